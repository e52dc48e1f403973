//! The paper's published numbers (AsyncShield, arXiv 2604.24086, Tables I–III), the reference our tables are
//! printed beside. One place, copied verbatim from `asyncshield.tex`; nothing here is computed.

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

const fn main(sr_pct: f64, cte_m: f64, rer_pct: f64, ttg_s: f64) -> PaperRow {
    PaperRow {
        sr_pct,
        cte_m: Some(cte_m),
        rer_pct,
        ttg_s: Some(ttg_s),
    }
}

const fn ablation(sr_pct: f64, cte_m: f64, rer_pct: f64) -> PaperRow {
    PaperRow {
        sr_pct,
        cte_m: Some(cte_m),
        rer_pct,
        ttg_s: None,
    }
}

const fn embodiment(sr_pct: f64, rer_pct: f64) -> PaperRow {
    PaperRow {
        sr_pct,
        cte_m: None,
        rer_pct,
        ttg_s: None,
    }
}

/// Every published number: table, scenario preset, method, row. "Ideal (Fast Update)" is
/// `paper-eval-ideal`, "Non-ideal (Mixed Degradation)" is `paper-eval-mixed`; Table III ran the mixed profile.
pub const REFERENCE: [(Table, &str, MethodId, PaperRow); 20] = [
    (
        Table::Main,
        "paper-eval-ideal",
        MethodId::AsyncShield,
        main(80.0, 0.717, 1.2, 8.87),
    ),
    (
        Table::Main,
        "paper-eval-ideal",
        MethodId::A2c2,
        main(56.7, 0.937, 1.5, 8.41),
    ),
    (
        Table::Main,
        "paper-eval-ideal",
        MethodId::Rtc,
        main(40.0, 0.673, 3.0, 8.18),
    ),
    (
        Table::Main,
        "paper-eval-ideal",
        MethodId::Naive,
        main(20.0, 1.175, 5.2, 7.92),
    ),
    (
        Table::Main,
        "paper-eval-mixed",
        MethodId::AsyncShield,
        main(76.7, 0.725, 1.3, 9.29),
    ),
    (
        Table::Main,
        "paper-eval-mixed",
        MethodId::A2c2,
        main(43.3, 1.146, 1.7, 9.64),
    ),
    (
        Table::Main,
        "paper-eval-mixed",
        MethodId::Rtc,
        main(30.0, 1.178, 4.0, 9.81),
    ),
    (
        Table::Main,
        "paper-eval-mixed",
        MethodId::Naive,
        main(16.7, 1.272, 5.5, 10.25),
    ),
    (
        Table::Ablation,
        "paper-eval-ideal",
        MethodId::AsyncShield,
        ablation(80.0, 0.717, 1.2),
    ),
    (
        Table::Ablation,
        "paper-eval-ideal",
        MethodId::NoTemporalAlignment,
        ablation(53.3, 0.915, 1.6),
    ),
    (
        Table::Ablation,
        "paper-eval-ideal",
        MethodId::NoRlAdapter,
        ablation(66.7, 1.232, 1.3),
    ),
    (
        Table::Ablation,
        "paper-eval-ideal",
        MethodId::NoSafety,
        ablation(40.0, 0.681, 4.2),
    ),
    (
        Table::Ablation,
        "paper-eval-mixed",
        MethodId::AsyncShield,
        ablation(76.7, 0.725, 1.3),
    ),
    (
        Table::Ablation,
        "paper-eval-mixed",
        MethodId::NoTemporalAlignment,
        ablation(36.7, 1.194, 3.6),
    ),
    (
        Table::Ablation,
        "paper-eval-mixed",
        MethodId::NoRlAdapter,
        ablation(53.3, 1.443, 1.4),
    ),
    (
        Table::Ablation,
        "paper-eval-mixed",
        MethodId::NoSafety,
        ablation(23.3, 0.692, 4.7),
    ),
    (
        Table::CrossEmbodiment,
        "paper-eval-doggo-a",
        MethodId::AsyncShield,
        embodiment(78.0, 1.25),
    ),
    (
        Table::CrossEmbodiment,
        "paper-eval-doggo-b",
        MethodId::AsyncShield,
        embodiment(76.0, 1.31),
    ),
    (
        Table::CrossEmbodiment,
        "paper-eval-racecar-a",
        MethodId::AsyncShield,
        embodiment(79.0, 1.20),
    ),
    (
        Table::CrossEmbodiment,
        "paper-eval-racecar-b",
        MethodId::AsyncShield,
        embodiment(76.0, 1.29),
    ),
];

/// Size of the paper's shared-success set (Table I caption), per scenario.
pub const SHARED_SUCCESSES: [(&str, usize); 2] =
    [("paper-eval-ideal", 120), ("paper-eval-mixed", 100)];

/// Episodes per method and profile in the paper.
pub const EPISODES: u64 = 600;

/// The published row for `method` on `scenario` in `table`, if there is one.
pub fn reference(table: Table, scenario: &str, method: MethodId) -> Option<PaperRow> {
    REFERENCE
        .iter()
        .find(|(t, s, m, _)| *t == table && *s == scenario && *m == method)
        .map(|(.., row)| *row)
}

/// Whether `scenario` is one of Table III's embodiments.
pub fn is_cross_embodiment(scenario: &str) -> bool {
    REFERENCE
        .iter()
        .any(|(t, s, ..)| *t == Table::CrossEmbodiment && *s == scenario)
}

/// The paper's shared-success set size on `scenario`.
pub fn shared_successes(scenario: &str) -> Option<usize> {
    SHARED_SUCCESSES
        .iter()
        .find(|(s, _)| *s == scenario)
        .map(|(_, n)| *n)
}
