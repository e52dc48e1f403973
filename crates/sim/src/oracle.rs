//! The motion-aware oracle: the evaluation's ceiling (DESIGN §6, issue 19 ruling 4).
//!
//! Every method is measured against what was possible in its world. The oracle knows the future: at each
//! control tick it rolls *clones* of the episode's world and robot forward exactly as
//! [`Episode::execute`] does (per physics sub-step `Robot::apply`, `World::step` with the robot's centre,
//! `World::footprint_collides`), so obstacle motion, yields, the actuator's lag, limits and even its noise
//! (the cloned robot carries a clone of its noise stream, which draws a fixed count per step) come out
//! exactly as they will if the plan is executed. It commands the actuator directly, through the same
//! `Robot::apply` as everyone else, reading only the robot's episode-scaled limits.
//!
//! **Search** (receding horizon, `horizon_s` ≥ 3 s, every `replan_period_ticks`): a set of candidate
//! command sequences is rolled out to the horizon:
//! - *follow*: track the static cost-to-go field's descent at each of `follow_speed_fractions` of top speed;
//! - *hold*: one command (speed fraction × turn fraction: stop, turn in place, arcs, reverse where
//!   `allow_reverse`) for the whole horizon;
//! - two segments: *hold then follow* and *follow then stop*, switching after each of `switch_times_s`;
//! - the previous best plan shifted by one tick (continued by following), so a plan that is known to
//!   survive is never lost.
//!
//! A cheap subset (previous plan, the followers, stop-then-follow, follow-then-stop, stop) is searched every
//! replan; the whole set every `full_search_period_ticks`, and whenever no cheap candidate survives.
//!
//! **Scoring**, lexicographic: reaching the goal within the horizon (sooner is better), then surviving the
//! horizon (or the episode's time limit), then colliding later. Survivors are ranked by an estimated time to
//! goal at the rollout's end: the static cost-to-go (Dijkstra from the goal on an [`OccupancyGrid`] inflated
//! by the robot's circumscribed radius plus `field_margin_m`) over top speed, plus the time to turn towards
//! the field's descent; goal-reachers by their arrival time. Both add a small clearance penalty
//! (`clearance_weight` seconds per metre per second of dynamic obstacles inside `clearance_m` of the
//! footprint's circumscribed disc), because beyond the horizon the future is not checked.
//!
//! **Exact rollouts at low cost.** The dynamic obstacles' motion depends on the robot only through
//! yielding, which acts only on obstacles whose bounding disc comes within the yield distance of the robot.
//! So the world is stepped once per replan *without* the robot into per-sub-step snapshots; a rollout reads
//! them while no dynamic obstacle's bounding disc is within that distance (plus `SHORTCUT_MARGIN_M`) of its
//! robot, and from the first sub-step where one is, continues on its own clone stepped with its robot.
//! `rollouts_are_exact` pins this against the episode itself.
//!
//! Chassis: the unicycle is supported fully; holonomic and Ackermann bases get commands of their own
//! variant (holonomic: planar velocity towards the target and yaw towards it; Ackermann: pure pursuit on
//! the field, hold arcs over the steering range).
//!
//! Entry point for the evaluation: [`run_oracle_episode`].

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::f64::consts::FRAC_PI_2;

use asyncshield_core::controller::{Chassis, Command};
use asyncshield_core::math::{Point, Pose, normalize_yaw, yaw};
use asyncshield_core::metrics::EpisodeSummary;
use serde::{Deserialize, Serialize};

use crate::episode::{Episode, EpisodeError};
use crate::footprint::Footprint;
use crate::grid::{EIGHT_NEIGHBOURS, OccupancyGrid};
use crate::robot::Robot;
use crate::scenario::{InvalidKey, Scenario};
use crate::world::World;

/// `[oracle]`: the motion-aware oracle's search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OracleConfig {
    /// Look-ahead of every rollout, s. At least 3 s (ruling 4): longer than a stop from the fastest
    /// evaluation speed (1.4 m/s at 0.6 m/s²: 2.3 s plus the lag).
    pub horizon_s: f64,
    /// Control ticks between two searches; in between the best plan is executed as planned (it is exact).
    pub replan_period_ticks: u32,
    /// Searches between two searches of the whole candidate set (the cheap subset in between, and the
    /// whole set whenever no cheap candidate survives the horizon).
    pub full_search_period: u32,
    /// Speed fractions of the *hold* commands (of the episode's top speed; negative: reverse).
    pub speed_fractions: Vec<f64>,
    /// Turn fractions of the *hold* commands (of the top yaw rate; steering range on a car; lateral
    /// direction on a holonomic base).
    pub turn_fractions: Vec<f64>,
    /// Speed fractions at which the field is followed.
    pub follow_speed_fractions: Vec<f64>,
    /// Switch times of the two-segment candidates, s (each below `horizon_s`).
    pub switch_times_s: Vec<f64>,
    /// Whether *hold* commands may reverse (every shipped chassis' actuator can).
    pub allow_reverse: bool,
    /// How far along the field's descent the follower aims, m.
    pub lookahead_m: f64,
    /// Yaw-rate command per radian of heading error when following, 1/s.
    pub heading_gain_per_s: f64,
    /// Cell size of the cost-to-go field, m.
    pub field_resolution_m: f64,
    /// Inflation of the cost-to-go field beyond the robot's circumscribed radius, m. Small: rollouts check
    /// collisions exactly, the field only says which way the goal is.
    pub field_margin_m: f64,
    /// Dynamic obstacles nearer than this to the footprint's circumscribed disc are penalised, m.
    pub clearance_m: f64,
    /// Penalty per metre of intrusion into `clearance_m` per second, s/(m·s).
    pub clearance_weight: f64,
}

