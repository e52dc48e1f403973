//! The training environment: the episode loop with the policy outside, in the Safety-Gymnasium convention.
//!
//! The agent takes the place of a method. Its observation is what the AsyncShield daemon computes on the
//! robot, from the same core code: the latest packet re-projected with the odometry pose buffer (paper Eq. 1)
//! and resampled to 5 points at 0.2 m, the 144 LiDAR bins, and the motion state (odometry twist, previous
//! action, intent age: observation v2). Its action is the
//! universal sub-goal `(dx, dy)` in metres, executed by the shared chassis controller. Reward is core's paper
//! Eq. 2 with the flow taken from the robot's motion (plus `goal_bonus` on the step that reaches the goal) and
//! cost core's Eq. 5 (plus, on a collision, the contact cost of every step the crash cut off), both evaluated
//! on the state the action led to; before the first packet the look-ahead points are all zero (the robot's origin:
//! "no intent").
//!
//! [`VecEnv`] steps N independent worlds into caller-provided slices with Gymnasium's same-step autoreset, for
//! the PyO3 wrapper of the trainer.

use asyncshield_core::follower::Anchoring;
use asyncshield_core::governor::GovernorConfig;
use asyncshield_core::intent::Lookahead;
use asyncshield_core::math::{Point, Vector};
use asyncshield_core::metrics::{FlowSource, Outcome, cost, reward};
use asyncshield_core::observation::{LIDAR_BINS, LidarBins, OBS_LEN, Observation};
use asyncshield_core::policy::Subgoal;
use asyncshield_core::shield::{Observer, ShieldConfig};
use serde::Serialize;

use crate::baselines::a2c2::{
    A2C2_DIM, Demonstrator, NaiveBase, a2c2_ticks_per_chunk, pure_pursuit,
};
use crate::episode::{Episode, EpisodeError};
use crate::method::MethodContext;
use crate::scenario::Scenario;

/// Largest sub-goal norm an action may have, m: the end of the 5 × 0.2 m look-ahead window. Actions beyond
/// it are scaled back onto the circle (by norm, keeping the direction); NaN or infinite components become 0.
pub const SUBGOAL_MAX_M: f64 = 1.0;

/// The length of an observation.
pub const OBSERVATION_LEN: usize = OBS_LEN;

/// Obstacles the privileged critic state describes (the nearest, by distance from the robot's centre).
pub const PRIVILEGED_OBSTACLES: usize = 6;
/// Floats per obstacle in the privileged state: present, x, y, vx, vy (robot frame), surface distance,
/// bounding radius, dynamic.
const PRIVILEGED_PER_OBSTACLE: usize = 8;
/// Length of the privileged critic state: goal (x, y) in the robot frame, fraction of the step budget left,
/// wall distance, then [`PRIVILEGED_OBSTACLES`] obstacles.
pub const PRIVILEGED_LEN: usize = 4 + PRIVILEGED_OBSTACLES * PRIVILEGED_PER_OBSTACLE;
/// What an absent obstacle's distance reads, m (beyond the LiDAR's range).
const PRIVILEGED_FAR_M: f64 = 10.0;

/// The A2C2 side channel of one world: the Naive base the head corrects and the demonstrator it learns from.
#[derive(Debug, Clone, Default)]
struct A2c2State {
    base: NaiveBase,
    lookahead: Option<Lookahead>,
    demonstrator: Demonstrator,
}

impl A2c2State {
    /// Forgets the episode; the next one runs under `context`.
    fn reset(&mut self, context: &MethodContext) {
        self.base.reset(a2c2_ticks_per_chunk(context));
        self.demonstrator.reset();
    }
}

/// One tick of the A2C2 side channel ([`Env::a2c2`]).
#[derive(Debug, Clone, PartialEq)]
pub struct A2c2Sample {
    /// The head's input ([`A2C2_DIM`] floats).
    pub features: [f32; A2C2_DIM],
    /// What Naive executes now (`None` before its first packet: the head is not run then).
    pub base: Option<Subgoal>,
    /// The demonstrator's sub-goal (`None` where it has no route: no label).
    pub label: Option<Subgoal>,
}

/// How a finished episode went.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EpisodeOutcome {
    /// The episode seed.
    pub seed: u64,
    /// Reached the goal.
    pub success: bool,
    /// Hit something.
    pub collision: bool,
    /// Ran out of time (the only truncation).
    pub timeout: bool,
    /// Control steps.
    pub steps: u64,
    /// Sum of rewards.
    pub episode_return: f64,
    /// Sum of costs.
    pub episode_cost: f64,
}

