//! The report as files: Markdown tables for people, JSON for tools, one CSV line per episode.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::{DROVE_IN_MPS, Metrics, Report, Row, TableColumn};
use crate::baselines::MethodId;
use crate::eval::{Evaluation, MethodStatus};
use crate::paper::{self, PaperRow};

impl Report {
    /// Table I as Markdown.
    pub fn table_i_markdown(&self) -> String {
        let mut md = String::from("## Table I — main comparison\n\n");
        md += "SR with its Wilson 95 % interval; CTE episode-weighted, the distance to the VLA intent in force \
               on the robot placed at the true pose of its anchor; RER pooled over all steps; TTG on the \
               shared-success set (episodes every Table I method that ran solved), and each method's own \
               median TTG over its own successes.\n\n";
        grid(
            &mut md,
            &self.table_i,
            &["SR %", "CTE m", "RER %", "TTG s", "own median TTG s"],
            |m, p| {
                let [sr, cte, rer] = sr_cte_rer_cells(m, p);
                [
                    sr,
                    cte,
                    rer,
                    (
                        m.map(|m| m.core.ttg_s.map_or("—".into(), |v| format!("{v:.2}"))),
                        p.and_then(|p| p.ttg_s).map(|v| format!("{v:.2}")),
                    ),
                    (
                        m.map(|m| {
                            m.core
                                .own_median_ttg_s
                                .map_or("—".into(), |v| format!("{v:.2}"))
                        }),
                        None,
                    ),
                ]
            },
        );
        md += "\nShared-success set:";
        for c in &self.table_i {
            match c.shared_successes {
                Some((n, paper)) => {
                    let _ = write!(md, " {} {n}/{}", c.scenario, c.episodes);
                    if let Some(p) = paper {
                        let _ = write!(md, " (paper {p}/{})", paper::episodes());
                    }
                    md += ";";
                }
                None => md += &format!(" {} —;", c.scenario),
            }
        }
        md.pop();
        md += ".\n";
        footnotes(&mut md, &self.table_i);
        md
    }

    /// Table II as Markdown.
    pub fn table_ii_markdown(&self) -> String {
        let mut md = String::from("## Table II — ablations\n\n");
        grid(
            &mut md,
            &self.table_ii,
            &["SR %", "CTE m", "RER %"],
            sr_cte_rer_cells,
        );
        footnotes(&mut md, &self.table_ii);
        md
    }

    /// Table III as Markdown.
    pub fn table_iii_markdown(&self) -> String {
        let mut md = String::from("## Table III — zero-shot cross-embodiment (AsyncShield)\n\n");
        let trained = self
            .trained_radius_m
            .map_or("unknown (model unavailable)".into(), |t| {
                format!("{t:.3} m")
            });
        let _ = writeln!(
            md,
            "Collision Radius Inflation = robot radius − trained radius ({trained}).\n"
        );
        md += "| Embodiment | Network | Inflation m | | SR % [95 % CI] | RER % |\n|---|---|---|---|---|---|\n";
        for c in &self.table_iii {
            let inflation = c.inflation_m.map_or("—".into(), |v| format!("{v:+.3}"));
            for row in &c.rows {
                let ours = match &row.ours {
                    Some(m) => format!("{} | {:.2}", sr_cell(m), m.core.rer_pct),
                    None => "unavailable¹ | —".into(),
                };
                let _ = writeln!(
                    md,
                    "| {} | {} | {inflation} | ours | {ours} |",
                    c.scenario, c.network
                );
                if let Some(p) = row.paper {
                    let _ = writeln!(md, "| | | | paper | {:.1} | {:.2} |", p.sr_pct, p.rer_pct);
                }
            }
        }
        footnotes(&mut md, &self.table_iii);
        md
    }

