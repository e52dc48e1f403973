//! Hot-path benchmarks of asyncshield-core: one 20 Hz control tick and its parts.
//!
//! Run: `cargo bench --bench core`. The policy is the committed 160→256→256→2 fixture
//! (`crates/core/fixtures/bench_mlp.onnx`, random weights); `plain_matvec` multiplies the same weights
//! (bias included, activations left out) in straightforward Rust as the lower bound for inference.
//!
//! Every benchmark runs twice: with criterion's wall clock, and as `on_cpu/…` with the benchmark thread's
//! CPU time (`CLOCK_THREAD_CPUTIME_ID`), which leaves out the time the thread sat preempted — on a shared
//! 2-core machine that time, not the code, dominates wall-clock medians.

mod on_cpu;

use asyncshield::core::controller::{Chassis, Controller, TrackingGains};
use asyncshield::core::governor::{GovernorConfig, govern};
use asyncshield::core::intent::{Intent, IntentConfig};
use asyncshield::core::math::{Point, Pose, pose};
use asyncshield::core::observation::{
    LIDAR_BINS, LidarBins, MotionState, ObservationConfig, lidar_bins, observation,
};
use asyncshield::core::policy::{OnnxPolicy, Policy, fixtures};
use asyncshield::core::pose_buffer::PoseBuffer;
use asyncshield::core::scan::LaserScan;
use asyncshield::core::stamp::Stamp;
use criterion::Criterion;
use criterion::measurement::Measurement;
use std::f32::consts::PI;
use std::hint::black_box;
use tract_onnx::prelude::Framework;

const DT_S: f64 = 0.05;

/// 10 s of 100 Hz odometry along a gentle arc.
fn pose_buffer() -> PoseBuffer {
    let mut buffer = PoseBuffer::default();
    for i in 0..1000 {
        let t = i as f64 * 0.01;
        buffer
            .insert(Stamp::from_secs_f64(t), pose(0.5 * t, 0.1 * t * t, 0.2 * t))
            .unwrap();
    }
    buffer
}

/// A 12-point VLA packet at 0.25 m spacing curving left, anchored 0.6 s before the current pose.
fn intent(buffer: &PoseBuffer) -> (Intent, Pose) {
    let waypoints: Vec<Point> = (1..=12)
        .map(|i| Point::new(0.25 * i as f64, 0.02 * (i * i) as f64))
        .collect();
    let anchor = buffer.lookup(Stamp::from_secs_f64(9.39)).unwrap();
    let intent = Intent::new(
        Stamp::from_secs_f64(9.39),
        anchor,
        &waypoints,
        &IntentConfig::default(),
    )
    .unwrap();
    (intent, buffer.newest().unwrap().1)
}

/// A 360-beam scan of an irregular room, with a few NaN and +inf readings.
fn ranges_360() -> Vec<f32> {
    (0..360)
        .map(|i| match i % 97 {
            13 => f32::NAN,
            41 => f32::INFINITY,
            _ => {
                2.0 + (3.0 * i as f32).to_radians().sin()
                    + 0.5 * (7.0 * i as f32).to_radians().cos()
            }
        })
        .collect()
}

fn scan(ranges: &[f32]) -> LaserScan<'_> {
    let increment = 2.0 * PI / ranges.len() as f32;
    LaserScan {
        angle_min_rad: -PI,
        angle_max_rad: -PI + increment * (ranges.len() - 1) as f32,
        angle_increment_rad: increment,
        range_min_m: 0.05,
        range_max_m: 12.0,
        ranges,
        mount: pose(0.1, 0.0, 0.0),
    }
}

/// The bench model's dense layers, read from the ONNX initializers: `(weights [in × out], bias [out])`.
fn dense_layers() -> Vec<(Vec<f32>, Vec<f32>)> {
    let proto = tract_onnx::onnx()
        .proto_model_for_path(fixtures::BENCH_MLP_PATH)
        .unwrap();
    let graph = proto.graph.unwrap();
    let floats = |name: &str| -> Vec<f32> {
        let tensor = graph.initializer.iter().find(|t| t.name == name).unwrap();
        tensor
            .raw_data
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect()
    };
    (0..3)
        .map(|i| (floats(&format!("w{i}")), floats(&format!("b{i}"))))
        .collect()
}

/// `out = b + xᵀW` with row-major `W` (one axpy per input), the straightforward dense layer.
fn dense(x: &[f32], weights: &[f32], bias: &[f32], out: &mut [f32]) {
    out.copy_from_slice(bias);
    for (xi, row) in x.iter().zip(weights.chunks_exact(bias.len())) {
        for (o, w) in out.iter_mut().zip(row) {
            *o += xi * w;
        }
    }
}

fn benches<M: Measurement + 'static>(c: &mut Criterion<M>, prefix: &str) {
    let buffer = pose_buffer();
    c.bench_function(&format!("{prefix}pose_buffer_lookup"), |b| {
        b.iter(|| {
            buffer
                .lookup(black_box(Stamp::from_secs_f64(7.123_456)))
                .unwrap()
        })
    });

    let (mut packet, current) = intent(&buffer);
    c.bench_function(&format!("{prefix}reproject_resample_12pt"), |b| {
        b.iter(|| packet.lookahead(black_box(&current), 0.2))
    });

    let ranges = ranges_360();
    let config = ObservationConfig::default();
    let mut bins: LidarBins = [0.0; LIDAR_BINS];
    c.bench_function(&format!("{prefix}observation_360_beams"), |b| {
        b.iter(|| {
            lidar_bins(black_box(&scan(&ranges)), &config, &mut bins).unwrap();
            observation(
                &packet.lookahead(&current, 0.2),
                &bins,
                &MotionState::default(),
            )
        })
    });

    let mut policy = OnnxPolicy::from_path(fixtures::BENCH_MLP_PATH).unwrap();
    let obs = observation(
        &packet.lookahead(&current, 0.2),
        &bins,
        &MotionState::default(),
    );
    c.bench_function(&format!("{prefix}tract_mlp_160_256_256_2"), |b| {
        b.iter(|| policy.subgoal(black_box(&obs)).unwrap())
    });

    let layers = dense_layers();
    let (mut h1, mut h2, mut out) = (vec![0.0f32; 256], vec![0.0f32; 256], vec![0.0f32; 2]);
    c.bench_function(&format!("{prefix}plain_matvec_160_256_256_2"), |b| {
        b.iter(|| {
            dense(black_box(&obs), &layers[0].0, &layers[0].1, &mut h1);
            dense(&h1, &layers[1].0, &layers[1].1, &mut h2);
            dense(&h2, &layers[2].0, &layers[2].1, &mut out);
            black_box(out[0] + out[1])
        })
    });

    let mut controller = Controller::new(Chassis::default(), TrackingGains::default());
    let governor = GovernorConfig::default();
    let mut hits = Vec::with_capacity(ranges.len());
    c.bench_function(&format!("{prefix}full_tick"), |b| {
        b.iter(|| {
            let current = buffer.newest().unwrap().1;
            let look = packet.lookahead(black_box(&current), 0.2);
            let laser = scan(black_box(&ranges));
            lidar_bins(&laser, &config, &mut bins).unwrap();
            let subgoal = policy
                .subgoal(&observation(&look, &bins, &MotionState::default()))
                .unwrap();
            let command = controller.command(subgoal, DT_S);
            laser.hit_points_in_base(&mut hits).unwrap();
            let governed = govern(&governor, &command, &hits);
            controller.record_sent(&governed.command);
            governed.command
        })
    });
}

on_cpu::wall_and_cpu_main!(benches, "", "on_cpu/");
