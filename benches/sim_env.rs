//! Training throughput of the simulator: environment steps per second, resets included, on one thread.
//!
//! One iteration steps 16 `paper-train` worlds once (the trainer's default `num_envs`) through
//! [`VecEnv::step`] with same-step autoreset, so world generation, the A* feasibility check, the VLA
//! emulator's planning, the network link, 144-beam LiDAR, observation, reward and cost are all in the number.
//! The actions follow the observation's pure-pursuit look-ahead point (pure pursuit on the re-projected intent), so
//! episodes end the way a competent policy's do — at the goal, in a collision or at the time limit — and the
//! reset rate is realistic. steps/s = 16 / (time per iteration).
//!
//! Two worlds: the paper's `paper_train` (obstacles of equal-area radius U(0.1, 1.0) m, the size ruling) and
//! the stress preset `paper_literal_train` (U(0.2, 2.0) m, the size read literally), where the VLA
//! emulator's A* has more pockets to fill (`crates/sim/README.md#measured`).
//!
//! Run: `cargo bench --bench sim_env`. Like `benches/core.rs` it runs twice: with criterion's wall clock
//! and as `on_cpu/…` with the benchmark thread's CPU time, which a busy neighbour on this shared machine
//! does not inflate (steps/s *per core* is what the CPU-time figure gives).

mod on_cpu;

use asyncshield::sim::env::{OBSERVATION_LEN, VecEnv, VecStepBuffers};
use asyncshield::sim::method::PURE_PURSUIT_LOOKAHEAD_INDEX;
use asyncshield::sim::scenario::Scenario;
use criterion::measurement::Measurement;
use criterion::{Criterion, Throughput};
use std::hint::black_box;

const WORLDS: usize = 16;

/// Index of the pure-pursuit look-ahead point's x in the observation (points come first, `x, y` interleaved).
const PURSUIT_X: usize = 2 * PURE_PURSUIT_LOOKAHEAD_INDEX;

/// The scenarios measured, by bench name.
fn scenarios() -> [(&'static str, Scenario); 2] {
    [
        ("paper_train", "paper-train"),
        ("paper_literal_train", "paper-literal-train"),
    ]
    .map(|(bench, preset)| {
        let scenario = Scenario::preset(preset).expect("the training presets load");
        (bench, scenario)
    })
}

fn vec_env_step<M: Measurement>(c: &mut Criterion<M>, prefix: &str) {
    let mut group = c.benchmark_group(format!("{prefix}vec_env"));
    group.throughput(Throughput::Elements(WORLDS as u64));
    for (name, scenario) in scenarios() {
        let mut env = VecEnv::new(scenario, WORLDS).expect("16 worlds");
        let mut out = VecStepBuffers::zeroed(WORLDS);
        let mut actions = vec![0.0f32; 2 * WORLDS];
        env.reset(0, &mut out.obs);
        group.bench_function(format!("step_16_worlds_with_autoreset/{name}"), |b| {
            b.iter(|| {
                for (action, world_obs) in actions
                    .chunks_exact_mut(2)
                    .zip(out.obs.chunks_exact(OBSERVATION_LEN))
                {
                    action.copy_from_slice(&world_obs[PURSUIT_X..PURSUIT_X + 2]);
                }
                env.step(&actions, &mut out);
                black_box(out.reward[0])
            })
        });
    }
    group.finish();
}

on_cpu::wall_and_cpu_main!(vec_env_step, "", "on_cpu/");
