//! The paper's tables from an [`Evaluation`]: Markdown for people, JSON for tools, CSV per episode.
//!
//! - **Table I** (main comparison): AsyncShield, A2C2, RTC, Naive, then ours beyond the paper (AsyncShield +
//!   governor, re-projection + pure pursuit); SR with its Wilson 95 % interval, CTE (episode-weighted) with
//!   a normal 95 % interval, RER (pooled over steps), TTG on the shared-success set of the Table I methods
//!   that ran, whose size is stated.
//! - **Table II** (ablations): AsyncShield (Full), w/o temporal alignment, w/o RL adapter, w/o safety.
//! - **Table III** (cross-embodiment): AsyncShield on the Doggo / Racecar scenarios, with the Collision
//!   Radius Inflation in force (robot radius − the model's trained radius).
//! - **Paired with AsyncShield** (beyond the paper): on each scenario, AsyncShield (Full) against every other
//!   method seed by seed — the seeds only one of the two solved, and the exact McNemar p-value
//!   ([`crate::paired`]). On Table III's embodiments the others are [`crate::eval::EMBODIMENT_CONTEXT`].
//! - **Reference methods and solvability** (beyond the paper): the oracle (the ceiling) and the blind fresh
//!   follower (the VLA alone) beside every method, each method's SR over all seeds and over the seeds the
//!   oracle solved, its RER, and what its collisions touched ([`CollisionAnatomy`]), on every scenario.
//!
//! Scenarios named in the paper's Table III go to Table III; every other scenario is a column group of
//! Tables I and II. Under each of our rows is the paper's, where the paper has one ([`crate::paper`]).
//! Metrics are core's ([`asyncshield_core::metrics::aggregate`]): one definition everywhere. Nothing here
//! depends on time or thread count, so the same evaluation gives the same bytes. This module computes the
//! tables; [`output`] writes them.

use std::collections::BTreeMap;

use asyncshield_core::metrics::{
    Contact, EpisodeSummary, MethodMetrics, Outcome, Touched, aggregate, median,
};
use serde::Serialize;

use crate::baselines::MethodId;
use crate::eval::{Evaluation, MethodStatus, ScenarioResult};
use crate::paired::Paired;
use crate::paper::{self, PaperRow, Table};

pub mod output;
pub use output::{episodes_csv, write};

/// Rows of Table I, in order (the paper's four, then ours).
pub const TABLE_I: [MethodId; 6] = [
    MethodId::AsyncShield,
    MethodId::A2c2,
    MethodId::Rtc,
    MethodId::Naive,
    MethodId::AsyncShieldGovernor,
    MethodId::Reprojection,
];

/// Rows of Table II, in order.
pub const TABLE_II: [MethodId; 4] = [
    MethodId::AsyncShield,
    MethodId::NoTemporalAlignment,
    MethodId::NoRlAdapter,
    MethodId::NoSafety,
];

/// z of a two-sided 95 % interval.
const Z_95: f64 = 1.959_963_984_540_054;

/// Wilson score interval of a binomial proportion, as fractions in `[0, 1]` (`(0, 1)` when `n = 0`).
pub fn wilson_interval(successes: usize, n: usize, z: f64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let n_f = n as f64;
    let p = successes as f64 / n_f;
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n_f)) / (1.0 + z2 / n_f);
    let half = z / (1.0 + z2 / n_f) * (p * (1.0 - p) / n_f + z2 / (4.0 * n_f * n_f)).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// One method's metrics on one scenario.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metrics {
    /// Core's aggregate (TTG over the shared-success set of the table the row is in).
    #[serde(flatten)]
    pub core: MethodMetrics,
    /// Wilson 95 % interval of SR, %.
    pub sr_ci95_pct: (f64, f64),
    /// Normal 95 % interval of the episode-weighted CTE, m.
    pub cte_ci95_m: (f64, f64),
    /// Collisions, %.
    pub collision_pct: f64,
    /// Time-outs, %.
    pub timeout_pct: f64,
}