/// What one step returns.
#[derive(Debug, Clone, PartialEq)]
pub struct StepOutput {
    /// The observation after the step (the final one when the episode ended).
    pub obs: Observation,
    /// Eq. 2.
    pub reward: f64,
    /// Eq. 5.
    pub cost: f64,
    /// Success or collision.
    pub terminated: bool,
    /// Time-out.
    pub truncated: bool,
    /// LiDAR clearance `d_min` the cost used, m.
    pub clearance_m: f64,
    /// Set when the episode ended in this step.
    pub outcome: Option<EpisodeOutcome>,
}

/// One training world.
#[derive(Debug)]
pub struct Env {
    episode: Episode,
    /// The daemon's observation stage (core's [`Observer`]), fed from the episode.
    observer: Observer,
    trained_radius_m: f64,
    lookahead: Lookahead,
    episode_return: f64,
    episode_cost: f64,
    a2c2: Option<A2c2State>,
}

impl Env {
    /// A world of `scenario` at the start of episode `seed`. The policy is trained at this chassis' radius,
    /// so no Collision Radius Inflation applies.
    ///
    /// # Errors
    /// [`EpisodeError`] when the episode cannot be set up.
    pub fn new(scenario: &Scenario, seed: u64) -> Result<Self, EpisodeError> {
        let mut episode = Episode::new(scenario, seed)?;
        episode.set_track_metrics(false);
        let trained_radius_m = episode.footprint().circumscribed_radius_m();
        let config = ShieldConfig {
            anchoring: Anchoring::PacketStamp,
            pose_buffer: Default::default(),
            intent: Default::default(),
            observation: Default::default(),
            robot_radius_m: trained_radius_m,
        };
        let mut env = Self {
            episode,
            observer: Observer::new(config, trained_radius_m),
            trained_radius_m,
            lookahead: Lookahead::ZERO,
            episode_return: 0.0,
            episode_cost: 0.0,
            a2c2: None,
        };
        env.observe();
        Ok(env)
    }

    /// Starts episode `seed` and returns its first observation.
    ///
    /// # Errors
    /// [`EpisodeError`] when no world can be generated for `seed`; the environment then still holds its
    /// previous episode.
    pub fn reset(&mut self, seed: u64) -> Result<Observation, EpisodeError> {
        self.episode.reset(seed)?;
        self.observer.reset();
        self.episode_return = 0.0;
        self.episode_cost = 0.0;
        if let Some(a2c2) = &mut self.a2c2 {
            a2c2.reset(&self.episode.method_context());
        }
        Ok(self.observe())
    }

    /// The footprint radius the policy is trained for (`asyncshield.trained_radius_m`), m.
    pub fn trained_radius_m(&self) -> f64 {
        self.trained_radius_m
    }

    /// The underlying episode (ground truth, world, for diagnostics).
    pub fn episode(&self) -> &Episode {
        &self.episode
    }

    /// Applies `action` (`dx, dy`, metres, ego frame). After the episode ended, call [`Self::reset`].
    pub fn step(&mut self, action: [f32; 2]) -> StepOutput {
        let action = sanitise(action);
        let before = self.episode.odometry().pose;
        let report = self.episode.advance(Some(action));
        let previous_action = self.observer.previous_subgoal();
        self.observer.record_subgoal(Some(action));
        let obs = self.observe();
        let constants = self.episode.scenario().metrics;
        let flow = match constants.flow_source {
            FlowSource::Action => action,
            FlowSource::Motion => {
                // Displacement over the tick in the ego frame after it.
                let after = self.episode.odometry().pose;
                let moved = after.inverse_transform_point(&Point::from(before.translation.vector));
                Subgoal {
                    dx_m: -moved.x,
                    dy_m: -moved.y,
                }
            }
        };
        let bonus = if report.outcome == Some(Outcome::Success) {
            constants.goal_bonus
        } else {
            0.0
        };
        let reward = reward(&constants, flow, action, previous_action, &self.lookahead) + bonus;
        let clearance_m = f64::from(self.bins().iter().copied().fold(f32::INFINITY, f32::min))
            - self.trained_radius_m;
        let mut cost = cost(&constants, clearance_m);
        if report.outcome == Some(Outcome::Collision) {
            let remaining = self
                .episode
                .scenario()
                .max_steps()
                .saturating_sub(self.episode.steps());
            cost += constants.collision_cost(remaining);
        }
        self.episode_return += reward;
        self.episode_cost += cost;
        let outcome = report.outcome.map(|o| EpisodeOutcome {
            seed: self.episode.seed(),
            success: o == Outcome::Success,
            collision: o == Outcome::Collision,
            timeout: o == Outcome::Timeout,
            steps: self.episode.steps(),
            episode_return: self.episode_return,
            episode_cost: self.episode_cost,
        });
        StepOutput {
            obs,
            reward,
            cost,
            terminated: matches!(report.outcome, Some(Outcome::Success | Outcome::Collision)),
            truncated: report.outcome == Some(Outcome::Timeout),
            clearance_m,
            outcome,
        }
    }

