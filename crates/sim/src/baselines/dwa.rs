//! The ablation *w/o RL adapter* (paper Table II): the re-projected VLA waypoints tracked by a dynamic window
//! approach with Nav2 DWB's critics, scored on the LiDAR hit points instead of a costmap.
//!
//! Every tick, velocities `(v, ω)` are sampled on a grid over the dynamic window (measured velocity ± the
//! chassis' acceleration × one control period, within its velocity limits, as DWB's
//! `StandardTrajectoryGenerator` does with `sim_period`), each rolled out as a constant-velocity arc for
//! `sim_time_s`. An arc whose swept footprint (a disc of the robot's circumscribed radius) comes within the
//! radius of any LiDAR point is illegal (DWB's `IllegalTrajectoryException` from the obstacle critics); the
//! check is exact (closed-form point-to-arc distance), not sampled. Legal arcs are scored by DWB's critics on
//! the arc's *last* pose (DWB's default aggregation), with Nav2's default weights:
//!
//! | critic | score | weight |
//! |---|---|---|
//! | PathDist | distance from the end pose to the re-projected path, in 0.05 m cells | 32 |
//! | PathAlign | same, for the point `forward_point_distance_m` ahead of the end pose | 32 |
//! | GoalDist | distance from the end pose to the path's last point, in cells | 24 |
//! | GoalAlign | same, for the forward point | 24 |
//! | ObstacleFootprint | Nav2 inflation cost `252·e^{−3 (d − r)}` at the end pose (0 beyond `r + 0.35 m`) | 0.02 |
//!
//! Distances are in cells of Nav2's default 0.05 m local costmap so the weights keep their relative meaning.
//! Rotation-only, oscillation and twirling critics are left out (the evaluation has no final heading).
//!
//! The chosen `(v, ω)` is handed to the shared controller as the sub-goal that controller turns into exactly
//! that command (heading `ω / k_yaw`, distance `v / (k_speed · cos heading)`), so DWA goes through the same
//! controller, limits and stop fallback as every method. When every arc is illegal the method stops.

use std::f64::consts::{FRAC_PI_2, TAU};

use asyncshield_core::controller::{Chassis, TrackingGains};
use asyncshield_core::math::{Point, Vector};
use asyncshield_core::metrics::distance_to_polyline_m;
use asyncshield_core::policy::Subgoal;

use crate::method::{Anchoring, Method, MethodContext, PathFollower, TickInput};

/// DWA sampling and critic weights (defaults: Nav2 DWB where it has a default).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct DwaConfig {
    /// Linear velocity samples across the window (DWB `vx_samples` 20; 11 here, for speed).
    pub linear_samples: usize,
    /// Angular velocity samples across the window (DWB `vtheta_samples` 20; 21 here so ω = 0 is sampled).
    pub angular_samples: usize,
    /// Rollout duration, s (DWB `sim_time` 1.7).
    pub sim_time_s: f64,
    /// PathDist weight (Nav2 32).
    pub path_dist_scale: f64,
    /// PathAlign weight (Nav2 32).
    pub path_align_scale: f64,
    /// GoalDist weight (Nav2 24).
    pub goal_dist_scale: f64,
    /// GoalAlign weight (Nav2 24).
    pub goal_align_scale: f64,
    /// ObstacleFootprint / BaseObstacle weight (Nav2 0.02).
    pub obstacle_scale: f64,
    /// Look-ahead of the align critics, m (DWB `forward_point_distance` 0.325).
    pub forward_point_distance_m: f64,
    /// Cell size the distance critics count in, m (Nav2 local costmap 0.05).
    pub cell_size_m: f64,
    /// Inflation beyond the footprint radius, m (Nav2 `inflation_radius` 0.55 for a 0.2 m robot).
    pub inflation_margin_m: f64,
    /// Inflation decay, 1/m (Nav2 `cost_scaling_factor` 3.0).
    pub cost_scaling_factor: f64,
    /// The shared controller's gains, to invert it (must equal the scenario's `[episode.gains]`).
    pub gains: TrackingGains,
}

