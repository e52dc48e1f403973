//! Safety governor: caps a command's speed so the robot can always brake before the first LiDAR contact
//! along the arc it is about to drive (DESIGN §4.5; beyond the paper, switchable so both variants are
//! measured).
//!
//! The commanded twist defines an arc (constant curvature `ω / v`); for a circular footprint the first
//! contact with each LiDAR point is found in closed form, giving the free arc length `L`. The speed is then
//! capped by the braking bound `v ≤ −aτ + √((aτ)² + 2a(L − margin))`, i.e. reaction distance `vτ` plus
//! braking distance `v²/2a` fits in `L − margin`. Linear and angular velocity scale together, so the arc
//! (and hence `L`) is unchanged. Nav2's `collision_monitor` "approach" mode is the first-order version of
//! this (`v ≤ d / time_before_collision`). The governor only ever slows down.

use crate::controller::Command;
use crate::math::{Point, Vector};
use std::f64::consts::TAU;

/// Governor knobs.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GovernorConfig {
    /// Off: commands pass unchanged (the paper's configuration).
    pub enabled: bool,
    /// Radius of the circular footprint, centred on the base origin, m.
    pub footprint_radius_m: f64,
    /// Deceleration the base can be relied on to achieve, m/s² (the low end of the paper's
    /// `a_max ~ U(0.5, 1.5)` m/s², so the bound holds for every randomised chassis).
    pub braking_decel_mps2: f64,
    /// Delay before braking starts (control period + actuator lag), s.
    pub reaction_time_s: f64,
    /// Distance to keep between footprint and obstacle after stopping, m.
    pub margin_m: f64,
    /// Look this far ahead in time at the commanded speed (at least the stopping distance), s.
    pub horizon_s: f64,
}

impl Default for GovernorConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            footprint_radius_m: 0.3,
            braking_decel_mps2: 0.5,
            reaction_time_s: 0.1,
            margin_m: 0.05,
            horizon_s: 3.0,
        }
    }
}

/// Why the governor let the command through as it did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum GovernorReason {
    /// The governor is switched off.
    Disabled,
    /// The command does not translate (a circular footprint may always spin in place).
    NoTranslation,
    /// No contact within the horizon.
    Clear,
    /// A contact exists but the commanded speed is within the braking bound.
    WithinBound,
    /// Speed reduced to the braking bound.
    Limited,
    /// No free arc beyond the margin (or already touching and moving closer): full stop.
    Stopped,
    /// The command was not finite: full stop.
    NonFiniteCommand,
}

/// The governed command and why.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GovernorOutcome {
    /// The command to send: the input scaled by `scale`.
    pub command: Command,
    /// Applied factor in `[0, 1]`.
    pub scale: f64,
    /// Arc length to the first contact within the horizon, m (`None` when none was found or not checked).
    pub free_arc_m: Option<f64>,
    /// What decided the scale.
    pub reason: GovernorReason,
}

/// The largest speed from which reaction plus braking fits in `free_m`: `−aτ + √((aτ)² + 2a·free_m)`.
pub fn braking_speed_bound_mps(free_m: f64, decel_mps2: f64, reaction_time_s: f64) -> f64 {
    if free_m <= 0.0 {
        return 0.0;
    }
    let a_tau = decel_mps2 * reaction_time_s;
    -a_tau + (a_tau * a_tau + 2.0 * decel_mps2 * free_m).sqrt()
}