impl Metrics {
    fn of(episodes: &[EpisodeSummary], core: MethodMetrics) -> Self {
        let n = episodes.len();
        let successes = episodes
            .iter()
            .filter(|e| e.outcome == Outcome::Success)
            .count();
        let (lo, hi) = wilson_interval(successes, n, Z_95);
        let pct = |outcome| {
            if n == 0 {
                0.0
            } else {
                100.0 * episodes.iter().filter(|e| e.outcome == outcome).count() as f64 / n as f64
            }
        };
        let half_m = if n > 1 {
            let var = episodes
                .iter()
                .map(|e| (e.mean_cte_m - core.cte_m).powi(2))
                .sum::<f64>()
                / (n - 1) as f64;
            Z_95 * (var / n as f64).sqrt()
        } else {
            0.0
        };
        Self {
            core,
            sr_ci95_pct: (100.0 * lo, 100.0 * hi),
            cte_ci95_m: (core.cte_m - half_m, core.cte_m + half_m),
            collision_pct: pct(Outcome::Collision),
            timeout_pct: pct(Outcome::Timeout),
        }
    }
}

/// A row of a table: ours, or why there is none, and the paper's.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    /// Which method.
    pub method: MethodId,
    /// Its label.
    pub label: &'static str,
    /// Our metrics, `None` when the method was unavailable.
    pub ours: Option<Metrics>,
    /// Why it was unavailable.
    pub unavailable: Option<String>,
    /// Seeds whose episode could not be set up (left out of the metrics).
    pub setup_errors: usize,
    /// The paper's row.
    pub paper: Option<PaperRow>,
}

/// One scenario's rows of one table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TableColumn {
    /// Scenario name.
    pub scenario: String,
    /// Network profile.
    pub network: String,
    /// Seeds `first_seed..first_seed + episodes`.
    pub first_seed: u64,
    /// Episodes per method.
    pub episodes: u64,
    /// Shared-success set size (Table I), and the paper's.
    pub shared_successes: Option<(usize, Option<usize>)>,
    /// Collision Radius Inflation applied to the AsyncShield policy, m (Table III).
    pub inflation_m: Option<f64>,
    /// The rows.
    pub rows: Vec<Row>,
}

/// AsyncShield (Full) against one other method on one scenario, on the seeds both ran.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairedRow {
    /// The other method.
    pub method: MethodId,
    /// Its label.
    pub label: &'static str,
    /// A = AsyncShield (Full), B = `method`.
    pub paired: Paired,
}

/// Every paired comparison on one scenario.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairedColumn {
    /// Scenario name.
    pub scenario: String,
    /// One row per other method that ran, in request order.
    pub rows: Vec<PairedRow>,
}

/// Every table of an evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// Table I columns (one per scenario).
    pub table_i: Vec<TableColumn>,
    /// Table II columns.
    pub table_ii: Vec<TableColumn>,
    /// Table III rows (one column per embodiment scenario).
    pub table_iii: Vec<TableColumn>,
    /// AsyncShield against the others, seed by seed, on every scenario (on Table III's embodiments against
    /// [`crate::eval::EMBODIMENT_CONTEXT`]).
    pub paired: Vec<PairedColumn>,
    /// Every method's SR over all seeds and over the oracle-solved ones, on every scenario.
    pub solvability: Vec<SolvabilityColumn>,
    /// `asyncshield.trained_radius_m` of the AsyncShield model, m.
    pub trained_radius_m: Option<f64>,
}

/// One method's success over all seeds and over the oracle-solved ones.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SolvabilityRow {
    /// Which method.
    pub method: MethodId,
    /// Its label.
    pub label: &'static str,
    /// SR over every seed it ran, %.
    pub sr_pct: f64,
    /// Collisions, %.
    pub collision_pct: f64,
    /// SR over the seeds the oracle solved, % (`None` when the oracle did not run or solved none).
    pub solvable_sr_pct: Option<f64>,
    /// Mean per-episode Eq. 5 cost `J_c` (ground-truth clearance; a collision adds the cost of the steps it
    /// cut off), the quantity the training constraint bounds.
    pub mean_episode_cost: f64,
    /// Risk exposure rate over every seed it ran (pooled over steps), %: the oracle's is the RER of a driver
    /// that solves every world.
    pub rer_pct: f64,
    /// What its collisions touched and how.
    pub collisions: CollisionAnatomy,
}