impl Default for DwaConfig {
    fn default() -> Self {
        Self {
            linear_samples: 11,
            angular_samples: 21,
            sim_time_s: 1.7,
            path_dist_scale: 32.0,
            path_align_scale: 32.0,
            goal_dist_scale: 24.0,
            goal_align_scale: 24.0,
            obstacle_scale: 0.02,
            forward_point_distance_m: 0.325,
            cell_size_m: 0.05,
            inflation_margin_m: 0.35,
            cost_scaling_factor: 3.0,
            gains: TrackingGains::default(),
        }
    }
}

/// Nav2's largest non-lethal inflation cost (`INSCRIBED_INFLATED_OBSTACLE − 1`).
const MAX_INFLATION_COST: f64 = 252.0;

/// A constant-velocity rollout from the robot's origin, heading +x.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arc {
    /// Forward speed, m/s.
    pub v_mps: f64,
    /// Yaw rate, rad/s.
    pub omega_radps: f64,
    /// Duration, s.
    pub duration_s: f64,
}

impl Arc {
    /// Position and heading after `t_s`.
    pub fn pose_at(&self, t_s: f64) -> (Point, f64) {
        let heading = self.omega_radps * t_s;
        if self.omega_radps.abs() < 1e-9 {
            return (Point::new(self.v_mps * t_s, 0.0), heading);
        }
        let r = self.v_mps / self.omega_radps;
        (
            Point::new(r * heading.sin(), r * (1.0 - heading.cos())),
            heading,
        )
    }

    /// Smallest distance from `p` to the path the robot's centre sweeps.
    pub fn distance_to(&self, p: Point) -> f64 {
        let length_m = self.v_mps * self.duration_s;
        if length_m < 1e-9 {
            return p.coords.norm();
        }
        let curvature = self.omega_radps / self.v_mps;
        if curvature.abs() < 1e-9 {
            let along = p.x.clamp(0.0, length_m);
            return (p - Point::new(along, 0.0)).norm();
        }
        let centre = Vector::new(0.0, 1.0 / curvature);
        let radius_m = 1.0 / curvature.abs();
        let sweep_rad = (length_m * curvature.abs()).min(TAU);
        let to_point = p.coords - centre;
        let start = -centre;
        // Angle from the start to the point around the centre, in the direction of travel.
        let ahead_rad = (curvature.signum() * start.perp(&to_point))
            .atan2(start.dot(&to_point))
            .rem_euclid(TAU);
        if ahead_rad <= sweep_rad {
            (to_point.norm() - radius_m).abs()
        } else {
            let end = self.pose_at(self.duration_s).0;
            p.coords.norm().min((p - end).norm())
        }
    }
}

/// Velocity limits DWA samples within.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    /// Fastest forward speed, m/s.
    pub max_speed_mps: f64,
    /// Fastest yaw rate, rad/s.
    pub max_yaw_rate_radps: f64,
    /// Speed change per second, m/s².
    pub max_accel_mps2: f64,
    /// Yaw rate change per second, rad/s².
    pub max_yaw_accel_radps2: f64,
    /// Tightest turn, 1/m (Ackermann; infinite otherwise).
    pub max_curvature_per_m: f64,
}

impl Window {
    /// The limits of `chassis` (a holonomic base is sampled as a unicycle).
    pub fn of(chassis: &Chassis) -> Self {
        match chassis {
            Chassis::Unicycle(l) => Self {
                max_speed_mps: l.max_speed_mps,
                max_yaw_rate_radps: l.max_yaw_rate_radps,
                max_accel_mps2: l.max_accel_mps2,
                max_yaw_accel_radps2: l.max_yaw_accel_radps2,
                max_curvature_per_m: f64::INFINITY,
            },
            Chassis::Holonomic(l) => Self {
                max_speed_mps: l.max_speed_mps,
                max_yaw_rate_radps: l.max_yaw_rate_radps,
                max_accel_mps2: l.max_accel_mps2,
                max_yaw_accel_radps2: l.max_yaw_accel_radps2,
                max_curvature_per_m: f64::INFINITY,
            },
            Chassis::Ackermann(l) => Self {
                max_speed_mps: l.max_speed_mps,
                max_yaw_rate_radps: l.max_speed_mps / l.min_turning_radius_m,
                max_accel_mps2: l.max_accel_mps2,
                max_yaw_accel_radps2: f64::INFINITY,
                max_curvature_per_m: 1.0 / l.min_turning_radius_m,
            },
        }
    }
}

