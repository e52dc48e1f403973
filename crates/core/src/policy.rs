//! The RL adapter: observation → universal local sub-goal, and the ONNX model contract (DESIGN §4.3).
//!
//! The [`Policy`] trait is what every method's adapter implements. [`OnnxPolicy`] runs a PPO-Lagrangian
//! actor exported to ONNX through tract: it checks the model's shapes and `asyncshield.*` metadata at load
//! (so a model trained for another observation layout, LiDAR range or spacing is refused with the key that
//! differs), optimises once for batch 1, and reuses its input tensor so a tick allocates only what tract does.

use crate::intent::{IntentConfig, LOOKAHEAD_POINTS};
use crate::observation::{LIDAR_BINS, OBS_LEN, OBS_VERSION, Observation, ObservationConfig};
use std::path::Path;
use std::sync::Arc;
use tract_onnx::prelude::*;
use tract_onnx::tract_hir::infer::Factoid;

/// Metadata key: observation layout version (integer, must be [`OBS_VERSION`]).
pub const META_OBS_VERSION: &str = "asyncshield.obs_version";
/// Metadata key: number of LiDAR bins (integer, must be [`LIDAR_BINS`]).
pub const META_LIDAR_BINS: &str = "asyncshield.lidar_bins";
/// Metadata key: LiDAR clip range the policy was trained with, metres.
pub const META_LIDAR_MAX_RANGE_M: &str = "asyncshield.lidar_max_range_m";
/// Metadata key: number of look-ahead points (integer, must be [`LOOKAHEAD_POINTS`]).
pub const META_WAYPOINTS: &str = "asyncshield.waypoints";
/// Metadata key: look-ahead spacing the policy was trained with, metres.
pub const META_WAYPOINT_SPACING_M: &str = "asyncshield.waypoint_spacing_m";
/// Metadata key: largest sub-goal norm the graph can output, metres.
pub const META_SUBGOAL_MAX_M: &str = "asyncshield.subgoal_max_m";
/// Metadata key: footprint radius of the training robot, metres (for Collision Radius Inflation).
pub const META_TRAINED_RADIUS_M: &str = "asyncshield.trained_radius_m";

/// Tolerance when comparing metadata lengths with the runtime configuration, metres.
const METADATA_TOLERANCE_M: f64 = 1e-6;

/// Committed fixture models (random weights, made by `crates/core/fixtures/make_fixture.py`) for tests and
/// benchmarks of this and dependent crates. They are not trained policies.
pub mod fixtures {
    /// A valid 160→4→2 model with the full `asyncshield.*` metadata.
    pub const TINY_MLP_PATH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/tiny_mlp.onnx");
    /// A valid 160→256→256→2 model, the size the benchmarks use.
    pub const BENCH_MLP_PATH: &str =
        concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/bench_mlp.onnx");
}

/// A universal local sub-goal: where to go next in the current ego frame (x forward, y left), metres.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Subgoal {
    /// Forward offset.
    pub dx_m: f64,
    /// Leftward offset.
    pub dy_m: f64,
}

impl Subgoal {
    /// Distance to the sub-goal.
    pub fn norm_m(&self) -> f64 {
        self.dx_m.hypot(self.dy_m)
    }

    /// Whether both components are finite.
    pub fn is_finite(&self) -> bool {
        self.dx_m.is_finite() && self.dy_m.is_finite()
    }
}

/// Why one inference failed. The caller should stop the robot for this tick.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PolicyError {
    /// The runtime failed (message from tract).
    #[error("inference failed: {0}")]
    Inference(String),
    /// The observation contains NaN or infinity.
    #[error("observation element {index} is not finite")]
    NonFiniteObservation {
        /// First offending element.
        index: usize,
    },
    /// The model produced NaN or infinity.
    #[error("policy output ({dx_m}, {dy_m}) is not finite")]
    NonFiniteOutput {
        /// Forward component.
        dx_m: f64,
        /// Leftward component.
        dy_m: f64,
    },
}

/// Maps an observation to a sub-goal. Implemented by the ONNX adapter and by baselines.
pub trait Policy {
    /// One decision.
    ///
    /// # Errors
    /// [`PolicyError`] when no finite sub-goal can be produced.
    fn subgoal(&mut self, observation: &Observation) -> Result<Subgoal, PolicyError>;
}

