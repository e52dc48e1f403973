//! The `asyncshield_env` Python module: [`PyVecEnv`] over the simulator's batched `VecEnv`.
//!
//! numpy in, numpy out, one call per step for all worlds: the actions are read as one contiguous `f32`
//! slice, the worlds step with the GIL released (on a persistent pool of `threads` threads), and the outputs are
//! moved into fresh numpy arrays without copying element by element.

use std::collections::HashMap;

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::batch::{Batch, BatchError, BatchOptions, StepBuffers};

impl From<BatchError> for PyErr {
    fn from(err: BatchError) -> Self {
        PyValueError::new_err(err.to_string())
    }
}

/// `VecEnv(scenario, num_envs, threads=1, a2c2=False, overrides=[], governor=False, privileged=False)`: `num_envs` worlds of a scenario
/// (preset name or TOML path, with `dotted.key=value` overrides). `reset(seed) -> obs[N,160]`; `step(actions[N,2]) -> (obs, reward, cost, terminated,
/// truncated, info)` with same-step auto-reset (`info["final_obs"]` holds the last observation of every
/// episode that just ended; `info["episode_done"]` marks them, with their outcome in `info["success"]`,
/// `info["collision"]`, `info["episode_return"]`, `info["episode_cost"]`, `info["episode_length"]`).
/// `governor=True` puts core's braking-distance governor behind the controller in every world;
/// `privileged=True` adds the critics' ground truth to every step (`info["privileged"]`,
/// `info["final_privileged"]`).
#[pyclass(name = "VecEnv", module = "asyncshield_env")]
struct PyVecEnv {
    batch: Batch,
}

