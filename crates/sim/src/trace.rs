//! Running a method through an episode, with or without a full per-step recording.
//!
//! [`run_episode`] is the evaluation loop (summary only, fast); [`record_episode`] runs the same loop and keeps
//! an [`EpisodeTrace`]: per tick the ground truth, odometry, scan, sub-goal, command, clearance, CTE, the
//! latest generated intent and the executed one (both in the world frame), packet events and the dynamic
//! obstacles' poses. Plots and MCAP files are made from traces, and the determinism tests compare their bytes.

use asyncshield_core::controller::Command;
use asyncshield_core::math::{Point, Pose, yaw};
use asyncshield_core::metrics::EpisodeSummary;
use asyncshield_core::policy::Subgoal;
use serde::Serialize;

use crate::episode::{Episode, EpisodeError, PacketEvent};
use crate::method::{Method, TickInput};
use crate::scenario::Scenario;
use crate::vla::PlanStatus;
use crate::world::Part;

/// A planar pose in a record.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseRecord {
    /// x, m.
    pub x_m: f64,
    /// y, m.
    pub y_m: f64,
    /// Heading, rad.
    pub yaw_rad: f64,
}

impl From<&Pose> for PoseRecord {
    fn from(pose: &Pose) -> Self {
        Self {
            x_m: pose.translation.x,
            y_m: pose.translation.y,
            yaw_rad: yaw(pose),
        }
    }
}

/// A body twist in a record.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TwistRecord {
    /// Forward speed, m/s.
    pub vx_mps: f64,
    /// Leftward speed, m/s.
    pub vy_mps: f64,
    /// Yaw rate, rad/s.
    pub omega_radps: f64,
}

/// One control tick.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepRecord {
    /// Tick index from 0.
    pub step: u64,
    /// Robot-clock time of the tick, ns.
    pub stamp_ns: i64,
    /// True pose (world frame).
    pub ground_truth: PoseRecord,
    /// Odometry pose (odometry frame), what the method saw.
    pub odometry: PoseRecord,
    /// LiDAR ranges (laser frame; `inf` = nothing, NaN = dropout, serialised as `null`).
    pub ranges: Vec<f32>,
    /// The method's sub-goal in the ego frame, `None` = stop.
    pub subgoal: Option<[f64; 2]>,
    /// The command sent.
    pub command: TwistRecord,
    /// Footprint clearance to the nearest wall or obstacle, m.
    pub clearance_m: f64,
    /// Distance to the VLA intent in force on the robot, m (`None` before the first packet arrived).
    pub cte_m: Option<f64>,
    /// Id of the latest generated plan ([`EpisodeTrace::plans`]).
    pub generated_intent: Option<u64>,
    /// The path the method follows after this tick, in the world frame (through the true pose).
    pub executed_intent: Vec<[f64; 2]>,
    /// Packets sent or arrived at this tick.
    pub events: Vec<PacketEvent>,
    /// Poses of the dynamic obstacles, in [`EpisodeTrace::obstacles`] order.
    pub dynamic_obstacles: Vec<PoseRecord>,
    /// Moves the dynamic obstacles have declined so far to yield to the robot ([`World::yields`]); obstacle
    /// motion is the same for every method until the first yield.
    ///
    /// [`World::yields`]: crate::world::World::yields
    pub obstacle_yields: u64,
}

/// One convex part of an obstacle outline, in the obstacle's body frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "part", rename_all = "snake_case")]
pub enum PartRecord {
    /// A disc.
    Circle {
        /// Centre.
        center: [f64; 2],
        /// Radius, m.
        radius_m: f64,
    },
    /// A convex polygon (counter-clockwise).
    Polygon {
        /// Vertices.
        vertices: Vec<[f64; 2]>,
    },
}