/// Why a model was refused at load.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LoadError {
    /// The file could not be read.
    #[error("cannot read model {path}: {source}")]
    Io {
        /// The path given.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The bytes are not a model tract can parse (message from tract).
    #[error("cannot parse ONNX model: {0}")]
    Parse(String),
    /// A required `asyncshield.*` metadata key is absent.
    #[error("model metadata lacks `{key}`; export it with the asyncshield metadata_props")]
    MissingMetadata {
        /// The key.
        key: &'static str,
    },
    /// A metadata value does not parse or is out of range.
    #[error("model metadata `{key}` = {value:?} is invalid: {reason}")]
    InvalidMetadata {
        /// The key.
        key: &'static str,
        /// The raw value.
        value: String,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// The model was trained on another observation layout.
    #[error(
        "model was trained on observation v{model}, this build feeds v{expected} ({OBS_LEN} floats: look-ahead, \
         LiDAR bins, motion state); retrain it, or export it again, for v{expected}"
    )]
    ObservationVersion {
        /// The model's `asyncshield.obs_version`.
        model: u32,
        /// [`OBS_VERSION`].
        expected: u32,
    },
    /// A metadata value disagrees with what this build or configuration expects.
    #[error("model metadata `{key}` = {model} but this runtime expects {expected}")]
    MetadataMismatch {
        /// The key.
        key: &'static str,
        /// The model's value.
        model: String,
        /// The expected value.
        expected: String,
    },
    /// The graph's inputs or outputs do not match the contract `f32[1, 160] → f32[1, 2]`.
    #[error("model {what} is {found}, expected {expected}")]
    Shape {
        /// "input" or "output", with its index when relevant.
        what: &'static str,
        /// What the model declares.
        found: String,
        /// The contract.
        expected: &'static str,
    },
    /// Type inference or optimisation failed (message from tract).
    #[error("cannot prepare model: {0}")]
    Prepare(String),
}

/// The `asyncshield.*` metadata of a policy model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelMetadata {
    /// Observation layout version.
    pub obs_version: u32,
    /// LiDAR bins.
    pub lidar_bins: usize,
    /// LiDAR clip range, metres.
    pub lidar_max_range_m: f64,
    /// Look-ahead points.
    pub waypoints: usize,
    /// Look-ahead spacing, metres.
    pub waypoint_spacing_m: f64,
    /// Largest sub-goal norm, metres.
    pub subgoal_max_m: f64,
    /// Training robot footprint radius, metres.
    pub trained_radius_m: f64,
}

impl ModelMetadata {
    /// Reads and checks the metadata entries of an ONNX model.
    ///
    /// # Errors
    /// [`LoadError::MissingMetadata`], [`LoadError::InvalidMetadata`] or, for the layout constants this build
    /// is compiled for, [`LoadError::MetadataMismatch`].
    pub fn from_entries<'a>(
        entries: impl IntoIterator<Item = (&'a str, &'a str)> + Clone,
    ) -> Result<Self, LoadError> {
        let get = |key: &'static str| {
            entries
                .clone()
                .into_iter()
                .find(|(k, _)| *k == key)
                .map(|(_, v)| v)
                .ok_or(LoadError::MissingMetadata { key })
        };
        let integer = |key: &'static str| -> Result<usize, LoadError> {
            let value = get(key)?;
            value
                .trim()
                .parse::<usize>()
                .map_err(|_| LoadError::InvalidMetadata {
                    key,
                    value: value.to_owned(),
                    reason: "not a non-negative integer",
                })
        };
        let metres = |key: &'static str, allow_zero: bool| -> Result<f64, LoadError> {
            let value = get(key)?;
            let parsed = value.trim().parse::<f64>().ok().filter(|v| v.is_finite());
            match parsed {
                Some(v) if v > 0.0 || (allow_zero && v == 0.0) => Ok(v),
                _ => Err(LoadError::InvalidMetadata {
                    key,
                    value: value.to_owned(),
                    reason: if allow_zero {
                        "not a finite length ≥ 0"
                    } else {
                        "not a finite length > 0"
                    },
                }),
            }
        };
        let metadata = Self {
            obs_version: integer(META_OBS_VERSION)? as u32,
            lidar_bins: integer(META_LIDAR_BINS)?,
            lidar_max_range_m: metres(META_LIDAR_MAX_RANGE_M, false)?,
            waypoints: integer(META_WAYPOINTS)?,
            waypoint_spacing_m: metres(META_WAYPOINT_SPACING_M, false)?,
            subgoal_max_m: metres(META_SUBGOAL_MAX_M, false)?,
            trained_radius_m: metres(META_TRAINED_RADIUS_M, true)?,
        };
        if metadata.obs_version != OBS_VERSION {
            return Err(LoadError::ObservationVersion {
                model: metadata.obs_version,
                expected: OBS_VERSION,
            });
        }
        let layout = [
            (META_LIDAR_BINS, metadata.lidar_bins, LIDAR_BINS),
            (META_WAYPOINTS, metadata.waypoints, LOOKAHEAD_POINTS),
        ];
        for (key, model, expected) in layout {
            if model != expected {
                return Err(LoadError::MetadataMismatch {
                    key,
                    model: model.to_string(),
                    expected: expected.to_string(),
                });
            }
        }
        Ok(metadata)
    }

    /// Checks that the runtime configuration feeds the observation the model was trained on.
    ///
    /// # Errors
    /// [`LoadError::MetadataMismatch`] naming the key whose value differs.
    pub fn check_runtime(
        &self,
        observation: &ObservationConfig,
        intent: &IntentConfig,
    ) -> Result<(), LoadError> {
        let pairs = [
            (
                META_LIDAR_MAX_RANGE_M,
                self.lidar_max_range_m,
                observation.lidar_max_range_m,
            ),
            (
                META_WAYPOINT_SPACING_M,
                self.waypoint_spacing_m,
                intent.spacing_m,
            ),
        ];
        for (key, model, runtime) in pairs {
            if (model - runtime).abs() > METADATA_TOLERANCE_M {
                return Err(LoadError::MetadataMismatch {
                    key,
                    model: model.to_string(),
                    expected: runtime.to_string(),
                });
            }
        }
        Ok(())
    }
}