/// Arc length along the path of the footprint centre (start at the origin, unit tangent `direction`,
/// signed curvature `curvature_per_m`) until a disc of `radius_m` first touches `point`; `None` if never
/// within one turn (or never on a straight line). A point already inside the disc gives `Some(0.0)` when
/// the motion approaches it and `None` when it moves away, so a robot can always back off a contact.
pub fn arc_contact_m(
    direction: Vector,
    curvature_per_m: f64,
    point: Point,
    radius_m: f64,
) -> Option<f64> {
    let p = point.coords;
    if p.norm_squared() <= radius_m * radius_m {
        return (direction.dot(&p) > 0.0).then_some(0.0);
    }
    if curvature_per_m.abs() < 1e-9 {
        let along = direction.dot(&p);
        let lateral = direction.perp(&p);
        if lateral.abs() > radius_m {
            return None;
        }
        let s = along - (radius_m * radius_m - lateral * lateral).sqrt();
        return (s >= 0.0).then_some(s);
    }
    let turn_radius_m = 1.0 / curvature_per_m.abs();
    let left = Vector::new(-direction.y, direction.x);
    let centre = left * (1.0 / curvature_per_m);
    let to_point = p - centre;
    let distance_m = to_point.norm();
    let cos_window = (turn_radius_m * turn_radius_m + distance_m * distance_m
        - radius_m * radius_m)
        / (2.0 * turn_radius_m * distance_m);
    if cos_window > 1.0 {
        return None;
    }
    let half_window_rad = cos_window.max(-1.0).acos();
    let start = -centre;
    let sense = curvature_per_m.signum();
    // Angle from the start to the point, measured in the direction of travel around the centre.
    let ahead_rad = (sense * start.perp(&to_point))
        .atan2(start.dot(&to_point))
        .rem_euclid(TAU);
    Some(turn_radius_m * (ahead_rad - half_window_rad).max(0.0))
}

