//! Low-level controllers: universal sub-goal → chassis velocity command (DESIGN §4.4).
//!
//! The policy's output is chassis-agnostic; these controllers are the only chassis-specific step. Every
//! evaluated method shares the same controller for a given chassis, so differences between methods come from
//! the sub-goals alone. Each applies its chassis' velocity and acceleration limits relative to the command
//! that was actually sent last, and never returns a non-finite command.

use crate::policy::Subgoal;

/// A velocity command in the base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Differential drive: forward speed and yaw rate.
    Unicycle {
        /// Forward speed, m/s.
        v_mps: f64,
        /// Yaw rate (counter-clockwise positive), rad/s.
        omega_radps: f64,
    },
    /// Holonomic base (quadruped): planar velocity and yaw rate.
    Holonomic {
        /// Forward speed, m/s.
        vx_mps: f64,
        /// Leftward speed, m/s.
        vy_mps: f64,
        /// Yaw rate, rad/s.
        omega_radps: f64,
    },
    /// Car-like base: rear-axle speed and front steering angle.
    Ackermann {
        /// Forward speed, m/s.
        v_mps: f64,
        /// Steering angle (left positive), rad.
        steering_rad: f64,
        /// Wheelbase used to turn steering into yaw rate, m.
        wheelbase_m: f64,
    },
}

/// A body twist: the common denominator of all commands (what `geometry_msgs/Twist` carries).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Twist {
    /// Forward speed, m/s.
    pub vx_mps: f64,
    /// Leftward speed, m/s.
    pub vy_mps: f64,
    /// Yaw rate, rad/s.
    pub omega_radps: f64,
}

impl Command {
    /// The body twist this command asks for.
    pub fn twist(&self) -> Twist {
        match *self {
            Command::Unicycle { v_mps, omega_radps } => Twist {
                vx_mps: v_mps,
                vy_mps: 0.0,
                omega_radps,
            },
            Command::Holonomic {
                vx_mps,
                vy_mps,
                omega_radps,
            } => Twist {
                vx_mps,
                vy_mps,
                omega_radps,
            },
            Command::Ackermann {
                v_mps,
                steering_rad,
                wheelbase_m,
            } => Twist {
                vx_mps: v_mps,
                vy_mps: 0.0,
                omega_radps: v_mps * steering_rad.tan() / wheelbase_m,
            },
        }
    }

    /// Translational speed, m/s.
    pub fn speed_mps(&self) -> f64 {
        let t = self.twist();
        t.vx_mps.hypot(t.vy_mps)
    }

    /// This command with all velocities multiplied by `scale` (curvature and steering unchanged).
    pub fn scaled(&self, scale: f64) -> Command {
        match *self {
            Command::Unicycle { v_mps, omega_radps } => Command::Unicycle {
                v_mps: v_mps * scale,
                omega_radps: omega_radps * scale,
            },
            Command::Holonomic {
                vx_mps,
                vy_mps,
                omega_radps,
            } => Command::Holonomic {
                vx_mps: vx_mps * scale,
                vy_mps: vy_mps * scale,
                omega_radps: omega_radps * scale,
            },
            Command::Ackermann {
                v_mps,
                steering_rad,
                wheelbase_m,
            } => Command::Ackermann {
                v_mps: v_mps * scale,
                steering_rad,
                wheelbase_m,
            },
        }
    }

    /// The same kind of command at standstill (steering centred; an invalid wheelbase becomes 1 m so the
    /// result is always finite).
    pub fn stopped(&self) -> Command {
        match *self {
            Command::Unicycle { .. } => Command::Unicycle {
                v_mps: 0.0,
                omega_radps: 0.0,
            },
            Command::Holonomic { .. } => Command::Holonomic {
                vx_mps: 0.0,
                vy_mps: 0.0,
                omega_radps: 0.0,
            },
            Command::Ackermann { wheelbase_m, .. } => Command::Ackermann {
                v_mps: 0.0,
                steering_rad: 0.0,
                wheelbase_m: if wheelbase_m.is_finite() && wheelbase_m > 0.0 {
                    wheelbase_m
                } else {
                    1.0
                },
            },
        }
    }