/// A policy model run by tract, optimised for one observation per call.
#[derive(Debug)]
pub struct OnnxPolicy {
    metadata: ModelMetadata,
    state: TypedSimpleState,
    input: Arc<Tensor>,
}

impl OnnxPolicy {
    /// Loads a model from ONNX bytes (e.g. `include_bytes!` of the default model).
    ///
    /// # Errors
    /// [`LoadError`] naming the parse failure, the missing or mismatched metadata key, or the shape.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, LoadError> {
        let onnx = onnx();
        let proto = onnx
            .proto_model_for_read(&mut &bytes[..])
            .map_err(|e| LoadError::Parse(format!("{e:#}")))?;
        let metadata = ModelMetadata::from_entries(
            proto
                .metadata_props
                .iter()
                .map(|e| (e.key.as_str(), e.value.as_str())),
        )?;
        let model = onnx
            .model_for_proto_model(&proto)
            .map_err(|e| LoadError::Parse(format!("{e:#}")))?;
        Self::prepare(model, metadata)
    }

    /// Loads a model from an ONNX file.
    ///
    /// # Errors
    /// [`LoadError::Io`] when the file cannot be read, otherwise as [`Self::from_bytes`].
    pub fn from_path(path: impl AsRef<Path>) -> Result<Self, LoadError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| LoadError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_bytes(&bytes)
    }

    fn prepare(mut model: InferenceModel, metadata: ModelMetadata) -> Result<Self, LoadError> {
        const INPUT_CONTRACT: &str = "one f32 input of shape [1, 160] (or [N, 160])";
        const OUTPUT_CONTRACT: &str = "one f32 output of shape [1, 2]";
        let prepare_err = |e: TractError| LoadError::Prepare(format!("{e:#}"));
        if model.inputs.len() != 1 {
            return Err(LoadError::Shape {
                what: "input count",
                found: model.inputs.len().to_string(),
                expected: INPUT_CONTRACT,
            });
        }
        if model.outputs.len() != 1 {
            return Err(LoadError::Shape {
                what: "output count",
                found: model.outputs.len().to_string(),
                expected: OUTPUT_CONTRACT,
            });
        }
        let declared = model.input_fact(0).map_err(prepare_err)?.clone();
        let declared_ok = declared
            .datum_type
            .concretize()
            .is_none_or(|t| t == f32::datum_type())
            && declared.shape.rank().concretize().is_none_or(|r| r == 2)
            && declared
                .shape
                .dims()
                .nth(1)
                .and_then(|d| d.concretize())
                .is_none_or(|d| d.to_i64().ok() == Some(OBS_LEN as i64));
        if !declared_ok {
            return Err(LoadError::Shape {
                what: "input",
                found: format!("{declared:?}"),
                expected: INPUT_CONTRACT,
            });
        }
        model
            .set_input_fact(0, f32::fact([1, OBS_LEN]).into())
            .map_err(prepare_err)?;
        let typed = model.into_optimized().map_err(prepare_err)?;
        let output = typed.output_fact(0).map_err(prepare_err)?;
        let output_ok = output.datum_type == f32::datum_type()
            && output.shape.as_concrete() == Some(&[1usize, 2][..]);
        if !output_ok {
            return Err(LoadError::Shape {
                what: "output",
                found: format!("{output:?}"),
                expected: OUTPUT_CONTRACT,
            });
        }
        let plan = typed.into_runnable().map_err(prepare_err)?;
        let state = plan.spawn().map_err(prepare_err)?;
        let input = Arc::new(Tensor::zero::<f32>(&[1, OBS_LEN]).map_err(prepare_err)?);
        Ok(Self {
            metadata,
            state,
            input,
        })
    }

    /// The model's checked metadata.
    pub fn metadata(&self) -> &ModelMetadata {
        &self.metadata
    }
}