/// An obstacle's outline and initial pose.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObstacleRecord {
    /// Whether it random-walks (its later poses are in [`StepRecord::dynamic_obstacles`]).
    pub dynamic: bool,
    /// Pose at `t = 0`.
    pub pose: PoseRecord,
    /// Outline in the body frame.
    pub parts: Vec<PartRecord>,
}

/// One VLA plan, as generated.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlanRecord {
    /// Packet id.
    pub id: u64,
    /// `t_a`, ns.
    pub anchor_ns: i64,
    /// How the search ended.
    pub status: PlanStatus,
    /// The robot at `t_a` and the waypoints, world frame.
    pub world_path: Vec<[f64; 2]>,
}

/// The LiDAR's geometry (ROS LaserScan fields) and mounting pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LidarRecord {
    /// Angle of the first beam, rad.
    pub angle_min_rad: f32,
    /// Angle of the last beam, rad.
    pub angle_max_rad: f32,
    /// Angular step, rad.
    pub angle_increment_rad: f32,
    /// Minimum valid range, m.
    pub range_min_m: f32,
    /// Maximum range, m.
    pub range_max_m: f32,
    /// Laser pose in the base frame.
    pub mount: PoseRecord,
}

/// A whole recorded episode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeTrace {
    /// Scenario name.
    pub scenario: String,
    /// Episode seed.
    pub seed: u64,
    /// Method name.
    pub method: String,
    /// Side of the square map, m.
    pub map_size_m: f64,
    /// Start pose.
    pub start: PoseRecord,
    /// Goal position.
    pub goal: [f64; 2],
    /// Success radius, m.
    pub goal_radius_m: f64,
    /// Circumscribed footprint radius, m.
    pub robot_radius_m: f64,
    /// Control period, s.
    pub control_period_s: f64,
    /// The LiDAR.
    pub lidar: LidarRecord,
    /// Every obstacle.
    pub obstacles: Vec<ObstacleRecord>,
    /// Every VLA plan.
    pub plans: Vec<PlanRecord>,
    /// Every tick.
    pub steps: Vec<StepRecord>,
    /// True pose when the episode ended (the collision point on a collision).
    pub final_pose: PoseRecord,
    /// Outcome and metric inputs.
    pub summary: EpisodeSummary,
}

impl EpisodeTrace {
    /// The trace as JSON bytes (the determinism contract compares these).
    pub fn to_json_bytes(&self) -> Vec<u8> {
        serde_json::to_vec(self).expect("traces serialise")
    }
}

fn xy(p: &Point) -> [f64; 2] {
    [p.x, p.y]
}

/// Runs `method` through episode `seed` of `scenario` and returns its summary.
///
/// # Errors
/// [`EpisodeError`] when the episode cannot be set up.
pub fn run_episode(
    scenario: &Scenario,
    seed: u64,
    method: &mut dyn Method,
) -> Result<EpisodeSummary, EpisodeError> {
    let mut episode = Episode::new(scenario, seed)?;
    drive(&mut episode, method, None);
    Ok(episode.summary())
}

/// Runs `method` through episode `seed` of `scenario` and records every tick.
///
/// # Errors
/// [`EpisodeError`] when the episode cannot be set up.
pub fn record_episode(
    scenario: &Scenario,
    seed: u64,
    method: &mut dyn Method,
) -> Result<EpisodeTrace, EpisodeError> {
    let mut episode = Episode::new(scenario, seed)?;
    let mut trace = EpisodeTrace::begin(&episode, method.name());
    drive(&mut episode, method, Some(&mut trace));
    trace.finish(&episode);
    Ok(trace)
}