    /// The paired comparisons as Markdown: one row per method, one cell per scenario.
    pub fn paired_markdown(&self) -> String {
        let mut md = String::from("## Paired with AsyncShield (Full), same seeds\n\n");
        if self.paired.is_empty() {
            md += "AsyncShield (Full) did not run, or nothing ran beside it.\n";
            return md;
        }
        md += "Per cell: seeds only AsyncShield (Full) solved : seeds only the row's method solved, and the \
               exact two-sided McNemar p-value of \"both succeed equally often\" (the seeds both solved or \
               both failed carry no information about the difference).\n\n| Method |";
        for c in &self.paired {
            let _ = write!(md, " {} |", c.scenario);
        }
        md += "\n|---|";
        md += &"---|".repeat(self.paired.len());
        md.push('\n');
        // Rows in the first scenario's order, as in the other tables.
        let methods: Vec<(MethodId, &str)> = self.paired[0]
            .rows
            .iter()
            .map(|r| (r.method, r.label))
            .collect();
        for (method, label) in methods {
            let _ = write!(md, "| {label} |");
            for c in &self.paired {
                match c.rows.iter().find(|r| r.method == method) {
                    Some(r) => {
                        let p = &r.paired;
                        let _ = write!(
                            md,
                            " {} : {}, p = {} |",
                            p.only_a,
                            p.only_b,
                            p_cell(p.p_value)
                        );
                    }
                    None => md += " — |",
                }
            }
            md.push('\n');
        }
        md
    }

    /// The reference methods and every method's SR on the oracle-solvable seeds, as Markdown.
    pub fn solvability_markdown(&self) -> String {
        let mut md = String::from("## Reference methods and oracle-solvable seeds\n\n");
        md += "The oracle knows the obstacles' future and commands the actuator: a seed it solves is \
               solvable. The blind fresh follower tracks zero-latency intents without LiDAR: how safe the \
               emulated VLA is on its own. Every method's SR over all seeds and over the seeds the oracle \
               solved, and its mean per-episode cost J_c (Eq. 5 on the ground-truth clearance, plus a \
               collision's cost of the steps it cut off: what the training constraint bounds).\n\n";
        if self.solvability.is_empty() {
            md += "Nothing ran.\n";
            return md;
        }
        // One table per scenario: Table III's embodiments run fewer methods than Tables I and II.
        for c in &self.solvability {
            let oracle = c
                .oracle_solved
                .map_or("the oracle did not run".into(), |(solved, ran)| {
                    format!("the oracle solves {solved}/{ran} seeds")
                });
            let _ = write!(
                md,
                "`{}`: {oracle}.\n\n| Method | SR % | collisions % | SR on solvable % | RER % | J_c |\n\
                 |---|---|---|---|---|---|\n",
                c.scenario
            );
            for r in &c.rows {
                let solvable = r.solvable_sr_pct.map_or("—".into(), |v| format!("{v:.1}"));
                let _ = writeln!(
                    md,
                    "| {} | {:.1} | {:.1} | {solvable} | {:.2} | {:.0} |",
                    r.label, r.sr_pct, r.collision_pct, r.rer_pct, r.mean_episode_cost
                );
            }
            md.push('\n');
        }
        md += &self.collision_anatomy_markdown();
        md
    }

    /// Per scenario: what each method's collisions touched, and how many it drove into.
    fn collision_anatomy_markdown(&self) -> String {
        let mut md = format!(
            "\n### What the collisions touched\n\nAt each collision, ground truth: a wall, a static or a moving \
             obstacle, and the robot's own speed towards it along the contact normal. *Drove in*: the robot \
             closed at {DROVE_IN_MPS} m/s or faster; below that it was stopped, turning or grazing. A moving \
             obstacle's closing speed is its own, towards the robot (≤ 0: it had stopped or turned away).\n"
        );
        for c in &self.solvability {
            let _ = write!(
                md,
                "\n`{}`:\n\n| Method | collisions | walls | static obstacles | moving obstacles | drove in | \
                 median robot closing m/s | median moving obstacle closing m/s |\n\
                 |---|---|---|---|---|---|---|---|\n",
                c.scenario
            );
            for r in &c.rows {
                let a = &r.collisions;
                let cell = |v: Option<f64>| v.map_or("—".into(), |v| format!("{v:.2}"));
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {} | {} | {} | {} | {} |",
                    r.label,
                    a.collisions,
                    a.walls,
                    a.static_obstacles,
                    a.moving_obstacles,
                    a.drove_in,
                    cell(a.median_robot_closing_mps),
                    cell(a.median_moving_obstacle_closing_mps)
                );
            }
        }
        md
    }

    /// Every table, JSON (metrics and the paper's numbers; per-episode data is in the CSV).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("reports serialise")
    }
}