impl Default for OracleConfig {
    fn default() -> Self {
        Self {
            horizon_s: 3.0,
            replan_period_ticks: 1,
            full_search_period: 5,
            speed_fractions: vec![1.0, 0.5, 0.0, -0.5, -1.0],
            turn_fractions: vec![-1.0, -0.5, 0.0, 0.5, 1.0],
            follow_speed_fractions: vec![1.0, 0.6, 0.3],
            switch_times_s: vec![0.5, 1.0, 2.0],
            allow_reverse: true,
            lookahead_m: 0.6,
            heading_gain_per_s: 3.0,
            field_resolution_m: 0.1,
            field_margin_m: 0.1,
            clearance_m: 0.3,
            clearance_weight: 1.0,
        }
    }
}

impl OracleConfig {
    /// Checks every field.
    ///
    /// # Errors
    /// [`InvalidKey`] naming `oracle.<field>`.
    pub fn validate(&self) -> Result<(), InvalidKey> {
        let bad = |key: &str, reason: &str| Err(InvalidKey::new(format!("oracle.{key}"), reason));
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !(self.horizon_s.is_finite() && (3.0..=30.0).contains(&self.horizon_s)) {
            return bad("horizon_s", "must be in [3, 30]");
        }
        if self.replan_period_ticks == 0 {
            return bad("replan_period_ticks", "must be at least 1");
        }
        if self.full_search_period == 0 {
            return bad("full_search_period", "must be at least 1");
        }
        let fractions =
            |v: &[f64]| !v.is_empty() && v.iter().all(|f| f.is_finite() && f.abs() <= 1.0);
        if !fractions(&self.speed_fractions) {
            return bad("speed_fractions", "must be non-empty, each in [-1, 1]");
        }
        if !fractions(&self.turn_fractions) {
            return bad("turn_fractions", "must be non-empty, each in [-1, 1]");
        }
        if !fractions(&self.follow_speed_fractions)
            || self.follow_speed_fractions.iter().any(|&f| f <= 0.0)
        {
            return bad(
                "follow_speed_fractions",
                "must be non-empty, each in (0, 1]",
            );
        }
        if self
            .switch_times_s
            .iter()
            .any(|&t| !(positive(t) && t < self.horizon_s))
        {
            return bad("switch_times_s", "each must be in (0, horizon_s)");
        }
        for (key, value) in [
            ("lookahead_m", self.lookahead_m),
            ("heading_gain_per_s", self.heading_gain_per_s),
            ("field_resolution_m", self.field_resolution_m),
        ] {
            if !positive(value) {
                return bad(key, "must be positive and finite");
            }
        }
        for (key, value) in [
            ("field_margin_m", self.field_margin_m),
            ("clearance_m", self.clearance_m),
            ("clearance_weight", self.clearance_weight),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return bad(key, "must be non-negative and finite");
            }
        }
        Ok(())
    }
}

/// Runs the oracle through episode `seed` of `scenario` and returns its summary.
///
/// # Errors
/// [`EpisodeError`] when the episode cannot be set up or `config` is invalid.
pub fn run_oracle_episode(
    scenario: &Scenario,
    seed: u64,
    config: &OracleConfig,
) -> Result<EpisodeSummary, EpisodeError> {
    let mut episode = Episode::new(scenario, seed)?;
    let mut oracle = Oracle::new(config.clone(), &episode)?;
    while episode.outcome().is_none() {
        let command = oracle.decide(&episode);
        episode.execute(command);
    }
    Ok(episode.summary())
}

/// Margin on the yield distance within which a rollout leaves the shared snapshots for its own world, m:
/// slack against rounding, never needed for exactness under today's yield rule.
const SHORTCUT_MARGIN_M: f64 = 0.05;

/// Relative cost of crossing an inflated (occupied) cell of the field: robots that start or stray inside
/// the inflation band still get a gradient out of it, and the free region's costs stay exact.
const OCCUPIED_STEP_FACTOR: f64 = 4.0;

/// One segment of a candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Segment {
    /// One command.
    Hold(Command),
    /// Follow the field at this fraction of the top speed.
    Follow(f64),
    /// The previous best plan, shifted to the current tick.
    Previous,
}

/// A candidate: `first` until `switch_tick`, then `then`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Candidate {
    first: Segment,
    switch_tick: usize,
    then: Segment,
}

impl Candidate {
    fn single(segment: Segment) -> Self {
        Self {
            first: segment,
            switch_tick: usize::MAX,
            then: segment,
        }
    }
}

/// What the oracle's current plan leads to within its horizon, as its last search rolled it out.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "verdict", rename_all = "snake_case")]
pub enum Verdict {
    /// No search yet.
    Unplanned,
    /// The plan reaches the goal.
    ReachesGoal,
    /// The plan survives the horizon (or the episode's time limit).
    Survives,
    /// Every candidate collides; the plan collides last, after `in_s` seconds.
    Collides {
        /// Time to the contact, s.
        in_s: f64,
    },
}

