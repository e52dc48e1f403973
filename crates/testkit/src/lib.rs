//! Helpers shared by the workspace's integration tests and examples, never published: a loopback TCP port
//! reserved for the test that listens on it ([`port`]), and the daemon's inputs as a robot and a cloud VLA
//! send them, ROS 2 CDR-encoded (module `cdr`, behind the feature `cdr`).
//!
//! It is a dev-dependency only. The daemon's own tests use it too (a dev-dependency cycle cargo allows):
//! its integration tests share the daemon crate with it, so the `cdr` module's types are theirs.

#[cfg(feature = "cdr")]
pub mod cdr;
pub mod port;

pub use port::Port;
