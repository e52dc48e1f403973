//! Episodes: the clock that ties world, robot, LiDAR, VLA emulator, network and method together.
//!
//! One control tick at `t_k = k / control_hz`:
//! 1. the VLA captures `t_a = t_k` if it is due and sends its packet into the link (it arrives after the
//!    link's delay, possibly in the same tick when the delay is zero; with metrics off, a packet the link
//!    drops is not planned);
//! 2. the link delivers every packet whose arrival time is `≤ t_k`;
//! 3. the robot reports odometry stamped `t_k` and the LiDAR scans;
//! 4. the method turns arrivals, odometry and scan into a sub-goal (or `None`: stop), the shared controller
//!    turns that into a command within the chassis limits;
//! 5. physics advances `1 / control_hz` in `physics_substeps` sub-steps (robot, then dynamic obstacles),
//!    checking the footprint for collision after every sub-step.
//!
//! The episode ends with success when the true position is within `goal_radius_m` of the goal, with failure on
//! collision, or with a time-out after `time_limit_s` (constants: [`MetricConstants`](asyncshield_core::metrics::MetricConstants), one place for all of
//! them). Metrics are taken per tick on the ground truth: CTE, the distance from the true position to the
//! VLA intent *in force on the robot* (of the packets delivered so far, the one with the newest anchor,
//! placed in the world at the true pose of its anchor `t_a`; no reference, and no CTE, before the first
//! arrives), and clearance of the footprint to the nearest wall or obstacle (core metrics).
//!
//! Determinism: an episode is a function of `(scenario, seed)` and the method's sub-goals; the world, the
//! obstacles' motion, the actuator, the sensors, the VLA and the network each draw from their own stream of
//! the seed, so a method changes nothing but the robot's own path.

use asyncshield_core::controller::{Command, TrackingGains};
use asyncshield_core::drive::Drive;
use asyncshield_core::governor::GovernorConfig;
use asyncshield_core::math::{Point, Pose, Vector};
use asyncshield_core::metrics::{
    Contact, EpisodeRecorder, EpisodeSummary, Outcome, Touched, distance_to_polyline_m,
};
use asyncshield_core::policy::Subgoal;
use asyncshield_core::scan::LaserScan;
use asyncshield_core::stamp::Stamp;
use asyncshield_netem::{Link, SendDecision};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::chassis::ChassisSpec;
use crate::footprint::Footprint;
use crate::lidar::{Lidar, LidarError};
use crate::method::{MethodContext, Odometry};
use crate::rng::{Stream, stream};
use crate::robot::Robot;
use crate::scenario::{InvalidKey, Scenario};
use crate::vla::{Plan, PlanStatus, VlaEmulator, WaypointPacket};
use crate::world::{Touch, World, WorldError};

/// `[episode]`: the control clock.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EpisodeConfig {
    /// Control (and odometry, LiDAR) rate, Hz. Paper: the edge runs at a high rate; 20 Hz is the daemon's.
    pub control_hz: f64,
    /// Physics sub-steps per control tick. 2 at 20 Hz moves a 1 m/s robot 2.5 cm between collision checks.
    pub physics_substeps: u32,
    /// Controller gains shared by every method.
    pub gains: TrackingGains,
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        Self {
            control_hz: 20.0,
            physics_substeps: 2,
            gains: TrackingGains::default(),
        }
    }
}

impl EpisodeConfig {
    /// Checks every field.
    ///
    /// # Errors
    /// [`InvalidKey`] naming `episode.<field>`.
    pub fn validate(&self) -> Result<(), InvalidKey> {
        if !(self.control_hz.is_finite() && self.control_hz > 0.0 && self.control_hz <= 1000.0) {
            return Err(InvalidKey::new(
                "episode.control_hz",
                "must be in (0, 1000]",
            ));
        }
        if !(1..=100).contains(&self.physics_substeps) {
            return Err(InvalidKey::new(
                "episode.physics_substeps",
                "must be in 1..=100",
            ));
        }
        Ok(())
    }