/// The DWA itself: samples, rejects and scores arcs.
#[derive(Debug, Clone)]
pub struct Dwa {
    config: DwaConfig,
    near: Vec<Point>,
}

impl Dwa {
    /// A planner with `config`.
    pub fn new(config: DwaConfig) -> Self {
        Self {
            config,
            near: Vec::new(),
        }
    }

    /// The best legal arc for a robot of `radius_m` moving at `(v, ω)`, over `path` (current ego frame)
    /// among `hits` (LiDAR points, base frame), or `None` when every sampled arc is illegal or `path` is empty.
    #[allow(clippy::too_many_arguments)]
    pub fn choose(
        &mut self,
        path: &[Point],
        hits: &[Point],
        radius_m: f64,
        v_mps: f64,
        omega_radps: f64,
        window: &Window,
        period_s: f64,
    ) -> Option<Arc> {
        let c = self.config;
        let goal = *path.last()?;
        let v_lo = (v_mps - window.max_accel_mps2 * period_s).clamp(0.0, window.max_speed_mps);
        let v_hi = (v_mps + window.max_accel_mps2 * period_s).clamp(0.0, window.max_speed_mps);
        let w_step = window.max_yaw_accel_radps2 * period_s;
        let w_lo =
            (omega_radps - w_step).clamp(-window.max_yaw_rate_radps, window.max_yaw_rate_radps);
        let w_hi =
            (omega_radps + w_step).clamp(-window.max_yaw_rate_radps, window.max_yaw_rate_radps);
        let inflation_m = radius_m + c.inflation_margin_m;
        let reach_m = v_hi * c.sim_time_s + inflation_m;
        self.near.clear();
        self.near.extend(hits.iter().filter(|p| {
            p.coords.norm_squared() <= reach_m * reach_m && p.x.is_finite() && p.y.is_finite()
        }));
        let sample = |lo: f64, hi: f64, n: usize, k: usize| {
            if n <= 1 {
                0.5 * (lo + hi)
            } else {
                lo + (hi - lo) * k as f64 / (n - 1) as f64
            }
        };
        let cells = |d: f64| d / c.cell_size_m;
        let mut best: Option<(f64, Arc)> = None;
        for i in 0..c.linear_samples {
            let v = sample(v_lo, v_hi, c.linear_samples, i);
            for j in 0..c.angular_samples {
                let mut omega = sample(w_lo, w_hi, c.angular_samples, j);
                if window.max_curvature_per_m.is_finite() {
                    let bound = v * window.max_curvature_per_m;
                    omega = omega.clamp(-bound, bound);
                }
                let arc = Arc {
                    v_mps: v,
                    omega_radps: omega,
                    duration_s: c.sim_time_s,
                };
                let mut nearest_end_m = f64::INFINITY;
                let (end, heading) = arc.pose_at(c.sim_time_s);
                let mut legal = true;
                for p in &self.near {
                    if arc.distance_to(*p) < radius_m {
                        legal = false;
                        break;
                    }
                    nearest_end_m = nearest_end_m.min((p - end).norm());
                }
                if !legal {
                    continue;
                }
                let forward =
                    end + Vector::new(heading.cos(), heading.sin()) * c.forward_point_distance_m;
                let to_path = |q: Point| distance_to_polyline_m(q, path).unwrap_or(0.0);
                let obstacle = if nearest_end_m <= inflation_m {
                    MAX_INFLATION_COST * (-c.cost_scaling_factor * (nearest_end_m - radius_m)).exp()
                } else {
                    0.0
                };
                let score = c.path_dist_scale * cells(to_path(end))
                    + c.path_align_scale * cells(to_path(forward))
                    + c.goal_dist_scale * cells((end - goal).norm())
                    + c.goal_align_scale * cells((forward - goal).norm())
                    + c.obstacle_scale * obstacle;
                if best.is_none_or(|(s, _)| score < s) {
                    best = Some((score, arc));
                }
            }
        }
        best.map(|(_, arc)| arc)
    }