impl EpisodeTrace {
    /// An empty trace of `episode` (at its first tick) driven by `method`: the world, start, goal and sensor
    /// geometry. Record ticks with [`EpisodeTrace::record_tick`], close it with [`EpisodeTrace::finish`].
    pub fn begin(episode: &Episode, method: &str) -> Self {
        let world = episode.world();
        let scan = episode.scan();
        let scenario = episode.scenario();
        Self {
            scenario: scenario.name.clone(),
            seed: episode.seed(),
            method: method.to_owned(),
            map_size_m: world.bounds().size_m,
            start: PoseRecord::from(&world.start()),
            goal: xy(&world.goal()),
            goal_radius_m: scenario.metrics.goal_radius_m,
            robot_radius_m: episode.footprint().circumscribed_radius_m(),
            control_period_s: scenario.control_period_s(),
            lidar: LidarRecord {
                angle_min_rad: scan.angle_min_rad,
                angle_max_rad: scan.angle_max_rad,
                angle_increment_rad: scan.angle_increment_rad,
                range_min_m: scan.range_min_m,
                range_max_m: scan.range_max_m,
                mount: PoseRecord::from(&scan.mount),
            },
            obstacles: world
                .obstacles()
                .iter()
                .map(|o| ObstacleRecord {
                    dynamic: o.is_dynamic(),
                    pose: PoseRecord::from(&o.pose()),
                    parts: o
                        .shape()
                        .parts()
                        .iter()
                        .map(|part| match part {
                            Part::Circle { center, radius_m } => PartRecord::Circle {
                                center: xy(center),
                                radius_m: *radius_m,
                            },
                            Part::Polygon { vertices } => PartRecord::Polygon {
                                vertices: vertices.iter().map(xy).collect(),
                            },
                        })
                        .collect(),
                })
                .collect(),
            plans: Vec::new(),
            steps: Vec::new(),
            final_pose: PoseRecord::from(&world.start()),
            summary: episode.summary(),
        }
    }

    /// Records the tick `episode` is at, before it executes: a new VLA plan, and a step with the method's
    /// `subgoal` and `executed_intent` (robot frame). `command` is what the step is about to execute.
    pub fn record_tick(
        &mut self,
        episode: &Episode,
        subgoal: Option<Subgoal>,
        executed_intent: &[Point],
        command: &Command,
    ) {
        let truth = episode.ground_truth();
        if let Some(plan) = episode.latest_plan()
            && self
                .plans
                .last()
                .is_none_or(|last| last.id != plan.packet.id)
        {
            self.plans.push(PlanRecord {
                id: plan.packet.id,
                anchor_ns: plan.packet.anchor.0,
                status: plan.status,
                world_path: plan.world_path.iter().map(xy).collect(),
            });
        }
        let twist = command.twist();
        self.steps.push(StepRecord {
            step: episode.steps(),
            stamp_ns: episode.now().0,
            ground_truth: PoseRecord::from(&truth),
            odometry: PoseRecord::from(&episode.odometry().pose),
            ranges: episode.ranges().to_vec(),
            subgoal: subgoal.map(|s| [s.dx_m, s.dy_m]),
            command: TwistRecord {
                vx_mps: twist.vx_mps,
                vy_mps: twist.vy_mps,
                omega_radps: twist.omega_radps,
            },
            clearance_m: episode.clearance_m(),
            cte_m: episode.cte_m(),
            generated_intent: episode.latest_plan().map(|p| p.packet.id),
            executed_intent: executed_intent.iter().map(|p| xy(&(truth * p))).collect(),
            events: episode.events().to_vec(),
            dynamic_obstacles: episode
                .world()
                .obstacles()
                .iter()
                .filter(|o| o.is_dynamic())
                .map(|o| PoseRecord::from(&o.pose()))
                .collect(),
            obstacle_yields: episode.world().yields(),
        });
    }

    /// Closes the trace after the episode ended: final pose and summary.
    pub fn finish(&mut self, episode: &Episode) {
        self.final_pose = PoseRecord::from(&episode.ground_truth());
        self.summary = episode.summary();
    }
}