    /// Control period in ns (exact integer arithmetic keeps every clock in step).
    pub fn period_ns(&self) -> i64 {
        (1e9 / self.control_hz).round() as i64
    }
}

/// Why an episode could not be set up.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EpisodeError {
    /// No feasible world for this seed, or a bad world configuration.
    #[error("world: {0}")]
    World(#[from] WorldError),
    /// Bad LiDAR configuration.
    #[error("lidar: {0}")]
    Lidar(#[from] LidarError),
    /// Bad VLA or episode configuration.
    #[error("{0}")]
    Invalid(#[from] InvalidKey),
}

/// Network events of one packet, as seen from the episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum PacketEvent {
    /// The VLA captured `t_a` and sent packet `id`; `fate` is the link's decision.
    Sent {
        /// Packet id.
        id: u64,
        /// How the plan ended; `None` when it was not planned (a dropped packet while metrics are off).
        status: Option<PlanStatus>,
        /// Arrival time, or `None` when the link dropped it.
        arrival_ns: Option<i64>,
        /// Why it was dropped (`loss`, `blackout`, `overflow`), if it was.
        dropped_by: Option<&'static str>,
    },
    /// Packet `id` reached the robot.
    Arrived {
        /// Packet id.
        id: u64,
        /// Its anchor `t_a`.
        anchor_ns: i64,
    },
}

/// The per-tick result of [`Episode::advance`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// The command sent to the actuators.
    pub command: Command,
    /// How the episode ended, if it did in this step.
    pub outcome: Option<Outcome>,
}

/// The robot side of an episode: chassis model, footprint, the shared command stage.
#[derive(Debug, Clone)]
struct RobotSetup {
    robot: Robot,
    footprint: Footprint,
    drive: Drive,
}

impl RobotSetup {
    /// The scenario's chassis at the world's start, with this episode's actuator draw. The shared controller
    /// gets the chassis' nominal limits; the actuator enforces the episode-scaled ones (the evaluation's
    /// ±40 %), which no method is told.
    fn new(scenario: &Scenario, world: &World, seed: u64) -> Self {
        let spec = ChassisSpec::of(scenario.chassis);
        let params = scenario
            .actuator
            .sample(&mut stream(seed, Stream::Actuator));
        let footprint = spec.footprint();
        let drive = Drive::new(spec.limits, scenario.episode.gains, None);
        let robot = Robot::new(spec, params, scenario.odometry, world.start(), seed);
        Self {
            robot,
            footprint,
            drive,
        }
    }
}

/// One episode in progress. Create it with [`Episode::new`], reuse it with [`Episode::reset`].
#[derive(Debug)]
pub struct Episode {
    scenario: Scenario,
    seed: u64,
    period_ns: i64,
    world: World,
    robot: RobotSetup,
    lidar: Lidar,
    ranges: Vec<f32>,
    vla: VlaEmulator,
    link: Link<WaypointPacket>,
    now: Stamp,
    steps: u64,
    odometry: Odometry,
    arrivals: Vec<WaypointPacket>,
    latest_plan: Option<Plan>,
    events: Vec<PacketEvent>,
    outcome: Option<Outcome>,
    track_metrics: bool,
    hits: Vec<Point>,
    recorder: EpisodeRecorder,
    clearance_m: f64,
    in_force: IntentInForce,
    cte_m: Option<f64>,
    /// Obstacle centres before the current physics substep (velocities at a collision).
    obstacle_centres: Vec<Point>,
    contact: Option<Contact>,
}

/// The VLA intent in force on the robot, the reference of CTE: of the packets delivered so far, the one with
/// the newest anchor (a packet older than the intent it would replace is dropped on the robot, DESIGN §4.2),
/// placed in the world at the true pose of its anchor `t_a` — where the VLA meant the robot to go.
#[derive(Debug, Clone, Default)]
struct IntentInForce {
    /// World paths of the packets on their way, by id.
    in_flight: Vec<(u64, Vec<Point>)>,
    /// Anchor and world path of the intent in force.
    current: Option<(Stamp, Vec<Point>)>,
}