    /// The sub-goal the shared controller turns into `arc`'s `(v, ω)` (see the module docs).
    pub fn subgoal_for(&self, arc: &Arc) -> Subgoal {
        let g = self.config.gains;
        let heading = (arc.omega_radps / g.yaw_gain_per_s).clamp(-FRAC_PI_2 + 0.1, FRAC_PI_2 - 0.1);
        let distance_m =
            (arc.v_mps / (g.speed_gain_per_s * heading.cos())).max(2.0 * g.arrive_radius_m);
        Subgoal {
            dx_m: distance_m * heading.cos(),
            dy_m: distance_m * heading.sin(),
        }
    }
}

/// *w/o RL adapter*: core re-projection + resampling, then [`Dwa`] on the re-projected path.
#[derive(Debug, Clone)]
pub struct DwaTracker {
    name: &'static str,
    follower: PathFollower,
    dwa: Dwa,
    window: Window,
    radius_m: f64,
    period_s: f64,
    path: Vec<Point>,
    hits: Vec<Point>,
}

impl DwaTracker {
    /// A tracker with `config`; limits and radius come from the episode on [`Method::reset`].
    pub fn new(name: &'static str, config: DwaConfig) -> Self {
        Self {
            name,
            follower: PathFollower::new(Anchoring::PacketStamp),
            dwa: Dwa::new(config),
            window: Window::of(&Chassis::default()),
            radius_m: 0.3,
            period_s: 0.05,
            path: Vec::new(),
            hits: Vec::new(),
        }
    }
}

impl Method for DwaTracker {
    fn name(&self) -> &str {
        self.name
    }

    fn reset(&mut self, context: &MethodContext) {
        self.follower.reset();
        self.window = Window::of(&context.chassis);
        self.radius_m = context.robot_radius_m;
        self.period_s = context.control_period_s;
    }

    fn tick(&mut self, input: &TickInput<'_>) -> Option<Subgoal> {
        self.follower.update(input.odometry, input.arrivals)?;
        self.follower.current_path(&mut self.path);
        input.scan.hit_points_in_base(&mut self.hits).ok()?;
        let twist = input.odometry.twist;
        let arc = self.dwa.choose(
            &self.path,
            &self.hits,
            self.radius_m,
            twist.vx_mps,
            twist.omega_radps,
            &self.window,
            self.period_s,
        )?;
        Some(self.dwa.subgoal_for(&arc))
    }

