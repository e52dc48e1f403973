//! The batched stepping behind the Python module, in plain Rust (testable with `cargo test`, no Python).
//!
//! A [`Batch`] is the simulator's [`VecEnv`] split into one shard per world, stepped on a persistent rayon
//! pool of the requested size, writing into owned buffers that the Python layer hands to numpy without
//! copying element by element. One shard per world lets the pool balance the uneven steps (a reset or a VLA
//! plan costs ten to twenty ordinary steps); a persistent pool avoids spawning threads on every step, which
//! costs more than a step itself.

use std::collections::HashMap;

use rayon::prelude::*;

use asyncshield_core::intent::{IntentConfig, LOOKAHEAD_POINTS};
use asyncshield_core::observation::{LIDAR_BINS, OBS_LEN, OBS_VERSION, ObservationConfig};
use asyncshield_core::policy::{
    META_LIDAR_BINS, META_LIDAR_MAX_RANGE_M, META_OBS_VERSION, META_SUBGOAL_MAX_M,
    META_TRAINED_RADIUS_M, META_WAYPOINT_SPACING_M, META_WAYPOINTS,
};
use asyncshield_sim::baselines::a2c2::{A2C2_DIM, A2C2_LAYOUT};
use asyncshield_sim::env::{A2c2Buffers, VecEnv, VecStepBuffers};
use asyncshield_sim::scenario::Scenario;

/// Observation length.
pub const OBS_DIM: usize = OBS_LEN;
/// Action length: the sub-goal `(dx, dy)`.
pub const ACT_DIM: usize = 2;
/// Largest sub-goal norm the simulator executes, m.
pub const SUBGOAL_MAX_M: f64 = asyncshield_sim::env::SUBGOAL_MAX_M;
/// Length of the privileged critic state (ground truth the critics see and the policy never does).
pub const PRIVILEGED_DIM: usize = asyncshield_sim::env::PRIVILEGED_LEN;
/// Length of the A2C2 head's input (the simulator's feature builder).
pub const A2C2_FEATURE_DIM: usize = A2C2_DIM;

/// Why a batch could not be built.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BatchError {
    /// The scenario name or file could not be loaded.
    #[error("scenario '{name}': {message}")]
    Scenario {
        /// What was asked for.
        name: String,
        /// The simulator's message.
        message: String,
    },
    /// A size argument is out of range.
    #[error("{0}")]
    Invalid(String),
}

/// Everything one step returns, for all worlds in order (`N` values each, `N·160` for observations).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepBuffers {
    /// What the simulator's `VecEnv::step` writes: observations, reward, cost, terminated, truncated, final
    /// observations, clearance.
    pub sim: VecStepBuffers,
    /// An episode ended in this step.
    pub episode_done: Vec<bool>,
    /// The ended episode reached its goal.
    pub success: Vec<bool>,
    /// The ended episode hit something.
    pub collision: Vec<bool>,
    /// Sum of rewards of the ended episode.
    pub episode_return: Vec<f32>,
    /// Sum of costs of the ended episode.
    pub episode_cost: Vec<f32>,
    /// Control steps of the ended episode.
    pub episode_length: Vec<u32>,
}

impl StepBuffers {
    fn zeroed(n: usize, privileged: bool) -> Self {
        Self {
            sim: if privileged {
                VecStepBuffers::with_privileged(n)
            } else {
                VecStepBuffers::zeroed(n)
            },
            episode_done: vec![false; n],
            success: vec![false; n],
            collision: vec![false; n],
            episode_return: vec![0.0; n],
            episode_cost: vec![0.0; n],
            episode_length: vec![0; n],
        }
    }

    fn append(&mut self, other: &Self) {
        let (sim, other_sim) = (&mut self.sim, &other.sim);
        sim.obs.extend_from_slice(&other_sim.obs);
        sim.reward.extend_from_slice(&other_sim.reward);
        sim.cost.extend_from_slice(&other_sim.cost);
        sim.terminated.extend_from_slice(&other_sim.terminated);
        sim.truncated.extend_from_slice(&other_sim.truncated);
        sim.final_obs.extend_from_slice(&other_sim.final_obs);
        sim.clearance_m.extend_from_slice(&other_sim.clearance_m);
        sim.privileged.extend_from_slice(&other_sim.privileged);
        sim.final_privileged
            .extend_from_slice(&other_sim.final_privileged);
        self.episode_done.extend_from_slice(&other.episode_done);
        self.success.extend_from_slice(&other.success);
        self.collision.extend_from_slice(&other.collision);
        self.episode_return.extend_from_slice(&other.episode_return);
        self.episode_cost.extend_from_slice(&other.episode_cost);
        self.episode_length.extend_from_slice(&other.episode_length);
    }
}