/// Two significant digits; scientific below 0.001.
pub(super) fn p_cell(p: f64) -> String {
    if p >= 0.001 {
        let decimals = (1 - p.log10().floor() as i32).max(2) as usize;
        format!("{p:.decimals$}")
    } else {
        format!("{p:.1e}")
    }
}

/// The SR, CTE and RER cells of Tables I and II: ours, then the paper's.
fn sr_cte_rer_cells(
    m: Option<&Metrics>,
    p: Option<&PaperRow>,
) -> [(Option<String>, Option<String>); 3] {
    [
        (m.map(sr_cell), p.map(|p| format!("{:.1}", p.sr_pct))),
        (
            m.map(|m| format!("{:.3}", m.core.cte_m)),
            p.and_then(|p| p.cte_m).map(|v| format!("{v:.3}")),
        ),
        (
            m.map(|m| format!("{:.2}", m.core.rer_pct)),
            p.map(|p| format!("{:.1}", p.rer_pct)),
        ),
    ]
}

fn sr_cell(m: &Metrics) -> String {
    format!(
        "{:.1} [{:.1}, {:.1}]",
        m.core.success_rate_pct, m.sr_ci95_pct.0, m.sr_ci95_pct.1
    )
}

/// A Markdown grid: methods down, `(scenario × metric)` across, an "ours" and a "paper" line per method.
fn grid<const N: usize>(
    md: &mut String,
    columns: &[TableColumn],
    metrics: &[&str; N],
    cells: impl Fn(Option<&Metrics>, Option<&PaperRow>) -> [(Option<String>, Option<String>); N],
) {
    if columns.is_empty() {
        md.push_str("No scenario of this table was evaluated.\n");
        return;
    }
    for c in columns {
        let _ = writeln!(
            md,
            "- `{}`: network `{}`, seeds {}..{} ({} episodes per method)",
            c.scenario,
            c.network,
            c.first_seed,
            c.first_seed + c.episodes,
            c.episodes
        );
    }
    md.push_str("\n| Method | |");
    for c in columns {
        for m in metrics {
            let _ = write!(md, " {} {m} |", c.scenario);
        }
    }
    md.push_str("\n|---|---|");
    md.push_str(&"---|".repeat(columns.len() * N));
    md.push('\n');
    let methods: Vec<(MethodId, &str)> = columns[0]
        .rows
        .iter()
        .map(|r| (r.method, r.label))
        .collect();
    for (method, label) in methods {
        let rows: Vec<Option<&Row>> = columns
            .iter()
            .map(|c| c.rows.iter().find(|r| r.method == method))
            .collect();
        let per_column: Vec<[(Option<String>, Option<String>); N]> = rows
            .iter()
            .map(|r| {
                cells(
                    r.and_then(|r| r.ours.as_ref()),
                    r.and_then(|r| r.paper.as_ref()),
                )
            })
            .collect();
        let unavailable = rows
            .iter()
            .any(|r| r.is_some_and(|r| r.unavailable.is_some()));
        let _ = write!(
            md,
            "| {label}{} | ours |",
            if unavailable { " ¹" } else { "" }
        );
        for (row, cells) in rows.iter().zip(&per_column) {
            for (ours, _) in cells {
                let text = match (row.and_then(|r| r.unavailable.as_ref()), ours) {
                    (Some(_), _) => "unavailable".to_owned(),
                    (None, Some(v)) => v.clone(),
                    (None, None) => "—".to_owned(),
                };
                let _ = write!(md, " {text} |");
            }
        }
        md.push('\n');
        if per_column
            .iter()
            .any(|cells| cells.iter().any(|(_, p)| p.is_some()))
        {
            md.push_str("| | paper |");
            for cells in &per_column {
                for (_, paper) in cells {
                    let _ = write!(md, " {} |", paper.as_deref().unwrap_or("—"));
                }
            }
            md.push('\n');
        }
    }
}