impl IntentInForce {
    fn clear(&mut self) {
        self.in_flight.clear();
        self.current = None;
    }

    /// A packet the link will deliver, with its plan's world path (robot at `t_a` first).
    fn sent(&mut self, id: u64, world_path: &[Point]) {
        self.in_flight.push((id, world_path.to_vec()));
    }

    /// Packet `id`, anchored at `anchor`, reached the robot.
    fn arrived(&mut self, id: u64, anchor: Stamp) {
        let Some(index) = self.in_flight.iter().position(|(i, _)| *i == id) else {
            return;
        };
        let (_, path) = self.in_flight.swap_remove(index);
        if self.current.as_ref().is_none_or(|(a, _)| anchor > *a) {
            self.current = Some((anchor, path));
        }
    }

    /// Distance from `position` to the intent in force, m; `None` before the first arrival.
    fn cte_m(&self, position: Point) -> Option<f64> {
        let (_, path) = self.current.as_ref()?;
        distance_to_polyline_m(position, path)
    }
}

impl Episode {
    /// The episode `seed` of `scenario`, at its first tick (`t = 0`), with per-tick metrics on.
    ///
    /// # Errors
    /// [`EpisodeError`] when the world cannot be generated or a configuration is invalid.
    pub fn new(scenario: &Scenario, seed: u64) -> Result<Self, EpisodeError> {
        Self::with_world(scenario, World::generate(&scenario.world, seed)?, seed)
    }

    /// Episode `seed` of `scenario` in a given world (hand-made situations); every other source of
    /// randomness still draws from `seed`.
    ///
    /// # Errors
    /// [`EpisodeError`] when a configuration is invalid.
    pub fn with_world(scenario: &Scenario, world: World, seed: u64) -> Result<Self, EpisodeError> {
        let robot = RobotSetup::new(scenario, &world, seed);
        let lidar = Lidar::new(scenario.lidar.clone(), seed)?;
        let vla = VlaEmulator::new(
            &scenario.vla,
            &world,
            robot.footprint.circumscribed_radius_m(),
            seed,
        )?;
        let link = Link::new(&scenario.network, network_seed(seed));
        let mut episode = Self {
            period_ns: scenario.episode.period_ns(),
            scenario: scenario.clone(),
            seed,
            ranges: vec![0.0; lidar.beams()],
            world,
            robot,
            lidar,
            vla,
            link,
            now: Stamp(0),
            steps: 0,
            odometry: Odometry {
                stamp: Stamp(0),
                pose: Pose::identity(),
                twist: Default::default(),
            },
            arrivals: Vec::new(),
            latest_plan: None,
            events: Vec::new(),
            outcome: None,
            track_metrics: true,
            hits: Vec::new(),
            recorder: EpisodeRecorder::default(),
            clearance_m: f64::INFINITY,
            in_force: IntentInForce::default(),
            cte_m: None,
            obstacle_centres: Vec::new(),
            contact: None,
        };
        episode.begin_tick();
        Ok(episode)
    }

    /// Starts episode `seed` of the same scenario, reusing the buffers; the settings (metrics, governor) stay.
    ///
    /// # Errors
    /// [`EpisodeError`] when no world can be generated for `seed`.
    pub fn reset(&mut self, seed: u64) -> Result<(), EpisodeError> {
        self.world = World::generate(&self.scenario.world, seed)?;
        let governor = self.robot.drive.governor().copied();
        self.robot = RobotSetup::new(&self.scenario, &self.world, seed);
        self.robot.drive.set_governor(governor);
        self.lidar = Lidar::new(self.scenario.lidar.clone(), seed)?;
        self.vla.reset(
            &self.world,
            self.robot.footprint.circumscribed_radius_m(),
            seed,
        );
        self.link = Link::new(&self.scenario.network, network_seed(seed));
        self.seed = seed;
        self.now = Stamp(0);
        self.steps = 0;
        self.arrivals.clear();
        self.latest_plan = None;
        self.in_force.clear();
        self.outcome = None;
        self.contact = None;
        self.recorder = EpisodeRecorder::default();
        self.begin_tick();
        Ok(())
    }

