//! Layout rules, feasibility, obstacle motion, determinism and collision queries of [`World`].

use super::*;
use crate::footprint::FootprintGeometry;
use approx::assert_relative_eq;

/// Whether two obstacles overlap, checked with parry2d directly on every pair of parts.
fn parry_overlap(a: &Obstacle, b: &Obstacle) -> bool {
    a.shape
        .parry_parts()
        .iter()
        .enumerate()
        .any(|(i, (_, sa))| {
            b.shape
                .parry_parts()
                .iter()
                .enumerate()
                .any(|(j, (_, sb))| {
                    query::intersection_test(
                        &a.parry_pose(i),
                        sa.as_ref(),
                        &b.parry_pose(j),
                        sb.as_ref(),
                    )
                    .unwrap()
                    .intersecting
                })
        })
}

fn inside_walls(world: &World, obstacle: &Obstacle) -> bool {
    let size = world.bounds().size_m;
    obstacle.placed().iter().all(|part| match part {
        PlacedPart::Circle(d) => {
            d.x - d.r >= 0.0 && d.y - d.r >= 0.0 && d.x + d.r <= size && d.y + d.r <= size
        }
        PlacedPart::Polygon { vertices, .. } => vertices
            .iter()
            .all(|v| v.x >= 0.0 && v.y >= 0.0 && v.x <= size && v.y <= size),
    })
}

#[test]
fn generated_layouts_follow_the_rules_and_are_feasible() {
    for config in [WorldConfig::paper_train(), WorldConfig::paper_eval()] {
        for seed in 0..40 {
            let world = World::generate(&config, seed).unwrap();
            let statics: Vec<_> = world
                .obstacles()
                .iter()
                .filter(|o| !o.is_dynamic())
                .collect();
            let dynamics: Vec<_> = world
                .obstacles()
                .iter()
                .filter(|o| o.is_dynamic())
                .collect();
            assert_eq!(
                (statics.len(), dynamics.len()),
                (config.static_obstacles, config.dynamic_obstacles)
            );
            let start = Point::from(world.start().translation.vector);
            let goal = world.goal();
            assert!((goal - start).norm() >= config.min_start_goal_distance_m);
            let margin = config.robot_radius_m + config.wall_clearance_m;
            assert!(
                world.bounds().contains(&start, margin) && world.bounds().contains(&goal, margin)
            );
            let bearing = (goal.y - start.y).atan2(goal.x - start.x);
            let heading_error = normalize_yaw(world.start().rotation.angle() - bearing).abs();
            assert!(heading_error <= config.start_heading_spread_rad + 1e-12);
            for o in world.obstacles() {
                let r = o.shape().equivalent_radius_m();
                assert!(
                    (config.equivalent_radius_m[0]..config.equivalent_radius_m[1]).contains(&r)
                );
            }
            for o in &statics {
                for p in [start, goal] {
                    assert!(
                        o.distance_to_point(&p)
                            >= config.robot_radius_m + config.static_clearance_m
                    );
                }
            }
            for o in &dynamics {
                assert!(
                    inside_walls(&world, o),
                    "seed {seed}: dynamic obstacle starts outside the map"
                );
                assert!(
                    !statics.iter().any(|s| parry_overlap(s, o)),
                    "seed {seed}: dynamic starts in a static"
                );
                for p in [start, goal] {
                    assert!(
                        o.distance_to_point(&p)
                            >= config.robot_radius_m + config.dynamic_clearance_m,
                        "seed {seed}: dynamic obstacle spawned inside a start/goal keep-out"
                    );
                }
            }
            let robot = Footprint::circle(config.robot_radius_m).unwrap();
            assert!(!world.footprint_collides(&robot, &world.start()));
            // Feasibility, checked on the actual geometry: the robot's disc fits everywhere along the plan.
            let grid = OccupancyGrid::rasterise_static(
                &world,
                config.robot_radius_m + config.feasibility_margin_m,
                config.feasibility_resolution_m,
            );
            let mut path = Vec::new();
            AStar::default()
                .plan(&grid, &start, &goal, &mut path)
                .unwrap();
            for pair in path.windows(2) {
                let samples = ((pair[1] - pair[0]).norm() / 0.01).ceil() as usize;
                for i in 0..=samples {
                    let p = pair[0] + (pair[1] - pair[0]) * (i as f64 / samples.max(1) as f64);
                    let clearance = statics
                        .iter()
                        .map(|o| o.distance_to_point(&p))
                        .fold(world.bounds().wall_distance(&p), f64::min);
                    assert!(
                        clearance >= config.robot_radius_m,
                        "seed {seed}: {clearance} m at {p}"
                    );
                }
            }
        }
    }
}