/// What a method's collisions touched, and whether the robot drove into it ([`Contact`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct CollisionAnatomy {
    /// Collisions.
    pub collisions: usize,
    /// Of those, with a wall.
    pub walls: usize,
    /// With a static obstacle.
    pub static_obstacles: usize,
    /// With a moving obstacle.
    pub moving_obstacles: usize,
    /// Collisions in which the robot itself closed at [`DROVE_IN_MPS`] or faster.
    pub drove_in: usize,
    /// Median of the robot's closing speed over its collisions, m/s (`None` without any).
    pub median_robot_closing_mps: Option<f64>,
    /// Median of the obstacle's own closing speed over the collisions with moving obstacles, m/s.
    pub median_moving_obstacle_closing_mps: Option<f64>,
}

/// A robot closing on what it touched at this speed or faster drove into it, m/s (about a tenth of the
/// chassis' top speed; below it the robot was stopped, turning in place or grazing).
pub const DROVE_IN_MPS: f64 = 0.1;

impl CollisionAnatomy {
    /// The anatomy of `episodes`' collisions (those the simulator resolved a contact for).
    pub fn of(episodes: &[EpisodeSummary]) -> Self {
        let contacts: Vec<Contact> = episodes.iter().filter_map(|e| e.contact).collect();
        let touched = |t: Touched| contacts.iter().filter(|c| c.touched == t).count();
        let robot: Vec<f64> = contacts.iter().map(|c| c.robot_closing_mps).collect();
        let moving: Vec<f64> = contacts
            .iter()
            .filter(|c| c.touched == Touched::MovingObstacle)
            .map(|c| c.obstacle_closing_mps)
            .collect();
        Self {
            collisions: contacts.len(),
            walls: touched(Touched::Wall),
            static_obstacles: touched(Touched::StaticObstacle),
            moving_obstacles: touched(Touched::MovingObstacle),
            drove_in: robot.iter().filter(|&&v| v >= DROVE_IN_MPS).count(),
            median_robot_closing_mps: median(robot),
            median_moving_obstacle_closing_mps: median(moving),
        }
    }
}

/// The solvability rows of one scenario.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SolvabilityColumn {
    /// Scenario name.
    pub scenario: String,
    /// Seeds the oracle solved, and the seeds it ran (`None` when it did not run).
    pub oracle_solved: Option<(usize, usize)>,
    /// Every method that ran, in request order.
    pub rows: Vec<SolvabilityRow>,
}

fn solvability_column(scenario: &ScenarioResult) -> SolvabilityColumn {
    let oracle = scenario
        .method(MethodId::Oracle)
        .map(|m| successes_by_seed(&m.status))
        .filter(|by_seed| !by_seed.is_empty());
    let solvable: Option<Vec<u64>> = oracle.as_ref().map(|by_seed| {
        by_seed
            .iter()
            .filter(|(_, solved)| **solved)
            .map(|(seed, _)| *seed)
            .collect()
    });
    let percent = |count: usize, total: usize| 100.0 * count as f64 / total.max(1) as f64;
    let rows = scenario
        .methods
        .iter()
        .filter_map(|m| {
            let episodes = m.status.summaries();
            if episodes.is_empty() {
                return None;
            }
            let count = |outcome| episodes.iter().filter(|e| e.outcome == outcome).count();
            let by_seed = successes_by_seed(&m.status);
            let solvable_sr_pct = solvable.as_ref().filter(|s| !s.is_empty()).map(|seeds| {
                let solved = seeds
                    .iter()
                    .filter(|s| by_seed.get(s) == Some(&true))
                    .count();
                percent(solved, seeds.len())
            });
            Some(SolvabilityRow {
                method: m.method,
                label: m.label,
                sr_pct: percent(count(Outcome::Success), episodes.len()),
                collision_pct: percent(count(Outcome::Collision), episodes.len()),
                solvable_sr_pct,
                mean_episode_cost: episodes.iter().map(|e| e.episode_cost).sum::<f64>()
                    / episodes.len() as f64,
                rer_pct: aggregate(&[&episodes])[0].rer_pct,
                collisions: CollisionAnatomy::of(&episodes),
            })
        })
        .collect();
    SolvabilityColumn {
        scenario: scenario.name.clone(),
        oracle_solved: solvable
            .zip(oracle)
            .map(|(solvable, all)| (solvable.len(), all.len())),
        rows,
    }
}