    /// Puts core's braking-distance governor behind the controller from now on, as the daemon and the
    /// harness's *AsyncShield + governor* run it (sized to this chassis' footprint), so a policy can be trained
    /// in the loop it is deployed in.
    pub fn enable_governor(&mut self) {
        self.episode.set_governor(Some(GovernorConfig {
            footprint_radius_m: self.trained_radius_m,
            ..GovernorConfig::default()
        }));
    }

    /// Also tracks what Naive would execute and runs the A2C2 demonstrator, for [`Self::a2c2`] (from the
    /// next tick on).
    pub fn enable_a2c2(&mut self) {
        let mut state = A2c2State::default();
        state.reset(&self.episode.method_context());
        self.a2c2 = Some(state);
    }

    /// The A2C2 features of the current tick, Naive's sub-goal and the demonstrator's label
    /// ([`Demonstrator`]: the route Naive is on while the latest observation shows it free, else the cloud
    /// emulator's plan from the true pose now; tracked by the same pure-pursuit rule).
    /// `None` unless [`Self::enable_a2c2`] was called.
    pub fn a2c2(&mut self) -> Option<A2c2Sample> {
        let bins = *self.bins();
        let state = self.a2c2.as_mut()?;
        let odometry = self.episode.odometry();
        let now = odometry.stamp;
        let features = state
            .base
            .features(&bins, &odometry.twist, state.lookahead.as_ref(), now);
        let base = state.lookahead.as_ref().map(pure_pursuit);
        let truth = self.episode.ground_truth();
        let (vla, world) = self.episode.vla_and_world();
        let label = state.demonstrator.label(vla, world, &truth, now);
        Some(A2c2Sample {
            features,
            base,
            label,
        })
    }

    /// Ground truth for the critics only (asymmetric actor-critic; never an input of the deployed policy):
    /// what decides the value but is not in the observation — where the goal is, how much of the step
    /// budget is left, and the nearest obstacles' true positions and velocities, in the robot's true frame.
    pub fn privileged(&self) -> [f32; PRIVILEGED_LEN] {
        let mut out = [0.0f32; PRIVILEGED_LEN];
        let pose = self.episode.ground_truth();
        let world = self.episode.world();
        let centre = Point::from(pose.translation.vector);
        let goal = pose.inverse_transform_point(&world.goal());
        let max_steps = self.episode.scenario().max_steps().max(1);
        let left = max_steps.saturating_sub(self.episode.steps()) as f64 / max_steps as f64;
        let head = [goal.x, goal.y, left, world.bounds().wall_distance(&centre)];
        for (o, v) in out.iter_mut().zip(head) {
            *o = v as f32;
        }
        let radius_m = self.trained_radius_m;
        let mut near: Vec<(f64, &crate::world::Obstacle)> = world
            .obstacles()
            .iter()
            .map(|o| (o.distance_to_point(&centre) - radius_m, o))
            .collect();
        near.sort_by(|a, b| a.0.total_cmp(&b.0));
        for k in 0..PRIVILEGED_OBSTACLES {
            let slot =
                &mut out[4 + k * PRIVILEGED_PER_OBSTACLE..4 + (k + 1) * PRIVILEGED_PER_OBSTACLE];
            let Some(&(distance_m, o)) = near.get(k) else {
                slot[5] = PRIVILEGED_FAR_M as f32;
                continue;
            };
            let at = pose.inverse_transform_point(&Point::from(o.pose().translation.vector));
            let v = pose.rotation.inverse() * o.walk().map_or(Vector::zeros(), |w| w.velocity());
            let values = [
                1.0,
                at.x,
                at.y,
                v.x,
                v.y,
                distance_m.min(PRIVILEGED_FAR_M),
                o.bounding_radius_m(),
                f64::from(u8::from(o.is_dynamic())),
            ];
            for (s, v) in slot.iter_mut().zip(values) {
                *s = v as f32;
            }
        }
        out
    }

    /// The latest scan's bins (zeros before the first).
    fn bins(&self) -> &LidarBins {
        const NO_SCAN: LidarBins = [0.0; LIDAR_BINS];
        self.observer.bins().unwrap_or(&NO_SCAN)
    }