fn footnotes(md: &mut String, columns: &[TableColumn]) {
    let mut reasons: Vec<&str> = columns
        .iter()
        .flat_map(|c| &c.rows)
        .filter_map(|r| r.unavailable.as_deref())
        .collect();
    reasons.sort_unstable();
    reasons.dedup();
    if !reasons.is_empty() {
        md.push_str("\n¹ Not run — no substitute was used:\n");
        for reason in reasons {
            let _ = writeln!(md, "- {reason}");
        }
    }
    let errors: usize = columns
        .iter()
        .flat_map(|c| &c.rows)
        .map(|r| r.setup_errors)
        .sum();
    if errors > 0 {
        let _ = writeln!(
            md,
            "\n{errors} episode(s) could not be set up (no feasible world for the seed) and are left out."
        );
    }
}

/// Per-episode CSV: one line per (scenario, method, seed).
pub fn episodes_csv(evaluation: &Evaluation) -> String {
    let mut csv = String::from(
        "scenario,method,seed,outcome,duration_s,steps,mean_cte_m,risk_steps,episode_cost,touched,\
         robot_closing_mps,obstacle_closing_mps,error\n",
    );
    for scenario in &evaluation.scenarios {
        for method in &scenario.methods {
            let MethodStatus::Ran { episodes } = &method.status else {
                continue;
            };
            for e in episodes {
                let _ = match &e.summary {
                    Ok(s) => writeln!(
                        csv,
                        "{},{},{},{},{},{},{},{},{},{},",
                        scenario.name,
                        method.method,
                        e.seed,
                        snake_case(&s.outcome),
                        s.duration_s,
                        s.steps,
                        s.mean_cte_m,
                        s.risk_steps,
                        s.episode_cost,
                        s.contact.map_or(",,".into(), |c| format!(
                            "{},{},{}",
                            snake_case(&c.touched),
                            c.robot_closing_mps,
                            c.obstacle_closing_mps
                        )),
                    ),
                    Err(error) => writeln!(
                        csv,
                        "{},{},{},,,,,,,,,,\"{}\"",
                        scenario.name,
                        method.method,
                        e.seed,
                        error.replace('"', "'")
                    ),
                };
            }
        }
    }
    csv
}

/// A unit enum's serde name (`collision`, `moving_obstacle`).
fn snake_case(value: &impl Serialize) -> String {
    serde_json::to_value(value)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_default()
}

/// Writes `table1.md`, `table2.md`, `table3.md`, `paired.md`, `solvability.md`, `tables.md` (all of them),
/// `results.json` and `episodes.csv` into `dir` (created if needed) and returns their paths.
///
/// # Errors
/// The I/O error, with the file it concerns.
pub fn write(evaluation: &Evaluation, dir: &Path) -> Result<Vec<PathBuf>, std::io::Error> {
    let with_path = |path: &Path| {
        let path = path.display().to_string();
        move |e: std::io::Error| std::io::Error::new(e.kind(), format!("{path}: {e}"))
    };
    std::fs::create_dir_all(dir).map_err(with_path(dir))?;
    let report = Report::new(evaluation);
    let (t1, t2, t3, paired, solvability) = (
        report.table_i_markdown(),
        report.table_ii_markdown(),
        report.table_iii_markdown(),
        report.paired_markdown(),
        report.solvability_markdown(),
    );
    let all = format!("{t1}\n{t2}\n{t3}\n{paired}\n{solvability}");
    let files = [
        ("table1.md", t1),
        ("table2.md", t2),
        ("table3.md", t3),
        ("paired.md", paired),
        ("solvability.md", solvability),
        ("tables.md", all),
        ("results.json", report.to_json()),
        ("episodes.csv", episodes_csv(evaluation)),
    ];
    let mut written = Vec::new();
    for (name, text) in files {
        let path = dir.join(name);
        std::fs::write(&path, text).map_err(with_path(&path))?;
        written.push(path);
    }
    Ok(written)
}