    /// Turns the per-tick ground-truth metrics (clearance, CTE) on or off. Training needs neither, and the
    /// clearance query is the costliest part of a step after the LiDAR. Off, the VLA also skips planning
    /// packets the link drops (see [`Episode::latest_plan`]); what the robot receives is unchanged.
    pub fn set_track_metrics(&mut self, on: bool) {
        self.track_metrics = on;
    }

    /// Applies `governor` to every command from now on, across [`Self::reset`] too (after the shared
    /// controller, on the current scan's hit points); `None` turns it off.
    pub fn set_governor(&mut self, governor: Option<GovernorConfig>) {
        self.robot.drive.set_governor(governor);
    }

    /// The scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The episode seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// What the method may know before the episode starts.
    pub fn method_context(&self) -> MethodContext {
        MethodContext {
            chassis: *self.robot.drive.chassis(),
            control_period_s: self.scenario.control_period_s(),
            robot_radius_m: self.robot.footprint.circumscribed_radius_m(),
            vla_period_s: 1.0 / self.scenario.vla.rate_hz,
        }
    }

    /// Robot-clock time of the current tick.
    pub fn now(&self) -> Stamp {
        self.now
    }

    /// Control steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The world as it is at the current tick.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The VLA emulator and the world, for privileged planning (the A2C2 expert).
    pub fn vla_and_world(&mut self) -> (&mut VlaEmulator, &World) {
        (&mut self.vla, &self.world)
    }

    /// The robot's true pose in the world frame.
    pub fn ground_truth(&self) -> Pose {
        self.robot.robot.ground_truth()
    }

    /// The robot's footprint.
    pub fn footprint(&self) -> &Footprint {
        &self.robot.footprint
    }

    /// The simulated robot: its actuator state, this episode's scaled limits and noise stream (privileged,
    /// for the oracle, which rolls clones of it forward; never for the methods).
    pub fn robot(&self) -> &Robot {
        &self.robot.robot
    }

    /// The odometry of the current tick.
    pub fn odometry(&self) -> &Odometry {
        &self.odometry
    }

    /// The current scan's ranges (one per beam).
    pub fn ranges(&self) -> &[f32] {
        &self.ranges
    }