/// A rollout's verdict; lower is better, compared by `rank` then `cost`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Score {
    /// 0: reaches the goal; 1: survives the horizon; 2: collides.
    rank: u8,
    /// Goal: arrival time; survivor: estimated time to goal; collision: minus the time of contact. All plus
    /// the clearance penalty, s.
    cost: f64,
}

impl Score {
    fn better_than(&self, other: &Score) -> bool {
        self.rank
            .cmp(&other.rank)
            .then(self.cost.total_cmp(&other.cost))
            .is_lt()
    }

    fn survives(&self) -> bool {
        self.rank <= 1
    }

    fn verdict(&self) -> Verdict {
        match self.rank {
            0 => Verdict::ReachesGoal,
            1 => Verdict::Survives,
            _ => Verdict::Collides { in_s: -self.cost },
        }
    }
}

/// The oracle of one episode. Build it with [`Oracle::new`] at the episode's first tick, then call
/// [`Oracle::decide`] once per tick.
#[derive(Debug, Clone)]
pub struct Oracle {
    config: OracleConfig,
    field: CostField,
    /// The best plan from the current tick on.
    plan: Vec<Command>,
    ticks_to_replan: u32,
    searches_to_full: u32,
    verdict: Verdict,
    snapshots: Vec<World>,
    scratch: Vec<Command>,
    best: Vec<Command>,
}

impl Oracle {
    /// The oracle for `episode`: computes the static cost-to-go field of its world.
    ///
    /// # Errors
    /// [`InvalidKey`] when `config` is invalid.
    pub fn new(config: OracleConfig, episode: &Episode) -> Result<Self, InvalidKey> {
        config.validate()?;
        let world = episode.world();
        let inflation_m = episode.footprint().circumscribed_radius_m() + config.field_margin_m;
        let field = CostField::new(world, inflation_m, config.field_resolution_m);
        Ok(Self {
            config,
            field,
            plan: Vec::new(),
            ticks_to_replan: 0,
            searches_to_full: 0,
            verdict: Verdict::Unplanned,
            snapshots: Vec::new(),
            scratch: Vec::new(),
            best: Vec::new(),
        })
    }

    /// The actuator command for the episode's current tick (a zero command once it ended).
    pub fn decide(&mut self, episode: &Episode) -> Command {
        let limits = *episode.robot().limits();
        if episode.outcome().is_some() {
            return limits.zero_command();
        }
        if self.ticks_to_replan == 0 || self.plan.is_empty() {
            self.search(episode);
            self.ticks_to_replan = self.config.replan_period_ticks;
        }
        self.ticks_to_replan -= 1;
        if self.plan.is_empty() {
            limits.zero_command()
        } else {
            self.plan.remove(0)
        }
    }

    /// What the current plan leads to, as of the last search (failure analysis: a collision the oracle saw
    /// coming with every candidate is one it could not escape).
    pub fn verdict(&self) -> Verdict {
        self.verdict
    }

    /// Rolls out the candidates and keeps the best as `self.plan`.
    fn search(&mut self, episode: &Episode) {
        let context = Context::new(&self.field, &self.config, &self.plan, episode);
        take_snapshots(
            &mut self.snapshots,
            episode.world(),
            context.ticks * context.substeps,
            context.h_s,
        );
        let robot = episode.robot();
        let full = self.searches_to_full == 0;
        // The best plan so far lives in `self.best`, the rollout under way in `self.scratch`.
        let mut best: Option<Score> = None;
        let mut consider = |candidate: &Candidate, best: &mut Option<Score>| {
            let score = rollout(
                &context,
                &self.snapshots,
                &mut robot.clone(),
                candidate,
                &mut self.scratch,
            );
            if best.is_none_or(|b| score.better_than(&b)) {
                *best = Some(score);
                std::mem::swap(&mut self.best, &mut self.scratch);
            }
        };
        for candidate in cheap_candidates(&context) {
            consider(&candidate, &mut best);
        }
        if full || !best.is_some_and(|b| b.survives()) {
            for candidate in full_candidates(&context) {
                consider(&candidate, &mut best);
            }
            self.searches_to_full = self.config.full_search_period;
        }
        self.searches_to_full = self.searches_to_full.saturating_sub(1);
        self.verdict = best.map_or(Verdict::Unplanned, |b| b.verdict());
        std::mem::swap(&mut self.plan, &mut self.best);
    }
}

/// What a rollout needs besides its robot and snapshots.
struct Context<'a> {
    field: &'a CostField,
    config: &'a OracleConfig,
    footprint: &'a Footprint,
    limits: Chassis,
    goal: Point,
    goal_radius_m: f64,
    ticks: usize,
    substeps: usize,
    dt_s: f64,
    h_s: f64,
    /// Robot radius plus yield distance when obstacles yield.
    yield_reach_m: Option<f64>,
    previous: &'a [Command],
}

