//! MCAP export of a recorded episode, in Foxglove's well-known JSON schemas so Foxglove opens it as is.
//!
//! Topics (log time = the tick's simulated time):
//! - `/tf` `foxglove.FrameTransform`: `map → base_link` (ground truth) every tick, `base_link → laser` once;
//! - `/ground_truth` and `/odom` `foxglove.PoseInFrame` (frames `map` and `odom`);
//! - `/scan` `foxglove.LaserScan` in `laser` (no return and dropouts are `null`);
//! - `/intent/generated` `foxglove.PosesInFrame` (the VLA's latest plan, world frame, once per plan) and
//!   `/intent/executed` (the path the method follows, world frame, every tick);
//! - `/scene` `foxglove.SceneUpdate`: obstacle outlines (dynamic ones every tick) and the goal;
//! - `/command` and `/metrics` with small documented JSON schemas (`asyncshield.Command`,
//!   `asyncshield.StepMetrics`).
//!
//! The resolved scenario, seed, method and outcome go into an `asyncshield.episode` metadata record.

use std::collections::BTreeMap;
use std::io::{Seek, Write};
use std::path::Path;

use serde_json::{Value, json};

use crate::trace::{EpisodeTrace, PartRecord, PoseRecord};

/// Why an MCAP file could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum McapExportError {
    /// The file could not be created.
    #[error("cannot create {path}: {source}")]
    Create {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The MCAP writer failed.
    #[error("mcap: {0}")]
    Mcap(#[from] mcap::McapError),
}

const TOPICS: [(&str, &str, &str); 9] = [
    ("/tf", "foxglove.FrameTransform", FRAME_TRANSFORM_SCHEMA),
    (
        "/ground_truth",
        "foxglove.PoseInFrame",
        POSE_IN_FRAME_SCHEMA,
    ),
    ("/odom", "foxglove.PoseInFrame", POSE_IN_FRAME_SCHEMA),
    ("/scan", "foxglove.LaserScan", LASER_SCAN_SCHEMA),
    (
        "/intent/generated",
        "foxglove.PosesInFrame",
        POSES_IN_FRAME_SCHEMA,
    ),
    (
        "/intent/executed",
        "foxglove.PosesInFrame",
        POSES_IN_FRAME_SCHEMA,
    ),
    ("/scene", "foxglove.SceneUpdate", SCENE_UPDATE_SCHEMA),
    ("/command", "asyncshield.Command", COMMAND_SCHEMA),
    ("/metrics", "asyncshield.StepMetrics", METRICS_SCHEMA),
];

/// Writes `trace` as an MCAP file at `path`; `scenario_json` is the resolved scenario for the metadata.
///
/// # Errors
/// [`McapExportError`] when the file cannot be created or written.
pub fn write_mcap_file(
    trace: &EpisodeTrace,
    scenario_json: &str,
    path: &Path,
) -> Result<(), McapExportError> {
    let file = std::fs::File::create(path).map_err(|source| McapExportError::Create {
        path: path.display().to_string(),
        source,
    })?;
    write_mcap(trace, scenario_json, std::io::BufWriter::new(file))
}

/// Writes `trace` as MCAP into `out`.
///
/// # Errors
/// [`McapExportError::Mcap`] when writing fails.
pub fn write_mcap<W: Write + Seek>(
    trace: &EpisodeTrace,
    scenario_json: &str,
    out: W,
) -> Result<(), McapExportError> {
    let mut writer = mcap::WriteOptions::new().profile("").create(out)?;
    let mut channels = BTreeMap::new();
    for (topic, schema_name, schema) in TOPICS {
        let schema_id = writer.add_schema(schema_name, "jsonschema", schema.as_bytes())?;
        let channel = writer.add_channel(schema_id, topic, "json", &BTreeMap::new())?;
        channels.insert(topic, channel);
    }
    let mut sequence = 0u32;
    let mut put = |writer: &mut mcap::Writer<W>, topic: &str, t_ns: u64, message: &Value| {
        sequence += 1;
        let header = mcap::records::MessageHeader {
            channel_id: channels[topic],
            sequence,
            log_time: t_ns,
            publish_time: t_ns,
        };
        writer.write_to_known_channel(
            &header,
            &serde_json::to_vec(message).expect("JSON values serialise"),
        )
    };

    put(
        &mut writer,
        "/tf",
        0,
        &transform(0, "base_link", "laser", &trace.lidar.mount),
    )?;
    put(&mut writer, "/scene", 0, &static_scene(trace))?;
    let mut last_plan = None;
    for step in &trace.steps {
        let t_ns = u64::try_from(step.stamp_ns).unwrap_or(0);
        put(
            &mut writer,
            "/tf",
            t_ns,
            &transform(t_ns, "map", "base_link", &step.ground_truth),
        )?;
        put(
            &mut writer,
            "/ground_truth",
            t_ns,
            &pose_in_frame(t_ns, "map", &step.ground_truth),
        )?;
        put(
            &mut writer,
            "/odom",
            t_ns,
            &pose_in_frame(t_ns, "odom", &step.odometry),
        )?;
        put(
            &mut writer,
            "/scan",
            t_ns,
            &json!({
                "timestamp": time(t_ns),
                "frame_id": "laser",
                "pose": pose_json(&PoseRecord { x_m: 0.0, y_m: 0.0, yaw_rad: 0.0 }),
                "start_angle": trace.lidar.angle_min_rad,
                "end_angle": trace.lidar.angle_max_rad,
                "ranges": step.ranges,
                "intensities": [],
            }),
        )?;
        if step.generated_intent != last_plan
            && let Some(plan) = step
                .generated_intent
                .and_then(|id| trace.plans.iter().find(|p| p.id == id))
        {
            put(
                &mut writer,
                "/intent/generated",
                t_ns,
                &poses_in_frame(t_ns, &plan.world_path),
            )?;
            last_plan = step.generated_intent;
        }
        put(
            &mut writer,
            "/intent/executed",
            t_ns,
            &poses_in_frame(t_ns, &step.executed_intent),
        )?;
        put(
            &mut writer,
            "/scene",
            t_ns,
            &dynamic_scene(trace, step.stamp_ns, &step.dynamic_obstacles),
        )?;
        put(
            &mut writer,
            "/command",
            t_ns,
            &json!({
                "timestamp": time(t_ns),
                "subgoal_dx_m": step.subgoal.map(|s| s[0]),
                "subgoal_dy_m": step.subgoal.map(|s| s[1]),
                "vx_mps": step.command.vx_mps,
                "vy_mps": step.command.vy_mps,
                "omega_radps": step.command.omega_radps,
            }),
        )?;
        put(
            &mut writer,
            "/metrics",
            t_ns,
            &json!({ "timestamp": time(t_ns), "clearance_m": step.clearance_m, "cte_m": step.cte_m }),
        )?;
    }
    let metadata = BTreeMap::from([
        ("scenario".to_owned(), scenario_json.to_owned()),
        ("seed".to_owned(), trace.seed.to_string()),
        ("method".to_owned(), trace.method.clone()),
        (
            "summary".to_owned(),
            serde_json::to_string(&trace.summary).expect("summaries serialise"),
        ),
    ]);
    writer.write_metadata(&mcap::records::Metadata {
        name: "asyncshield.episode".to_owned(),
        metadata,
    })?;
    writer.finish()?;
    Ok(())
}

fn time(t_ns: u64) -> Value {
    json!({ "sec": t_ns / 1_000_000_000, "nsec": t_ns % 1_000_000_000 })
}

fn pose_json(p: &PoseRecord) -> Value {
    let half = 0.5 * p.yaw_rad;
    json!({
        "position": { "x": p.x_m, "y": p.y_m, "z": 0.0 },
        "orientation": { "x": 0.0, "y": 0.0, "z": half.sin(), "w": half.cos() },
    })
}

fn pose_in_frame(t_ns: u64, frame: &str, p: &PoseRecord) -> Value {
    json!({ "timestamp": time(t_ns), "frame_id": frame, "pose": pose_json(p) })
}

fn poses_in_frame(t_ns: u64, points: &[[f64; 2]]) -> Value {
    let poses: Vec<Value> = points
        .iter()
        .map(|p| {
            pose_json(&PoseRecord {
                x_m: p[0],
                y_m: p[1],
                yaw_rad: 0.0,
            })
        })
        .collect();
    json!({ "timestamp": time(t_ns), "frame_id": "map", "poses": poses })
}

fn transform(t_ns: u64, parent: &str, child: &str, p: &PoseRecord) -> Value {
    let half = 0.5 * p.yaw_rad;
    json!({
        "timestamp": time(t_ns),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": { "x": p.x_m, "y": p.y_m, "z": 0.0 },
        "rotation": { "x": 0.0, "y": 0.0, "z": half.sin(), "w": half.cos() },
    })
}

/// Closed outlines of an obstacle's parts in its body frame (discs as 32-gons).
fn part_lines(parts: &[PartRecord], color: Value) -> Vec<Value> {
    parts
        .iter()
        .map(|part| {
            let points: Vec<Value> = match part {
                PartRecord::Circle { center, radius_m } => (0..32)
                    .map(|k| {
                        let a = std::f64::consts::TAU * f64::from(k) / 32.0;
                        json!({ "x": center[0] + radius_m * a.cos(), "y": center[1] + radius_m * a.sin(), "z": 0.0 })
                    })
                    .collect(),
                PartRecord::Polygon { vertices } => vertices.iter().map(|v| json!({ "x": v[0], "y": v[1], "z": 0.0 })).collect(),
            };
            json!({
                "type": 1,
                "pose": pose_json(&PoseRecord { x_m: 0.0, y_m: 0.0, yaw_rad: 0.0 }),
                "thickness": 0.04,
                "scale_invariant": false,
                "points": points,
                "color": color,
                "colors": [],
                "indices": [],
            })
        })
        .collect()
}

fn entity(t_ns: u64, id: String, pose: &PoseRecord, lines: Vec<Value>) -> Value {
    json!({
        "timestamp": time(t_ns),
        "frame_id": "map",
        "id": id,
        "lifetime": { "sec": 0, "nsec": 0 },
        "frame_locked": false,
        "metadata": [],
        "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "triangles": [], "texts": [], "models": [],
        "lines": lines.into_iter().map(|mut l| { l["pose"] = pose_json(pose); l }).collect::<Vec<_>>(),
    })
}

fn static_scene(trace: &EpisodeTrace) -> Value {
    let grey = json!({ "r": 0.5, "g": 0.5, "b": 0.5, "a": 1.0 });
    let mut entities: Vec<Value> = trace
        .obstacles
        .iter()
        .enumerate()
        .filter(|(_, o)| !o.dynamic)
        .map(|(i, o)| {
            entity(
                0,
                format!("obstacle-{i}"),
                &o.pose,
                part_lines(&o.parts, grey.clone()),
            )
        })
        .collect();
    let size = trace.map_size_m;
    let walls = json!({
        "type": 1, "pose": pose_json(&PoseRecord { x_m: 0.0, y_m: 0.0, yaw_rad: 0.0 }), "thickness": 0.05,
        "scale_invariant": false, "color": { "r": 0.1, "g": 0.1, "b": 0.1, "a": 1.0 }, "colors": [], "indices": [],
        "points": [ { "x": 0.0, "y": 0.0, "z": 0.0 }, { "x": size, "y": 0.0, "z": 0.0 },
                    { "x": size, "y": size, "z": 0.0 }, { "x": 0.0, "y": size, "z": 0.0 } ],
    });
    let goal = PartRecord::Circle {
        center: trace.goal,
        radius_m: trace.goal_radius_m,
    };
    let mut goal_lines = part_lines(&[goal], json!({ "r": 0.1, "g": 0.7, "b": 0.2, "a": 1.0 }));
    goal_lines.push(walls);
    entities.push(entity(
        0,
        "goal-and-walls".to_owned(),
        &PoseRecord {
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad: 0.0,
        },
        goal_lines,
    ));
    json!({ "deletions": [], "entities": entities })
}

fn dynamic_scene(trace: &EpisodeTrace, stamp_ns: i64, poses: &[PoseRecord]) -> Value {
    let t_ns = u64::try_from(stamp_ns).unwrap_or(0);
    let orange = json!({ "r": 0.95, "g": 0.6, "b": 0.2, "a": 1.0 });
    let entities: Vec<Value> = trace
        .obstacles
        .iter()
        .enumerate()
        .filter(|(_, o)| o.dynamic)
        .zip(poses)
        .map(|((i, o), pose)| {
            entity(
                t_ns,
                format!("obstacle-{i}"),
                pose,
                part_lines(&o.parts, orange.clone()),
            )
        })
        .collect();
    json!({ "deletions": [], "entities": entities })
}

// Minimal JSON Schemas: Foxglove recognises the well-known schema names; the bodies document the fields.
const FRAME_TRANSFORM_SCHEMA: &str = concat!(
    r#"{"title":"foxglove.FrameTransform","type":"object","properties":{"timestamp":{"type":"object"},"#,
    r#""parent_frame_id":{"type":"string"},"child_frame_id":{"type":"string"},"#,
    r#""translation":{"type":"object"},"rotation":{"type":"object"}}}"#
);
const POSE_IN_FRAME_SCHEMA: &str = concat!(
    r#"{"title":"foxglove.PoseInFrame","type":"object","properties":{"timestamp":{"type":"object"},"#,
    r#""frame_id":{"type":"string"},"pose":{"type":"object"}}}"#
);
const POSES_IN_FRAME_SCHEMA: &str = concat!(
    r#"{"title":"foxglove.PosesInFrame","type":"object","properties":{"timestamp":{"type":"object"},"#,
    r#""frame_id":{"type":"string"},"poses":{"type":"array","items":{"type":"object"}}}}"#
);
const LASER_SCAN_SCHEMA: &str = concat!(
    r#"{"title":"foxglove.LaserScan","type":"object","properties":{"timestamp":{"type":"object"},"#,
    r#""frame_id":{"type":"string"},"pose":{"type":"object"},"start_angle":{"type":"number"},"#,
    r#""end_angle":{"type":"number"},"ranges":{"type":"array","items":{"type":["number","null"]}},"#,
    r#""intensities":{"type":"array","items":{"type":"number"}}}}"#
);
const SCENE_UPDATE_SCHEMA: &str = concat!(
    r#"{"title":"foxglove.SceneUpdate","type":"object","properties":{"deletions":{"type":"array"},"#,
    r#""entities":{"type":"array","items":{"type":"object"}}}}"#
);
const COMMAND_SCHEMA: &str = concat!(
    r#"{"title":"asyncshield.Command","description":"The method's sub-goal (ego frame, m; null = stop) and the "#,
    r#"velocity command sent","type":"object","properties":{"timestamp":{"type":"object"},"#,
    r#""subgoal_dx_m":{"type":["number","null"]},"subgoal_dy_m":{"type":["number","null"]},"#,
    r#""vx_mps":{"type":"number"},"vy_mps":{"type":"number"},"omega_radps":{"type":"number"}}}"#
);
const METRICS_SCHEMA: &str = concat!(
    r#"{"title":"asyncshield.StepMetrics","description":"Ground-truth footprint clearance and distance to the "#,
    r#"latest generated intent","type":"object","properties":{"timestamp":{"type":"object"},"#,
    r#""clearance_m":{"type":"number"},"cte_m":{"type":["number","null"]}}}"#
);