    /// The current scan as a ROS LaserScan view.
    pub fn scan(&self) -> LaserScan<'_> {
        self.lidar.laser_scan(&self.ranges)
    }

    /// Packets that arrived at the current tick, in arrival order.
    pub fn arrivals(&self) -> &[WaypointPacket] {
        &self.arrivals
    }

    /// The VLA's latest generated plan (whether or not it will arrive). With metrics off, a capture whose
    /// packet the link drops is not planned, and this is `None` until the next capture.
    pub fn latest_plan(&self) -> Option<&Plan> {
        self.latest_plan.as_ref()
    }

    /// Network events of the current tick.
    pub fn events(&self) -> &[PacketEvent] {
        &self.events
    }

    /// Footprint clearance at the current tick, m (`+∞` when metrics are off).
    pub fn clearance_m(&self) -> f64 {
        self.clearance_m
    }

    /// Distance to the intent in force at the current tick, m (`None` before the first packet arrives and
    /// when metrics are off).
    pub fn cte_m(&self) -> Option<f64> {
        self.cte_m
    }

    /// How the episode ended, once it has.
    pub fn outcome(&self) -> Option<Outcome> {
        self.outcome
    }

    /// The metrics summary so far (final once [`Self::outcome`] is set).
    pub fn summary(&self) -> EpisodeSummary {
        let duration_s = self.steps as f64 * self.scenario.control_period_s();
        let outcome = self.outcome.unwrap_or(Outcome::Timeout);
        let terminal_cost = if outcome == Outcome::Collision {
            let cut_off = self.scenario.max_steps().saturating_sub(self.steps);
            self.scenario.metrics.collision_cost(cut_off)
        } else {
            0.0
        };
        EpisodeSummary {
            contact: self.contact,
            ..self
                .recorder
                .finish(self.seed, outcome, duration_s, terminal_cost)
        }
    }

    /// What the collision of this episode touched and how, once it has collided (`None` with metrics off).
    pub fn contact(&self) -> Option<Contact> {
        self.contact
    }

    /// Executes one control step with the method's `subgoal` (`None`: stop) and moves to the next tick.
    /// Calling it after the episode ended changes nothing and returns a zero command.
    pub fn advance(&mut self, subgoal: Option<Subgoal>) -> StepReport {
        let command = self.command_for(subgoal);
        self.execute(command)
    }

    /// The command the shared controller (and the governor, when set) makes of `subgoal` this tick; the
    /// controller remembers it as sent. A zero command once the episode ended.
    pub fn command_for(&mut self, subgoal: Option<Subgoal>) -> Command {
        if self.outcome.is_some() {
            return self.robot.drive.chassis().zero_command();
        }
        if self.robot.drive.governor().is_some() {
            // The simulated scan's geometry is valid by construction; an error would only mean no points.
            if self
                .lidar
                .laser_scan(&self.ranges)
                .hit_points_in_base(&mut self.hits)
                .is_err()
            {
                self.hits.clear();
            }
        }
        let dt_s = self.scenario.control_period_s();
        let drive = &mut self.robot.drive;
        drive
            .command(subgoal, dt_s, &self.hits)
            .unwrap_or_else(|_| drive.halt())
    }

    /// Executes `command` for one control step and moves to the next tick. The command may come from
    /// anywhere — [`Episode::command_for`], or a controller outside the simulator (the daemon over Zenoh);
    /// the actuator enforces this episode's limits and executes a stop for a non-finite command or one for
    /// another chassis. Calling it after the episode ended changes nothing and returns a zero command.
    pub fn execute(&mut self, command: Command) -> StepReport {
        if self.outcome.is_some() {
            return StepReport {
                command: self.robot.drive.chassis().zero_command(),
                outcome: self.outcome,
            };
        }
        let constants = self.scenario.metrics;
        if self.track_metrics {
            self.recorder.step(&constants, self.cte_m, self.clearance_m);
        }
        let dt_s = self.scenario.control_period_s();
        let substeps = self.scenario.episode.physics_substeps;
        let h = dt_s / f64::from(substeps);
        let mut collided = false;
        for _ in 0..substeps {
            // The contact is a metric: training (metrics off) skips what its velocities need.
            let robot_before = self.track_metrics.then(|| {
                self.obstacle_centres.clear();
                self.obstacle_centres.extend(
                    self.world
                        .obstacles()
                        .iter()
                        .map(|o| Point::from(o.pose().translation.vector)),
                );
                Point::from(self.robot.robot.ground_truth().translation.vector)
            });
            // The controller's commands are finite and of this chassis; a refusal would execute a stop.
            let _ = self.robot.robot.apply(&command, h);
            let truth = self.robot.robot.ground_truth();
            let centre = Point::from(truth.translation.vector);
            self.world.step(h, Some(centre));
            if let Some(touch) = self.world.touch(&self.robot.footprint, &truth) {
                if let Some(before) = robot_before {
                    self.contact = Some(self.contact_of(touch, (centre - before) / h, h));
                }
                collided = true;
                break;
            }
        }
        self.steps += 1;
        self.now = Stamp(self.steps as i64 * self.period_ns);
        let position = Point::from(self.ground_truth().translation.vector);
        self.outcome = if collided {
            Some(Outcome::Collision)
        } else if (position - self.world.goal()).norm() <= constants.goal_radius_m {
            Some(Outcome::Success)
        } else if self.steps >= self.scenario.max_steps() {
            Some(Outcome::Timeout)
        } else {
            None
        };
        // Also after the last step: the final observation (scan, odometry) must show where the robot ended.
        self.begin_tick();
        StepReport {
            command,
            outcome: self.outcome,
        }
    }

    /// The [`Contact`] of `touch`, the robot having moved at `robot_velocity` over the last substep of `h_s`.
    fn contact_of(&self, touch: Touch, robot_velocity: Vector, h_s: f64) -> Contact {
        let (touched, obstacle_velocity) = match touch.obstacle {
            None => (Touched::Wall, Vector::zeros()),
            Some(index) => {
                let obstacle = &self.world.obstacles()[index];
                let moved =
                    Point::from(obstacle.pose().translation.vector) - self.obstacle_centres[index];
                if obstacle.is_dynamic() {
                    (Touched::MovingObstacle, moved / h_s)
                } else {
                    (Touched::StaticObstacle, Vector::zeros())
                }
            }
        };
        Contact {
            touched,
            robot_closing_mps: robot_velocity.dot(&touch.normal),
            obstacle_closing_mps: -obstacle_velocity.dot(&touch.normal),
        }
    }

    /// Steps 1–3 of a tick at `self.now`: VLA capture, deliveries, odometry, scan, metrics.
    fn begin_tick(&mut self) {
        self.events.clear();
        self.arrivals.clear();
        let truth = self.ground_truth();
        if self.vla.is_due(self.now) {
            let (now, send_ns) = (
                self.now,
                self.now.0 + (self.scenario.vla.compute_s * 1e9).round() as i64,
            );
            // A dropped packet's plan reaches nobody but the metrics (CTE against the latest generated intent)
            // and the records; without them, only delivered packets are planned (14 % of the plans in
            // `paper-train` are dropped).
            let (vla, world) = (&mut self.vla, &self.world);
            let mut plan = self.track_metrics.then(|| vla.capture(now, &truth, world));
            let decision = self.link.send_with(send_ns, || {
                plan.get_or_insert_with(|| vla.capture(now, &truth, world))
                    .packet
                    .clone()
            });
            let id = match &plan {
                Some(plan) => plan.packet.id,
                None => self.vla.skip_capture(),
            };
            let (arrival_ns, dropped_by) = match decision {
                SendDecision::Delivered { arrival_ns } => (Some(arrival_ns), None),
                SendDecision::DroppedByLoss => (None, Some("loss")),
                SendDecision::DroppedByBlackout => (None, Some("blackout")),
                SendDecision::DroppedByOverflow => (None, Some("overflow")),
            };
            self.events.push(PacketEvent::Sent {
                id,
                status: plan.as_ref().map(|plan| plan.status),
                arrival_ns,
                dropped_by,
            });
            if let (true, Some(plan), Some(_)) = (self.track_metrics, &plan, arrival_ns) {
                self.in_force.sent(id, &plan.world_path);
            }
            self.latest_plan = plan;
        }
        for packet in self.link.deliver(self.now.0) {
            self.events.push(PacketEvent::Arrived {
                id: packet.id,
                anchor_ns: packet.anchor.0,
            });
            if self.track_metrics {
                self.in_force.arrived(packet.id, packet.anchor);
            }
            self.arrivals.push(packet);
        }
        let reported = self.robot.robot.odometry();
        self.odometry = Odometry {
            stamp: self.now,
            pose: reported.pose,
            twist: reported.twist,
        };
        self.lidar.scan(&self.world, &truth, &mut self.ranges);
        if self.track_metrics {
            let position = Point::from(truth.translation.vector);
            self.clearance_m = self.world.clearance_m(&self.robot.footprint, &truth);
            self.cte_m = self.in_force.cte_m(position);
        }
    }
}