fn column(
    scenario: &ScenarioResult,
    methods: &[MethodId],
    table: Table,
    trained_radius_m: Option<f64>,
) -> TableColumn {
    let present: Vec<_> = methods.iter().filter_map(|m| scenario.method(*m)).collect();
    let ran: Vec<(MethodId, Vec<EpisodeSummary>)> = present
        .iter()
        .filter(|m| matches!(m.status, MethodStatus::Ran { .. }))
        .map(|m| (m.method, m.status.summaries()))
        .collect();
    let slices: Vec<&[EpisodeSummary]> = ran.iter().map(|(_, e)| e.as_slice()).collect();
    let aggregated = aggregate(&slices);
    let rows = present
        .iter()
        .map(|m| {
            let index = ran.iter().position(|(id, _)| *id == m.method);
            let (unavailable, setup_errors) = match &m.status {
                MethodStatus::Unavailable { reason } => (Some(reason.clone()), 0),
                MethodStatus::Ran { episodes } => {
                    (None, episodes.iter().filter(|e| e.summary.is_err()).count())
                }
            };
            Row {
                method: m.method,
                label: m.label,
                ours: index.map(|i| Metrics::of(&ran[i].1, aggregated[i])),
                unavailable,
                setup_errors,
                paper: paper::reference(table, &scenario.name, m.method),
            }
        })
        .collect();
    let shared = (table == Table::Main)
        .then(|| {
            aggregated
                .first()
                .map(|m| (m.shared_successes, paper::shared_successes(&scenario.name)))
        })
        .flatten();
    let inflation_m = (table == Table::CrossEmbodiment)
        .then(|| {
            scenario
                .robot_radius_m
                .zip(trained_radius_m)
                .map(|(r, t)| r - t)
        })
        .flatten();
    TableColumn {
        scenario: scenario.name.clone(),
        network: scenario.network.clone(),
        first_seed: scenario.first_seed,
        episodes: scenario.episodes,
        shared_successes: shared,
        inflation_m,
        rows,
    }
}

/// Success per episode seed (`EpisodeSummary::episode`, the key the shared-success set pairs on); empty
/// when the method did not run.
fn successes_by_seed(status: &MethodStatus) -> BTreeMap<u64, bool> {
    status
        .summaries()
        .iter()
        .map(|s| (s.episode, s.outcome == Outcome::Success))
        .collect()
}

fn paired_column(scenario: &ScenarioResult) -> PairedColumn {
    let reference = scenario
        .method(MethodId::AsyncShield)
        .map_or_else(BTreeMap::new, |m| successes_by_seed(&m.status));
    let rows = if reference.is_empty() {
        Vec::new()
    } else {
        scenario
            .methods
            .iter()
            .filter(|m| m.method != MethodId::AsyncShield && !m.method.is_reference())
            .filter_map(|m| {
                let other = successes_by_seed(&m.status);
                (!other.is_empty()).then(|| PairedRow {
                    method: m.method,
                    label: m.label,
                    paired: Paired::of(
                        reference
                            .iter()
                            .filter_map(|(seed, a)| other.get(seed).map(|b| (*a, *b))),
                    ),
                })
            })
            .collect()
    };
    PairedColumn {
        scenario: scenario.name.clone(),
        rows,
    }
}