    fn executed_intent(&self, out: &mut Vec<Point>) {
        self.follower.current_path(out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use asyncshield_core::controller::{Command, Controller, UnicycleLimits};
    use proptest::prelude::*;

    fn window() -> Window {
        Window::of(&Chassis::Unicycle(UnicycleLimits::default()))
    }

    /// Dense sampling of the swept centre path: the independent check of the closed form.
    fn sampled_clearance(arc: &Arc, p: Point) -> f64 {
        (0..=2000)
            .map(|k| (arc.pose_at(arc.duration_s * k as f64 / 2000.0).0 - p).norm())
            .fold(f64::INFINITY, f64::min)
    }

    proptest! {
        #[test]
        fn point_to_arc_distance_matches_sampling(v in 0.0..1.5f64, w in -2.0..2.0f64, x in -3.0..3.0f64, y in -3.0..3.0f64) {
            let arc = Arc { v_mps: v, omega_radps: w, duration_s: 1.7 };
            let exact = arc.distance_to(Point::new(x, y));
            prop_assert!((exact - sampled_clearance(&arc, Point::new(x, y))).abs() < 2e-3, "{} vs sampled", exact);
        }

        #[test]
        fn never_picks_an_arc_that_hits_a_lidar_point(
            points in proptest::collection::vec((-3.0..3.0f64, -3.0..3.0f64), 1..40),
            v in 0.0..1.0f64,
            w in -2.0..2.0f64,
        ) {
            let hits: Vec<Point> = points.iter().map(|&(x, y)| Point::new(x, y)).filter(|p| p.coords.norm() > 0.35).collect();
            let path: Vec<Point> = (0..12).map(|i| Point::new(0.25 * i as f64, 0.0)).collect();
            let mut dwa = Dwa::new(DwaConfig::default());
            if let Some(arc) = dwa.choose(&path, &hits, 0.3, v, w, &window(), 0.05) {
                for p in &hits {
                    prop_assert!(sampled_clearance(&arc, *p) >= 0.3 - 1e-6, "{arc:?} hits {p:?}");
                }
            }
        }
    }

    #[test]
    fn avoids_a_wall_across_the_path_and_stops_when_boxed_in() {
        // A wall 0.8 m ahead from the path to 0.6 m left of it: at 0.3 m/s going straight is illegal; slowing
        // down short of it or veering right is not.
        let path: Vec<Point> = (0..12).map(|i| Point::new(0.25 * i as f64, 0.0)).collect();
        let wall: Vec<Point> = (0..=6).map(|k| Point::new(0.8, 0.1 * k as f64)).collect();
        let mut dwa = Dwa::new(DwaConfig::default());
        let straight = Arc {
            v_mps: 0.3,
            omega_radps: 0.0,
            duration_s: 1.7,
        };
        assert!(wall.iter().any(|p| straight.distance_to(*p) < 0.3));
        let arc = dwa
            .choose(&path, &wall, 0.3, 0.3, 0.0, &window(), 0.05)
            .expect("a legal arc exists");
        assert!(
            wall.iter().all(|p| sampled_clearance(&arc, *p) >= 0.3),
            "{arc:?}"
        );
        assert!(
            arc.omega_radps < 0.0 || arc.v_mps < straight.v_mps,
            "veers right or slows down short of the wall: {arc:?}"
        );
        // With nothing in the way it follows the path at speed.
        let free = dwa
            .choose(&path, &[], 0.3, 1.0, 0.0, &window(), 0.05)
            .unwrap();
        assert!(
            free.omega_radps.abs() < 1e-9 && free.v_mps > 0.9,
            "{free:?}"
        );
        // Surrounded: no arc is legal.
        let ring: Vec<Point> = (0..72)
            .map(|k| {
                let a = TAU * k as f64 / 72.0;
                Point::new(0.32 * a.cos(), 0.32 * a.sin())
            })
            .collect();
        assert!(
            dwa.choose(&path, &ring, 0.3, 0.5, 0.0, &window(), 0.05)
                .is_none()
        );
    }

    #[test]
    fn subgoal_makes_the_shared_controller_command_the_arc() {
        let dwa = Dwa::new(DwaConfig::default());
        for (v, w) in [(0.6, 0.0), (0.5, 0.8), (0.8, -1.2)] {
            let limits = UnicycleLimits {
                max_accel_mps2: 100.0,
                max_yaw_accel_radps2: 100.0,
                ..UnicycleLimits::default()
            };
            let mut controller =
                Controller::new(Chassis::Unicycle(limits), TrackingGains::default());
            let subgoal = dwa.subgoal_for(&Arc {
                v_mps: v,
                omega_radps: w,
                duration_s: 1.7,
            });
            let Command::Unicycle { v_mps, omega_radps } = controller.command(subgoal, 0.05) else {
                unreachable!()
            };
            assert!(
                (v_mps - v).abs() < 1e-9 && (omega_radps - w).abs() < 1e-9,
                "({v}, {w}) → ({v_mps}, {omega_radps})"
            );
        }
    }
}