impl<'a> Context<'a> {
    /// The episode's clock, robot and goal at its current tick; the horizon ends at the time limit.
    fn new(
        field: &'a CostField,
        config: &'a OracleConfig,
        previous: &'a [Command],
        episode: &'a Episode,
    ) -> Self {
        let scenario = episode.scenario();
        let substeps = scenario.episode.physics_substeps as usize;
        let remaining = scenario.max_steps().saturating_sub(episode.steps()) as usize;
        let dt_s = scenario.control_period_s();
        let world_config = episode.world().config();
        Self {
            field,
            config,
            footprint: episode.footprint(),
            limits: *episode.robot().limits(),
            goal: episode.world().goal(),
            goal_radius_m: scenario.metrics.goal_radius_m,
            ticks: ((config.horizon_s / dt_s).round() as usize)
                .min(remaining)
                .max(1),
            substeps,
            dt_s,
            h_s: dt_s / substeps as f64,
            yield_reach_m: world_config
                .dynamic_yield_to_robot
                .then_some(world_config.robot_radius_m + world_config.dynamic_yield_distance_m),
            previous,
        }
    }

    fn switch_tick(&self, time_s: f64) -> usize {
        (time_s / self.dt_s).round() as usize
    }

    fn stop(&self) -> Segment {
        Segment::Hold(self.limits.zero_command())
    }
}

/// The subset searched at every replan.
fn cheap_candidates(context: &Context<'_>) -> Vec<Candidate> {
    let config = context.config;
    let mut candidates = vec![Candidate {
        first: Segment::Previous,
        switch_tick: context.previous.len(),
        then: Segment::Follow(1.0),
    }];
    candidates.extend(
        config
            .follow_speed_fractions
            .iter()
            .map(|&s| Candidate::single(Segment::Follow(s))),
    );
    for &t in &config.switch_times_s {
        let switch_tick = context.switch_tick(t);
        candidates.push(Candidate {
            first: context.stop(),
            switch_tick,
            then: Segment::Follow(1.0),
        });
        candidates.push(Candidate {
            first: Segment::Follow(1.0),
            switch_tick,
            then: context.stop(),
        });
    }
    candidates.push(Candidate::single(context.stop()));
    candidates
}

/// The rest of the set: every hold command alone and before following.
fn full_candidates(context: &Context<'_>) -> Vec<Candidate> {
    let config = context.config;
    let mut candidates = Vec::new();
    for &v in &config.speed_fractions {
        if v < 0.0 && !config.allow_reverse {
            continue;
        }
        for &w in &config.turn_fractions {
            let hold = Segment::Hold(hold_command(&context.limits, v, w));
            candidates.push(Candidate::single(hold));
            for &t in &config.switch_times_s {
                candidates.push(Candidate {
                    first: hold,
                    switch_tick: context.switch_tick(t),
                    then: Segment::Follow(1.0),
                });
            }
        }
    }
    candidates
}

/// `world` and then its obstacle motion without the robot, one snapshot per physics sub-step of `h_s`:
/// computed once per search and shared by every rollout that stays clear of the obstacles.
fn take_snapshots(snapshots: &mut Vec<World>, world: &World, substeps: usize, h_s: f64) {
    snapshots.clear();
    snapshots.push(world.clone());
    for j in 1..=substeps {
        let mut next = snapshots[j - 1].clone();
        next.step(h_s, None);
        snapshots.push(next);
    }
}

/// Rolls `candidate` out on `robot` (a clone of the episode's) exactly as the episode would execute it,
/// writing its commands into `commands`.
fn rollout(
    context: &Context<'_>,
    snapshots: &[World],
    robot: &mut Robot,
    candidate: &Candidate,
    commands: &mut Vec<Command>,
) -> Score {
    commands.clear();
    let mut own: Option<World> = None;
    let mut penalty_s = 0.0;
    let radius_m = context.footprint.circumscribed_radius_m();
    for tick in 0..context.ticks {
        let segment = if tick < candidate.switch_tick {
            candidate.first
        } else {
            candidate.then
        };
        let command = match segment {
            Segment::Hold(command) => command,
            Segment::Previous => match context.previous.get(tick) {
                Some(command) => *command,
                None => follow_command(context, &robot.ground_truth(), 1.0),
            },
            Segment::Follow(speed) => follow_command(context, &robot.ground_truth(), speed),
        };
        commands.push(command);
        for sub in 0..context.substeps {
            // Commands are built for this chassis and finite; a refusal would be the episode's too.
            let _ = robot.apply(&command, context.h_s);
            let centre = Point::from(robot.ground_truth().translation.vector);
            let j = tick * context.substeps + sub + 1;
            let world: &World = match own {
                Some(ref mut world) => {
                    world.step(context.h_s, Some(centre));
                    world
                }
                None if influenced(&snapshots[j], &centre, context.yield_reach_m) => {
                    let mut world = snapshots[j - 1].clone();
                    world.step(context.h_s, Some(centre));
                    own.insert(world)
                }
                None => &snapshots[j],
            };
            if world.footprint_collides(context.footprint, &robot.ground_truth()) {
                let time_s = tick as f64 * context.dt_s + (sub + 1) as f64 * context.h_s;
                return Score {
                    rank: 2,
                    cost: -time_s,
                };
            }
        }
        let world = own
            .as_ref()
            .unwrap_or(&snapshots[(tick + 1) * context.substeps]);
        let pose = robot.ground_truth();
        let centre = Point::from(pose.translation.vector);
        penalty_s += context.dt_s * crowding_m(world, &centre, radius_m, context.config);
        if (centre - context.goal).norm() <= context.goal_radius_m {
            return Score {
                rank: 0,
                cost: (tick + 1) as f64 * context.dt_s + penalty_s,
            };
        }
    }
    let pose = robot.ground_truth();
    let time_s = context.ticks as f64 * context.dt_s;
    Score {
        rank: 1,
        cost: time_s + time_to_goal_s(context, &pose) + penalty_s,
    }
}

