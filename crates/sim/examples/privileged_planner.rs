//! The reference the methods are up against: the VLA emulator re-planned at every tick from the true pose
//! with no latency at all, its path tracked by pure pursuit through the shared controller. No deployable
//! method has this information; how often it still fails says how hard a scenario is for the world's own
//! reasons (moving obstacles, tracking), before any latency.
//!
//! ```sh
//! cargo run --release -p asyncshield-sim --example privileged_planner -- paper-eval-ideal 200 1.0
//! ```
//! Arguments: scenario (preset or TOML path), episodes from the scenario's first seed, look-ahead in metres.
//! Prints the outcomes, what each collision touched, and where the time-outs ended.

use std::collections::BTreeMap;
use std::process::ExitCode;

use asyncshield_core::math::Point;
use asyncshield_core::metrics::Outcome;
use asyncshield_core::policy::Subgoal;
use asyncshield_sim::episode::Episode;
use asyncshield_sim::scenario::Scenario;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(name), Some(Ok(episodes)), Some(Ok(lookahead_m))) = (
        args.first(),
        args.get(1).map(|a| a.parse::<u64>()),
        args.get(2).map(|a| a.parse::<f64>()),
    ) else {
        eprintln!("usage: privileged_planner SCENARIO EPISODES LOOKAHEAD_M");
        return ExitCode::from(2);
    };
    let scenario = match Scenario::load(name) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let mut outcomes: BTreeMap<&str, u64> = BTreeMap::new();
    let mut touched: BTreeMap<&str, u64> = BTreeMap::new();
    let mut timeout_goal_distances_m = Vec::new();
    for index in 0..episodes {
        let seed = scenario.episode_seed(index);
        let mut episode = match Episode::new(&scenario, seed) {
            Ok(e) => e,
            Err(e) => {
                eprintln!("error: seed {seed}: {e}");
                return ExitCode::FAILURE;
            }
        };
        while episode.outcome().is_none() {
            let truth = episode.ground_truth();
            let (vla, world) = episode.vla_and_world();
            let target = point_along(
                &Point::from(truth.translation.vector),
                vla.plan_now(&truth, world),
                lookahead_m,
            );
            let subgoal = target.map(|t| {
                let ego = truth.inverse_transform_point(&t);
                Subgoal {
                    dx_m: ego.x,
                    dy_m: ego.y,
                }
            });
            episode.advance(subgoal);
        }
        let position = Point::from(episode.ground_truth().translation.vector);
        let outcome = episode.outcome().expect("the loop ran to the end");
        *outcomes.entry(label(outcome)).or_default() += 1;
        match outcome {
            Outcome::Collision => *touched.entry(nearest(&episode, &position)).or_default() += 1,
            Outcome::Timeout => {
                timeout_goal_distances_m.push((episode.world().goal() - position).norm())
            }
            Outcome::Success => {}
        }
    }
    timeout_goal_distances_m.sort_by(f64::total_cmp);
    println!(
        "{} · {episodes} episodes · privileged planner, zero latency, look-ahead {lookahead_m} m",
        scenario.name
    );
    println!("outcomes: {outcomes:?}");
    println!("collisions with: {touched:?}");
    if let Some(median) = timeout_goal_distances_m.get(timeout_goal_distances_m.len() / 2) {
        println!("time-outs end {median:.2} m from the goal (median)");
    }
    ExitCode::SUCCESS
}

/// The point `distance_m` along the polyline that starts at `from`, or its last point when it is shorter.
fn point_along(from: &Point, path: &[Point], distance_m: f64) -> Option<Point> {
    let mut previous = *from;
    let mut left_m = distance_m;
    for p in path {
        let step_m = (p - previous).norm();
        if step_m >= left_m {
            return Some(previous + (p - previous) * (left_m / step_m));
        }
        left_m -= step_m;
        previous = *p;
    }
    path.last().copied()
}

/// What the robot most likely touched: the nearest of the walls, the static and the dynamic obstacles.
fn nearest(episode: &Episode, position: &Point) -> &'static str {
    let world = episode.world();
    let wall_m = world.bounds().wall_distance(position);
    let nearest_of = |dynamic: bool| {
        world
            .obstacles()
            .iter()
            .filter(|o| o.is_dynamic() == dynamic)
            .map(|o| o.distance_to_point(position))
            .fold(f64::INFINITY, f64::min)
    };
    let (static_m, dynamic_m) = (nearest_of(false), nearest_of(true));
    if dynamic_m <= static_m && dynamic_m <= wall_m {
        "dynamic obstacle"
    } else if static_m <= wall_m {
        "static obstacle"
    } else {
        "wall"
    }
}

fn label(outcome: Outcome) -> &'static str {
    match outcome {
        Outcome::Success => "success",
        Outcome::Collision => "collision",
        Outcome::Timeout => "time-out",
    }
}
