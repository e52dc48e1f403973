//! AsyncShield core: pure, clock-free building blocks shared by the daemon, simulator and trainer.
#![forbid(unsafe_code)]