impl Policy for OnnxPolicy {
    fn subgoal(&mut self, observation: &Observation) -> Result<Subgoal, PolicyError> {
        if let Some(index) = observation.iter().position(|v| !v.is_finite()) {
            return Err(PolicyError::NonFiniteObservation { index });
        }
        // Unique after the previous run (tract clears its values), so this writes in place.
        let input = Arc::make_mut(&mut self.input);
        input
            .try_as_plain_ram_mut()
            .and_then(|mut view| {
                view.as_slice_mut::<f32>()
                    .map(|slice| slice.copy_from_slice(observation))
            })
            .map_err(|e| PolicyError::Inference(format!("{e:#}")))?;
        let outputs = self
            .state
            .run(tvec![TValue::from_const(Arc::clone(&self.input))])
            .map_err(|e| PolicyError::Inference(format!("{e:#}")))?;
        let subgoal = outputs[0]
            .try_as_plain_ram()
            .and_then(|view| {
                view.as_slice::<f32>().map(|v| Subgoal {
                    dx_m: f64::from(v[0]),
                    dy_m: f64::from(v[1]),
                })
            })
            .map_err(|e| PolicyError::Inference(format!("{e:#}")))?;
        if !subgoal.is_finite() {
            return Err(PolicyError::NonFiniteOutput {
                dx_m: subgoal.dx_m,
                dy_m: subgoal.dy_m,
            });
        }
        Ok(subgoal)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture(name: &str) -> String {
        format!("{}/fixtures/{name}", env!("CARGO_MANIFEST_DIR"))
    }

    struct Expected {
        tolerance: f64,
        input: Observation,
        output: [f64; 2],
    }

    fn expected() -> Expected {
        let text = std::fs::read_to_string(fixture("tiny_mlp.expected.json")).unwrap();
        let json: serde_json::Value = serde_json::from_str(&text).unwrap();
        let floats = |key: &str| -> Vec<f64> {
            json[key]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect()
        };
        let input: Vec<f32> = floats("input").into_iter().map(|v| v as f32).collect();
        let output = floats("output");
        Expected {
            tolerance: json["tolerance"].as_f64().unwrap(),
            input: input.try_into().unwrap(),
            output: [output[0], output[1]],
        }
    }

    #[test]
    fn policy_is_send() {
        fn assert_send<T: Send>() {}
        assert_send::<OnnxPolicy>();
    }

    #[test]
    fn tiny_fixture_matches_numpy_and_reuses_its_input_tensor() {
        let want = expected();
        let mut policy = OnnxPolicy::from_path(fixtures::TINY_MLP_PATH).unwrap();
        assert_eq!(policy.metadata().trained_radius_m, 0.25);
        assert_eq!(policy.metadata().lidar_max_range_m, 5.0);
        let buffer = Arc::as_ptr(&policy.input);
        for _ in 0..3 {
            let got = policy.subgoal(&want.input).unwrap();
            assert!(
                (got.dx_m - want.output[0]).abs() < want.tolerance,
                "{got:?} vs {:?}",
                want.output
            );
            assert!(
                (got.dy_m - want.output[1]).abs() < want.tolerance,
                "{got:?} vs {:?}",
                want.output
            );
        }
        assert_eq!(
            Arc::as_ptr(&policy.input),
            buffer,
            "input tensor was reallocated"
        );
        let other = policy.subgoal(&[0.0; OBS_LEN]).unwrap();
        assert!(
            (other.dx_m - want.output[0]).abs() > 1e-3,
            "output does not depend on the input"
        );
    }

    #[test]
    fn symbolic_batch_is_fixed_to_one() {
        let want = expected();
        let mut policy = OnnxPolicy::from_path(fixture("tiny_mlp_batch_n.onnx")).unwrap();
        let got = policy.subgoal(&want.input).unwrap();
        assert!((got.dx_m - want.output[0]).abs() < want.tolerance);
    }

    #[test]
    fn bad_models_are_refused_naming_the_problem() {
        let load = |name: &str| OnnxPolicy::from_path(fixture(name)).unwrap_err();
        assert!(matches!(
            load("tiny_mlp_no_metadata.onnx"),
            LoadError::MissingMetadata {
                key: META_OBS_VERSION
            }
        ));
        let err = load("tiny_mlp_wrong_bins.onnx");
        assert!(
            matches!(
                &err,
                LoadError::MetadataMismatch {
                    key: META_LIDAR_BINS,
                    ..
                }
            ),
            "{err}"
        );
        assert_eq!(
            err.to_string(),
            "model metadata `asyncshield.lidar_bins` = 72 but this runtime expects 144"
        );
        let v1 = load("tiny_mlp_obs_v1.onnx");
        assert!(
            matches!(
                v1,
                LoadError::ObservationVersion {
                    model: 1,
                    expected: 2
                }
            ),
            "{v1}"
        );
        assert!(
            v1.to_string()
                .starts_with("model was trained on observation v1, this build feeds v2")
        );
        assert!(matches!(
            load("tiny_mlp_input_159.onnx"),
            LoadError::Shape { what: "input", .. }
        ));
        assert!(matches!(
            load("tiny_mlp_output_3.onnx"),
            LoadError::Shape { what: "output", .. }
        ));
        assert!(matches!(load("does_not_exist.onnx"), LoadError::Io { .. }));
        assert!(matches!(
            OnnxPolicy::from_bytes(b"not a model"),
            Err(LoadError::Parse(_))
        ));
    }

    #[test]
    fn non_finite_observations_are_refused_before_inference() {
        let mut policy = OnnxPolicy::from_path(fixtures::TINY_MLP_PATH).unwrap();
        let mut obs = [1.0f32; OBS_LEN];
        obs[20] = f32::NAN;
        assert_eq!(
            policy.subgoal(&obs),
            Err(PolicyError::NonFiniteObservation { index: 20 })
        );
    }

    #[test]
    fn metadata_values_are_validated_and_compared_with_the_runtime() {
        let good = [
            (META_OBS_VERSION, "2"),
            (META_LIDAR_BINS, "144"),
            (META_LIDAR_MAX_RANGE_M, "5.0"),
            (META_WAYPOINTS, "5"),
            (META_WAYPOINT_SPACING_M, "0.2"),
            (META_SUBGOAL_MAX_M, "1.0"),
            (META_TRAINED_RADIUS_M, "0"),
        ];
        let with = |key: &str, value: &'static str| {
            let entries: Vec<(&str, &str)> = good
                .iter()
                .map(|&(k, v)| if k == key { (k, value) } else { (k, v) })
                .collect();
            ModelMetadata::from_entries(entries.iter().copied())
        };
        let metadata = ModelMetadata::from_entries(good.iter().copied()).unwrap();
        assert_eq!(metadata.trained_radius_m, 0.0);
        assert!(matches!(
            with(META_WAYPOINTS, "five"),
            Err(LoadError::InvalidMetadata {
                key: META_WAYPOINTS,
                ..
            })
        ));
        assert!(matches!(
            with(META_SUBGOAL_MAX_M, "0"),
            Err(LoadError::InvalidMetadata { .. })
        ));
        assert!(matches!(
            with(META_TRAINED_RADIUS_M, "-0.1"),
            Err(LoadError::InvalidMetadata { .. })
        ));
        assert!(matches!(
            with(META_LIDAR_MAX_RANGE_M, "NaN"),
            Err(LoadError::InvalidMetadata { .. })
        ));
        assert!(matches!(
            with(META_OBS_VERSION, "1"),
            Err(LoadError::ObservationVersion {
                model: 1,
                expected: 2
            })
        ));

        metadata
            .check_runtime(&ObservationConfig::default(), &IntentConfig::default())
            .unwrap();
        let spacing = IntentConfig {
            spacing_m: 0.25,
            ..Default::default()
        };
        assert!(matches!(
            metadata.check_runtime(&ObservationConfig::default(), &spacing),
            Err(LoadError::MetadataMismatch {
                key: META_WAYPOINT_SPACING_M,
                ..
            })
        ));
        let range = ObservationConfig {
            lidar_max_range_m: 3.5,
            ..Default::default()
        };
        assert!(matches!(
            metadata.check_runtime(&range, &IntentConfig::default()),
            Err(LoadError::MetadataMismatch {
                key: META_LIDAR_MAX_RANGE_M,
                ..
            })
        ));
    }
}