/// Smallest parry2d distance between any two parts of `a` and `b` (zero when they overlap).
fn parry_distance(a: &Obstacle, b: &Obstacle) -> f64 {
    let mut best = f64::INFINITY;
    for (i, (_, sa)) in a.shape.parry_parts().iter().enumerate() {
        for (j, (_, sb)) in b.shape.parry_parts().iter().enumerate() {
            let d = query::distance(&a.parry_pose(i), sa.as_ref(), &b.parry_pose(j), sb.as_ref());
            best = best.min(f64::from(d.unwrap().distance));
        }
    }
    best
}

#[test]
fn analytic_overlap_agrees_with_parry() {
    use rand::SeedableRng;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let kinds = [
        ShapeKind::Cylinder,
        ShapeKind::ConvexPolygon,
        ShapeKind::Irregular,
    ];
    let (mut overlapping, mut apart, mut grazing) = (0, 0, 0);
    for _ in 0..4000 {
        let obstacle = |rng: &mut ChaCha8Rng| {
            let kind = kinds[rng.random_range(0..3)];
            let shape = Shape::random(kind, rng.random_range(0.2..1.5), rng);
            let at = pose(
                rng.random_range(0.0..3.0),
                rng.random_range(0.0..3.0),
                rng.random_range(-PI..PI),
            );
            Obstacle::new(Arc::new(shape), at)
        };
        let (a, b) = (obstacle(&mut rng), obstacle(&mut rng));
        // Near contact the answers rightly differ: parry works in f32 with a contact tolerance, and the
        // analytic test keeps an `OBSTACLE_GAP_M` gap (a few times more at polygon corners).
        if (1e-9..10.0 * OBSTACLE_GAP_M).contains(&parry_distance(&a, &b)) {
            grazing += 1;
            continue;
        }
        let expected = parry_overlap(&a, &b);
        assert_eq!(a.intersects(&b), expected, "{a:?} vs {b:?}");
        assert_eq!(b.intersects(&a), expected, "symmetric");
        if expected {
            overlapping += 1;
        } else {
            apart += 1;
        }
    }
    assert!(
        overlapping > 1000 && apart > 1000,
        "both answers exercised: {overlapping} overlapping, {apart} apart, {grazing} grazing"
    );
}

#[test]
fn every_geometry_family_appears() {
    let mut seen = [0usize; 3];
    for seed in 0..20 {
        for o in World::generate(&WorldConfig::paper_train(), seed)
            .unwrap()
            .obstacles()
        {
            seen[o.shape().kind() as usize] += 1;
        }
    }
    assert!(
        seen.iter().all(|&n| n > 40),
        "cylinders, polygons, irregular: {seen:?}"
    );
}

#[test]
fn an_impossible_map_is_reported_not_looped_on() {
    let config = WorldConfig {
        static_obstacles: 40,
        equivalent_radius_m: [1.9, 2.0],
        max_attempts: 5,
        ..WorldConfig::paper_train()
    };
    assert_eq!(
        World::generate(&config, 1).unwrap_err(),
        WorldError::NoFeasibleLayout { attempts: 5 }
    );
    let bad = WorldConfig {
        min_start_goal_distance_m: 20.0,
        ..WorldConfig::default()
    };
    assert!(matches!(
        bad.validate(),
        Err(WorldError::InvalidConfig {
            key: "min_start_goal_distance_m",
            ..
        })
    ));
    let bad = WorldConfig {
        equivalent_radius_m: [2.0, 0.2],
        ..WorldConfig::default()
    };
    assert!(matches!(
        World::generate(&bad, 0),
        Err(WorldError::InvalidConfig {
            key: "equivalent_radius_m",
            ..
        })
    ));
}

#[test]
fn config_reads_from_toml_and_refuses_unknown_keys() {
    let config: WorldConfig =
        toml::from_str("static_obstacles = 7\ndynamic_obstacles = 4").unwrap();
    assert_eq!(config, WorldConfig::paper_eval());
    let err = toml::from_str::<WorldConfig>("static_obstacle = 7").unwrap_err();
    assert!(err.to_string().contains("static_obstacle"), "{err}");
}

