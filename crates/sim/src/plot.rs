//! Trajectory figures in the style of the paper's Fig. 3, drawn from an [`EpisodeTrace`].
//!
//! One panel shows the map with its static obstacles (grey), the dynamic obstacles at the end of the episode
//! (orange) with their centre tracks (thin, from a dot where they started), the VLA's generated intents
//! (thin grey), the intents the method actually executed when each packet arrived (thin red: stale for
//! Naive, re-projected for the aligned methods), the executed path (blue), start, goal and, on a collision,
//! where it happened. The caption shrinks to fit the panel and the legend has its own strip under the map,
//! so neither hides the map. [`draw_panel`] draws into any plotters area so a report can tile many episodes.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::episode::PacketEvent;
use crate::trace::{EpisodeTrace, PartRecord, PoseRecord};
use asyncshield_core::metrics::Outcome;

/// Why a figure could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    /// The output extension is neither `.png` nor `.svg`.
    #[error("unsupported figure format `{0}` (use .png or .svg)")]
    Format(String),
    /// Drawing or writing failed (e.g. the folder does not exist, or no font is installed for the labels).
    #[error("cannot draw {path}: {message}")]
    Draw {
        /// The output file.
        path: String,
        /// The backend's message.
        message: String,
    },
}

/// Side of a single-episode figure, pixels.
const FIGURE_PX: u32 = 900;
const STATIC_FILL: RGBColor = RGBColor(150, 150, 150);
const DYNAMIC_FILL: RGBColor = RGBColor(245, 160, 60);
const PATH_BLUE: RGBColor = RGBColor(30, 90, 200);
const INTENT_RED: RGBColor = RGBColor(215, 40, 40);
const GENERATED_GREY: RGBColor = RGBColor(110, 110, 110);
/// Height of one row of the legend strip under the map, pixels.
const LEGEND_ROW_PX: i32 = 18;
/// Left margin of the legend strip, pixels (aligned with the map's y axis).
const LEGEND_LEFT_PX: i32 = 46;
/// The caption's largest font size; smaller when the caption would not fit the panel.
const CAPTION_MAX_PT: f64 = 18.0;