    /// Feeds the episode's current tick to the observer and returns its observation.
    fn observe(&mut self) -> Observation {
        let odometry = *self.episode.odometry();
        // The simulator's inputs are valid by construction; a refused one is dropped, as on the robot.
        let _ = self
            .observer
            .on_odometry(odometry.stamp, odometry.pose, odometry.twist);
        for packet in self.episode.arrivals() {
            let _ = self.observer.on_packet(packet.anchor, &packet.waypoints);
        }
        let _ = self.observer.on_scan(&self.episode.scan());
        if let Some(state) = &mut self.a2c2 {
            state.lookahead = state
                .base
                .update(self.episode.odometry(), self.episode.arrivals());
            if let Some(packet) = state.base.just_adopted() {
                // Where Naive puts it: in the frame of the robot now, at its arrival.
                let truth = self.episode.ground_truth();
                state.demonstrator.hold_chunk(&packet.waypoints, &truth);
            }
        }
        match self.observer.observe(self.episode.now()) {
            Some(observed) => {
                self.lookahead = observed.lookahead.unwrap_or(Lookahead::ZERO);
                observed.observation
            }
            // Unreachable: every tick has a scan; an all-zero observation would read as "boxed in".
            None => [0.0; OBS_LEN],
        }
    }
}

/// NaN/inf → 0, then the norm clipped to [`SUBGOAL_MAX_M`].
fn sanitise(action: [f32; 2]) -> Subgoal {
    let finite = |v: f32| if v.is_finite() { f64::from(v) } else { 0.0 };
    let subgoal = Subgoal {
        dx_m: finite(action[0]),
        dy_m: finite(action[1]),
    };
    let norm = subgoal.norm_m();
    if norm > SUBGOAL_MAX_M {
        Subgoal {
            dx_m: subgoal.dx_m * SUBGOAL_MAX_M / norm,
            dy_m: subgoal.dy_m * SUBGOAL_MAX_M / norm,
        }
    } else {
        subgoal
    }
}

/// `splitmix64`: decorrelates the seeds of consecutive worlds and episodes.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of episode `episode` of world `world` in a vectorised run started with `seed`.
pub fn vec_episode_seed(seed: u64, world: usize, episode: u64) -> u64 {
    mix(mix(mix(seed) ^ world as u64) ^ episode)
}

/// What [`VecEnv::step`] writes for its `n` worlds, in world order: `n·OBSERVATION_LEN` floats for the observations, `n`
/// values for everything else. Allocate once with [`Self::zeroed`] and reuse it step after step.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct VecStepBuffers {
    /// Observations after the step (the next episode's first where one ended).
    pub obs: Vec<f32>,
    /// Paper Eq. 2.
    pub reward: Vec<f32>,
    /// Paper Eq. 5.
    pub cost: Vec<f32>,
    /// Success or collision.
    pub terminated: Vec<bool>,
    /// Time-out.
    pub truncated: Vec<bool>,
    /// Last observation of each world's current or just-ended episode.
    pub final_obs: Vec<f32>,
    /// LiDAR clearance `d_min` the cost used, m.
    pub clearance_m: Vec<f32>,
    /// `n·PRIVILEGED_LEN` privileged critic states after the step (the next episode's first where one
    /// ended); empty, and not computed, unless the buffers come from [`Self::with_privileged`].
    pub privileged: Vec<f32>,
    /// `n·PRIVILEGED_LEN` privileged critic states of the state `final_obs` describes (empty likewise).
    pub final_privileged: Vec<f32>,
}

impl VecStepBuffers {
    /// Buffers for `n` worlds, all zero.
    pub fn zeroed(n: usize) -> Self {
        Self {
            obs: vec![0.0; n * OBS_LEN],
            reward: vec![0.0; n],
            cost: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            final_obs: vec![0.0; n * OBS_LEN],
            clearance_m: vec![0.0; n],
            privileged: Vec::new(),
            final_privileged: Vec::new(),
        }
    }

    /// [`Self::zeroed`] with room for the privileged critic states, so [`VecEnv::step`] fills them.
    pub fn with_privileged(n: usize) -> Self {
        Self {
            privileged: vec![0.0; n * PRIVILEGED_LEN],
            final_privileged: vec![0.0; n * PRIVILEGED_LEN],
            ..Self::zeroed(n)
        }
    }
}

/// Where [`VecEnv::a2c2`] writes, in world order.
#[derive(Debug)]
pub struct A2c2Buffers<'a> {
    /// `n·A2C2_DIM` features.
    pub features: &'a mut [f32],
    /// `n·2` Naive sub-goals (zero before its first packet).
    pub base: &'a mut [f32],
    /// `n·2` demonstrator labels (zero where there is none).
    pub label: &'a mut [f32],
    /// Whether Naive has a packet yet.
    pub has_base: &'a mut [bool],
    /// Whether the demonstrator gave a label.
    pub has_label: &'a mut [bool],
}

/// N independent worlds of one scenario, stepped together into caller-provided buffers.
#[derive(Debug)]
pub struct VecEnv {
    scenario: Scenario,
    envs: Vec<Env>,
    first_world: usize,
    seed: u64,
    episode_counters: Vec<u64>,
    outcomes: Vec<Option<EpisodeOutcome>>,
}