#[test]
fn dynamic_obstacles_move_within_limits_and_never_enter_walls_statics_or_keep_outs() {
    let dt_s = 0.05;
    for seed in 0..8 {
        let mut world = World::generate(&WorldConfig::paper_train(), seed).unwrap();
        let start: Vec<Pose> = world.obstacles().iter().map(Obstacle::pose).collect();
        let mut travelled = vec![0.0; start.len()];
        for _ in 0..1200 {
            let before: Vec<Pose> = world.obstacles().iter().map(Obstacle::pose).collect();
            world.step(dt_s, None);
            for (i, o) in world.obstacles().iter().enumerate() {
                let moved = (o.pose().translation.vector - before[i].translation.vector).norm();
                travelled[i] += moved;
                if !o.is_dynamic() {
                    assert_eq!(o.pose(), start[i], "static obstacles never move");
                    continue;
                }
                let walk = o.walk().unwrap();
                assert!((0.2..=1.0).contains(&walk.speed_mps));
                assert!((0.1..=1.0).contains(&walk.turn_rate_rps.abs()));
                assert!(moved <= 1.0 * dt_s + 1e-12, "speed limit");
                assert!(inside_walls(&world, o), "seed {seed}: left the map");
                let keep_out_m = world.config().robot_radius_m + world.config().dynamic_clearance_m;
                let start_point = Point::from(world.start().translation.vector);
                for (place, p) in [("start", start_point), ("goal", world.goal())] {
                    assert!(
                        o.distance_to_point(&p) >= keep_out_m,
                        "seed {seed}: wandered into the {place}'s keep-out"
                    );
                }
                for s in world.obstacles().iter().filter(|s| !s.is_dynamic()) {
                    assert!(
                        !parry_overlap(s, o),
                        "seed {seed}: entered a static obstacle (analytic overlap {}, parry distance {})",
                        s.intersects(o),
                        parry_distance(s, o)
                    );
                }
            }
        }
        let moving = world
            .obstacles()
            .iter()
            .zip(&travelled)
            .filter(|(o, d)| o.is_dynamic() && **d > 5.0)
            .count();
        assert!(
            moving >= 3,
            "seed {seed}: only {moving} dynamic obstacles travelled 5 m in 60 s"
        );
        assert_relative_eq!(world.time_s(), 60.0, epsilon = 1e-9);
    }
}

#[test]
fn generation_and_motion_are_deterministic_per_seed() {
    let trace = |seed| {
        let mut world = World::generate(&WorldConfig::paper_eval(), seed).unwrap();
        let mut poses = Vec::new();
        for _ in 0..200 {
            world.step(0.05, None);
            poses.extend(world.obstacles().iter().map(|o| o.pose()));
        }
        (world.start(), world.goal(), poses)
    };
    assert_eq!(trace(11), trace(11));
    assert_ne!(trace(11), trace(12));
    // A snapshot is independent of the world it was taken from.
    let mut world = World::generate(&WorldConfig::paper_eval(), 3).unwrap();
    let snapshot = world.clone();
    world.step(1.0, None);
    let poses = |w: &World| w.obstacles().iter().map(Obstacle::pose).collect::<Vec<_>>();
    assert_ne!(poses(&snapshot), poses(&world));
    assert_eq!(snapshot.time_s(), 0.0);
}

fn one_obstacle(shape: Shape, at: Pose) -> World {
    let obstacle = Obstacle::new(Arc::new(shape), at);
    World::from_parts(
        WorldConfig::default(),
        pose(1.0, 1.0, 0.0),
        Point::new(9.0, 9.0),
        vec![(obstacle, None)],
        0,
    )
}

#[test]
fn circle_footprint_collides_exactly_at_contact() {
    let world = one_obstacle(Shape::cylinder(1.0).unwrap(), pose(5.0, 5.0, 0.0));
    let robot = Footprint::circle(0.3).unwrap();
    for angle in [0.0, 1.0, 2.5, -2.0] {
        let at = |d: f64| pose(5.0 + d * f64::cos(angle), 5.0 + d * f64::sin(angle), 0.0);
        assert!(world.footprint_collides(&robot, &at(1.29)));
        assert!(!world.footprint_collides(&robot, &at(1.31)));
        assert_relative_eq!(world.clearance_m(&robot, &at(2.0)), 0.7, epsilon = 1e-5);
    }
    // Walls: the disc touches x = 0 when its centre is closer than its radius.
    assert!(world.footprint_collides(&robot, &pose(0.29, 2.0, 0.0)));
    assert!(!world.footprint_collides(&robot, &pose(0.31, 2.0, 0.0)));
    assert_relative_eq!(
        world.clearance_m(&robot, &pose(0.5, 2.0, 0.0)),
        0.2,
        epsilon = 1e-9
    );
}