    /// Whether every field is finite.
    pub fn is_finite(&self) -> bool {
        match *self {
            Command::Unicycle { v_mps, omega_radps } => {
                v_mps.is_finite() && omega_radps.is_finite()
            }
            Command::Holonomic {
                vx_mps,
                vy_mps,
                omega_radps,
            } => vx_mps.is_finite() && vy_mps.is_finite() && omega_radps.is_finite(),
            Command::Ackermann {
                v_mps,
                steering_rad,
                wheelbase_m,
            } => {
                v_mps.is_finite()
                    && steering_rad.is_finite()
                    && wheelbase_m.is_finite()
                    && wheelbase_m > 0.0
            }
        }
    }
}

/// Limits of a differential-drive base. Defaults: a small indoor robot (TurtleBot-class speed, the middle of
/// the paper's `a_max ~ U(0.5, 1.5)` m/s² range).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UnicycleLimits {
    /// Largest forward speed, m/s (the controller never reverses).
    pub max_speed_mps: f64,
    /// Largest yaw rate magnitude, rad/s.
    pub max_yaw_rate_radps: f64,
    /// Largest change of speed, m/s².
    pub max_accel_mps2: f64,
    /// Largest change of yaw rate, rad/s².
    pub max_yaw_accel_radps2: f64,
}

impl Default for UnicycleLimits {
    fn default() -> Self {
        Self {
            max_speed_mps: 1.0,
            max_yaw_rate_radps: 2.0,
            max_accel_mps2: 1.0,
            max_yaw_accel_radps2: 4.0,
        }
    }
}

/// Limits of a holonomic base (the paper's quadruped "Doggo").
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HolonomicLimits {
    /// Largest planar speed (norm of `(vx, vy)`), m/s.
    pub max_speed_mps: f64,
    /// Largest yaw rate magnitude, rad/s.
    pub max_yaw_rate_radps: f64,
    /// Largest change of planar velocity (norm), m/s².
    pub max_accel_mps2: f64,
    /// Largest change of yaw rate, rad/s².
    pub max_yaw_accel_radps2: f64,
}

impl Default for HolonomicLimits {
    fn default() -> Self {
        Self {
            max_speed_mps: 0.8,
            max_yaw_rate_radps: 1.5,
            max_accel_mps2: 1.0,
            max_yaw_accel_radps2: 3.0,
        }
    }
}

/// Limits of a car-like base (the paper's "Racecar"). Defaults: a 1:10 car (F1TENTH wheelbase).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AckermannLimits {
    /// Distance between the axles, m.
    pub wheelbase_m: f64,
    /// Tightest turning radius of the rear axle, m; sets the steering limit `atan(wheelbase / radius)`.
    pub min_turning_radius_m: f64,
    /// Largest forward speed, m/s.
    pub max_speed_mps: f64,
    /// Largest change of speed, m/s².
    pub max_accel_mps2: f64,
    /// Largest steering rate, rad/s.
    pub max_steering_rate_radps: f64,
}

impl Default for AckermannLimits {
    fn default() -> Self {
        Self {
            wheelbase_m: 0.33,
            min_turning_radius_m: 0.8,
            max_speed_mps: 1.0,
            max_accel_mps2: 1.0,
            max_steering_rate_radps: 3.0,
        }
    }
}

impl AckermannLimits {
    /// The steering limit implied by the minimum turning radius, rad.
    pub fn max_steering_rad(&self) -> f64 {
        (self.wheelbase_m / self.min_turning_radius_m).atan()
    }
}

/// Which chassis a [`Controller`] drives, with its limits.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Chassis {
    /// Differential drive → [`Command::Unicycle`].
    Unicycle(UnicycleLimits),
    /// Holonomic → [`Command::Holonomic`].
    Holonomic(HolonomicLimits),
    /// Car-like, pure pursuit → [`Command::Ackermann`].
    Ackermann(AckermannLimits),
}