impl VecEnv {
    /// `n` worlds of `scenario` (initialised with seed 0; call [`Self::reset`]).
    ///
    /// # Errors
    /// [`EpisodeError`] when an episode cannot be set up; `n == 0` is an invalid configuration.
    pub fn new(scenario: Scenario, n: usize) -> Result<Self, EpisodeError> {
        Self::new_worlds(scenario, 0..n)
    }

    /// A shard of a larger vectorised run: local world `i` is global world `worlds.start + i`, so its seeds
    /// are those it would have in one big `VecEnv` and results do not depend on how worlds are sharded.
    ///
    /// # Errors
    /// [`EpisodeError`] when an episode cannot be set up; an empty range is an invalid configuration.
    pub fn new_worlds(
        scenario: Scenario,
        worlds: std::ops::Range<usize>,
    ) -> Result<Self, EpisodeError> {
        let n = worlds.len();
        if n == 0 {
            return Err(crate::scenario::InvalidKey::new("num_envs", "must be positive").into());
        }
        let mut vec_env = Self {
            envs: Vec::with_capacity(n),
            first_world: worlds.start,
            seed: 0,
            episode_counters: vec![0; n],
            outcomes: vec![None; n],
            scenario,
        };
        for i in 0..n {
            let (env, counter) = first_env(&vec_env.scenario, 0, worlds.start + i)?;
            vec_env.envs.push(env);
            vec_env.episode_counters[i] = counter;
        }
        Ok(vec_env)
    }

    /// Turns on the braking-distance governor in every world ([`Env::enable_governor`]).
    pub fn enable_governor(&mut self) {
        self.envs.iter_mut().for_each(Env::enable_governor);
    }

    /// Turns on the A2C2 side channel of every world ([`Self::a2c2`]).
    pub fn enable_a2c2(&mut self) {
        self.envs.iter_mut().for_each(Env::enable_a2c2);
    }

    /// Writes the A2C2 samples of the current tick of every world (after [`Self::reset`] or [`Self::step`],
    /// i.e. for the observations just returned): features (`n·A2C2_DIM`), Naive's sub-goals and the labels
    /// (`n·2` each, zero where absent), and whether each exists (`n` each).
    ///
    /// # Panics
    /// When [`Self::enable_a2c2`] was not called or a slice length does not match `n`.
    pub fn a2c2(&mut self, out: &mut A2c2Buffers<'_>) {
        let n = self.envs.len();
        assert!(
            out.features.len() == n * A2C2_DIM
                && out.base.len() == 2 * n
                && out.label.len() == 2 * n
                && out.has_base.len() == n
                && out.has_label.len() == n,
            "a2c2 outputs must hold n·{A2C2_DIM}, n·2, n·2, n and n values"
        );
        for (i, env) in self.envs.iter_mut().enumerate() {
            let sample = env.a2c2().expect("enable_a2c2 must be called first");
            out.features[i * A2C2_DIM..(i + 1) * A2C2_DIM].copy_from_slice(&sample.features);
            for (subgoal, xy, has) in [
                (sample.base, &mut *out.base, &mut *out.has_base),
                (sample.label, &mut *out.label, &mut *out.has_label),
            ] {
                let s = subgoal.unwrap_or_default();
                xy[2 * i] = s.dx_m as f32;
                xy[2 * i + 1] = s.dy_m as f32;
                has[i] = subgoal.is_some();
            }
        }
    }

    /// Number of worlds.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// The scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The footprint radius the policy is trained for, m.
    pub fn trained_radius_m(&self) -> f64 {
        self.envs[0].trained_radius_m()
    }

    /// Resets every world: world `i`'s episodes use seeds [`vec_episode_seed`]`(seed, i, k)`, `k = 0, 1, …`
    /// (a seed whose world cannot be generated is skipped). Writes `n·OBSERVATION_LEN` floats into `obs`.
    ///
    /// # Panics
    /// When `obs.len() != n·OBSERVATION_LEN`.
    pub fn reset(&mut self, seed: u64, obs: &mut [f32]) {
        assert_eq!(
            obs.len(),
            self.envs.len() * OBS_LEN,
            "obs must hold n·OBSERVATION_LEN floats"
        );
        self.seed = seed;
        for (i, chunk) in obs.chunks_exact_mut(OBS_LEN).enumerate() {
            self.episode_counters[i] = 0;
            chunk.copy_from_slice(&self.reset_world(i));
            self.outcomes[i] = None;
        }
    }

