//! The paper's published numbers (AsyncShield, arXiv 2604.24086, Tables I–III), the reference our tables are
//! printed beside. They are data, in `paper.toml` beside this file (copied verbatim from `asyncshield.tex`;
//! nothing there is computed); this module reads it.

use std::collections::BTreeMap;
use std::sync::LazyLock;

use crate::baselines::MethodId;

/// Which table a reference row belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Table {
    /// Table I: main comparison (SR, CTE, RER, TTG).
    Main,
    /// Table II: ablations (SR, CTE, RER).
    Ablation,
    /// Table III: zero-shot cross-embodiment (SR, RER).
    CrossEmbodiment,
}

/// One published row. Absent columns are `None`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PaperRow {
    /// Success rate, %.
    pub sr_pct: f64,
    /// Episode-weighted cross-track error, m.
    pub cte_m: Option<f64>,
    /// Risk exposure rate, %.
    pub rer_pct: f64,
    /// Time to goal on the shared-success set, s.
    pub ttg_s: Option<f64>,
}

/// The published numbers, from `paper.toml` next to this file (see its header).
struct Paper {
    episodes: u64,
    shared_successes: BTreeMap<String, usize>,
    rows: Vec<(Table, String, MethodId, PaperRow)>,
}

/// `paper.toml` as written: one array of rows per table.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct PaperFile {
    episodes: u64,
    shared_successes: BTreeMap<String, usize>,
    main: Vec<FileRow>,
    ablation: Vec<FileRow>,
    cross_embodiment: Vec<FileRow>,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct FileRow {
    scenario: String,
    method: String,
    sr_pct: f64,
    cte_m: Option<f64>,
    rer_pct: f64,
    ttg_s: Option<f64>,
}

fn parse(text: &str) -> Result<Paper, String> {
    let file: PaperFile = toml::from_str(text).map_err(|e| e.to_string())?;
    let mut rows = Vec::new();
    for (table, file_rows) in [
        (Table::Main, file.main),
        (Table::Ablation, file.ablation),
        (Table::CrossEmbodiment, file.cross_embodiment),
    ] {
        for r in file_rows {
            let method: MethodId = r.method.parse().map_err(|e| format!("{e}"))?;
            let row = PaperRow {
                sr_pct: r.sr_pct,
                cte_m: r.cte_m,
                rer_pct: r.rer_pct,
                ttg_s: r.ttg_s,
            };
            rows.push((table, r.scenario, method, row));
        }
    }
    Ok(Paper {
        episodes: file.episodes,
        shared_successes: file.shared_successes,
        rows,
    })
}

/// Parsed once; the file is compiled in, and a test proves it parses.
static PAPER: LazyLock<Paper> = LazyLock::new(|| {
    parse(include_str!("paper.toml")).expect("crates/sim/src/paper.toml parses (tested)")
});

/// Episodes per method and profile in the paper.
pub fn episodes() -> u64 {
    PAPER.episodes
}

/// The published row for `method` on `scenario` in `table`, if there is one.
pub fn reference(table: Table, scenario: &str, method: MethodId) -> Option<PaperRow> {
    PAPER
        .rows
        .iter()
        .find(|(t, s, m, _)| *t == table && s == scenario && *m == method)
        .map(|(.., row)| *row)
}

/// Whether `scenario` is one of Table III's embodiments.
pub fn is_cross_embodiment(scenario: &str) -> bool {
    PAPER
        .rows
        .iter()
        .any(|(t, s, ..)| *t == Table::CrossEmbodiment && s == scenario)
}

/// The paper's shared-success set size on `scenario`.
pub fn shared_successes(scenario: &str) -> Option<usize> {
    PAPER.shared_successes.get(scenario).copied()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_published_numbers_parse_and_read_as_the_paper_prints_them() {
        let paper = parse(include_str!("paper.toml")).unwrap();
        let count = |t: Table| paper.rows.iter().filter(|r| r.0 == t).count();
        assert_eq!(
            (
                count(Table::Main),
                count(Table::Ablation),
                count(Table::CrossEmbodiment)
            ),
            (8, 8, 4)
        );
        assert_eq!(episodes(), 600);
        assert_eq!(shared_successes("paper-eval-mixed"), Some(100));
        let full = reference(Table::Main, "paper-eval-ideal", MethodId::AsyncShield).unwrap();
        assert_eq!(
            (full.sr_pct, full.cte_m, full.rer_pct, full.ttg_s),
            (80.0, Some(0.717), 1.2, Some(8.87))
        );
        let dwa = reference(Table::Ablation, "paper-eval-mixed", MethodId::NoRlAdapter).unwrap();
        assert_eq!(
            (dwa.sr_pct, dwa.cte_m, dwa.ttg_s),
            (53.3, Some(1.443), None)
        );
        let racecar = reference(
            Table::CrossEmbodiment,
            "paper-eval-racecar-b",
            MethodId::AsyncShield,
        );
        assert_eq!(
            racecar.map(|r| (r.sr_pct, r.cte_m, r.rer_pct)),
            Some((76.0, None, 1.29))
        );
        assert!(
            is_cross_embodiment("paper-eval-doggo-a") && !is_cross_embodiment("paper-eval-mixed")
        );
        assert_eq!(
            reference(Table::Main, "paper-eval-ideal", MethodId::Oracle),
            None
        );
    }

    #[test]
    fn a_misspelt_key_or_method_is_an_error_naming_it() {
        let text = include_str!("paper.toml");
        let e = parse(&text.replacen("sr_pct", "sr", 1)).err().unwrap();
        assert!(e.contains("sr"), "{e}");
        let e = parse(&text.replacen("\"a2c2\"", "\"a2c3\"", 1))
            .err()
            .unwrap();
        assert!(e.contains("a2c3"), "{e}");
    }
}
