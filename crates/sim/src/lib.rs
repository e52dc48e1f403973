//! AsyncShield simulator: a 10 m × 10 m parry2d world with static and dynamic obstacles, a 2-D LiDAR that
//! emits ROS LaserScan geometry, randomised chassis dynamics, a VLA emulator and deterministic episodes.
//!
//! Everything is a deterministic function of explicit seeds; each random source draws from its own
//! `rand_chacha` stream ([`rng`]) so one consumer's draws never shift another's.
#![forbid(unsafe_code)]

pub mod baselines;
pub mod chassis;
pub mod env;
pub mod episode;
pub mod eval;
pub mod figure;
pub mod footprint;
pub mod grid;
pub mod lidar;
pub mod mcap_export;
pub mod method;
pub mod oracle;
pub mod paired;
pub mod paper;
pub mod plot;
pub mod report;
pub mod rng;
pub mod robot;
pub mod scenario;
pub mod trace;
pub mod vla;
pub mod world;
