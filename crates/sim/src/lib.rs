//! AsyncShield simulator: a 10 m × 10 m parry2d world with static and dynamic obstacles, a 2-D LiDAR that
//! emits ROS LaserScan geometry, randomised chassis dynamics, a VLA emulator and deterministic episodes.
//!
//! Everything is a deterministic function of explicit seeds; each random source draws from its own
//! `rand_chacha` stream ([`rng`]) so one consumer's draws never shift another's.
#![forbid(unsafe_code)]

pub mod chassis;
pub mod footprint;
pub mod grid;
pub mod lidar;
pub mod rng;
pub mod robot;
pub mod world;
