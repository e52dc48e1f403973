//! The shipped adapters in open space follow the intent they are given.
//!
//! With nothing in sight of the LiDAR there is nothing to avoid, so a sound adapter hands the controller a
//! sub-goal on the intent: the robot should drive along it. Each case feeds one intent (straight ahead,
//! straight at an angle, an arc either way), an empty scan (every bin at the model's maximum range) and the
//! robot's exact pose through the core pieces the daemon runs (intent re-projection and look-ahead,
//! observation v2 with the commanded twist as the measured one, the previous sub-goal and a fresh intent's
//! age, the ONNX policy through tract, the differential-drive controller), and integrates the commanded
//! twist. Bounds: the heading error (robot heading against the path tangent at its projection)
//! averaged over the drive at most [`MAX_MEAN_HEADING_ERROR_DEG`], and the robot never farther than
//! [`MAX_LATERAL_DRIFT_M`] from the path. The look-ahead fixture model (sub-goal = first look-ahead point)
//! shows what the harness itself gives: ≈ 0.

use asyncshield::core::controller::{Chassis, Controller, TrackingGains, UnicycleLimits};
use asyncshield::core::intent::{Intent, IntentConfig};
use asyncshield::core::math::{Point, Pose, pose};
use asyncshield::core::metrics::distance_to_polyline_m;
use asyncshield::core::observation::{LIDAR_BINS, MotionState, observation};
use asyncshield::core::policy::{OnnxPolicy, Policy, Subgoal};
use asyncshield::core::stamp::Stamp;
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};
use std::path::PathBuf;

/// Mean heading error a deployable tracker may have in open space, degrees.
const MAX_MEAN_HEADING_ERROR_DEG: f64 = 5.0;
/// Largest distance from the intent in open space, m: `R_safe` (0.3 m), the clearance the training cost
/// keeps from obstacles, so a robot inside it is where the planner meant it to be.
const MAX_LATERAL_DRIFT_M: f64 = 0.3;
/// Path progress after which the robot must have turned onto the intent, m (the behind-left case needs a
/// turn on the spot first); drift and heading error are measured from there on.
const SETTLE_M: f64 = 1.5;
const DT_S: f64 = 0.05;

struct Tracking {
    mean_heading_error_deg: f64,
    max_drift_m: f64,
    progress_m: f64,
}

/// The intents: 8 m polylines in the robot's start frame, 0.1 m apart.
fn intents() -> Vec<(&'static str, Vec<Point>)> {
    let straight = |heading: f64| -> Vec<Point> {
        (0..=80)
            .map(|i| Point::new(heading.cos(), heading.sin()) * (0.1 * i as f64))
            .collect()
    };
    let arc = |radius_m: f64, left: bool| -> Vec<Point> {
        let sign = if left { 1.0 } else { -1.0 };
        (0..=80)
            .map(|i| {
                let angle = 0.1 * i as f64 / radius_m;
                Point::new(
                    radius_m * angle.sin(),
                    sign * radius_m * (1.0 - angle.cos()),
                )
            })
            .collect()
    };
    vec![
        ("straight ahead", straight(0.0)),
        ("straight 45° left", straight(FRAC_PI_4)),
        ("straight 90° right", straight(-FRAC_PI_2)),
        ("straight 135° left", straight(3.0 * FRAC_PI_4)),
        ("arc r = 3 m left", arc(3.0, true)),
        ("arc r = 3 m right", arc(3.0, false)),
    ]
}

fn wrap(angle: f64) -> f64 {
    (angle + PI).rem_euclid(2.0 * PI) - PI
}

fn drive(policy: &mut OnnxPolicy, path: &[Point]) -> Tracking {
    let config = IntentConfig::default();
    let mut intent = Intent::new(Stamp(0), Pose::identity(), path, &config).unwrap();
    let mut controller = Controller::new(
        Chassis::Unicycle(UnicycleLimits::default()),
        TrackingGains::default(),
    );
    let range_m = policy.metadata().lidar_max_range_m as f32;
    let bins = [range_m; LIDAR_BINS];
    let (mut x, mut y, mut yaw) = (0.0f64, 0.0f64, 0.0f64);
    let (mut heading_error_sum, mut heading_samples, mut max_drift_m) = (0.0, 0u32, 0.0f64);
    let mut motion = MotionState::default();
    // 40 s: five times what 8 m take at the 1 m/s limit.
    for _ in 0..800 {
        let pose = pose(x, y, yaw);
        let lookahead = intent.lookahead(&pose, config.spacing_m);
        if intent.length_m() - intent.progress_m() < 0.3 {
            break;
        }
        let subgoal: Subgoal = policy
            .subgoal(&observation(&lookahead, &bins, &motion))
            .unwrap();
        let twist = controller.command(subgoal, DT_S).twist();
        motion = MotionState {
            twist,
            previous_subgoal: subgoal,
            // A cloud VLA at 3 Hz with 0.2 s of latency: the intent in force is 0.2–0.53 s old.
            intent_age_s: 0.35,
        };
        if intent.progress_m() > SETTLE_M {
            // The path tangent at the projection, in the world frame (the anchor is the world origin).
            let ahead = pose * lookahead.points[0];
            let on_path = pose * lookahead.on_path;
            let tangent = (ahead - on_path).y.atan2((ahead - on_path).x);
            heading_error_sum += wrap(yaw - tangent).abs();
            heading_samples += 1;
            let drift_m = distance_to_polyline_m(Point::new(x, y), path).unwrap();
            max_drift_m = max_drift_m.max(drift_m);
        }
        x += twist.vx_mps * yaw.cos() * DT_S;
        y += twist.vx_mps * yaw.sin() * DT_S;
        yaw = wrap(yaw + twist.omega_radps * DT_S);
    }
    Tracking {
        mean_heading_error_deg: (heading_error_sum / f64::from(heading_samples.max(1)))
            .to_degrees(),
        max_drift_m,
        progress_m: intent.progress_m(),
    }
}

fn check(model: &PathBuf) {
    let mut policy = OnnxPolicy::from_path(model).unwrap();
    let mut failures = Vec::new();
    for (name, path) in intents() {
        let t = drive(&mut policy, &path);
        println!(
            "{}: {name}: mean heading error {:.2}°, max drift {:.3} m, progress {:.2} of 8 m",
            model.display(),
            t.mean_heading_error_deg,
            t.max_drift_m,
            t.progress_m
        );
        if t.mean_heading_error_deg > MAX_MEAN_HEADING_ERROR_DEG
            || t.max_drift_m > MAX_LATERAL_DRIFT_M
            || t.progress_m < 7.5
        {
            failures.push(format!(
                "{name}: {:.1}°, {:.2} m, {:.1} m",
                t.mean_heading_error_deg, t.max_drift_m, t.progress_m
            ));
        }
    }
    assert!(
        failures.is_empty(),
        "{} does not follow the intent in open space (mean heading error, max drift, progress): {failures:?}",
        model.display()
    );
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn the_lookahead_fixture_tracks_every_intent() {
    check(&root().join("crates/daemon/tests/fixtures/lookahead_fixture.onnx"));
}

#[test]
fn the_shipped_adapters_track_every_intent_in_open_space() {
    for model in ["asyncshield.onnx", "asyncshield-nosafety.onnx"] {
        check(&root().join("models").join(model));
    }
}