/// The network link's seed for episode `seed` (its own stream, so nothing else shifts it).
pub fn network_seed(seed: u64) -> u64 {
    stream(seed, Stream::Network).next_u64()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// CTE by hand: the VLA at `t_a` = 0 s meant the robot to drive along y = 0 from the origin; the packet
    /// arrives stale at 0.5 s, when the robot stands at (0.6, 0.3). Until then there is no reference; then
    /// the reference is that path in the world, wherever the robot is — 0.3 m off it. A newer packet takes
    /// over, and an older one arriving late (reordered) does not.
    #[test]
    fn cte_is_measured_against_the_intent_in_force_in_the_world() {
        let mut in_force = IntentInForce::default();
        let along_x = [
            Point::new(0.0, 0.0),
            Point::new(1.0, 0.0),
            Point::new(2.0, 0.0),
        ];
        let robot = Point::new(0.6, 0.3);
        in_force.sent(0, &along_x);
        assert_eq!(in_force.cte_m(robot), None, "no packet has arrived");
        in_force.arrived(0, Stamp(0));
        let cte = in_force.cte_m(robot).unwrap();
        assert!((cte - 0.3).abs() < 1e-12, "{cte}");
        // Packet 1 (t_a = 0.3 s: the robot at (0.6, 0.3), heading +y) and packet 2 (t_a = 0.2 s) are sent;
        // 1 arrives first and is in force, 2 arrives after it and is older, so it is not.
        let along_y = [Point::new(0.6, 0.3), Point::new(0.6, 1.3)];
        let elsewhere = [Point::new(5.0, 5.0), Point::new(6.0, 5.0)];
        in_force.sent(1, &along_y);
        in_force.sent(2, &elsewhere);
        in_force.arrived(1, Stamp(300_000_000));
        in_force.arrived(2, Stamp(200_000_000));
        let at = Point::new(0.5, 1.0);
        assert!((in_force.cte_m(at).unwrap() - 0.1).abs() < 1e-12);
        assert!(in_force.in_flight.is_empty());
    }

    /// Driving blind straight ahead through worlds of static obstacles: every collision names a wall or a
    /// static obstacle and the robot's own closing speed; every other ending has no contact.
    #[test]
    fn a_collision_records_what_was_touched_and_the_robot_closing_on_it() {
        let scenario = Scenario::from_toml_str(
            "name = \"static\"\n[world]\nstatic_obstacles = 6\ndynamic_obstacles = 0\n[network]\nprofile = \"ideal\"\n",
            "test",
            None,
        )
        .unwrap();
        let ahead = Command::Unicycle {
            v_mps: 0.5,
            omega_radps: 0.0,
        };
        let mut collisions = 0;
        for seed in 0..5 {
            let mut episode = Episode::new(&scenario, seed).unwrap();
            while episode.outcome().is_none() {
                assert_eq!(episode.contact(), None);
                episode.execute(ahead);
            }
            let contact = episode.contact();
            assert_eq!(episode.summary().contact, contact);
            if episode.outcome() != Some(Outcome::Collision) {
                assert_eq!(contact, None, "seed {seed}");
                continue;
            }
            collisions += 1;
            let contact = contact.expect("a collision has a contact");
            assert_ne!(contact.touched, Touched::MovingObstacle, "seed {seed}");
            assert_eq!(contact.obstacle_closing_mps, 0.0);
            // Driving straight ahead at 0.5 m/s (with actuator noise) into what it touched.
            assert!(
                contact.robot_closing_mps > 0.0 && contact.robot_closing_mps < 0.7,
                "seed {seed}: {contact:?}"
            );
        }
        assert!(
            collisions >= 3,
            "driving blind, most seeds end in a collision: {collisions}"
        );
    }

    /// In an episode the reference is the plan of the delivered packet, at the world pose of its `t_a`:
    /// under a constant 0.5 s delay, no CTE before the first arrival, then the distance to that plan.
    #[test]
    fn episode_cte_waits_for_the_first_arrival() {
        let scenario = Scenario::from_toml_str(
            "name = \"stale\"\n[world]\nstatic_obstacles = 3\ndynamic_obstacles = 0\n\
             [network.inline]\ndelay = { kind = \"constant\", value_s = 0.5 }\n",
            "test",
            None,
        )
        .unwrap();
        let mut episode = Episode::new(&scenario, 3).unwrap();
        let first_plan = episode.latest_plan().unwrap().world_path.clone();
        let mut arrived = false;
        for _ in 0..20 {
            // Drive straight on at 0.8 m/s whatever the plan says: the robot leaves the t_a path.
            episode.execute(Command::Unicycle {
                v_mps: 0.8,
                omega_radps: 0.3,
            });
            arrived |= episode
                .events()
                .iter()
                .any(|e| matches!(e, PacketEvent::Arrived { id: 0, .. }));
            let position = Point::from(episode.ground_truth().translation.vector);
            if !arrived {
                assert_eq!(episode.cte_m(), None, "tick {}", episode.steps());
            } else if episode.steps() <= 12 {
                // Packets 1.. are made at 1/3 s steps and arrive 0.5 s later, from tick 17 on.
                let expected = distance_to_polyline_m(position, &first_plan).unwrap();
                assert_eq!(episode.cte_m(), Some(expected), "tick {}", episode.steps());
            }
        }
        assert!(arrived, "the first packet arrives at 0.5 s");
    }

    /// Turning the metrics off must change nothing the robot receives, and skip only plans nobody sees.
    #[test]
    fn metrics_off_skips_only_the_plans_of_dropped_packets() {
        // The training world and link, with noisy and erroneous intents, so that a skipped capture that
        // did not spend its packet id and random draw would change every later packet.
        let scenario = Scenario::from_toml_str(
            "name = \"train-noisy-intents\"\n[world]\nstatic_obstacles = 6\ndynamic_obstacles = 6\n\
             [network]\nprofile = \"train\"\n\
             [vla]\nwaypoint_noise_m = 0.03\nintent_error_probability = 0.3\n",
            "test",
            None,
        )
        .unwrap();
        let (mut captures, mut skipped) = (0, 0);
        for seed in 0..6 {
            let Ok(mut on) = Episode::new(&scenario, seed) else {
                continue;
            };
            let mut off = Episode::new(&scenario, seed).unwrap();
            off.set_track_metrics(false);
            while on.outcome().is_none() {
                // Standing still: the episode runs to its time limit unless an obstacle comes by.
                let (a, b) = (on.advance(None), off.advance(None));
                assert_eq!(a, b, "seed {seed} tick {}", on.steps());
                assert_eq!(on.arrivals(), off.arrivals());
                assert_eq!(on.odometry(), off.odometry());
                let bits = |e: &Episode| e.ranges().iter().map(|r| r.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&on), bits(&off));
                assert_eq!(on.events().len(), off.events().len());
                for (e_on, e_off) in on.events().iter().zip(off.events()) {
                    // Off must see the same event, except that a dropped packet was not planned.
                    let expected = match *e_on {
                        PacketEvent::Sent {
                            id,
                            status,
                            arrival_ns,
                            dropped_by,
                        } => {
                            captures += 1;
                            assert!(status.is_some(), "metrics on: every capture is planned");
                            if dropped_by.is_some() {
                                skipped += 1;
                                assert!(off.latest_plan().is_none());
                                PacketEvent::Sent {
                                    id,
                                    status: None,
                                    arrival_ns,
                                    dropped_by,
                                }
                            } else {
                                assert_eq!(off.latest_plan(), on.latest_plan());
                                *e_on
                            }
                        }
                        arrived => arrived,
                    };
                    assert_eq!(*e_off, expected);
                }
            }
        }
        assert!(
            skipped >= 5 && skipped < captures,
            "{skipped} of {captures} captures dropped: the test must see both"
        );
    }
}