/// Whether the robot at `centre` may change the obstacles' next move: some dynamic obstacle's bounding
/// disc is within the yield reach.
fn influenced(world: &World, centre: &Point, yield_reach_m: Option<f64>) -> bool {
    yield_reach_m.is_some_and(|reach_m| {
        world
            .obstacles()
            .iter()
            .any(|o| o.is_dynamic() && o.bound().distance_to(centre) <= reach_m + SHORTCUT_MARGIN_M)
    })
}

/// Sum over dynamic obstacles of how far they intrude into `clearance_m` around the robot's disc, m.
fn crowding_m(world: &World, centre: &Point, radius_m: f64, config: &OracleConfig) -> f64 {
    if config.clearance_weight == 0.0 {
        return 0.0;
    }
    let reach_m = radius_m + config.clearance_m;
    world
        .obstacles()
        .iter()
        .filter(|o| o.is_dynamic() && o.bound().distance_to(centre) < reach_m)
        .map(|o| (reach_m - o.distance_to_point(centre)).max(0.0))
        .sum::<f64>()
        * config.clearance_weight
}

/// Estimated time from `pose` to the goal: cost-to-go over top speed plus the turn towards the descent.
fn time_to_goal_s(context: &Context<'_>, pose: &Pose) -> f64 {
    let position = Point::from(pose.translation.vector);
    let target = context
        .field
        .target(&position, context.config.lookahead_m, &context.goal);
    let error = heading_error_rad(pose, &target).abs();
    let (speed_mps, turn_s) = match context.limits {
        Chassis::Unicycle(l) => (l.max_speed_mps, error / l.max_yaw_rate_radps),
        Chassis::Holonomic(l) => (l.max_speed_mps, 0.0),
        Chassis::Ackermann(l) => (
            l.max_speed_mps,
            error * l.min_turning_radius_m / l.max_speed_mps,
        ),
    };
    context.field.cost_m(&position) / speed_mps + turn_s
}

fn heading_error_rad(pose: &Pose, target: &Point) -> f64 {
    let t = pose.translation.vector;
    let d = target - Point::new(t.x, t.y);
    if d.norm_squared() < 1e-12 {
        return 0.0;
    }
    normalize_yaw(d.y.atan2(d.x) - yaw(pose))
}

/// A constant command of the chassis: `speed` × top speed, `turn` × top yaw rate (steering range on a car,
/// a lateral direction `turn · π/2` on a holonomic base).
fn hold_command(limits: &Chassis, speed: f64, turn: f64) -> Command {
    match *limits {
        Chassis::Unicycle(l) => Command::Unicycle {
            v_mps: speed * l.max_speed_mps,
            omega_radps: turn * l.max_yaw_rate_radps,
        },
        Chassis::Holonomic(l) => {
            let (sin, cos) = (turn * FRAC_PI_2).sin_cos();
            Command::Holonomic {
                vx_mps: speed * l.max_speed_mps * cos,
                vy_mps: speed * l.max_speed_mps * sin,
                omega_radps: 0.0,
            }
        }
        Chassis::Ackermann(l) => Command::Ackermann {
            v_mps: speed * l.max_speed_mps,
            steering_rad: turn * l.max_steering_rad(),
            wheelbase_m: l.wheelbase_m,
        },
    }
}

/// Tracks the field's descent from `pose` at `speed` × top speed.
fn follow_command(context: &Context<'_>, pose: &Pose, speed: f64) -> Command {
    let position = Point::from(pose.translation.vector);
    let target = context
        .field
        .target(&position, context.config.lookahead_m, &context.goal);
    let error = heading_error_rad(pose, &target);
    let gain = context.config.heading_gain_per_s;
    match context.limits {
        Chassis::Unicycle(l) => Command::Unicycle {
            // Turn in place beyond ±90°; slow down in proportion to the heading error below it.
            v_mps: speed * l.max_speed_mps * error.cos().max(0.0),
            omega_radps: (gain * error).clamp(-l.max_yaw_rate_radps, l.max_yaw_rate_radps),
        },
        Chassis::Holonomic(l) => {
            let d = target - position;
            let norm = d.norm();
            let (wx, wy) = if norm > 1e-9 {
                (d.x / norm, d.y / norm)
            } else {
                (0.0, 0.0)
            };
            let (sin, cos) = yaw(pose).sin_cos();
            let v = speed * l.max_speed_mps;
            Command::Holonomic {
                vx_mps: v * (cos * wx + sin * wy),
                vy_mps: v * (-sin * wx + cos * wy),
                omega_radps: (gain * error).clamp(-l.max_yaw_rate_radps, l.max_yaw_rate_radps),
            }
        }
        Chassis::Ackermann(l) => {
            // Pure pursuit: curvature 2·sin(e)/L towards the target.
            let distance_m = (target - position).norm().max(1e-3);
            let curvature = 2.0 * error.sin() / distance_m;
            Command::Ackermann {
                v_mps: speed * l.max_speed_mps,
                steering_rad: (l.wheelbase_m * curvature)
                    .atan()
                    .clamp(-l.max_steering_rad(), l.max_steering_rad()),
                wheelbase_m: l.wheelbase_m,
            }
        }
    }
}

