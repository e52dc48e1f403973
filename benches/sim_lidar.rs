//! The simulator's world hot paths: one 144-beam LiDAR scan (target ≤ 10 µs), the VLA emulator's camera
//! cast (which obstacles its forward camera sees) and one whole capture, and what a reset and a step cost
//! the environment (world generation with its A* feasibility check, the VLA emulator's static grid and
//! cost-to-goal field, obstacle motion).
//!
//! Run: `cargo bench --bench sim_lidar`. Every measurement cycles through 64 generated worlds and
//! random collision-free poses, so no single lucky layout sets the number.

use asyncshield::core::math::{Point, Pose, pose};
use asyncshield::sim::footprint::Footprint;
use asyncshield::sim::grid::{AStar, OccupancyGrid};
use asyncshield::sim::lidar::{Lidar, LidarConfig};
use asyncshield::sim::rng::{Stream, stream};
use asyncshield::sim::vla::{VlaConfig, VlaEmulator};
use asyncshield::sim::world::{World, WorldConfig};
use criterion::{Criterion, criterion_group, criterion_main};
use rand::RngExt;
use std::hint::black_box;

/// 64 worlds, each with a collision-free robot pose.
fn scenes(config: &WorldConfig) -> Vec<(World, Pose)> {
    let mut rng = stream(0, Stream::Method);
    let robot = Footprint::circle(config.robot_radius_m).unwrap();
    (0..64)
        .map(|seed| {
            let world = World::generate(config, seed).unwrap();
            let base = loop {
                let p = pose(
                    rng.random_range(0.5..9.5),
                    rng.random_range(0.5..9.5),
                    rng.random_range(-3.1..3.1),
                );
                if !world.footprint_collides(&robot, &p) {
                    break p;
                }
            };
            (world, base)
        })
        .collect()
}

fn lidar(c: &mut Criterion) {
    let mut group = c.benchmark_group("lidar_scan_144");
    for (name, config) in [
        ("paper_train_12_obstacles", WorldConfig::paper_train()),
        ("paper_eval_11_obstacles", WorldConfig::paper_eval()),
    ] {
        let scenes = scenes(&config);
        for (label, lidar_config) in [
            ("noisy", LidarConfig::default()),
            (
                "exact",
                LidarConfig {
                    noise_std_m: 0.0,
                    ..LidarConfig::default()
                },
            ),
        ] {
            let mut lidar = Lidar::new(lidar_config, 0).unwrap();
            let mut ranges = vec![0.0f32; lidar.beams()];
            let mut i = 0;
            group.bench_function(format!("{name}/{label}"), |b| {
                b.iter(|| {
                    let (world, base) = &scenes[i % scenes.len()];
                    i += 1;
                    lidar.scan(world, base, &mut ranges);
                    black_box(ranges[0])
                })
            });
        }
    }
    group.finish();
}

/// The VLA's camera on its own (`[vla]` defaults: 90°, 5 m, 180 rays, occlusion by the LiDAR code), and a
/// whole capture (camera, A*, shortcut, resampling) from the same poses.
fn camera(c: &mut Criterion) {
    let mut group = c.benchmark_group("vla");
    let config = WorldConfig::paper_eval();
    let scenes = scenes(&config);
    let vla_config = VlaConfig::default();
    let mut camera = Lidar::new(
        LidarConfig {
            beams: vla_config.camera_rays,
            fov_rad: vla_config.camera_fov_deg.to_radians(),
            range_min_m: 0.0,
            range_max_m: vla_config.camera_range_m,
            noise_std_m: 0.0,
            ..LidarConfig::default()
        },
        0,
    )
    .unwrap();
    let mut seen = Vec::new();
    let mut i = 0;
    group.bench_function("camera_cast/paper_eval_11_obstacles", |b| {
        b.iter(|| {
            let (world, base) = &scenes[i % scenes.len()];
            i += 1;
            camera.first_hits(world, base, &mut seen);
            black_box(seen.len())
        })
    });
    let mut vlas: Vec<VlaEmulator> = scenes
        .iter()
        .map(|(world, _)| VlaEmulator::new(&vla_config, world, config.robot_radius_m, 0).unwrap())
        .collect();
    group.bench_function("capture/paper_eval_11_obstacles", |b| {
        b.iter(|| {
            let k = i % scenes.len();
            i += 1;
            let (world, base) = &scenes[k];
            black_box(vlas[k].plan_now(base, world).len())
        })
    });
    group.finish();
}

fn world(c: &mut Criterion) {
    let mut group = c.benchmark_group("world");
    let config = WorldConfig::paper_train();
    let mut seed = 0;
    group.bench_function("generate/paper_train", |b| {
        b.iter(|| {
            seed += 1;
            black_box(World::generate(&config, seed).unwrap())
        })
    });
    let mut scenes = scenes(&config);
    let mut i = 0;
    group.bench_function("step_50ms/paper_train", |b| {
        b.iter(|| {
            let n = scenes.len();
            let (world, _) = &mut scenes[i % n];
            i += 1;
            world.step(0.05, None);
        })
    });
    let grids: Vec<(OccupancyGrid, Point, Point)> = scenes
        .iter()
        .map(|(w, _)| {
            (
                OccupancyGrid::rasterise_static(w, 0.3, 0.1),
                Point::from(w.start().translation.vector),
                w.goal(),
            )
        })
        .collect();
    group.bench_function("rasterise_static_0.1m/paper_train", |b| {
        b.iter(|| {
            let (world, _) = &scenes[i % scenes.len()];
            i += 1;
            black_box(OccupancyGrid::rasterise_static(world, 0.3, 0.1))
        })
    });
    let mut astar = AStar::default();
    let mut path = Vec::new();
    group.bench_function("astar_start_to_goal_0.1m/paper_train", |b| {
        b.iter(|| {
            let (grid, start, goal) = &grids[i % grids.len()];
            i += 1;
            black_box(astar.plan(grid, start, goal, &mut path).is_ok())
        })
    });
    // The VLA emulator's per-episode work: the static grid at the plan's inflation and the cost-to-goal field.
    let mut vla = VlaEmulator::new(
        &VlaConfig::default(),
        &scenes[0].0,
        config.robot_radius_m,
        0,
    )
    .unwrap();
    group.bench_function("vla_reset/paper_train", |b| {
        b.iter(|| {
            let (world, _) = &scenes[i % scenes.len()];
            i += 1;
            vla.reset(world, config.robot_radius_m, 0);
        })
    });
    group.finish();
}

criterion_group!(benches, lidar, camera, world);
criterion_main!(benches);