/// What a [`Batch`]'s worlds do besides the plain training step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BatchOptions {
    /// Run the A2C2 side channel ([`Batch::a2c2_state`]).
    pub a2c2: bool,
    /// Put core's braking-distance governor behind the controller in every world.
    pub governor: bool,
    /// Return the privileged critic states with every step ([`StepBuffers`]' `sim.privileged`).
    pub privileged: bool,
}

/// Names of the simulator's scenario presets.
pub fn preset_names() -> Vec<&'static str> {
    Scenario::preset_names()
}

/// Metadata of an A2C2 head trained on these features (the key the simulator's `ResidualHead` checks, and a
/// human-readable layout).
pub fn a2c2_metadata() -> HashMap<String, String> {
    [
        ("asyncshield.a2c2.feature_dim", A2C2_DIM.to_string()),
        ("asyncshield.a2c2.features", A2C2_LAYOUT.to_owned()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .collect()
}

/// The A2C2 side channel of the current tick for all worlds.
#[derive(Debug, Clone, PartialEq)]
pub struct A2c2State {
    /// `N·A2C2_DIM` features.
    pub features: Vec<f32>,
    /// `N·2` Naive base sub-goals (zero before Naive's first packet).
    pub base_subgoal: Vec<f32>,
    /// `N·2` labels of the demonstrator (zero where it has none).
    pub expert_subgoal: Vec<f32>,
    /// `N`: whether Naive has a packet (the head runs only then).
    pub has_base: Vec<bool>,
    /// `N`: whether the demonstrator gave a label (samples without one are not trained on).
    pub has_label: Vec<bool>,
}

/// One world and its output buffers.
#[derive(Debug)]
struct Shard {
    env: VecEnv,
    out: StepBuffers,
}

impl Shard {
    /// Steps the world with its own `ACT_DIM` actions.
    fn step(&mut self, actions: &[f32]) {
        let out = &mut self.out;
        self.env.step(actions, &mut out.sim);
        for (i, outcome) in self.env.last_outcomes().iter().enumerate() {
            out.episode_done[i] = outcome.is_some();
            let (success, collision, ret, cost, steps) =
                outcome.map_or((false, false, 0.0, 0.0, 0), |o| {
                    (
                        o.success,
                        o.collision,
                        o.episode_return,
                        o.episode_cost,
                        o.steps,
                    )
                });
            out.success[i] = success;
            out.collision[i] = collision;
            out.episode_return[i] = ret as f32;
            out.episode_cost[i] = cost as f32;
            out.episode_length[i] = u32::try_from(steps).unwrap_or(u32::MAX);
        }
    }
}

/// `N` worlds of one scenario, stepped in parallel on `threads` threads.
#[derive(Debug)]
pub struct Batch {
    shards: Vec<Shard>,
    /// `None` for one thread: the caller's thread steps every world.
    pool: Option<rayon::ThreadPool>,
    num_envs: usize,
    trained_radius_m: f64,
    a2c2: bool,
}

impl Batch {
    /// `num_envs` worlds of `scenario` (a preset name or a TOML path) on `threads` threads.
    ///
    /// # Errors
    /// [`BatchError`] when the scenario cannot be loaded or a count is zero.
    pub fn new(
        scenario: &str,
        num_envs: usize,
        threads: usize,
        options: BatchOptions,
    ) -> Result<Self, BatchError> {
        Self::with_overrides(scenario, &[], num_envs, threads, options)
    }

    /// [`Self::new`] with `overrides` (`dotted.key=value`, as `Scenario::load_with` takes them) applied to
    /// the scenario: the A2C2 trainer's `network.profile="mixed"` on the training worlds.
    ///
    /// # Errors
    /// As [`Self::new`], and for a malformed override.
    pub fn with_overrides(
        scenario: &str,
        overrides: &[String],
        num_envs: usize,
        threads: usize,
        options: BatchOptions,
    ) -> Result<Self, BatchError> {
        if num_envs == 0 || threads == 0 {
            return Err(BatchError::Invalid(format!(
                "num_envs ({num_envs}) and threads ({threads}) must both be positive"
            )));
        }
        let scenario_err = |e: &dyn std::fmt::Display| BatchError::Scenario {
            name: scenario.to_owned(),
            message: e.to_string(),
        };
        let loaded = Scenario::load_with(scenario, overrides).map_err(|e| scenario_err(&e))?;
        let threads = threads.min(num_envs);
        let pool = if threads > 1 {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .thread_name(|i| format!("asyncshield-env-{i}"))
                .build()
                .map_err(|e| BatchError::Invalid(format!("cannot start {threads} threads: {e}")))?;
            Some(pool)
        } else {
            None
        };
        let mut shards = Vec::with_capacity(num_envs);
        for world in 0..num_envs {
            let mut env = VecEnv::new_worlds(loaded.clone(), world..world + 1)
                .map_err(|e| scenario_err(&e))?;
            if options.a2c2 {
                env.enable_a2c2();
            }
            if options.governor {
                env.enable_governor();
            }
            shards.push(Shard {
                env,
                out: StepBuffers::zeroed(1, options.privileged),
            });
        }
        let trained_radius_m = shards[0].env.trained_radius_m();
        Ok(Self {
            shards,
            pool,
            num_envs,
            trained_radius_m,
            a2c2: options.a2c2,
        })
    }

    /// Number of worlds.
    pub fn num_envs(&self) -> usize {
        self.num_envs
    }

    /// The `asyncshield.*` ONNX metadata (core's keys) of a policy trained on these worlds.
    pub fn metadata(&self) -> HashMap<String, String> {
        let observation = ObservationConfig::default();
        let intent = IntentConfig::default();
        [
            (META_OBS_VERSION, OBS_VERSION.to_string()),
            (META_LIDAR_BINS, LIDAR_BINS.to_string()),
            (
                META_LIDAR_MAX_RANGE_M,
                observation.lidar_max_range_m.to_string(),
            ),
            (META_WAYPOINTS, LOOKAHEAD_POINTS.to_string()),
            (META_WAYPOINT_SPACING_M, intent.spacing_m.to_string()),
            (META_SUBGOAL_MAX_M, SUBGOAL_MAX_M.to_string()),
            (META_TRAINED_RADIUS_M, self.trained_radius_m.to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect()
    }

    /// The A2C2 features and expert labels of the worlds' current tick (after `reset` or `step`).
    ///
    /// # Errors
    /// [`BatchError::Invalid`] when the batch was built without `a2c2`.
    pub fn a2c2_state(&mut self) -> Result<A2c2State, BatchError> {
        if !self.a2c2 {
            return Err(BatchError::Invalid(
                "this VecEnv was built without a2c2=True".to_owned(),
            ));
        }
        let n = self.num_envs;
        let mut state = A2c2State {
            features: vec![0.0; n * A2C2_DIM],
            base_subgoal: vec![0.0; n * ACT_DIM],
            expert_subgoal: vec![0.0; n * ACT_DIM],
            has_base: vec![false; n],
            has_label: vec![false; n],
        };
        for (((((shard, features), base), label), has_base), has_label) in self
            .shards
            .iter_mut()
            .zip(state.features.chunks_exact_mut(A2C2_DIM))
            .zip(state.base_subgoal.chunks_exact_mut(ACT_DIM))
            .zip(state.expert_subgoal.chunks_exact_mut(ACT_DIM))
            .zip(state.has_base.chunks_exact_mut(1))
            .zip(state.has_label.chunks_exact_mut(1))
        {
            shard.env.a2c2(&mut A2c2Buffers {
                features,
                base,
                label,
                has_base,
                has_label,
            });
        }
        Ok(state)
    }

    /// Resets every world (world `i`'s episode seeds derive from `(seed, i)` whatever the thread count).
    pub fn reset(&mut self, seed: u64) -> Vec<f32> {
        let mut obs = vec![0.0; self.num_envs * OBS_DIM];
        for (shard, obs) in self.shards.iter_mut().zip(obs.chunks_exact_mut(OBS_DIM)) {
            shard.env.reset(seed, obs);
        }
        obs
    }

    /// Every world's privileged critic state now (`N·PRIVILEGED_LEN`; after `reset`, as `step` returns it).
    pub fn privileged(&self) -> Vec<f32> {
        let mut out = vec![0.0; self.num_envs * PRIVILEGED_DIM];
        for (shard, out) in self.shards.iter().zip(out.chunks_exact_mut(PRIVILEGED_DIM)) {
            shard.env.privileged(out);
        }
        out
    }

    /// Steps every world; `actions` holds `N·2` floats.
    ///
    /// # Panics
    /// When `actions.len() != N·2` (the Python layer checks the shape first).
    pub fn step(&mut self, actions: &[f32]) -> StepBuffers {
        assert_eq!(
            actions.len(),
            self.num_envs * ACT_DIM,
            "actions must hold N·2 floats"
        );
        match &self.pool {
            Some(pool) => pool.install(|| {
                self.shards
                    .par_iter_mut()
                    .zip(actions.par_chunks_exact(ACT_DIM))
                    .for_each(|(shard, actions)| shard.step(actions));
            }),
            None => self
                .shards
                .iter_mut()
                .zip(actions.chunks_exact(ACT_DIM))
                .for_each(|(shard, actions)| shard.step(actions)),
        }
        let mut all = StepBuffers::default();
        for shard in &self.shards {
            all.append(&shard.out);
        }
        all
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rollout(threads: usize, seed: u64, steps: usize) -> Vec<StepBuffers> {
        let mut batch =
            Batch::new("paper-train", 4, threads, BatchOptions::default()).expect("preset loads");
        batch.reset(seed);
        (0..steps)
            .map(|t| {
                let actions: Vec<f32> = (0..4 * ACT_DIM)
                    .map(|i| ((i + t) as f32 * 0.37).sin())
                    .collect();
                batch.step(&actions)
            })
            .collect()
    }

    #[test]
    fn thread_count_does_not_change_results() {
        let one = rollout(1, 11, 40);
        assert_eq!(one, rollout(2, 11, 40));
        assert_eq!(one, rollout(3, 11, 40));
    }

    #[test]
    fn outputs_have_one_value_per_world() {
        let out = rollout(2, 3, 1).remove(0);
        assert_eq!(out.sim.obs.len(), 4 * OBS_DIM);
        assert_eq!(out.sim.final_obs.len(), 4 * OBS_DIM);
        for len in [
            out.sim.reward.len(),
            out.sim.cost.len(),
            out.sim.clearance_m.len(),
            out.episode_length.len(),
        ] {
            assert_eq!(len, 4);
        }
        assert!(out.sim.obs.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn metadata_satisfies_the_core_loader() {
        let batch = Batch::new("paper-train", 1, 1, BatchOptions::default()).expect("preset loads");
        let meta = batch.metadata();
        let parsed = asyncshield_core::policy::ModelMetadata::from_entries(
            meta.iter().map(|(k, v)| (k.as_str(), v.as_str())),
        )
        .expect("core accepts the metadata");
        assert_eq!(parsed.subgoal_max_m, SUBGOAL_MAX_M);
        assert!(parsed.trained_radius_m > 0.0);
    }

    #[test]
    fn bad_arguments_are_errors() {
        assert!(matches!(
            Batch::new("no-such-scenario", 1, 1, BatchOptions::default()),
            Err(BatchError::Scenario { .. })
        ));
        assert!(matches!(
            Batch::new("paper-train", 0, 1, BatchOptions::default()),
            Err(BatchError::Invalid(_))
        ));
        let mut plain =
            Batch::new("paper-train", 1, 1, BatchOptions::default()).expect("preset loads");
        assert!(matches!(plain.a2c2_state(), Err(BatchError::Invalid(_))));
    }

    #[test]
    fn a2c2_samples_carry_the_base_and_a_label() {
        let overrides = ["network.profile=\"mixed\"".to_owned()];
        let mut batch = Batch::with_overrides(
            "paper-train",
            &overrides,
            2,
            2,
            BatchOptions {
                a2c2: true,
                ..BatchOptions::default()
            },
        )
        .expect("preset loads");
        batch.reset(1);
        let (mut labelled, mut based) = (0, 0);
        for _ in 0..40 {
            let state = batch.a2c2_state().expect("a2c2 enabled");
            assert_eq!(state.features.len(), 2 * A2C2_FEATURE_DIM);
            for i in 0..2 {
                let f = &state.features[i * A2C2_DIM..(i + 1) * A2C2_DIM];
                assert_eq!(state.base_subgoal[2 * i..2 * i + 2], f[157..159]);
                based += usize::from(state.has_base[i]);
                labelled += usize::from(state.has_label[i]);
                if !state.has_label[i] {
                    assert_eq!(state.expert_subgoal[2 * i..2 * i + 2], [0.0, 0.0]);
                }
            }
            batch.step(&state.expert_subgoal);
        }
        assert!(
            labelled > 60 && based > 40,
            "{labelled} labels, {based} bases"
        );
        assert!(matches!(
            Batch::with_overrides(
                "paper-train",
                &["network.profile=".to_owned()],
                1,
                1,
                BatchOptions {
                    a2c2: true,
                    ..BatchOptions::default()
                }
            ),
            Err(BatchError::Scenario { .. })
        ));
    }
}