/// Writes the figure of one episode to `path` (`.png` or `.svg`).
///
/// # Errors
/// [`PlotError`] for an unknown extension or a drawing failure.
pub fn write_figure(trace: &EpisodeTrace, path: &Path) -> Result<(), PlotError> {
    let draw_error = |e: &dyn std::fmt::Display| PlotError::Draw {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let extension = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    match extension.as_str() {
        "png" => {
            let root = BitMapBackend::new(path, (FIGURE_PX, FIGURE_PX)).into_drawing_area();
            draw_panel(&root, trace).map_err(|e| draw_error(&e))?;
            root.present().map_err(|e| draw_error(&e))
        }
        "svg" => {
            let root = SVGBackend::new(path, (FIGURE_PX, FIGURE_PX)).into_drawing_area();
            draw_panel(&root, trace).map_err(|e| draw_error(&e))?;
            root.present().map_err(|e| draw_error(&e))
        }
        other => Err(PlotError::Format(other.to_owned())),
    }
}

/// Side of one panel of a grid, pixels.
pub const PANEL_PX: u32 = 520;

/// Writes `traces` as a PNG grid of `columns` panels per row (row-major), e.g. one row per seed and one
/// column per method.
///
/// # Errors
/// [`PlotError::Draw`] when drawing fails or `columns` is 0 with traces to draw.
pub fn write_grid(traces: &[EpisodeTrace], columns: usize, path: &Path) -> Result<(), PlotError> {
    let draw_error = |e: &dyn std::fmt::Display| PlotError::Draw {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    if columns == 0 || traces.is_empty() {
        return Err(draw_error(&"nothing to draw"));
    }
    let rows = traces.len().div_ceil(columns);
    let size_px = (PANEL_PX * columns as u32, PANEL_PX * rows as u32);
    let root = BitMapBackend::new(path, size_px).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_error(&e))?;
    for (area, trace) in root.split_evenly((rows, columns)).iter().zip(traces) {
        draw_panel(area, trace).map_err(|e| draw_error(&e))?;
    }
    root.present().map_err(|e| draw_error(&e))
}

/// A short outcome line: "success in 9.35 s", "collision at 4.20 s", "time-out".
pub fn outcome_label(trace: &EpisodeTrace) -> String {
    let s = &trace.summary;
    match s.outcome {
        Outcome::Success => format!("success in {:.2} s", s.duration_s),
        Outcome::Collision => format!("collision at {:.2} s", s.duration_s),
        Outcome::Timeout => format!("time-out after {:.0} s", s.duration_s),
    }
}

/// Draws one episode into `area`, with a caption naming scenario, seed, method and outcome.
///
/// # Errors
/// The backend's error when drawing fails.
pub fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    trace: &EpisodeTrace,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    area.fill(&WHITE)?;
    let size = trace.map_size_m;
    let caption = format!(
        "{} · seed {} · {} — {}",
        trace.scenario,
        trace.seed,
        trace.method,
        outcome_label(trace)
    );
    let (width_px, height_px) = area.dim_in_pixel();
    // Sans-serif glyphs average about 0.55 em: shrink the font until the caption fits the panel.
    let caption_pt =
        CAPTION_MAX_PT.min(f64::from(width_px) / (0.55 * caption.chars().count() as f64));
    let collided = trace.summary.outcome == Outcome::Collision;
    // A live daemon's trace has no executed intents (the daemon keeps them): no legend entry for them then.
    let executed_intents = trace.steps.iter().any(|s| !s.executed_intent.is_empty());
    let legend = legend_layout(collided, executed_intents, width_px);
    let legend_px = legend.last().map_or(0, |e| e.y_px + LEGEND_ROW_PX / 2) as u32;
    let (map_area, legend_area) = area.split_vertically(height_px.saturating_sub(legend_px));
    let mut chart = ChartBuilder::on(&map_area)
        .caption(caption, ("sans-serif", caption_pt))
        .margin(12)
        .x_label_area_size(28)
        .y_label_area_size(34)
        .build_cartesian_2d(0.0..size, 0.0..size)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .draw()?;

    // Static obstacles, then the dynamic ones: their tracks from a dot at the start, their final pose.
    for obstacle in trace.obstacles.iter().filter(|o| !o.dynamic) {
        for outline in outlines(&obstacle.parts, &obstacle.pose) {
            chart.draw_series(std::iter::once(Polygon::new(outline, STATIC_FILL.filled())))?;
        }
    }
    let dynamic: Vec<_> = trace.obstacles.iter().filter(|o| o.dynamic).collect();
    for (k, obstacle) in dynamic.iter().enumerate() {
        let track: Vec<(f64, f64)> = trace
            .steps
            .iter()
            .map(|s| (s.dynamic_obstacles[k].x_m, s.dynamic_obstacles[k].y_m))
            .collect();
        if let Some(&first) = track.first() {
            chart.draw_series(std::iter::once(Circle::new(
                first,
                3,
                DYNAMIC_FILL.mix(0.8).filled(),
            )))?;
        }
        chart.draw_series(std::iter::once(PathElement::new(
            track,
            DYNAMIC_FILL.mix(0.8).stroke_width(1),
        )))?;
        let last = trace
            .steps
            .last()
            .map_or(obstacle.pose, |s| s.dynamic_obstacles[k]);
        for outline in outlines(&obstacle.parts, &last) {
            chart.draw_series(std::iter::once(Polygon::new(
                outline,
                DYNAMIC_FILL.mix(0.85).filled(),
            )))?;
        }
    }

    // Intents: as generated (grey) and as executed at each arrival (red).
    for plan in &trace.plans {
        let line: Vec<(f64, f64)> = plan.world_path.iter().map(|p| (p[0], p[1])).collect();
        chart.draw_series(std::iter::once(PathElement::new(
            line,
            GENERATED_GREY.mix(0.45).stroke_width(1),
        )))?;
    }
    let arrivals = trace.steps.iter().filter(|s| {
        s.events
            .iter()
            .any(|e| matches!(e, PacketEvent::Arrived { .. }))
    });
    for step in arrivals {
        let line: Vec<(f64, f64)> = step.executed_intent.iter().map(|p| (p[0], p[1])).collect();
        chart.draw_series(std::iter::once(PathElement::new(
            line,
            INTENT_RED.mix(0.7).stroke_width(1),
        )))?;
    }

    // Executed path, start, goal, collision.
    let path: Vec<(f64, f64)> = trace
        .steps
        .iter()
        .map(|s| (s.ground_truth.x_m, s.ground_truth.y_m))
        .chain(std::iter::once((
            trace.final_pose.x_m,
            trace.final_pose.y_m,
        )))
        .collect();
    chart.draw_series(std::iter::once(PathElement::new(
        path,
        PATH_BLUE.stroke_width(3),
    )))?;
    chart.draw_series(std::iter::once(Polygon::new(
        circle_points(trace.goal[0], trace.goal[1], trace.goal_radius_m),
        GREEN.mix(0.3).filled(),
    )))?;
    chart.draw_series(std::iter::once(Cross::new(
        (trace.goal[0], trace.goal[1]),
        7,
        GREEN.stroke_width(3),
    )))?;
    chart.draw_series(std::iter::once(Circle::new(
        (trace.start.x_m, trace.start.y_m),
        6,
        PATH_BLUE.filled(),
    )))?;
    if collided {
        let (x, y) = (trace.final_pose.x_m, trace.final_pose.y_m);
        chart.draw_series(std::iter::once(Polygon::new(
            circle_points(x, y, trace.robot_radius_m),
            RED.mix(0.5).filled(),
        )))?;
        chart.draw_series(std::iter::once(Cross::new(
            (x, y),
            9,
            BLACK.stroke_width(3),
        )))?;
    }
    draw_legend(&legend_area, &legend)
}

