//! The evaluation harness behind `asyncshield-sim eval`: every method on the same episodes of every
//! scenario, in parallel, reproducibly.
//!
//! For each scenario (preset name or TOML path) and each method, episode `k` (from 0) uses seed
//! `first + k`, where `first` is `--seed` or the scenario's `[seeds] first`. Episodes are independent
//! functions of `(scenario, seed, method)` and are collected in seed order, so the results are identical for
//! any thread count. A method whose model file is missing is reported [`MethodStatus::Unavailable`] with the
//! file named, never replaced by another. A seed whose world cannot be generated is recorded as a setup
//! error (identically for every method, since the world does not depend on the method) and left out of the
//! metrics.
//!
//! [`crate::report`] turns an [`Evaluation`] into the paper's tables, JSON and CSV.

use asyncshield_core::metrics::EpisodeSummary;
use asyncshield_core::policy::OnnxPolicy;
use rayon::prelude::*;
use serde::Serialize;

use crate::baselines::{MethodId, Models};
use crate::episode::Episode;
use crate::scenario::{Scenario, ScenarioError};

/// What to evaluate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalConfig {
    /// Scenario preset names or TOML paths, in column order.
    pub scenarios: Vec<String>,
    /// `dotted.key=value` overrides applied to every scenario ([`Scenario::load_with`]).
    pub overrides: Vec<String>,
    /// Methods, in row order.
    pub methods: Vec<MethodId>,
    /// Episodes per method and scenario (`None`: the scenario's `[seeds] episodes`).
    pub episodes: Option<u64>,
    /// Seed of episode 0 (`None`: the scenario's `[seeds] first`, or `validation_first` on the validation
    /// split).
    pub seed: Option<u64>,
    /// Run the validation seeds (`[seeds] validation_first`) instead of the evaluation seeds: everything
    /// that is tuned or selected is tuned or selected there.
    pub validation: bool,
    /// Model files.
    pub models: Models,
    /// Worker threads (`None`: one per core). The results do not depend on it.
    pub threads: Option<usize>,
}

/// Why an evaluation could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    /// A scenario could not be loaded.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The worker pool could not be started.
    #[error("cannot start {threads} worker threads: {source}")]
    Threads {
        /// Requested threads.
        threads: usize,
        /// Rayon's reason.
        source: rayon::ThreadPoolBuildError,
    },
    /// Nothing to do.
    #[error("no {0} given")]
    Empty(&'static str),
    /// A method name is not known.
    #[error(transparent)]
    UnknownMethod(#[from] crate::baselines::UnknownMethodId),
}

/// One episode's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeResult {
    /// The seed.
    pub seed: u64,
    /// The summary, or why the episode could not be set up.
    pub summary: Result<EpisodeSummary, String>,
}

/// How a method fared on one scenario.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum MethodStatus {
    /// It ran every episode.
    Ran {
        /// In seed order.
        episodes: Vec<EpisodeResult>,
    },
    /// It could not be built (missing or refused model); the reason names the file.
    Unavailable {
        /// Why.
        reason: String,
    },
}

impl MethodStatus {
    /// The summaries of the episodes that ran, in seed order (empty when unavailable).
    pub fn summaries(&self) -> Vec<EpisodeSummary> {
        match self {
            MethodStatus::Ran { episodes } => episodes
                .iter()
                .filter_map(|e| e.summary.as_ref().ok().copied())
                .collect(),
            MethodStatus::Unavailable { .. } => Vec::new(),
        }
    }
}

/// One method on one scenario.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MethodResult {
    /// Which method.
    pub method: MethodId,
    /// Its table label.
    pub label: &'static str,
    /// Its episodes or why it did not run.
    pub status: MethodStatus,
}

/// Every method on one scenario.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScenarioResult {
    /// Scenario name.
    pub name: String,
    /// What was given on the command line (preset name or path).
    pub source: String,
    /// Network profile name (or `inline`).
    pub network: String,
    /// Seeds `first..first + episodes`.
    pub first_seed: u64,
    /// Episodes per method.
    pub episodes: u64,
    /// Circumscribed footprint radius of the robot in its first episode, m.
    pub robot_radius_m: Option<f64>,
    /// One entry per requested method, in request order.
    pub methods: Vec<MethodResult>,
}

impl ScenarioResult {
    /// The result of `method`, if it was requested.
    pub fn method(&self, method: MethodId) -> Option<&MethodResult> {
        self.methods.iter().find(|m| m.method == method)
    }
}

/// A whole evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    /// What was asked.
    pub config: EvalConfig,
    /// `asyncshield.trained_radius_m` of the AsyncShield model, when it loads (Collision Radius Inflation).
    pub trained_radius_m: Option<f64>,
    /// One entry per scenario, in request order.
    pub scenarios: Vec<ScenarioResult>,
}

/// What [`evaluate`] reports while it runs (from worker threads).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// Sent once before the first episode: how many episodes will run.
    Planned {
        /// Episodes in total.
        episodes: u64,
    },
    /// One episode finished.
    Finished,
}