/// The control loop shared by [`run_episode`] and [`record_episode`].
fn drive(episode: &mut Episode, method: &mut dyn Method, mut trace: Option<&mut EpisodeTrace>) {
    method.reset(&episode.method_context());
    episode.set_governor(method.governor());
    let mut executed = Vec::new();
    while episode.outcome().is_none() {
        let subgoal = {
            let scan = episode.scan();
            let input = TickInput {
                now: episode.now(),
                odometry: episode.odometry(),
                scan: &scan,
                arrivals: episode.arrivals(),
            };
            method.tick(&input)
        };
        let command = episode.command_for(subgoal);
        if let Some(trace) = trace.as_deref_mut() {
            method.executed_intent(&mut executed);
            trace.record_tick(episode, subgoal, &executed, &command);
        }
        episode.execute(command);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::method::{Anchoring, PurePursuit};
    use asyncshield_core::metrics::Outcome;

    /// The paper's evaluation world without dynamic obstacles, behind a constant one-way delay.
    fn static_world_with_delay(delay_s: f64) -> Scenario {
        let text = format!(
            "name = \"delay-{delay_s}\"\n[world]\nstatic_obstacles = 7\ndynamic_obstacles = 0\n\
             [network.inline]\ndelay = {{ kind = \"constant\", value_s = {delay_s} }}\n"
        );
        Scenario::from_toml_str(&text, "test", None).unwrap()
    }

    #[test]
    fn same_inputs_give_byte_identical_records() {
        let scenario = Scenario::preset("paper-eval-mixed").unwrap();
        for anchoring in [Anchoring::Arrival, Anchoring::PacketStamp] {
            let method = || PurePursuit::new("pure pursuit", anchoring);
            let a = record_episode(&scenario, 3, &mut method()).unwrap();
            let b = record_episode(&scenario, 3, &mut method()).unwrap();
            assert!(!a.steps.is_empty());
            assert_eq!(a.to_json_bytes(), b.to_json_bytes(), "{anchoring:?}");
            assert_eq!(run_episode(&scenario, 3, &mut method()).unwrap(), a.summary);
        }
        let other = record_episode(
            &scenario,
            4,
            &mut PurePursuit::new("Naive", Anchoring::Arrival),
        )
        .unwrap();
        let first = record_episode(
            &scenario,
            3,
            &mut PurePursuit::new("Naive", Anchoring::Arrival),
        )
        .unwrap();
        assert_ne!(other.to_json_bytes(), first.to_json_bytes());
    }

    #[test]
    fn methods_see_identical_worlds_and_network_traces() {
        let scenario = Scenario::preset("paper-eval-mixed").unwrap();
        for seed in [1, 2] {
            let naive = record_episode(
                &scenario,
                seed,
                &mut PurePursuit::new("Naive", Anchoring::Arrival),
            )
            .unwrap();
            let aligned = record_episode(
                &scenario,
                seed,
                &mut PurePursuit::new("Re-projection", Anchoring::PacketStamp),
            )
            .unwrap();
            assert_eq!(naive.obstacles, aligned.obstacles);
            assert_eq!((naive.start, naive.goal), (aligned.start, aligned.goal));
            // Episodes may end at different ticks, and obstacles that yield to a robot follow that robot's
            // path: up to the first yield in either episode, the shared prefix must agree exactly.
            let unyielded = |t: &EpisodeTrace| {
                t.steps
                    .iter()
                    .position(|s| s.obstacle_yields > 0)
                    .unwrap_or(t.steps.len())
            };
            let common = unyielded(&naive).min(unyielded(&aligned));
            assert!(
                common > 20,
                "seed {seed}: episodes too short to compare ({common} ticks)"
            );
            for k in 0..common {
                assert_eq!(
                    naive.steps[k].dynamic_obstacles, aligned.steps[k].dynamic_obstacles,
                    "tick {k}"
                );
            }
            let fates = |t: &EpisodeTrace| -> Vec<(u64, Option<i64>, Option<&str>)> {
                t.steps[..common]
                    .iter()
                    .flat_map(|s| &s.events)
                    .filter_map(|e| match *e {
                        PacketEvent::Sent {
                            id,
                            arrival_ns,
                            dropped_by,
                            ..
                        } => Some((id, arrival_ns, dropped_by)),
                        PacketEvent::Arrived { .. } => None,
                    })
                    .collect()
            };
            assert_eq!(fates(&naive), fates(&aligned));
            // ... while the robots themselves did differ.
            assert_ne!(
                naive.steps[common - 1].ground_truth,
                aligned.steps[common - 1].ground_truth
            );
        }
    }

    #[test]
    fn naive_degrades_and_reprojection_helps_as_latency_grows() {
        // Static obstacles only: dynamic ones end most episodes within seconds, whatever the method does.
        let seeds = 0..12;
        // (successes, mean CTE over the episodes) per latency.
        let run = |scenario: &Scenario, anchoring: Anchoring| {
            let summaries: Vec<_> = seeds
                .clone()
                .map(|s| run_episode(scenario, s, &mut PurePursuit::new("m", anchoring)).unwrap())
                .collect();
            let successes = summaries
                .iter()
                .filter(|r| r.outcome == Outcome::Success)
                .count();
            let mean_cte_m =
                summaries.iter().map(|r| r.mean_cte_m).sum::<f64>() / summaries.len() as f64;
            (successes, mean_cte_m)
        };
        let (mut naive, mut aligned) = (Vec::new(), Vec::new());
        for delay_s in [0.2, 0.8, 1.5] {
            let scenario = static_world_with_delay(delay_s);
            naive.push(run(&scenario, Anchoring::Arrival));
            aligned.push(run(&scenario, Anchoring::PacketStamp));
        }
        let report = format!(
            "(successes of 12, mean CTE m) at 0.2/0.8/1.5 s: Naive {naive:?}, re-projection {aligned:?}"
        );
        assert!(
            naive[0].0 >= naive[1].0 && naive[1].0 >= naive[2].0 && naive[0].0 > naive[2].0,
            "Naive must lose episodes as latency grows: {report}"
        );
        for k in 1..3 {
            assert!(
                aligned[k].0 > naive[k].0 && aligned[k].1 < naive[k].1,
                "re-projection must beat Naive at long latency: {report}"
            );
        }
    }

    #[test]
    fn records_describe_the_episode() {
        let scenario = Scenario::preset("paper-eval-ideal").unwrap();
        let trace = record_episode(
            &scenario,
            5,
            &mut PurePursuit::new("Re-projection", Anchoring::PacketStamp),
        )
        .unwrap();
        assert_eq!(trace.steps.len() as u64, trace.summary.steps);
        assert_eq!(trace.steps[0].stamp_ns, 0);
        // Ideal link: every packet arrives 200 ms after its anchor, and the first one is sent at t = 0.
        let arrivals: Vec<(u64, i64)> = trace
            .steps
            .iter()
            .flat_map(|s| s.events.iter().map(move |e| (s.stamp_ns, *e)))
            .filter_map(|(t, e)| match e {
                PacketEvent::Arrived { anchor_ns, .. } => {
                    Some((u64::try_from(t).unwrap(), anchor_ns))
                }
                PacketEvent::Sent { .. } => None,
            })
            .collect();
        assert!(!arrivals.is_empty());
        for (t, anchor) in arrivals {
            assert_eq!(t as i64 - anchor, 200_000_000);
        }
        assert!(
            trace.steps.iter().skip(4).all(|s| s.subgoal.is_some()),
            "an intent is in force after 200 ms"
        );
        assert!(
            trace.steps[..4].iter().all(|s| s.subgoal.is_none()),
            "nothing to execute before the first arrival"
        );
        if trace.summary.outcome == Outcome::Success {
            let goal = Point::new(trace.goal[0], trace.goal[1]);
            let end = Point::new(trace.final_pose.x_m, trace.final_pose.y_m);
            assert!((end - goal).norm() <= trace.goal_radius_m);
        }
    }
}