#[pymethods]
impl PyVecEnv {
    #[new]
    #[pyo3(signature = (scenario, num_envs, threads = 1, a2c2 = false, overrides = Vec::new(), governor = false, privileged = false))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        scenario: &str,
        num_envs: usize,
        threads: usize,
        a2c2: bool,
        overrides: Vec<String>,
        governor: bool,
        privileged: bool,
    ) -> PyResult<Self> {
        let options = BatchOptions {
            a2c2,
            governor,
            privileged,
        };
        Ok(Self {
            batch: Batch::with_overrides(scenario, &overrides, num_envs, threads, options)?,
        })
    }

    /// Length of the A2C2 head's input (162).
    #[getter]
    fn a2c2_feature_dim(&self) -> usize {
        crate::batch::A2C2_FEATURE_DIM
    }

    /// Metadata an A2C2 head trained here carries (its input layout).
    #[getter]
    fn a2c2_metadata(&self) -> HashMap<String, String> {
        crate::batch::a2c2_metadata()
    }

    /// `(features[N,162], base_subgoal[N,2], expert_subgoal[N,2], has_base[N], has_label[N])` of the current
    /// tick (needs `a2c2=True`); the head runs only where `has_base`, and trains only where `has_label`.
    fn a2c2_state<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let state = py.detach(|| self.batch.a2c2_state())?;
        let result = (
            to_2d(py, state.features, crate::batch::A2C2_FEATURE_DIM)?,
            to_2d(py, state.base_subgoal, crate::batch::ACT_DIM)?,
            to_2d(py, state.expert_subgoal, crate::batch::ACT_DIM)?,
            state.has_base.into_pyarray(py),
            state.has_label.into_pyarray(py),
        );
        Ok(result.into_pyobject(py)?.into_any())
    }

    /// Number of worlds.
    #[getter]
    fn num_envs(&self) -> usize {
        self.batch.num_envs()
    }

    /// Observation length (160, observation v2).
    #[getter]
    fn obs_dim(&self) -> usize {
        crate::batch::OBS_DIM
    }

    /// Action length (2: the sub-goal `(dx, dy)` in metres).
    #[getter]
    fn act_dim(&self) -> usize {
        crate::batch::ACT_DIM
    }

    /// Bound on the sub-goal norm the simulator accepts, metres (larger ones are clipped by norm).
    #[getter]
    fn subgoal_max_m(&self) -> f64 {
        crate::batch::SUBGOAL_MAX_M
    }

    /// The `asyncshield.*` ONNX metadata a policy trained on this scenario must carry.
    #[getter]
    fn metadata(&self) -> HashMap<String, String> {
        self.batch.metadata()
    }

    /// Length of the privileged critic state (`privileged()`; `info["privileged"]` and
    /// `info["final_privileged"]` with `privileged=True`).
    #[getter]
    fn privileged_dim(&self) -> usize {
        crate::batch::PRIVILEGED_DIM
    }

    /// Every world's privileged critic state now, `[N, privileged_dim]` (ground truth for the critics only).
    fn privileged<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        to_2d(py, self.batch.privileged(), crate::batch::PRIVILEGED_DIM)
    }

    /// Resets every world; returns the first observations `[N, 160]`.
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let obs = py.detach(|| self.batch.reset(seed));
        to_2d(py, obs, crate::batch::OBS_DIM)
    }

    /// Steps every world with `actions` (`float32[N, 2]`, C-contiguous).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let n = self.batch.num_envs();
        if actions.shape() != [n, crate::batch::ACT_DIM] {
            return Err(PyValueError::new_err(format!(
                "actions must have shape ({n}, {}), got {:?}",
                crate::batch::ACT_DIM,
                actions.shape()
            )));
        }
        let actions = actions
            .as_slice()
            .map_err(|_| PyValueError::new_err("actions must be C-contiguous float32"))?;
        let out: StepBuffers = py.detach(|| self.batch.step(actions));
        let info = PyDict::new(py);
        info.set_item(
            "final_obs",
            to_2d(py, out.sim.final_obs, crate::batch::OBS_DIM)?,
        )?;
        info.set_item("clearance_m", out.sim.clearance_m.into_pyarray(py))?;
        if !out.sim.privileged.is_empty() {
            info.set_item(
                "privileged",
                to_2d(py, out.sim.privileged, crate::batch::PRIVILEGED_DIM)?,
            )?;
            info.set_item(
                "final_privileged",
                to_2d(py, out.sim.final_privileged, crate::batch::PRIVILEGED_DIM)?,
            )?;
        }
        info.set_item("episode_done", out.episode_done.into_pyarray(py))?;
        info.set_item("success", out.success.into_pyarray(py))?;
        info.set_item("collision", out.collision.into_pyarray(py))?;
        info.set_item("episode_return", out.episode_return.into_pyarray(py))?;
        info.set_item("episode_cost", out.episode_cost.into_pyarray(py))?;
        info.set_item("episode_length", out.episode_length.into_pyarray(py))?;
        let result = (
            to_2d(py, out.sim.obs, crate::batch::OBS_DIM)?,
            out.sim.reward.into_pyarray(py),
            out.sim.cost.into_pyarray(py),
            out.sim.terminated.into_pyarray(py),
            out.sim.truncated.into_pyarray(py),
            info,
        );
        Ok(result.into_pyobject(py)?.into_any())
    }
}

fn to_2d(py: Python<'_>, flat: Vec<f32>, cols: usize) -> PyResult<Bound<'_, PyArray2<f32>>> {
    let rows = flat.len() / cols;
    let array = Array2::from_shape_vec((rows, cols), flat)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(array.into_pyarray(py))
}

/// Names of the scenario presets shipped with the simulator.
#[pyfunction]
fn preset_names() -> Vec<&'static str> {
    crate::batch::preset_names()
}

/// The module.
#[pymodule]
fn asyncshield_env(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyVecEnv>()?;
    m.add_function(wrap_pyfunction!(preset_names, m)?)?;
    m.add("OBS_DIM", crate::batch::OBS_DIM)?;
    m.add("ACT_DIM", crate::batch::ACT_DIM)?;
    Ok(())
}