impl Report {
    /// The tables of `evaluation`.
    pub fn new(evaluation: &Evaluation) -> Self {
        let (embodiments, profiles): (Vec<&ScenarioResult>, Vec<&ScenarioResult>) = evaluation
            .scenarios
            .iter()
            .partition(|s| paper::is_cross_embodiment(&s.name));
        let t = evaluation.trained_radius_m;
        let has_rows = |c: &TableColumn| !c.rows.is_empty();
        Self {
            table_i: profiles
                .iter()
                .map(|s| column(s, &TABLE_I, Table::Main, t))
                .filter(has_rows)
                .collect(),
            table_ii: profiles
                .iter()
                .map(|s| column(s, &TABLE_II, Table::Ablation, t))
                .filter(has_rows)
                .collect(),
            table_iii: embodiments
                .iter()
                .map(|s| column(s, &[MethodId::AsyncShield], Table::CrossEmbodiment, t))
                .filter(has_rows)
                .collect(),
            paired: evaluation
                .scenarios
                .iter()
                .map(paired_column)
                .filter(|c| !c.rows.is_empty())
                .collect(),
            solvability: evaluation
                .scenarios
                .iter()
                .map(solvability_column)
                .filter(|c| !c.rows.is_empty())
                .collect(),
            trained_radius_m: t,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::output::p_cell;
    use super::*;
    use crate::baselines::Models;
    use crate::eval::{EpisodeResult, EvalConfig, MethodResult};

    #[test]
    fn same_command_twice_gives_identical_tables_whatever_the_thread_count() {
        let config = |threads| EvalConfig {
            scenarios: vec!["paper-eval-mixed".into()],
            overrides: Vec::new(),
            methods: vec![MethodId::Naive, MethodId::Rtc, MethodId::AsyncShield],
            episodes: Some(3),
            seed: Some(5),
            validation: false,
            models: Models {
                asyncshield: "/nonexistent/asyncshield.onnx".into(),
                ..Models::default()
            },
            threads: Some(threads),
        };
        let render = |threads| {
            let evaluation = crate::eval::evaluate(&config(threads), &|_| {}).unwrap();
            let report = Report::new(&evaluation);
            (
                report.table_i_markdown(),
                report.to_json(),
                episodes_csv(&evaluation),
            )
        };
        let (md, json, csv) = render(2);
        assert_eq!((md.clone(), json.clone(), csv.clone()), render(2));
        assert_eq!((md.clone(), json, csv.clone()), render(1));
        assert_eq!(csv.lines().count(), 1 + 2 * 3, "{csv}");
        assert!(md.contains("asyncshield.onnx does not exist"), "{md}");
    }

    #[test]
    fn wilson_matches_reference_values() {
        // Reference values computed independently (Python, the textbook Wilson score formula).
        let (lo, hi) = wilson_interval(480, 600, Z_95);
        assert!(
            (lo - 0.766_130_348).abs() < 1e-8 && (hi - 0.830_052_631).abs() < 1e-8,
            "{lo} {hi}"
        );
        // Never outside [0, 1], and wide for tiny n.
        assert_eq!(wilson_interval(0, 0, Z_95), (0.0, 1.0));
        let (lo, hi) = wilson_interval(0, 10, Z_95);
        assert!(lo == 0.0 && (hi - 0.2775).abs() < 1e-3, "{hi}");
    }

    fn episode(
        seed: u64,
        outcome: Outcome,
        duration_s: f64,
        steps: u64,
        cte: f64,
        risk: u64,
    ) -> EpisodeResult {
        EpisodeResult {
            seed,
            summary: Ok(EpisodeSummary {
                episode: seed,
                outcome,
                duration_s,
                steps,
                mean_cte_m: cte,
                risk_steps: risk,
                episode_cost: 0.0,
                contact: None,
            }),
        }
    }

    /// Two methods on three seeds, hand-made: every aggregate is checked by hand.
    fn synthetic() -> Evaluation {
        use Outcome::*;
        let a = vec![
            episode(0, Success, 8.0, 160, 0.5, 0),
            episode(1, Success, 10.0, 200, 0.7, 20),
            episode(2, Collision, 3.0, 60, 1.5, 30),
        ];
        let b = vec![
            episode(0, Success, 9.0, 180, 0.4, 18),
            episode(1, Timeout, 30.0, 600, 2.0, 0),
            episode(2, Success, 7.0, 140, 0.6, 0),
        ];
        let models = Models {
            asyncshield: "/nonexistent/m.onnx".into(),
            ..Models::default()
        };
        let method = |method: MethodId, episodes| MethodResult {
            method,
            label: method.label(),
            status: MethodStatus::Ran { episodes },
        };
        Evaluation {
            config: EvalConfig {
                scenarios: vec!["paper-eval-mixed".into()],
                overrides: Vec::new(),
                methods: vec![MethodId::Rtc, MethodId::Naive, MethodId::A2c2],
                episodes: Some(3),
                seed: Some(0),
                validation: false,
                models,
                threads: None,
            },
            trained_radius_m: None,
            scenarios: vec![ScenarioResult {
                name: "paper-eval-mixed".into(),
                source: "paper-eval-mixed".into(),
                network: "mixed".into(),
                first_seed: 0,
                episodes: 3,
                robot_radius_m: Some(0.3),
                methods: vec![
                    method(MethodId::Rtc, a),
                    method(MethodId::Naive, b),
                    MethodResult {
                        method: MethodId::A2c2,
                        label: MethodId::A2c2.label(),
                        status: MethodStatus::Unavailable {
                            reason: "A2C2: model file /x/a2c2-head.onnx does not exist".into(),
                        },
                    },
                ],
            }],
        }
    }

    #[test]
    fn asyncshield_is_paired_seed_by_seed_with_every_method_that_ran() {
        let mut evaluation = synthetic();
        assert!(
            Report::new(&evaluation).paired.is_empty(),
            "no AsyncShield, no pairs"
        );
        assert!(
            Report::new(&evaluation)
                .paired_markdown()
                .contains("did not run")
        );
        use Outcome::*;
        // Seed 1 is missing: pairs are formed on the seeds both ran.
        let ours = vec![
            episode(0, Collision, 4.0, 80, 0.5, 0),
            episode(2, Success, 9.0, 180, 0.5, 0),
        ];
        evaluation.scenarios[0].methods.push(MethodResult {
            method: MethodId::AsyncShield,
            label: MethodId::AsyncShield.label(),
            status: MethodStatus::Ran { episodes: ours },
        });
        let report = Report::new(&evaluation);
        let rows = &report.paired[0].rows;
        // RTC: seed 0 S, seed 2 C; Naive: seed 0 S, seed 2 S. The unavailable A2C2 has no row.
        let counts: Vec<_> = rows
            .iter()
            .map(|r| (r.method, r.paired.pairs, r.paired.only_a, r.paired.only_b))
            .collect();
        assert_eq!(
            counts,
            [(MethodId::Rtc, 2, 1, 1), (MethodId::Naive, 2, 0, 1)]
        );
        let md = report.paired_markdown();
        assert!(md.contains("| Naive | 0 : 1, p = 1.00 |"), "{md}");
        assert!(!md.contains("A2C2"), "{md}");
        assert_eq!(p_cell(2.374e-4), "2.4e-4");
        assert_eq!(
            (p_cell(0.1215), p_cell(0.0438), p_cell(0.00283)),
            ("0.12".into(), "0.044".into(), "0.0028".into())
        );
    }

    #[test]
    fn aggregation_on_synthetic_episodes() {
        let report = Report::new(&synthetic());
        let column = &report.table_i[0];
        // Only seed 0 is solved by both: shared-success set of size 1, TTG 8.0 and 9.0.
        assert_eq!(column.shared_successes, Some((1, Some(100))));
        let rtc = column
            .rows
            .iter()
            .find(|r| r.method == MethodId::Rtc)
            .unwrap()
            .ours
            .as_ref()
            .unwrap();
        let naive = column
            .rows
            .iter()
            .find(|r| r.method == MethodId::Naive)
            .unwrap()
            .ours
            .as_ref()
            .unwrap();
        assert_eq!((rtc.core.ttg_s, naive.core.ttg_s), (Some(8.0), Some(9.0)));
        // SR 2/3; CTE episode-weighted (0.5 + 0.7 + 1.5) / 3, not step-weighted; RER pooled 50 / 420 steps.
        assert!((rtc.core.success_rate_pct - 200.0 / 3.0).abs() < 1e-9);
        assert!((rtc.core.cte_m - 0.9).abs() < 1e-12);
        assert!((rtc.core.rer_pct - 100.0 * 50.0 / 420.0).abs() < 1e-9);
        assert!((naive.core.rer_pct - 100.0 * 18.0 / 920.0).abs() < 1e-9);
        assert!((rtc.collision_pct - 100.0 / 3.0).abs() < 1e-9 && naive.timeout_pct > 33.0);
        // The unavailable method is listed with its reason, never with numbers.
        let a2c2 = column
            .rows
            .iter()
            .find(|r| r.method == MethodId::A2c2)
            .unwrap();
        assert!(
            a2c2.ours.is_none()
                && a2c2
                    .unavailable
                    .as_deref()
                    .unwrap()
                    .contains("a2c2-head.onnx")
        );
        let md = report.table_i_markdown();
        assert!(
            md.contains("unavailable") && md.contains("a2c2-head.onnx"),
            "{md}"
        );
        assert!(md.contains("paper-eval-mixed 1/3 (paper 100/600)"), "{md}");
        // The paper's RTC mixed row sits under ours.
        assert!(md.contains("| 30.0 | 1.178 | 4.0 | 9.81 |"), "{md}");
    }

    /// The synthetic evaluation with a contact on RTC's collision (seed 2): it drove into a moving obstacle.
    fn with_contact() -> Evaluation {
        let mut evaluation = synthetic();
        let MethodStatus::Ran { episodes } = &mut evaluation.scenarios[0].methods[0].status else {
            unreachable!("RTC ran")
        };
        if let Ok(summary) = &mut episodes[2].summary {
            summary.contact = Some(Contact {
                touched: Touched::MovingObstacle,
                robot_closing_mps: 0.5,
                obstacle_closing_mps: -0.25,
            });
        }
        evaluation
    }

    #[test]
    fn csv_has_one_line_per_episode() {
        let csv = episodes_csv(&with_contact());
        assert_eq!(csv.lines().count(), 1 + 6);
        assert!(
            csv.contains(
                "paper-eval-mixed,rtc,2,collision,3,60,1.5,30,0,moving_obstacle,0.5,-0.25,\n"
            ),
            "{csv}"
        );
        assert!(
            csv.contains("paper-eval-mixed,naive,1,timeout,30,600,2,0,0,,,,\n"),
            "{csv}"
        );
    }

    #[test]
    fn the_collision_anatomy_counts_what_was_touched() {
        let report = Report::new(&with_contact());
        let rows = &report.solvability[0].rows;
        assert_eq!(
            rows[0].collisions,
            CollisionAnatomy {
                collisions: 1,
                walls: 0,
                static_obstacles: 0,
                moving_obstacles: 1,
                drove_in: 1,
                median_robot_closing_mps: Some(0.5),
                median_moving_obstacle_closing_mps: Some(-0.25),
            }
        );
        assert_eq!(rows[1].collisions, CollisionAnatomy::default());
        // RER pooled over RTC's 420 steps, 50 of them at risk.
        assert!((rows[0].rer_pct - 100.0 * 50.0 / 420.0).abs() < 1e-9);
        let md = report.solvability_markdown();
        assert!(
            md.contains("| RTC-style stitching | 1 | 0 | 0 | 1 | 1 | 0.50 | -0.25 |"),
            "{md}"
        );
        assert!(md.contains("| Naive | 0 | 0 | 0 | 0 | 0 | — | — |"), "{md}");
        // One table per scenario; RTC: SR 2/3, 1 collision in 3, no oracle, RER 50/420 steps, J_c 0.
        assert!(
            md.contains("`paper-eval-mixed`: the oracle did not run.\n\n| Method | SR % |"),
            "{md}"
        );
        assert!(
            md.contains("| RTC-style stitching | 66.7 | 33.3 | — | 11.90 | 0 |"),
            "{md}"
        );
        assert_eq!(median(vec![3.0, 1.0, 2.0, 10.0]), Some(2.5));
        assert_eq!(median(Vec::new()), None);
    }
}