impl Default for Chassis {
    fn default() -> Self {
        Chassis::Unicycle(UnicycleLimits::default())
    }
}

impl Chassis {
    /// The standstill command for this chassis (steering centred).
    pub fn zero_command(&self) -> Command {
        match self {
            Chassis::Unicycle(_) => Command::Unicycle {
                v_mps: 0.0,
                omega_radps: 0.0,
            },
            Chassis::Holonomic(_) => Command::Holonomic {
                vx_mps: 0.0,
                vy_mps: 0.0,
                omega_radps: 0.0,
            },
            Chassis::Ackermann(l) => Command::Ackermann {
                v_mps: 0.0,
                steering_rad: 0.0,
                wheelbase_m: l.wheelbase_m,
            },
        }
    }
}

/// How hard the controllers chase a sub-goal. Shared by all chassis.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackingGains {
    /// Desired speed per metre of sub-goal distance, 1/s (then capped by the limits).
    pub speed_gain_per_s: f64,
    /// Desired yaw rate per radian of heading error, 1/s.
    pub yaw_gain_per_s: f64,
    /// Sub-goals closer than this mean "stay", m.
    pub arrive_radius_m: f64,
}

impl Default for TrackingGains {
    fn default() -> Self {
        Self {
            speed_gain_per_s: 2.0,
            yaw_gain_per_s: 2.5,
            arrive_radius_m: 0.02,
        }
    }
}

/// A chassis controller with rate limiting against the last sent command.
#[derive(Debug, Clone)]
pub struct Controller {
    chassis: Chassis,
    gains: TrackingGains,
    last_sent: Command,
}

/// Moves `from` toward `to` by at most `max_step`.
fn step_toward(from: f64, to: f64, max_step: f64) -> f64 {
    from + (to - from).clamp(-max_step, max_step)
}

impl Controller {
    /// A controller starting from standstill.
    pub fn new(chassis: Chassis, gains: TrackingGains) -> Self {
        Self {
            last_sent: chassis.zero_command(),
            chassis,
            gains,
        }
    }

    /// The chassis and its limits.
    pub fn chassis(&self) -> &Chassis {
        &self.chassis
    }

    /// The command rate limits are applied against.
    pub fn last_sent(&self) -> Command {
        self.last_sent
    }

    /// Tells the controller what was finally sent (e.g. after the governor scaled it), so the next
    /// acceleration limit starts from there. [`Self::command`] records its own output; call this after.
    /// A non-finite or foreign-chassis command is ignored.
    pub fn record_sent(&mut self, sent: &Command) {
        if sent.is_finite()
            && std::mem::discriminant(sent) == std::mem::discriminant(&self.last_sent)
        {
            self.last_sent = *sent;
        }
    }

    /// Forgets the motion history (after a stop the robot is known to stand still).
    pub fn reset(&mut self) {
        self.last_sent = self.chassis.zero_command();
    }

    /// One step of a controlled stop: every velocity moves toward zero within the chassis' acceleration
    /// limits (steering is held). Use it for the intent timeout; for stale sensors send a zero command.
    pub fn decelerate(&mut self, dt_s: f64) -> Command {
        self.command(Subgoal::default(), dt_s)
    }