/// Scales `command` to the braking bound against `obstacles` (LiDAR hit points in the base frame).
/// Non-finite points are ignored; a non-finite command becomes a stop.
pub fn govern(config: &GovernorConfig, command: &Command, obstacles: &[Point]) -> GovernorOutcome {
    let outcome = |scale: f64, free_arc_m, reason| GovernorOutcome {
        command: command.scaled(scale),
        scale,
        free_arc_m,
        reason,
    };
    if !command.is_finite() {
        return GovernorOutcome {
            command: command.stopped(),
            scale: 0.0,
            free_arc_m: None,
            reason: GovernorReason::NonFiniteCommand,
        };
    }
    if !config.enabled {
        return outcome(1.0, None, GovernorReason::Disabled);
    }
    let twist = command.twist();
    let speed_mps = twist.vx_mps.hypot(twist.vy_mps);
    if speed_mps < 1e-9 {
        return outcome(1.0, None, GovernorReason::NoTranslation);
    }
    let direction = Vector::new(twist.vx_mps, twist.vy_mps) / speed_mps;
    let curvature_per_m = twist.omega_radps / speed_mps;
    let a = config.braking_decel_mps2;
    let stopping_m =
        speed_mps * config.reaction_time_s + speed_mps * speed_mps / (2.0 * a) + config.margin_m;
    let horizon_m = (speed_mps * config.horizon_s).max(stopping_m);
    // Arc length is at least the straight distance, so farther points cannot be touched within the horizon.
    let reach2 = (horizon_m + config.footprint_radius_m).powi(2);
    let free_arc_m = obstacles
        .iter()
        .filter(|p| p.coords.norm_squared() <= reach2)
        .filter_map(|&p| arc_contact_m(direction, curvature_per_m, p, config.footprint_radius_m))
        .filter(|&s| s <= horizon_m)
        .min_by(f64::total_cmp);
    let Some(free_arc_m) = free_arc_m else {
        return outcome(1.0, None, GovernorReason::Clear);
    };
    let bound_mps =
        braking_speed_bound_mps(free_arc_m - config.margin_m, a, config.reaction_time_s);
    if bound_mps >= speed_mps {
        outcome(1.0, Some(free_arc_m), GovernorReason::WithinBound)
    } else if bound_mps <= 0.0 {
        outcome(0.0, Some(free_arc_m), GovernorReason::Stopped)
    } else {
        outcome(
            bound_mps / speed_mps,
            Some(free_arc_m),
            GovernorReason::Limited,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn wall_at(x_m: f64) -> Vec<Point> {
        (-40..=40)
            .map(|i| Point::new(x_m, 0.05 * i as f64))
            .collect()
    }

    #[test]
    fn braking_bound_inverts_the_stopping_distance() {
        let (a, tau) = (0.8, 0.15);
        for v in [0.1, 0.5, 1.0, 2.0] {
            let stopping = v * tau + v * v / (2.0 * a);
            assert_relative_eq!(
                braking_speed_bound_mps(stopping, a, tau),
                v,
                epsilon = 1e-12
            );
        }
        assert_eq!(braking_speed_bound_mps(-0.1, a, tau), 0.0);
    }

    #[test]
    fn straight_and_arc_contacts_match_geometry() {
        let x = Vector::new(1.0, 0.0);
        // Straight at a point 2 m ahead, 0.1 m aside: touches at 2 − √(0.3² − 0.1²).
        let s = arc_contact_m(x, 0.0, Point::new(2.0, 0.1), 0.3).unwrap();
        assert_relative_eq!(s, 2.0 - (0.09f64 - 0.01).sqrt(), epsilon = 1e-12);
        assert_eq!(arc_contact_m(x, 0.0, Point::new(2.0, 0.5), 0.3), None);
        assert_eq!(arc_contact_m(x, 0.0, Point::new(-2.0, 0.0), 0.3), None);
        // Left turn of radius 1 around (0, 1): the centre reaches (1, 1) after a quarter turn; the disc
        // touches it earlier by the half-angle acos((1 + 1 − 0.09) / 2) of the contact window.
        let s = arc_contact_m(x, 1.0, Point::new(1.0, 1.0), 0.3).unwrap();
        let half = ((2.0 - 0.09) / 2.0f64).acos();
        assert_relative_eq!(s, std::f64::consts::FRAC_PI_2 - half, epsilon = 1e-12);
        // The same point is behind a right turn's path until almost a full circle: never on that circle.
        assert_eq!(arc_contact_m(x, -1.0, Point::new(1.0, 1.0), 0.3), None);
        // A point inside the disc stops approach but not retreat.
        assert_eq!(arc_contact_m(x, 0.0, Point::new(0.2, 0.0), 0.3), Some(0.0));
        assert_eq!(arc_contact_m(-x, 0.0, Point::new(0.2, 0.0), 0.3), None);
    }

    #[test]
    fn stops_before_a_wall_at_the_braking_distance() {
        // A robot asks for 1 m/s straight at a wall and executes the governed speed at 100 Hz. It must
        // start braking where the free arc equals the braking distance from 1 m/s, and come to rest with
        // the margin (not more than 2 cm extra) between footprint and wall.
        let config = GovernorConfig {
            reaction_time_s: 0.0,
            ..Default::default()
        };
        let (wall_x, dt) = (3.0, 0.01);
        let desired = Command::Unicycle {
            v_mps: 1.0,
            omega_radps: 0.0,
        };
        let (mut x, mut speed, mut first_limited_x) = (0.0, 0.0, None);
        for _ in 0..2000 {
            let governed = govern(&config, &desired, &wall_at(wall_x - x));
            if governed.reason == GovernorReason::Limited && first_limited_x.is_none() {
                first_limited_x = Some(x);
            }
            speed = governed.command.speed_mps();
            x += speed * dt;
        }
        let braking_m = 1.0 / (2.0 * config.braking_decel_mps2);
        let expected_start = wall_x - config.footprint_radius_m - config.margin_m - braking_m;
        assert_relative_eq!(first_limited_x.unwrap(), expected_start, epsilon = 0.011);
        let gap = wall_x - x - config.footprint_radius_m;
        assert!(gap >= config.margin_m - 1e-3, "gap {gap}");
        assert!(gap <= config.margin_m + 0.02, "gap {gap}");
        assert!(speed < 0.05, "still moving at {speed}");
    }

    #[test]
    fn limited_speed_is_exactly_the_bound_and_keeps_curvature() {
        let config = GovernorConfig::default();
        let command = Command::Unicycle {
            v_mps: 1.0,
            omega_radps: 0.5,
        };
        let ahead = Point::new(2.0 * 0.6f64.sin(), 2.0 * (1.0 - 0.6f64.cos())); // on the 2 m-radius arc
        let out = govern(&config, &command, &[ahead]);
        assert_eq!(out.reason, GovernorReason::Limited);
        let free = out.free_arc_m.unwrap();
        assert_relative_eq!(
            free,
            arc_contact_m(Vector::new(1.0, 0.0), 0.5, ahead, 0.3).unwrap()
        );
        let bound = braking_speed_bound_mps(
            free - config.margin_m,
            config.braking_decel_mps2,
            config.reaction_time_s,
        );
        let Command::Unicycle { v_mps, omega_radps } = out.command else {
            unreachable!()
        };
        assert_relative_eq!(v_mps, bound, epsilon = 1e-12);
        assert_relative_eq!(omega_radps / v_mps, 0.5, epsilon = 1e-12);
    }

    #[test]
    fn reasons_for_the_easy_cases() {
        let config = GovernorConfig::default();
        let spin = Command::Unicycle {
            v_mps: 0.0,
            omega_radps: 1.0,
        };
        assert_eq!(
            govern(&config, &spin, &[Point::new(0.1, 0.0)]).reason,
            GovernorReason::NoTranslation
        );
        let go = Command::Holonomic {
            vx_mps: 0.0,
            vy_mps: 0.5,
            omega_radps: 0.0,
        };
        assert_eq!(
            govern(&config, &go, &wall_at(2.0)).reason,
            GovernorReason::Clear
        );
        assert_eq!(
            govern(&config, &go, &[Point::new(0.0, 0.4)]).reason,
            GovernorReason::Limited
        );
        assert_eq!(
            govern(&config, &go, &[Point::new(0.0, 0.34)]).reason,
            GovernorReason::Stopped
        );
        let off = GovernorConfig {
            enabled: false,
            ..config
        };
        assert_eq!(govern(&off, &go, &[Point::new(0.0, 0.4)]).command, go);
        let bad = Command::Unicycle {
            v_mps: f64::NAN,
            omega_radps: 0.0,
        };
        let out = govern(&config, &bad, &[]);
        assert_eq!(out.reason, GovernorReason::NonFiniteCommand);
        assert_eq!(
            out.command,
            Command::Unicycle {
                v_mps: 0.0,
                omega_radps: 0.0
            }
        );
        let slow = Command::Ackermann {
            v_mps: 0.1,
            steering_rad: 0.0,
            wheelbase_m: 0.33,
        };
        assert_eq!(
            govern(&config, &slow, &wall_at(0.55)).reason,
            GovernorReason::WithinBound
        );
        assert_eq!(
            govern(&config, &slow, &wall_at(1.0)).reason,
            GovernorReason::Clear
        );
    }

    proptest! {
        #[test]
        fn never_increases_speed_and_never_returns_non_finite(
            v in -2.0..2.0f64, vy in -1.0..1.0f64, w in -3.0..3.0f64,
            points in proptest::collection::vec((-4.0..4.0f64, -4.0..4.0f64), 0..50),
        ) {
            let obstacles: Vec<Point> = points.into_iter().map(|(x, y)| Point::new(x, y)).collect();
            for command in [
                Command::Unicycle { v_mps: v, omega_radps: w },
                Command::Holonomic { vx_mps: v, vy_mps: vy, omega_radps: w },
                Command::Ackermann { v_mps: v, steering_rad: w / 6.0, wheelbase_m: 0.33 },
            ] {
                let out = govern(&GovernorConfig::default(), &command, &obstacles);
                prop_assert!((0.0..=1.0).contains(&out.scale));
                prop_assert!(out.command.is_finite());
                prop_assert!(out.command.speed_mps() <= command.speed_mps() + 1e-12);
                prop_assert!(out.command.twist().omega_radps.abs() <= command.twist().omega_radps.abs() + 1e-12);
            }
        }
    }
}
