//! Python bindings of the AsyncShield simulator (module `asyncshield_env`, built with maturin).
//!
//! The trainer needs millions of simulator steps, so the batching lives on the Rust side: [`batch`] steps
//! `N` worlds of the simulator's `VecEnv` per call on a persistent thread pool, into owned buffers; the
//! `python` feature (turned on by maturin, off in plain cargo builds so tests never link libpython) wraps it
//! as `asyncshield_env.VecEnv` with numpy arrays in and out.
// pyo3's macros expand to unsafe FFI glue; nothing else in this crate is unsafe.
#![cfg_attr(feature = "python", allow(unsafe_code))]
#![cfg_attr(not(feature = "python"), forbid(unsafe_code))]

pub mod batch;
#[cfg(feature = "python")]
mod python;