/// Cost-to-go from every cell to the goal over the static map, m, with each cell's steepest descent.
#[derive(Debug, Clone)]
struct CostField {
    resolution_m: f64,
    width: usize,
    height: usize,
    cost_m: Vec<f64>,
    /// Neighbour with the least cost (the cell itself at the goal or a local minimum).
    next: Vec<u32>,
}

impl CostField {
    /// Dijkstra from the goal over the free cells of the static map inflated by `inflation_m` (8-connected,
    /// no corner cutting), then on into the occupied cells at [`OCCUPIED_STEP_FACTOR`] times the step, so
    /// every cell has a finite cost and the free cells keep their exact one.
    fn new(world: &World, inflation_m: f64, resolution_m: f64) -> Self {
        let grid = OccupancyGrid::rasterise_static(world, inflation_m, resolution_m);
        let (width, height) = (grid.width(), grid.height());
        let n = width * height;
        let mut cost_m = vec![f64::INFINITY; n];
        let mut heap = BinaryHeap::new();
        if let Some((gx, gy)) = grid.cell_of(&world.goal()) {
            let goal = gy * width + gx;
            cost_m[goal] = 0.0;
            heap.push(Reverse((0u64, goal)));
        }
        let free = |cell: usize| grid.is_free(cell % width, cell / width);
        let neighbour = |cell: usize, (dx, dy): (isize, isize)| {
            let (x, y) = (
                (cell % width).checked_add_signed(dx)?,
                (cell / width).checked_add_signed(dy)?,
            );
            (x < width && y < height).then_some(y * width + x)
        };
        // `reached`: `None` in the first pass (free cells only), the first pass's cells in the second.
        let relax = |heap: &mut BinaryHeap<Reverse<(u64, usize)>>,
                     cost_m: &mut [f64],
                     reached: Option<&[bool]>| {
            while let Some(Reverse((bits, cell))) = heap.pop() {
                let cost = f64::from_bits(bits);
                if cost > cost_m[cell] {
                    continue;
                }
                for (k, &offset) in EIGHT_NEIGHBOURS.iter().enumerate() {
                    let Some(next) = neighbour(cell, offset) else {
                        continue;
                    };
                    let diagonal = k >= 4;
                    let step = if diagonal {
                        std::f64::consts::SQRT_2
                    } else {
                        1.0
                    } * resolution_m;
                    let candidate = if let Some(reached) = reached {
                        if reached[next] {
                            continue;
                        }
                        cost + step * OCCUPIED_STEP_FACTOR
                    } else {
                        // Never cutting an occupied corner.
                        let corners_free = !diagonal
                            || (neighbour(cell, (offset.0, 0)).is_some_and(free)
                                && neighbour(cell, (0, offset.1)).is_some_and(free));
                        if !(free(next) && corners_free) {
                            continue;
                        }
                        cost + step
                    };
                    if candidate < cost_m[next] {
                        cost_m[next] = candidate;
                        heap.push(Reverse((candidate.to_bits(), next)));
                    }
                }
            }
        };
        relax(&mut heap, &mut cost_m, None);
        let reached: Vec<bool> = cost_m.iter().map(|c| c.is_finite()).collect();
        heap.extend(
            (0..n)
                .filter(|&cell| reached[cell])
                .map(|cell| Reverse((cost_m[cell].to_bits(), cell))),
        );
        relax(&mut heap, &mut cost_m, Some(&reached));
        let next = (0..n)
            .map(|cell| {
                let mut best = (cost_m[cell], cell);
                for &offset in &EIGHT_NEIGHBOURS {
                    if let Some(other) = neighbour(cell, offset)
                        && cost_m[other] < best.0
                    {
                        best = (cost_m[other], other);
                    }
                }
                best.1 as u32
            })
            .collect();
        Self {
            resolution_m,
            width,
            height,
            cost_m,
            next,
        }
    }

    fn cell_of(&self, p: &Point) -> usize {
        let clamp =
            |v: f64, n: usize| ((v / self.resolution_m).floor().max(0.0) as usize).min(n - 1);
        clamp(p.y, self.height) * self.width + clamp(p.x, self.width)
    }

    fn centre(&self, cell: usize) -> Point {
        Point::new(
            ((cell % self.width) as f64 + 0.5) * self.resolution_m,
            ((cell / self.width) as f64 + 0.5) * self.resolution_m,
        )
    }

    /// Cost-to-go at `p`: bilinear between the four nearest cell centres, the nearest cell's where one of
    /// them is unreached.
    fn cost_m(&self, p: &Point) -> f64 {
        let (u, v) = (p.x / self.resolution_m - 0.5, p.y / self.resolution_m - 0.5);
        let (x0, y0) = (u.floor(), v.floor());
        let inside = x0 >= 0.0
            && y0 >= 0.0
            && (x0 as usize) + 1 < self.width
            && (y0 as usize) + 1 < self.height;
        let nearest = self.cost_m[self.cell_of(p)];
        if !inside {
            return nearest;
        }
        let (ix, iy) = (x0 as usize, y0 as usize);
        let at = |dx: usize, dy: usize| self.cost_m[(iy + dy) * self.width + ix + dx];
        let (c00, c10, c01, c11) = (at(0, 0), at(1, 0), at(0, 1), at(1, 1));
        if !(c00.is_finite() && c10.is_finite() && c01.is_finite() && c11.is_finite()) {
            return nearest;
        }
        let (fx, fy) = (u - x0, v - y0);
        (c00 * (1.0 - fx) + c10 * fx) * (1.0 - fy) + (c01 * (1.0 - fx) + c11 * fx) * fy
    }