    /// The command toward `subgoal` after `dt_s` since the last one, within velocity and acceleration
    /// limits. A non-finite sub-goal is treated as "stop" (decelerating within limits); a non-positive or
    /// non-finite `dt_s` allows no change.
    pub fn command(&mut self, subgoal: Subgoal, dt_s: f64) -> Command {
        let dt_s = if dt_s.is_finite() {
            dt_s.clamp(0.0, 1.0)
        } else {
            0.0
        };
        let subgoal = if subgoal.is_finite() {
            subgoal
        } else {
            Subgoal::default()
        };
        let distance_m = subgoal.norm_m();
        let arrived = distance_m < self.gains.arrive_radius_m;
        let heading_error_rad = if arrived {
            0.0
        } else {
            subgoal.dy_m.atan2(subgoal.dx_m)
        };
        let gains = self.gains;
        let command = match (self.chassis, self.last_sent) {
            (Chassis::Unicycle(l), Command::Unicycle { v_mps, omega_radps }) => {
                let v_goal = if arrived {
                    0.0
                } else {
                    (gains.speed_gain_per_s * distance_m).min(l.max_speed_mps)
                        * heading_error_rad.cos().max(0.0)
                };
                let omega_goal = (gains.yaw_gain_per_s * heading_error_rad)
                    .clamp(-l.max_yaw_rate_radps, l.max_yaw_rate_radps);
                Command::Unicycle {
                    v_mps: step_toward(v_mps, v_goal, l.max_accel_mps2 * dt_s)
                        .clamp(0.0, l.max_speed_mps),
                    omega_radps: step_toward(
                        omega_radps,
                        omega_goal,
                        l.max_yaw_accel_radps2 * dt_s,
                    )
                    .clamp(-l.max_yaw_rate_radps, l.max_yaw_rate_radps),
                }
            }
            (
                Chassis::Holonomic(l),
                Command::Holonomic {
                    vx_mps,
                    vy_mps,
                    omega_radps,
                },
            ) => {
                let speed_goal = if arrived {
                    0.0
                } else {
                    (gains.speed_gain_per_s * distance_m).min(l.max_speed_mps)
                };
                let (gx, gy) = if arrived {
                    (0.0, 0.0)
                } else {
                    (
                        speed_goal * subgoal.dx_m / distance_m,
                        speed_goal * subgoal.dy_m / distance_m,
                    )
                };
                let (dvx, dvy) = (gx - vx_mps, gy - vy_mps);
                let change = dvx.hypot(dvy);
                let max_change = l.max_accel_mps2 * dt_s;
                let shrink = if change > max_change {
                    max_change / change
                } else {
                    1.0
                };
                let (mut vx, mut vy) = (vx_mps + dvx * shrink, vy_mps + dvy * shrink);
                let speed = vx.hypot(vy);
                if speed > l.max_speed_mps {
                    vx *= l.max_speed_mps / speed;
                    vy *= l.max_speed_mps / speed;
                }
                let omega_goal = (gains.yaw_gain_per_s * heading_error_rad)
                    .clamp(-l.max_yaw_rate_radps, l.max_yaw_rate_radps);
                Command::Holonomic {
                    vx_mps: vx,
                    vy_mps: vy,
                    omega_radps: step_toward(
                        omega_radps,
                        omega_goal,
                        l.max_yaw_accel_radps2 * dt_s,
                    )
                    .clamp(-l.max_yaw_rate_radps, l.max_yaw_rate_radps),
                }
            }
            (
                Chassis::Ackermann(l),
                Command::Ackermann {
                    v_mps,
                    steering_rad,
                    ..
                },
            ) => {
                let max_steer = l.max_steering_rad();
                // Pure pursuit: the arc through the sub-goal has curvature 2·dy / d². A sub-goal beside or
                // behind the car needs the tightest turn toward its side.
                let steer_goal = if arrived {
                    steering_rad
                } else if subgoal.dx_m <= 0.0 {
                    if subgoal.dy_m < 0.0 {
                        -max_steer
                    } else {
                        max_steer
                    }
                } else {
                    let curvature = 2.0 * subgoal.dy_m / (distance_m * distance_m);
                    (l.wheelbase_m * curvature)
                        .atan()
                        .clamp(-max_steer, max_steer)
                };
                let v_goal = if arrived {
                    0.0
                } else {
                    (gains.speed_gain_per_s * distance_m).min(l.max_speed_mps)
                };
                Command::Ackermann {
                    v_mps: step_toward(v_mps, v_goal, l.max_accel_mps2 * dt_s)
                        .clamp(0.0, l.max_speed_mps),
                    steering_rad: step_toward(
                        steering_rad,
                        steer_goal,
                        l.max_steering_rate_radps * dt_s,
                    )
                    .clamp(-max_steer, max_steer),
                    wheelbase_m: l.wheelbase_m,
                }
            }
            // `last_sent` always has the chassis' variant (constructor, reset and record_sent keep it so).
            _ => self.chassis.zero_command(),
        };
        self.last_sent = if command.is_finite() {
            command
        } else {
            self.chassis.zero_command()
        };
        self.last_sent
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    const DT: f64 = 0.05;

    fn all_chassis() -> [Chassis; 3] {
        [
            Chassis::Unicycle(UnicycleLimits::default()),
            Chassis::Holonomic(HolonomicLimits::default()),
            Chassis::Ackermann(AckermannLimits::default()),
        ]
    }

    fn check_limits(chassis: &Chassis, previous: &Command, command: &Command, dt_s: f64) {
        let eps = 1e-12;
        match (chassis, previous, command) {
            (
                Chassis::Unicycle(l),
                Command::Unicycle {
                    v_mps: v0,
                    omega_radps: w0,
                },
                Command::Unicycle { v_mps, omega_radps },
            ) => {
                assert!((0.0..=l.max_speed_mps + eps).contains(v_mps));
                assert!(omega_radps.abs() <= l.max_yaw_rate_radps + eps);
                assert!((v_mps - v0).abs() <= l.max_accel_mps2 * dt_s + eps);
                assert!((omega_radps - w0).abs() <= l.max_yaw_accel_radps2 * dt_s + eps);
            }
            (
                Chassis::Holonomic(l),
                Command::Holonomic {
                    vx_mps: x0,
                    vy_mps: y0,
                    omega_radps: w0,
                },
                Command::Holonomic {
                    vx_mps,
                    vy_mps,
                    omega_radps,
                },
            ) => {
                assert!(vx_mps.hypot(*vy_mps) <= l.max_speed_mps + eps);
                assert!((vx_mps - x0).hypot(vy_mps - y0) <= l.max_accel_mps2 * dt_s + eps);
                assert!(omega_radps.abs() <= l.max_yaw_rate_radps + eps);
                assert!((omega_radps - w0).abs() <= l.max_yaw_accel_radps2 * dt_s + eps);
            }
            (
                Chassis::Ackermann(l),
                Command::Ackermann {
                    v_mps: v0,
                    steering_rad: s0,
                    ..
                },
                Command::Ackermann {
                    v_mps,
                    steering_rad,
                    ..
                },
            ) => {
                assert!((0.0..=l.max_speed_mps + eps).contains(v_mps));
                assert!(steering_rad.abs() <= l.max_steering_rad() + eps);
                assert!((v_mps - v0).abs() <= l.max_accel_mps2 * dt_s + eps);
                assert!((steering_rad - s0).abs() <= l.max_steering_rate_radps * dt_s + eps);
                let radius = l.wheelbase_m / steering_rad.tan().abs();
                assert!(radius >= l.min_turning_radius_m - 1e-9);
            }
            other => panic!("variant mismatch {other:?}"),
        }
    }

    proptest! {
        #[test]
        fn every_chassis_respects_its_limits(
            goals in proptest::collection::vec((-5.0..5.0f64, -5.0..5.0f64, 0.0..0.2f64), 1..40),
        ) {
            for chassis in all_chassis() {
                let mut controller = Controller::new(chassis, TrackingGains::default());
                for &(dx_m, dy_m, dt_s) in &goals {
                    let previous = controller.last_sent();
                    let command = controller.command(Subgoal { dx_m, dy_m }, dt_s);
                    prop_assert!(command.is_finite());
                    check_limits(&chassis, &previous, &command, dt_s);
                }
            }
        }
    }

    #[test]
    fn unicycle_converges_to_forward_motion_and_turns_in_place_for_goals_behind() {
        let mut controller = Controller::new(Chassis::default(), TrackingGains::default());
        let mut command = controller.command(
            Subgoal {
                dx_m: 1.0,
                dy_m: 0.0,
            },
            DT,
        );
        assert_relative_eq!(command.speed_mps(), 0.05, epsilon = 1e-12);
        for _ in 0..40 {
            command = controller.command(
                Subgoal {
                    dx_m: 1.0,
                    dy_m: 0.0,
                },
                DT,
            );
        }
        assert_eq!(
            command,
            Command::Unicycle {
                v_mps: 1.0,
                omega_radps: 0.0
            }
        );
        controller.reset();
        for _ in 0..40 {
            command = controller.command(
                Subgoal {
                    dx_m: -1.0,
                    dy_m: 0.1,
                },
                DT,
            );
        }
        let Command::Unicycle { v_mps, omega_radps } = command else {
            unreachable!()
        };
        assert_eq!(v_mps, 0.0);
        assert_relative_eq!(omega_radps, 2.0);
    }

    #[test]
    fn holonomic_moves_sideways_directly() {
        let mut controller = Controller::new(
            Chassis::Holonomic(HolonomicLimits::default()),
            TrackingGains::default(),
        );
        let mut command = controller.last_sent();
        for _ in 0..40 {
            command = controller.command(
                Subgoal {
                    dx_m: 0.0,
                    dy_m: 1.0,
                },
                DT,
            );
        }
        let Command::Holonomic { vx_mps, vy_mps, .. } = command else {
            unreachable!()
        };
        assert_relative_eq!(vx_mps, 0.0, epsilon = 1e-12);
        assert_relative_eq!(vy_mps, 0.8, epsilon = 1e-12);
    }

    #[test]
    fn ackermann_pure_pursuit_curvature_and_lock_for_goals_behind() {
        let limits = AckermannLimits {
            max_steering_rate_radps: 100.0,
            ..Default::default()
        };
        let mut controller = Controller::new(Chassis::Ackermann(limits), TrackingGains::default());
        // Goal on a circle of radius 2 m: (dx, dy) with curvature 2·dy/d² = 0.5.
        let theta = 0.6f64;
        let goal = Subgoal {
            dx_m: 2.0 * theta.sin(),
            dy_m: 2.0 * (1.0 - theta.cos()),
        };
        let Command::Ackermann { steering_rad, .. } = controller.command(goal, DT) else {
            unreachable!()
        };
        assert_relative_eq!(steering_rad, (0.33f64 * 0.5).atan(), epsilon = 1e-12);
        let Command::Ackermann { steering_rad, .. } = controller.command(
            Subgoal {
                dx_m: -1.0,
                dy_m: -0.2,
            },
            DT,
        ) else {
            unreachable!()
        };
        assert_relative_eq!(steering_rad, -limits.max_steering_rad());
    }

    #[test]
    fn non_finite_goal_and_dt_never_leak_into_the_command() {
        for chassis in all_chassis() {
            let mut controller = Controller::new(chassis, TrackingGains::default());
            for _ in 0..10 {
                controller.command(
                    Subgoal {
                        dx_m: 1.0,
                        dy_m: 0.3,
                    },
                    DT,
                );
            }
            let before = controller.last_sent();
            assert_eq!(
                controller.command(
                    Subgoal {
                        dx_m: 1.0,
                        dy_m: 0.3
                    },
                    f64::NAN
                ),
                before
            );
            let braking = controller.command(
                Subgoal {
                    dx_m: f64::NAN,
                    dy_m: 0.0,
                },
                DT,
            );
            assert!(braking.is_finite());
            assert!(braking.speed_mps() < before.speed_mps());
        }
    }

    #[test]
    fn record_sent_moves_the_rate_limit_origin() {
        let mut controller = Controller::new(Chassis::default(), TrackingGains::default());
        for _ in 0..40 {
            controller.command(
                Subgoal {
                    dx_m: 1.0,
                    dy_m: 0.0,
                },
                DT,
            );
        }
        controller.record_sent(&Command::Unicycle {
            v_mps: 0.2,
            omega_radps: 0.0,
        });
        let command = controller.command(
            Subgoal {
                dx_m: 1.0,
                dy_m: 0.0,
            },
            DT,
        );
        assert_relative_eq!(command.speed_mps(), 0.25, epsilon = 1e-12);
        controller.record_sent(&Command::Holonomic {
            vx_mps: 9.0,
            vy_mps: 0.0,
            omega_radps: 0.0,
        });
        assert_eq!(controller.last_sent(), command);
    }
}