    /// Steps every world with its action (`n·2` floats: `dx, dy` in metres) into `out`. Where an episode
    /// ends, its last observation goes to `out.final_obs` and `out.obs` already holds the first observation of
    /// the world's next episode (same-step autoreset); elsewhere `final_obs` equals `obs`. The privileged
    /// states follow the same rule when `out` has room for them.
    ///
    /// # Panics
    /// When a buffer length does not match `n` (`n·OBSERVATION_LEN` for observations, `n·2` for actions).
    pub fn step(&mut self, actions: &[f32], out: &mut VecStepBuffers) {
        let VecStepBuffers {
            obs,
            reward,
            cost,
            terminated,
            truncated,
            final_obs,
            clearance_m,
            privileged,
            final_privileged,
        } = out;
        let n = self.envs.len();
        assert_eq!(actions.len(), 2 * n, "actions must hold n·2 floats");
        assert!(
            obs.len() == n * OBS_LEN && final_obs.len() == n * OBS_LEN,
            "observations must hold n·OBSERVATION_LEN floats"
        );
        assert!(
            [
                reward.len(),
                cost.len(),
                terminated.len(),
                truncated.len(),
                clearance_m.len()
            ]
            .iter()
            .all(|&l| l == n),
            "per-world outputs must hold n values"
        );
        let with_privileged = !privileged.is_empty();
        assert!(
            !with_privileged
                || (privileged.len() == n * PRIVILEGED_LEN
                    && final_privileged.len() == n * PRIVILEGED_LEN),
            "privileged states must hold n·PRIVILEGED_LEN floats (or none)"
        );
        for i in 0..n {
            let out = self.envs[i].step([actions[2 * i], actions[2 * i + 1]]);
            reward[i] = out.reward as f32;
            cost[i] = out.cost as f32;
            terminated[i] = out.terminated;
            truncated[i] = out.truncated;
            clearance_m[i] = out.clearance_m as f32;
            final_obs[i * OBS_LEN..(i + 1) * OBS_LEN].copy_from_slice(&out.obs);
            let p = i * PRIVILEGED_LEN..(i + 1) * PRIVILEGED_LEN;
            if with_privileged {
                final_privileged[p.clone()].copy_from_slice(&self.envs[i].privileged());
            }
            self.outcomes[i] = out.outcome;
            let next = if out.outcome.is_some() {
                self.reset_world(i)
            } else {
                out.obs
            };
            if with_privileged {
                // The same state unless the world moved on to its next episode.
                if out.outcome.is_some() {
                    privileged[p].copy_from_slice(&self.envs[i].privileged());
                } else {
                    privileged[p.clone()].copy_from_slice(&final_privileged[p]);
                }
            }
            obs[i * OBS_LEN..(i + 1) * OBS_LEN].copy_from_slice(&next);
        }
    }

    /// Writes every world's current privileged critic state ([`Env::privileged`]; `n·PRIVILEGED_LEN`).
    ///
    /// # Panics
    /// When `out.len() != n·PRIVILEGED_LEN`.
    pub fn privileged(&self, out: &mut [f32]) {
        assert_eq!(
            out.len(),
            self.envs.len() * PRIVILEGED_LEN,
            "out must hold n·PRIVILEGED_LEN floats"
        );
        for (chunk, env) in out.chunks_exact_mut(PRIVILEGED_LEN).zip(&self.envs) {
            chunk.copy_from_slice(&env.privileged());
        }
    }

    /// Outcomes of the episodes that ended on the last step (`None` where still running).
    pub fn last_outcomes(&self) -> &[Option<EpisodeOutcome>] {
        &self.outcomes
    }

    /// Moves world `i` to its next episode seed that has a feasible world.
    fn reset_world(&mut self, i: usize) -> Observation {
        loop {
            let seed = vec_episode_seed(self.seed, self.first_world + i, self.episode_counters[i]);
            self.episode_counters[i] += 1;
            if let Ok(obs) = self.envs[i].reset(seed) {
                return obs;
            }
        }
    }
}

