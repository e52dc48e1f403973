//! The paper's Fig. 3 for an evaluation: four challenging episodes × the compared methods, as one PNG grid,
//! plus an MCAP file per panel for Foxglove.
//!
//! Episodes are not picked by hand. The scenario is `paper-eval-mixed` when it was evaluated (the paper's
//! figure uses the mixed profile), else the first scenario of Table I; the seeds are
//! [`challenging_seeds`] of the Table I methods that ran (most split success/failure first, then most kinds
//! of outcome, then the lowest seed). Each panel is re-run with [`record_episode`] — episodes are
//! deterministic, so it is the same episode the tables counted — and drawn with the shared `plot` panel:
//! executed path (blue), intents as executed at each arrival (red: stale or re-projected), the VLA's
//! generated intents (grey), obstacles.

use std::path::{Path, PathBuf};

use crate::baselines::{MethodId, Models};
use crate::eval::{Evaluation, MethodStatus, ScenarioResult, challenging_seeds};
use crate::mcap_export::write_mcap_file;
use crate::plot::write_grid;
use crate::report::TABLE_I;
use crate::scenario::Scenario;
use crate::trace::{EpisodeTrace, record_episode};

/// Episodes (rows) in the figure.
pub const FIGURE_EPISODES: usize = 4;

/// Why the figure could not be made.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FigureError {
    /// No scenario of Table I ran any Table I method.
    #[error("no Table I scenario with a method that ran")]
    Nothing,
    /// The scenario could not be reloaded or an episode not recorded.
    #[error("{0}")]
    Episode(String),
    /// Drawing failed.
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
    /// An MCAP file could not be written.
    #[error(transparent)]
    Mcap(#[from] crate::mcap_export::McapExportError),
}

/// What [`write_figure`] produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// The scenario drawn.
    pub scenario: String,
    /// The seeds (rows).
    pub seeds: Vec<u64>,
    /// The methods (columns).
    pub methods: Vec<MethodId>,
    /// The PNG.
    pub png: PathBuf,
    /// One MCAP per panel.
    pub mcaps: Vec<PathBuf>,
}

/// Draws Fig. 3 of `evaluation` into `dir/fig3.png` and `dir/fig3/seed<S>-<method>.mcap`.
///
/// # Errors
/// [`FigureError`] when there is nothing to draw or a file cannot be written.
pub fn write_figure(
    evaluation: &Evaluation,
    models: &Models,
    dir: &Path,
) -> Result<Figure, FigureError> {
    let table_i: Vec<&ScenarioResult> = evaluation
        .scenarios
        .iter()
        .filter(|s| !crate::paper::is_cross_embodiment(&s.name))
        .collect();
    let scenario = table_i
        .iter()
        .find(|s| s.name == "paper-eval-mixed")
        .or(table_i.first())
        .ok_or(FigureError::Nothing)?;
    let methods: Vec<MethodId> = TABLE_I
        .into_iter()
        .filter(|m| {
            scenario
                .method(*m)
                .is_some_and(|r| matches!(r.status, MethodStatus::Ran { .. }))
        })
        .collect();
    let seeds = challenging_seeds(scenario, &methods, FIGURE_EPISODES);
    if methods.is_empty() || seeds.is_empty() {
        return Err(FigureError::Nothing);
    }
    let loaded = Scenario::load_with(&scenario.source, &evaluation.config.overrides)
        .map_err(|e| FigureError::Episode(e.to_string()))?;
    let mut traces: Vec<EpisodeTrace> = Vec::new();
    for &seed in &seeds {
        for &method in &methods {
            let mut built = method
                .build(models)
                .map_err(|e| FigureError::Episode(e.to_string()))?
                .into_method()
                .ok_or_else(|| FigureError::Episode(format!("{method} has no intent to draw")))?;
            traces.push(
                record_episode(&loaded, seed, built.as_mut())
                    .map_err(|e| FigureError::Episode(format!("seed {seed}: {e}")))?,
            );
        }
    }
    let mcap_dir = dir.join("fig3");
    std::fs::create_dir_all(&mcap_dir)
        .map_err(|e| FigureError::Episode(format!("{}: {e}", mcap_dir.display())))?;
    let mut mcaps = Vec::new();
    for (trace, (seed, method)) in traces.iter().zip(
        seeds
            .iter()
            .flat_map(|s| methods.iter().map(move |m| (*s, *m))),
    ) {
        let path = mcap_dir.join(format!("seed{seed}-{method}.mcap"));
        write_mcap_file(trace, &loaded.to_json(), &path)?;
        mcaps.push(path);
    }
    let png = dir.join("fig3.png");
    write_grid(&traces, methods.len(), &png)?;
    Ok(Figure {
        scenario: scenario.name.clone(),
        seeds,
        methods,
        png,
        mcaps,
    })
}