/// A legend entry's sample glyph.
#[derive(Clone, Copy)]
enum Glyph {
    Line(RGBColor, u32),
    Cross(RGBColor),
    Dot(RGBColor),
}

/// One legend entry and where its glyph goes in the strip.
struct LegendEntry {
    glyph: Glyph,
    label: &'static str,
    x_px: i32,
    y_px: i32,
}

/// The legend's entries (the optional ones only when drawn), wrapped into rows of `width_px`.
fn legend_layout(collided: bool, executed_intents: bool, width_px: u32) -> Vec<LegendEntry> {
    let mut entries = vec![(Glyph::Line(PATH_BLUE, 3), "executed path")];
    if executed_intents {
        entries.push((Glyph::Line(INTENT_RED, 1), "executed intent at arrival"));
    }
    entries.extend([
        (
            Glyph::Line(GENERATED_GREY, 1),
            "generated intent (VLA at t_a)",
        ),
        (Glyph::Dot(PATH_BLUE), "start"),
        (Glyph::Cross(GREEN), "goal"),
        (Glyph::Line(DYNAMIC_FILL, 2), "moving obstacle, its track"),
    ]);
    if collided {
        entries.push((Glyph::Cross(BLACK), "collision"));
    }
    let (mut x, mut y) = (LEGEND_LEFT_PX, 10);
    let mut placed = Vec::with_capacity(entries.len());
    for (glyph, label) in entries {
        // Glyph (18 px), gap, label at about 6.5 px per character at 12 pt, then a gap to the next entry.
        let entry_px = 26 + (label.chars().count() as i32 * 13) / 2 + 14;
        if x + entry_px > width_px as i32 && x > LEGEND_LEFT_PX {
            (x, y) = (LEGEND_LEFT_PX, y + LEGEND_ROW_PX);
        }
        placed.push(LegendEntry {
            glyph,
            label,
            x_px: x,
            y_px: y,
        });
        x += entry_px;
    }
    placed
}

/// Draws the legend laid out by [`legend_layout`] into its strip under the map.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    legend: &[LegendEntry],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let font = ("sans-serif", 12).into_font();
    for e in legend {
        let (x, y) = (e.x_px, e.y_px);
        match e.glyph {
            Glyph::Line(color, width) => area.draw(&PathElement::new(
                [(x, y), (x + 18, y)],
                color.stroke_width(width),
            ))?,
            Glyph::Cross(color) => area.draw(&Cross::new((x + 9, y), 5, color.stroke_width(2)))?,
            Glyph::Dot(color) => area.draw(&Circle::new((x + 9, y), 5, color.filled()))?,
        }
        area.draw(&Text::new(e.label, (x + 24, y - 7), font.clone()))?;
    }
    Ok(())
}

/// World-frame outlines of an obstacle's parts at `pose` (discs as 40-gons).
fn outlines(parts: &[PartRecord], pose: &PoseRecord) -> Vec<Vec<(f64, f64)>> {
    let (c, s) = (pose.yaw_rad.cos(), pose.yaw_rad.sin());
    let to_world = |p: [f64; 2]| {
        (
            pose.x_m + c * p[0] - s * p[1],
            pose.y_m + s * p[0] + c * p[1],
        )
    };
    parts
        .iter()
        .map(|part| match part {
            PartRecord::Circle { center, radius_m } => {
                let (x, y) = to_world(*center);
                circle_points(x, y, *radius_m)
            }
            PartRecord::Polygon { vertices } => vertices.iter().map(|v| to_world(*v)).collect(),
        })
        .collect()
}

fn circle_points(x: f64, y: f64, r: f64) -> Vec<(f64, f64)> {
    (0..40)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / 40.0;
            (x + r * a.cos(), y + r * a.sin())
        })
        .collect()
}