/// World `i`'s first environment for `seed`, skipping infeasible seeds; returns the next episode counter.
fn first_env(scenario: &Scenario, seed: u64, i: usize) -> Result<(Env, u64), EpisodeError> {
    let mut last_error = None;
    for k in 0..64 {
        match Env::new(scenario, vec_episode_seed(seed, i, k)) {
            Ok(env) => return Ok((env, k + 1)),
            Err(e) => last_error = Some(e),
        }
    }
    Err(last_error.expect("at least one attempt"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario() -> Scenario {
        Scenario::preset("paper-train").unwrap()
    }

    #[test]
    fn observations_are_deterministic_and_well_formed() {
        let run = |seed| {
            let mut env = Env::new(&scenario(), seed).unwrap();
            let mut trace = vec![env.reset(seed).unwrap().to_vec()];
            for _ in 0..200 {
                let obs = trace.last().unwrap().clone();
                let out = env.step([obs[8], obs[9]]);
                assert!(out.obs.iter().all(|v| v.is_finite()));
                assert!(out.reward.is_finite() && out.cost >= 0.0);
                trace.push(out.obs.to_vec());
                if out.terminated || out.truncated {
                    break;
                }
            }
            trace
        };
        let a = run(11);
        assert_eq!(a, run(11));
        assert_ne!(a, run(12));
        assert_eq!(a[0].len(), OBSERVATION_LEN);
        assert!(
            a[0][..10].iter().all(|&v| v == 0.0),
            "no intent before the first packet"
        );
        assert!(
            a.iter().any(|o| o[..10].iter().any(|&v| v != 0.0)),
            "an intent arrives within 10 s"
        );
        assert!(a[0][10..].iter().all(|&v| (0.0..=5.0).contains(&v)));
    }

    #[test]
    fn the_privileged_state_is_the_ground_truth_in_the_robot_frame() {
        let slot = |p: &[f32; PRIVILEGED_LEN], k: usize| {
            let s = &p[4 + k * PRIVILEGED_PER_OBSTACLE..4 + (k + 1) * PRIVILEGED_PER_OBSTACLE];
            [s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7]].map(f64::from)
        };
        let (mut checked, mut hits) = (0, 0);
        for seed in 0..8 {
            let mut env = Env::new(&scenario(), seed).unwrap();
            let before = env.privileged();
            let pose = env.episode().ground_truth();
            let world = env.episode().world();
            let centre = Point::from(pose.translation.vector);
            let goal_m = (world.goal() - centre).norm();
            assert!((f64::from(before[0]).hypot(f64::from(before[1])) - goal_m).abs() < 1e-4);
            assert_eq!(before[2], 1.0, "the whole step budget is left at the start");
            let surfaces: Vec<f64> = (0..PRIVILEGED_OBSTACLES)
                .map(|k| slot(&before, k)[5])
                .collect();
            assert!(
                surfaces.windows(2).all(|w| w[0] <= w[1]),
                "nearest first: {surfaces:?}"
            );
            // Every slot's position, put back into the world frame, is an obstacle's centre.
            for k in 0..PRIVILEGED_OBSTACLES {
                let s = slot(&before, k);
                assert_eq!(
                    s[0], 1.0,
                    "paper-train has more than {PRIVILEGED_OBSTACLES} obstacles"
                );
                let at = pose.transform_point(&Point::new(s[1], s[2]));
                assert!(
                    world
                        .obstacles()
                        .iter()
                        .any(|o| { (Point::from(o.pose().translation.vector) - at).norm() < 1e-4 })
                );
            }
            // The velocities predict where the dynamic obstacles are one tick later (compared in the world
            // frame, so the robot's own motion does not count): a sign or frame error would miss by the whole
            // displacement.
            let dt_s = env.episode().scenario().control_period_s();
            // Obstacles whose walk segment ends within the tick redraw their speed; they are left out.
            let steady: Vec<Point> = world
                .obstacles()
                .iter()
                .filter(|o| o.walk().is_some_and(|w| w.segment_left_s > dt_s))
                .map(|o| Point::from(o.pose().translation.vector))
                .collect();
            let _ = env.step([0.0, 0.0]);
            let after = env.privileged();
            let pose_after = env.episode().ground_truth();
            for k in (0..PRIVILEGED_OBSTACLES).filter(|&k| slot(&before, k)[7] == 1.0) {
                let s = slot(&before, k);
                let was = pose.transform_point(&Point::new(s[1], s[2]));
                let moved_m = s[3].hypot(s[4]) * dt_s;
                if moved_m < 0.005 || !steady.iter().any(|p| (p - was).norm() < 1e-4) {
                    continue;
                }
                let predicted =
                    pose.transform_point(&Point::new(s[1] + s[3] * dt_s, s[2] + s[4] * dt_s));
                let miss_m = (0..PRIVILEGED_OBSTACLES)
                    .map(|j| slot(&after, j))
                    .map(|a| {
                        (pose_after.transform_point(&Point::new(a[1], a[2])) - predicted).norm()
                    })
                    .fold(f64::INFINITY, f64::min);
                checked += 1;
                hits += usize::from(miss_m < 0.1 * moved_m);
            }
        }
        // A move blocked within the tick (a static obstacle, a keep-out) is the world's, not the state's.
        assert!(
            checked >= 10 && hits * 10 >= checked * 9,
            "{hits} of {checked} moves predicted"
        );
    }

    #[test]
    fn the_governor_stays_on_across_resets_and_brakes_a_blind_drive() {
        // Full speed straight ahead, blind: the governor (braking distance against the scan) crashes less.
        let collisions = |governed: bool| {
            let mut env = Env::new(&scenario(), 0).unwrap();
            if governed {
                env.enable_governor();
            }
            let mut crashed = 0;
            for seed in 0..12 {
                env.reset(seed).unwrap();
                for _ in 0..300 {
                    let out = env.step([1.0, 0.0]);
                    if let Some(outcome) = out.outcome {
                        crashed += usize::from(outcome.collision);
                        break;
                    }
                }
            }
            crashed
        };
        let (blind, governed) = (collisions(false), collisions(true));
        assert!(blind >= 6, "the blind drive crashes in {blind} of 12");
        assert!(governed * 2 <= blind, "governed {governed} against {blind}");
    }

    #[test]
    fn every_training_preset_pays_any_success_more_than_any_timeout() {
        // Training actuators keep the chassis' nominal velocity limits, 1 m/s at most.
        for name in ["paper-train", "paper-literal-train"] {
            let scenario = Scenario::preset(name).unwrap();
            assert!(
                scenario.metrics.success_outweighs_timeout(
                    1.0,
                    scenario.control_period_s(),
                    scenario.max_steps(),
                    SUBGOAL_MAX_M
                ),
                "{name}"
            );
        }
    }

    #[test]
    fn bad_actions_are_sanitised() {
        assert_eq!(sanitise([f32::NAN, f32::INFINITY]), Subgoal::default());
        let clipped = sanitise([30.0, 40.0]);
        assert!(
            (clipped.norm_m() - SUBGOAL_MAX_M).abs() < 1e-12
                && (clipped.dx_m / clipped.dy_m - 0.75).abs() < 1e-12
        );
        assert_eq!(
            sanitise([0.3, -0.2]),
            Subgoal {
                dx_m: f64::from(0.3f32),
                dy_m: f64::from(-0.2f32)
            }
        );
        let mut env = Env::new(&scenario(), 3).unwrap();
        let out = env.step([f32::NAN, 1e30]);
        assert!(out.obs.iter().all(|v| v.is_finite()) && out.reward.is_finite());
    }

    #[test]
    fn vec_env_autoresets_and_shards_reproduce_one_big_run() {
        let n = 3;
        let mut big = VecEnv::new(scenario(), n).unwrap();
        let mut shard = VecEnv::new_worlds(scenario(), 1..3).unwrap();
        let (mut out, mut shard_obs) = (VecStepBuffers::zeroed(n), vec![0.0; 2 * OBSERVATION_LEN]);
        big.reset(9, &mut out.obs);
        shard.reset(9, &mut shard_obs);
        assert_eq!(&out.obs[OBSERVATION_LEN..], &shard_obs[..]);
        let mut ended = 0;
        for _ in 0..1200 {
            // Drive every world into something: full speed straight ahead.
            let actions = [1.0, 0.0].repeat(n);
            big.step(&actions, &mut out);
            let VecStepBuffers {
                obs,
                terminated,
                truncated,
                final_obs,
                ..
            } = &out;
            for i in 0..n {
                let done = terminated[i] || truncated[i];
                assert_eq!(done, big.last_outcomes()[i].is_some());
                if done {
                    ended += 1;
                    assert!(
                        obs[i * OBSERVATION_LEN..i * OBSERVATION_LEN + 10]
                            .iter()
                            .all(|&v| v == 0.0),
                        "a fresh episode starts without intent"
                    );
                } else {
                    assert_eq!(
                        obs[i * OBSERVATION_LEN..(i + 1) * OBSERVATION_LEN],
                        final_obs[i * OBSERVATION_LEN..(i + 1) * OBSERVATION_LEN]
                    );
                }
            }
        }
        assert!(
            ended >= n,
            "every world should end at least one episode in 60 s"
        );
    }

    #[test]
    fn a2c2_samples_follow_the_documented_layout() {
        let mut env = Env::new(&scenario(), 4).unwrap();
        env.enable_a2c2();
        env.reset(4).unwrap();
        let (mut saw_label, mut saw_base) = (false, false);
        for _ in 0..40 {
            let sample = env.a2c2().unwrap();
            let f = &sample.features;
            assert_eq!(f[..144], env.bins()[..]);
            assert!((f[159].powi(2) + f[160].powi(2) - 1.0).abs() < 1e-5);
            let subgoal = sample.base.unwrap_or_default();
            assert_eq!(f[157..159], [subgoal.dx_m as f32, subgoal.dy_m as f32]);
            assert_eq!(
                f[155..157],
                f[157..159],
                "the base sub-goal is look-ahead point 5"
            );
            if sample.base.is_some() {
                saw_base = true;
                // The chunk's age: the network delay plus the time since arrival, never negative.
                assert!(f[161] > 0.0 && f[161] < 5.0, "{}", f[161]);
            }
            saw_label |= sample.label.is_some_and(|l| l.norm_m() > 0.5);
            let action = sample.label.or(sample.base).unwrap_or_default();
            env.step([action.dx_m as f32, action.dy_m as f32]);
        }
        assert!(
            saw_base && saw_label,
            "the base and the demonstrator both drive"
        );
        let context = env.episode().method_context();
        assert_eq!(a2c2_ticks_per_chunk(&context), 7);
    }
}