/// The methods that run on `scenario`: all requested ones, except on the paper's Table III embodiments,
/// where AsyncShield runs with [`EMBODIMENT_CONTEXT`] only.
pub fn methods_for(config: &EvalConfig, scenario: &Scenario) -> Vec<MethodId> {
    if crate::paper::is_cross_embodiment(&scenario.name) {
        config
            .methods
            .iter()
            .copied()
            .filter(|m| *m == MethodId::AsyncShield || EMBODIMENT_CONTEXT.contains(m))
            .collect()
    } else {
        config.methods.clone()
    }
}

/// What runs beside the transferred policy on a Table III embodiment, so that its SR can be read: whether
/// the worlds are solvable for that body (the oracle), what the policy adds to its own base (re-projection +
/// pure pursuit, a correction of zero), what a planner that knows the body's kinematics reaches (DWA), and
/// what the daemon deploys (the policy behind the governor). Table III itself reports AsyncShield alone, as
/// the paper does; these go to the paired comparison and `solvability.md`.
pub const EMBODIMENT_CONTEXT: [MethodId; 4] = [
    MethodId::Oracle,
    MethodId::Reprojection,
    MethodId::NoRlAdapter,
    MethodId::AsyncShieldGovernor,
];

/// Runs every method of `config` on every scenario.
///
/// # Errors
/// [`EvalError`] when a scenario does not load, nothing was requested, or the pool cannot start.
pub fn evaluate(
    config: &EvalConfig,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Evaluation, EvalError> {
    if config.scenarios.is_empty() {
        return Err(EvalError::Empty("scenario"));
    }
    if config.methods.is_empty() {
        return Err(EvalError::Empty("method"));
    }
    let scenarios: Vec<Scenario> = config
        .scenarios
        .iter()
        .map(|s| Scenario::load_with(s, &config.overrides))
        .collect::<Result<_, _>>()?;
    let availability: Vec<(MethodId, Option<String>)> = config
        .methods
        .iter()
        .map(|&m| (m, m.build(&config.models).err().map(|e| e.to_string())))
        .collect();
    let unavailable = |m: MethodId| {
        availability
            .iter()
            .find(|(id, _)| *id == m)
            .and_then(|(_, r)| r.clone())
    };
    let planned: u64 = scenarios
        .iter()
        .map(|s| {
            let runnable = methods_for(config, s)
                .into_iter()
                .filter(|m| unavailable(*m).is_none())
                .count() as u64;
            runnable * (seeds(config, s).end - seeds(config, s).start)
        })
        .sum();
    progress(Progress::Planned { episodes: planned });
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(threads) = config.threads {
        pool = pool.num_threads(threads);
    }
    let pool = pool.build().map_err(|source| EvalError::Threads {
        threads: config.threads.unwrap_or(0),
        source,
    })?;
    let results = pool.install(|| {
        scenarios
            .iter()
            .zip(&config.scenarios)
            .map(|(scenario, source)| {
                evaluate_scenario(config, scenario, source, &unavailable, progress)
            })
            .collect()
    });
    let trained_radius_m = OnnxPolicy::from_path(&config.models.asyncshield)
        .ok()
        .map(|policy| policy.metadata().trained_radius_m);
    Ok(Evaluation {
        config: config.clone(),
        trained_radius_m,
        scenarios: results,
    })
}

/// The seeds of `scenario` under `config`.
pub fn seeds(config: &EvalConfig, scenario: &Scenario) -> std::ops::Range<u64> {
    let first = config.seed.unwrap_or(if config.validation {
        scenario.seeds.validation_first
    } else {
        scenario.seeds.first
    });
    first..first + config.episodes.unwrap_or(scenario.seeds.episodes)
}

fn evaluate_scenario(
    config: &EvalConfig,
    scenario: &Scenario,
    source: &str,
    unavailable: &dyn Fn(MethodId) -> Option<String>,
    progress: &(dyn Fn(Progress) + Sync),
) -> ScenarioResult {
    let seeds = seeds(config, scenario);
    let robot_radius_m = seeds
        .clone()
        .find_map(|seed| Episode::new(scenario, seed).ok())
        .map(|e| e.footprint().circumscribed_radius_m());
    let methods = methods_for(config, scenario)
        .into_iter()
        .map(|method| {
            let status = match unavailable(method) {
                Some(reason) => MethodStatus::Unavailable { reason },
                None => {
                    let episodes = seeds
                        .clone()
                        .into_par_iter()
                        .map_init(
                            || method.build(&config.models),
                            |built, seed| {
                                let summary = match built {
                                    Ok(runner) => method
                                        .run_episode(runner, scenario, seed)
                                        .map_err(|e| e.to_string()),
                                    Err(e) => Err(e.to_string()),
                                };
                                progress(Progress::Finished);
                                EpisodeResult { seed, summary }
                            },
                        )
                        .collect();
                    MethodStatus::Ran { episodes }
                }
            };
            MethodResult {
                method,
                label: method.label(),
                status,
            }
        })
        .collect();
    let network = scenario
        .network_source
        .profile
        .clone()
        .unwrap_or_else(|| "inline".to_owned());
    ScenarioResult {
        name: scenario.name.clone(),
        source: source.to_owned(),
        network,
        first_seed: seeds.start,
        episodes: seeds.end - seeds.start,
        robot_radius_m,
        methods,
    }
}

/// Fig. 3's episode rule: the `count` seeds on which `methods` disagree most. A seed's disagreement is
/// `min(successes, failures)` among the methods that ran it (a 2–2 split beats 3–1 beats unanimity), ties
/// broken by the number of distinct outcomes (success / collision / time-out), then by the lower seed.
/// Seeds some method could not run are skipped.
pub fn challenging_seeds(
    scenario: &ScenarioResult,
    methods: &[MethodId],
    count: usize,
) -> Vec<u64> {
    use asyncshield_core::metrics::Outcome;
    let ran: Vec<&Vec<EpisodeResult>> = methods
        .iter()
        .filter_map(|m| match &scenario.method(*m)?.status {
            MethodStatus::Ran { episodes } => Some(episodes),
            MethodStatus::Unavailable { .. } => None,
        })
        .collect();
    let Some(first) = ran.first() else {
        return Vec::new();
    };
    let mut scored: Vec<(usize, usize, u64)> = (0..first.len())
        .filter_map(|i| {
            let outcomes: Option<Vec<Outcome>> = ran
                .iter()
                .map(|eps| eps[i].summary.as_ref().ok().map(|s| s.outcome))
                .collect();
            let outcomes = outcomes?;
            let successes = outcomes.iter().filter(|o| **o == Outcome::Success).count();
            let distinct = [Outcome::Success, Outcome::Collision, Outcome::Timeout]
                .iter()
                .filter(|k| outcomes.contains(k))
                .count();
            Some((
                successes.min(outcomes.len() - successes),
                distinct,
                first[i].seed,
            ))
        })
        .collect();
    scored.sort_by(|a, b| b.0.cmp(&a.0).then(b.1.cmp(&a.1)).then(a.2.cmp(&b.2)));
    scored
        .into_iter()
        .take(count)
        .map(|(.., seed)| seed)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use asyncshield_core::metrics::Outcome;

    fn summary(seed: u64, outcome: Outcome) -> EpisodeResult {
        EpisodeResult {
            seed,
            summary: Ok(EpisodeSummary {
                episode: seed,
                outcome,
                duration_s: 1.0,
                steps: 20,
                mean_cte_m: 0.1,
                risk_steps: 0,
                episode_cost: 0.0,
                contact: None,
            }),
        }
    }

    #[test]
    fn challenging_seeds_prefer_split_outcomes_then_low_seeds() {
        use Outcome::{Collision as C, Success as S, Timeout as T};
        let runs = [
            [S, S, C, S, C],
            [S, C, C, S, T],
            [S, C, S, C, T],
            [S, S, C, C, C],
        ];
        let scenario = ScenarioResult {
            name: "x".into(),
            source: "x".into(),
            network: "ideal".into(),
            first_seed: 10,
            episodes: 5,
            robot_radius_m: None,
            methods: [
                MethodId::Naive,
                MethodId::Rtc,
                MethodId::Reprojection,
                MethodId::NoRlAdapter,
            ]
            .into_iter()
            .zip(runs)
            .map(|(method, outcomes)| MethodResult {
                method,
                label: method.label(),
                status: MethodStatus::Ran {
                    episodes: outcomes
                        .iter()
                        .enumerate()
                        .map(|(i, o)| summary(10 + i as u64, *o))
                        .collect(),
                },
            })
            .collect(),
        };
        let methods = [
            MethodId::Naive,
            MethodId::Rtc,
            MethodId::Reprojection,
            MethodId::NoRlAdapter,
        ];
        // Seed 10: 4–0; 11: 2–2 (S, C); 12: 1–3; 13: 2–2; 14: 0–4 with two kinds of failure.
        assert_eq!(challenging_seeds(&scenario, &methods, 4), [11, 13, 12, 14]);
    }

    #[test]
    fn embodiments_run_the_policy_with_its_context_and_profiles_run_everything() {
        let config = EvalConfig {
            scenarios: Vec::new(),
            overrides: Vec::new(),
            methods: MethodId::ALL.to_vec(),
            episodes: None,
            seed: None,
            validation: false,
            models: Models::default(),
            threads: None,
        };
        // In request order (here: table order), whatever the order of EMBODIMENT_CONTEXT.
        let racecar = Scenario::load("paper-eval-racecar-a").unwrap();
        assert_eq!(
            methods_for(&config, &racecar),
            [
                MethodId::AsyncShield,
                MethodId::NoRlAdapter,
                MethodId::AsyncShieldGovernor,
                MethodId::Reprojection,
                MethodId::Oracle,
            ]
        );
        let mixed = Scenario::load("paper-eval-mixed").unwrap();
        assert_eq!(methods_for(&config, &mixed), MethodId::ALL);
    }
}