#[test]
fn rectangle_footprint_respects_its_heading_and_offset() {
    // A 1 × 1 box at (5, 5); a racecar-like footprint reaching 0.5 m ahead and 0.1 m behind its base.
    let world = one_obstacle(Shape::rectangle(1.0, 1.0).unwrap(), pose(5.0, 5.0, 0.0));
    let car = Footprint::new(FootprintGeometry::Rectangle {
        front_m: 0.5,
        rear_m: 0.1,
        half_width_m: 0.2,
    })
    .unwrap();
    // Facing the box from the left: the nose reaches x = base + 0.5.
    assert!(world.footprint_collides(&car, &pose(4.01, 5.0, 0.0)));
    assert!(!world.footprint_collides(&car, &pose(3.99, 5.0, 0.0)));
    // Facing away: only the 0.1 m tail points at the box.
    assert!(!world.footprint_collides(&car, &pose(4.38, 5.0, PI)));
    assert!(world.footprint_collides(&car, &pose(4.45, 5.0, PI)));
    assert_relative_eq!(
        world.clearance_m(&car, &pose(3.0, 5.0, 0.0)),
        1.0,
        epsilon = 1e-5
    );
    // Rotated 90°: the half width (0.2 m) faces the box.
    assert!(!world.footprint_collides(&car, &pose(4.25, 5.0, PI / 2.0)));
    assert!(world.footprint_collides(&car, &pose(4.35, 5.0, PI / 2.0)));
    // A corner in the wall.
    assert!(world.footprint_collides(&car, &pose(0.45, 5.0, PI / 4.0 + PI)));
}

/// A 0.5 m cylinder starting at (2, 5) and walking straight east at 1 m/s into a robot standing at (5, 5),
/// far from the episode's start and goal (whose keep-outs would stop it).
fn obstacle_walking_at_a_robot(yield_to_robot: bool) -> World {
    let config = WorldConfig {
        dynamic_yield_to_robot: yield_to_robot,
        ..WorldConfig::default()
    };
    let walk = RandomWalk {
        heading_rad: 0.0,
        speed_mps: 1.0,
        turn_rate_rps: 0.0,
        segment_left_s: 100.0,
    };
    let obstacle = Obstacle::new(Arc::new(Shape::cylinder(0.5).unwrap()), pose(2.0, 5.0, 0.0));
    World::from_parts(
        config,
        pose(1.0, 9.0, 0.0),
        Point::new(9.0, 9.0),
        vec![(obstacle, Some(walk))],
        0,
    )
}

#[test]
fn dynamic_obstacles_yield_to_the_robot_unless_told_not_to() {
    let robot_at = Point::new(5.0, 5.0);
    let footprint = Footprint::circle(WorldConfig::default().robot_radius_m).unwrap();
    let closest = |yield_to_robot| {
        let mut world = obstacle_walking_at_a_robot(yield_to_robot);
        let mut closest_m = f64::INFINITY;
        for _ in 0..100 {
            world.step(0.05, Some(robot_at));
            closest_m = closest_m.min(world.clearance_m(&footprint, &pose(5.0, 5.0, 0.0)));
        }
        (closest_m, world.yields())
    };
    // Yielding: it stops short of the robot's disc by the yield distance, then turns back.
    let yield_m = WorldConfig::default().dynamic_yield_distance_m;
    let (clearance_m, yields) = closest(true);
    assert!(yields >= 1);
    assert!(
        (yield_m - 1e-6..yield_m + 0.05).contains(&clearance_m),
        "closest approach {clearance_m} m: must stop within one 5 cm step outside the {yield_m} m yield distance"
    );
    // The literal random walk runs the standing robot over.
    let (clearance_m, yields) = closest(false);
    assert_eq!((clearance_m, yields), (0.0, 0));
}

#[test]
fn touch_names_what_the_footprint_touches_and_the_normal_into_it() {
    let world = one_obstacle(Shape::cylinder(1.0).unwrap(), pose(5.0, 5.0, 0.0));
    let robot = Footprint::circle(0.3).unwrap();
    for angle in [0.0, 1.0, 2.5, -2.0] {
        let (c, s) = (f64::cos(angle), f64::sin(angle));
        let touch = world
            .touch(&robot, &pose(5.0 + 1.29 * c, 5.0 + 1.29 * s, 0.0))
            .expect("in contact");
        assert_eq!(touch.obstacle, Some(0));
        // From the robot towards the cylinder's centre.
        assert_relative_eq!(touch.normal.x, -c, epsilon = 1e-3);
        assert_relative_eq!(touch.normal.y, -s, epsilon = 1e-3);
        assert_eq!(
            world.touch(&robot, &pose(5.0 + 1.31 * c, 5.0 + 1.31 * s, 0.0)),
            None
        );
    }
    for (at, normal) in [
        (pose(0.29, 2.0, 0.0), [-1.0, 0.0]),
        (pose(9.71, 2.0, 0.0), [1.0, 0.0]),
        (pose(2.0, 0.29, 0.0), [0.0, -1.0]),
        (pose(2.0, 9.71, 0.0), [0.0, 1.0]),
    ] {
        let touch = world.touch(&robot, &at).expect("at a wall");
        assert_eq!(touch.obstacle, None);
        assert_eq!([touch.normal.x, touch.normal.y], normal);
    }
}
