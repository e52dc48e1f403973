//! AsyncShield: the edge adapter between a cloud Vision-Language-Action model and a robot chassis.
//!
//! This facade re-exports the workspace crates so examples, benches and integration tests share one
//! vocabulary. Start with [`core`] (pose buffer, re-projection, observation, policy, controllers); [`live`]
//! runs the simulated robot, cloud and network against the real daemon over Zenoh.

pub use asyncshield_core as core;
pub use asyncshield_daemon as daemon;
pub use asyncshield_netem as netem;
pub use asyncshield_sim as sim;

pub mod live;