    /// The point `lookahead_m` along the field's descent from `p` (the goal once within reach).
    fn target(&self, p: &Point, lookahead_m: f64, goal: &Point) -> Point {
        if (goal - p).norm() <= lookahead_m {
            return *goal;
        }
        let mut cell = self.cell_of(p);
        let steps = (lookahead_m / self.resolution_m).ceil() as usize;
        for _ in 0..steps {
            let next = self.next[cell] as usize;
            if next == cell {
                break;
            }
            cell = next;
            if (self.centre(cell) - p).norm() >= lookahead_m {
                break;
            }
        }
        if self.cost_m[cell] == 0.0 {
            *goal
        } else {
            self.centre(cell)
        }
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::PI;
    use std::sync::Arc;

    use asyncshield_core::math::pose;
    use asyncshield_core::metrics::Outcome;

    use super::*;
    use crate::method::{Anchoring, Method, PurePursuit, TickInput};
    use crate::world::{Obstacle, RandomWalk, Shape, WorldConfig};

    /// A hand-made situation's scenario: an ideal actuator (so timings are the geometry's), ideal network.
    fn scenario(world: &str, extra: &str) -> Scenario {
        let text = format!(
            "name = \"oracle-test\"\n[world]\n{world}\n[network]\nprofile = \"ideal\"\n\
             [actuator]\nlag_tau = [1.0, 1.0]\naccel_limit_scale = [1.0, 1.0]\n\
             noise_sigma = [0.0, 0.0]\nangular_bias_radps = [0.0, 0.0]\n{extra}"
        );
        Scenario::from_toml_str(&text, "test", None).unwrap()
    }

    /// A smaller candidate set: the dev profile runs this crate unoptimised.
    fn small_config() -> OracleConfig {
        OracleConfig {
            speed_fractions: vec![1.0, 0.0, -1.0],
            turn_fractions: vec![-1.0, 0.0, 1.0],
            switch_times_s: vec![1.0],
            ..OracleConfig::default()
        }
    }

    /// Start (1, 5) facing the goal (9, 5); a disc of radius 0.6 m crosses the straight line at x = 5,
    /// northwards at 1 m/s, without turning or yielding, reaching the line when a robot driving straight at
    /// full speed does.
    fn crossing(scenario: &Scenario) -> World {
        let disc = Obstacle::new(Arc::new(Shape::cylinder(0.6).unwrap()), pose(5.0, 0.7, 0.0));
        let walk = RandomWalk {
            heading_rad: PI / 2.0,
            speed_mps: 1.0,
            turn_rate_rps: 0.0,
            segment_left_s: 1e6,
        };
        World::from_parts(
            scenario.world.clone(),
            pose(1.0, 5.0, 0.0),
            Point::new(9.0, 5.0),
            vec![(disc, Some(walk))],
            0,
        )
    }

    /// The oracle through `episode`, returning its commands.
    fn drive_oracle(episode: &mut Episode, config: &OracleConfig) -> Vec<Command> {
        let mut oracle = Oracle::new(config.clone(), episode).unwrap();
        let mut commands = Vec::new();
        while episode.outcome().is_none() {
            let command = oracle.decide(episode);
            commands.push(command);
            episode.execute(command);
        }
        commands
    }

    /// `method` through `episode` the way the evaluation drives it (`trace::run_episode`'s loop).
    fn drive_method(episode: &mut Episode, method: &mut dyn Method) {
        method.reset(&episode.method_context());
        episode.set_governor(method.governor());
        while episode.outcome().is_none() {
            let subgoal = {
                let scan = episode.scan();
                method.tick(&TickInput {
                    now: episode.now(),
                    odometry: episode.odometry(),
                    scan: &scan,
                    arrivals: episode.arrivals(),
                })
            };
            let command = episode.command_for(subgoal);
            episode.execute(command);
        }
    }

    #[test]
    fn the_oracle_lets_a_crossing_obstacle_pass_that_pure_pursuit_runs_into() {
        let scenario = scenario("dynamic_yield_to_robot = false", "");
        let mut pursuit = Episode::with_world(&scenario, crossing(&scenario), 0).unwrap();
        drive_method(
            &mut pursuit,
            &mut PurePursuit::new("Re-projection", Anchoring::PacketStamp),
        );
        assert_eq!(pursuit.outcome(), Some(Outcome::Collision));
        let mut oracle = Episode::with_world(&scenario, crossing(&scenario), 0).unwrap();
        drive_oracle(&mut oracle, &small_config());
        assert_eq!(oracle.outcome(), Some(Outcome::Success));
    }

    #[test]
    fn same_episode_same_decisions_on_any_thread() {
        let scenario = scenario("dynamic_yield_to_robot = false", "");
        let run = || {
            let mut episode = Episode::with_world(&scenario, crossing(&scenario), 3).unwrap();
            let commands = drive_oracle(&mut episode, &small_config());
            (commands, episode.summary())
        };
        let (commands, summary) = run();
        assert!(!commands.is_empty());
        assert_eq!(run(), (commands.clone(), summary));
        let other = std::thread::scope(|s| s.spawn(run).join().unwrap());
        assert_eq!(other, (commands, summary));
    }

    /// Rolls `candidate` out from the episode's current tick, then executes its commands in the episode:
    /// both must agree to the bit. Returns whether the world yielded meanwhile.
    fn assert_rollout_is_exact(episode: &mut Episode, candidate: &Candidate) -> bool {
        let config = OracleConfig::default();
        let inflation_m = episode.footprint().circumscribed_radius_m() + config.field_margin_m;
        let field = CostField::new(episode.world(), inflation_m, config.field_resolution_m);
        let (mut snapshots, mut commands) = (Vec::new(), Vec::new());
        let mut robot = episode.robot().clone();
        let context = Context::new(&field, &config, &[], episode);
        take_snapshots(
            &mut snapshots,
            episode.world(),
            context.ticks * context.substeps,
            context.h_s,
        );
        let score = rollout(&context, &snapshots, &mut robot, candidate, &mut commands);
        let yields_before = episode.world().yields();
        for command in &commands {
            episode.execute(*command);
        }
        let expected = match score.rank {
            0 => Some(Outcome::Success),
            1 => episode.outcome().filter(|o| *o == Outcome::Timeout),
            _ => Some(Outcome::Collision),
        };
        assert_eq!(episode.outcome(), expected, "{score:?}");
        assert_eq!(episode.ground_truth(), robot.ground_truth());
        assert_eq!(episode.robot().executed_twist(), robot.executed_twist());
        episode.world().yields() > yields_before
    }

    #[test]
    fn rollouts_are_exact() {
        // Head-on into an obstacle that yields: the shared snapshots alone would be wrong after the yield.
        let scenario = scenario("", "");
        let disc = Obstacle::new(Arc::new(Shape::cylinder(0.5).unwrap()), pose(4.5, 5.0, 0.0));
        let walk = RandomWalk {
            heading_rad: PI,
            speed_mps: 0.5,
            turn_rate_rps: 0.0,
            segment_left_s: 1e6,
        };
        let world = World::from_parts(
            WorldConfig::default(),
            pose(1.0, 5.0, 0.0),
            Point::new(9.0, 5.0),
            vec![(disc, Some(walk))],
            0,
        );
        let mut episode = Episode::with_world(&scenario, world, 0).unwrap();
        let ahead = Segment::Hold(hold_command(episode.robot().limits(), 0.5, 0.0));
        assert!(assert_rollout_is_exact(
            &mut episode,
            &Candidate::single(ahead)
        ));
        // Generated evaluation worlds with a noisy, lagging actuator, yielding or not.
        let mut yielded = 0;
        for (yields, seed) in [(true, 10_000), (true, 10_001), (false, 10_002)] {
            let scenario = Scenario::from_toml_str(
                &format!(
                    "name = \"exact\"\n[world]\nstatic_obstacles = 7\ndynamic_obstacles = 4\n\
                     equivalent_radius_m = [0.1, 1.0]\ndynamic_yield_to_robot = {yields}\n\
                     [network]\nprofile = \"ideal\"\n"
                ),
                "test",
                None,
            )
            .unwrap();
            let mut episode = Episode::new(&scenario, seed).unwrap();
            while episode.outcome().is_none() {
                yielded += usize::from(assert_rollout_is_exact(
                    &mut episode,
                    &Candidate::single(Segment::Follow(1.0)),
                ));
            }
        }
        assert!(yielded > 0, "the generated worlds must exercise a yield");
    }

    #[test]
    fn commands_are_finite_and_of_the_episodes_chassis() {
        for (kind, radius_m) in [("unicycle", 0.2), ("doggo", 0.336), ("racecar", 0.494)] {
            let scenario = scenario(
                &format!(
                    "static_obstacles = 7\ndynamic_obstacles = 4\nequivalent_radius_m = [0.1, 1.0]\n\
                     robot_radius_m = {radius_m}"
                ),
                &format!("[chassis]\nkind = \"{kind}\"\n[metrics]\ntime_limit_s = 3.0\n"),
            );
            let mut episode = Episode::new(&scenario, 10_000).unwrap();
            let limits = *episode.robot().limits();
            let commands = drive_oracle(&mut episode, &small_config());
            assert!(!commands.is_empty());
            for command in commands {
                assert!(command.is_finite(), "{kind}: {command:?}");
                assert_eq!(
                    std::mem::discriminant(&command),
                    std::mem::discriminant(&limits.zero_command()),
                    "{kind}: {command:?}"
                );
            }
            let moved_m = (Point::from(episode.ground_truth().translation.vector)
                - Point::from(episode.world().start().translation.vector))
            .norm();
            assert!(moved_m > 0.5, "{kind} moved {moved_m} m in 3 s");
        }
    }

    #[test]
    fn invalid_keys_are_named() {
        let config = OracleConfig {
            horizon_s: 2.0,
            ..OracleConfig::default()
        };
        assert_eq!(config.validate().unwrap_err().key, "oracle.horizon_s");
        let config = OracleConfig {
            switch_times_s: vec![3.5],
            ..OracleConfig::default()
        };
        assert_eq!(config.validate().unwrap_err().key, "oracle.switch_times_s");
        assert!(OracleConfig::default().validate().is_ok());
    }
}
