//! Seeded network degradation for AsyncShield: what an unreliable cloud link does to the packets between a
//! cloud VLA and a robot.
//!
//! One vocabulary serves two clocks:
//! - the simulator drives a [`Link`] in virtual time (`now_ns`, robot-clock nanoseconds), deterministic for a
//!   given profile and seed;
//! - the `relay` feature (on by default) runs the same models in real time between two Zenoh keys
//!   (`relay::run`, and the `asyncshield-netem relay` binary).
//!
//! A [`Profile`] (TOML, presets [`PRESETS`]) describes delay, loss and blackouts, with any number allowed to be
//! a per-episode range. [`Profile::episode`] draws the concrete [`EpisodeModel`] of one episode from a seed, and
//! [`Link::new`] does that and builds the link in one step.
//!
//! Reproducibility: every random number comes from ChaCha8 streams derived from one `u64` seed, and every
//! transcendental function comes from the pure-Rust `libm`, so one seed gives bit-identical traces on every
//! machine.

mod blackout;
mod dist;
mod link;
mod loss;
mod param;
mod profile;
#[cfg(feature = "relay")]
pub mod relay;
mod rng;
mod tc;

pub use blackout::{Blackout, BlackoutSchedule};
pub use dist::{Component, Distribution};
pub use link::{Deliver, Link, LinkStats, SendDecision, TraceEntry};
pub use loss::Loss;
pub use param::Param;
pub use profile::{EpisodeModel, PRESETS, Profile, ProfileError};
pub use tc::{NoTcEquivalent, TcCommand};
