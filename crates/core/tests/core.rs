//! End-to-end checks of asyncshield-core's public API (one binary, themed modules).

// The paper's central claim at the core level: re-projecting stale packets keeps a robot on the VLA's path,
// executing them as if current does not.
mod latency_is_geometry {
    use asyncshield_core::controller::{Chassis, Controller, TrackingGains};
    use asyncshield_core::intent::{Intent, IntentConfig, IntentTracker, Lookahead};
    use asyncshield_core::math::{Point, Pose, pose};
    use asyncshield_core::metrics::distance_to_polyline_m;
    use asyncshield_core::observation::{MotionState, OBS_LEN, observation};
    use asyncshield_core::policy::{Policy, PolicyError, Subgoal};
    use asyncshield_core::pose_buffer::PoseBuffer;
    use asyncshield_core::stamp::{Stamp, StampDelta};
    use std::collections::VecDeque;

    /// A geometric stand-in for the RL adapter: aim at the third look-ahead point (0.6 m ahead).
    struct AimAhead;

    impl Policy for AimAhead {
        fn subgoal(&mut self, obs: &[f32; OBS_LEN]) -> Result<Subgoal, PolicyError> {
            Ok(Subgoal {
                dx_m: f64::from(obs[4]),
                dy_m: f64::from(obs[5]),
            })
        }
    }

    /// Ground-truth intent: a circle of radius 2 m around (0, 2), sampled densely.
    fn world_path() -> Vec<Point> {
        (0..=400)
            .map(|i| {
                let a = i as f64 / 400.0 * std::f64::consts::TAU - std::f64::consts::FRAC_PI_2;
                Point::new(2.0 * a.cos(), 2.0 + 2.0 * a.sin())
            })
            .collect()
    }

    /// The VLA at `t_a`: the next 12 path points (0.25 m apart) ahead of the robot, in its ego frame at t_a.
    fn vla_packet(robot: &Pose, path: &[Point]) -> Vec<Point> {
        let nearest = (0..path.len())
            .min_by(|&a, &b| {
                let da = (path[a] - robot.translation.vector).coords.norm();
                let db = (path[b] - robot.translation.vector).coords.norm();
                da.total_cmp(&db)
            })
            .unwrap();
        // 400 samples over 4π m ≈ 0.0314 m each; every 8th is ≈ 0.25 m.
        (1..=12)
            .map(|k| robot.inverse_transform_point(&path[(nearest + 8 * k) % path.len()]))
            .collect()
    }

    /// Drives 10 s at 20 Hz with packets every 1/3 s delivered `delay_s` late; returns the mean distance
    /// to the ground-truth path.
    fn mean_cte_m(delay_s: f64, reproject: bool) -> f64 {
        let path = world_path();
        let mut robot = pose(0.0, 0.0, 0.0);
        let mut poses = PoseBuffer::default();
        let mut tracker = IntentTracker::new(IntentConfig::default());
        let mut naive: Option<Intent> = None;
        let mut controller = Controller::new(Chassis::default(), TrackingGains::default());
        let mut policy = AimAhead;
        let mut in_flight: VecDeque<(Stamp, Stamp, Vec<Point>)> = VecDeque::new();
        let (dt, mut cte_sum, mut steps) = (0.05, 0.0, 0);
        for tick in 0..200 {
            let now = Stamp(tick * 50_000_000);
            poses.insert(now, robot).unwrap();
            if tick % 7 == 0 {
                in_flight.push_back((
                    now + StampDelta::from_secs_f64(delay_s),
                    now,
                    vla_packet(&robot, &path),
                ));
            }
            while in_flight
                .front()
                .is_some_and(|(arrival, _, _)| *arrival <= now)
            {
                let (_, anchor, waypoints) = in_flight.pop_front().unwrap();
                if reproject {
                    tracker.offer(anchor, &waypoints, &poses).unwrap();
                } else {
                    // Naive: the waypoints are taken to be in the frame of the robot on arrival.
                    naive = Some(
                        Intent::new(anchor, robot, &waypoints, &IntentConfig::default()).unwrap(),
                    );
                }
            }
            let look: Option<Lookahead> = if reproject {
                tracker.lookahead(&robot)
            } else {
                naive.as_mut().map(|i| i.lookahead(&robot, 0.2))
            };
            let Some(look) = look else { continue };
            let obs = observation(&look, &[5.0; 144], &MotionState::default());
            let command = controller.command(policy.subgoal(&obs).unwrap(), dt);
            let twist = command.twist();
            robot *= pose(twist.vx_mps * dt, twist.vy_mps * dt, twist.omega_radps * dt);
            if tick >= 40 {
                cte_sum +=
                    distance_to_polyline_m(Point::from(robot.translation.vector), &path).unwrap();
                steps += 1;
            }
        }
        cte_sum / steps as f64
    }

    #[test]
    fn reprojection_tracks_the_path_under_latency_and_naive_execution_does_not() {
        let shielded = mean_cte_m(0.6, true);
        let naive = mean_cte_m(0.6, false);
        let no_delay = mean_cte_m(0.0, true);
        eprintln!(
            "mean CTE: re-projected {shielded:.4} m, naive {naive:.4} m, no delay {no_delay:.4} m"
        );
        assert!(shielded < 0.05, "re-projected CTE {shielded:.3} m");
        assert!(
            naive > 3.0 * shielded.max(0.02),
            "naive {naive:.3} m vs re-projected {shielded:.3} m"
        );
        assert!(
            (shielded - no_delay).abs() < 0.03,
            "latency {shielded:.3} m vs none {no_delay:.3} m"
        );
    }
}
