//! A2C2 (edge adaptation of Sendai et al. 2025; DESIGN §7): a per-tick residual head over the stale
//! Naive-async base sub-goal.
//!
//! The base is exactly Naive (the latest packet taken to be in the frame of its arrival, pure pursuit on
//! look-ahead point 5). Every tick the head sees the 161 features of [`a2c2_features`] — latest LiDAR bins,
//! measured velocity, the base look-ahead points, the base sub-goal and the time-in-chunk
//! `(sin 2πk/H, cos 2πk/H)` — built by the one function the trainer's environment uses too, and outputs a
//! residual in metres that is added to the base sub-goal. The head is trained supervised against a
//! privileged zero-latency planner (training/asyncshield_train/a2c2.py), exported to ONNX as
//! `features f32[1, 161] → residual f32[1, 2]`, and run here through tract like the adapter.

use std::path::Path;
use std::sync::Arc;

use asyncshield_core::math::Point;
use asyncshield_core::observation::{LIDAR_BINS, LidarBinner, LidarBins, ObservationConfig};
use asyncshield_core::policy::Subgoal;
use tract_onnx::prelude::*;

use crate::env::{A2C2_DIM, a2c2_features};
use crate::method::{
    Anchoring, Method, MethodContext, PURE_PURSUIT_LOOKAHEAD_INDEX, PathFollower, TickInput,
};

/// Metadata key: length of the feature vector the head was trained on (must be [`A2C2_DIM`]).
pub const META_FEATURE_DIM: &str = "asyncshield.a2c2.feature_dim";

/// Why a head was refused at load, or an inference failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum HeadError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The path.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Not an ONNX model tract can parse, prepare or run (message from tract).
    #[error("tract: {0}")]
    Tract(String),
    /// `asyncshield.a2c2.feature_dim` is absent or differs from [`A2C2_DIM`].
    #[error(
        "metadata `{META_FEATURE_DIM}` is {found:?}, expected \"{A2C2_DIM}\" (export the head with the trainer)"
    )]
    FeatureDim {
        /// The model's value, if any.
        found: Option<String>,
    },
    /// The graph is not `f32[1, 161] → f32[1, 2]`.
    #[error("model {what} is {found}, expected {expected}")]
    Shape {
        /// "input" or "output".
        what: &'static str,
        /// What the model declares.
        found: String,
        /// The contract.
        expected: &'static str,
    },
    /// The head produced NaN or infinity.
    #[error("residual ({0}, {1}) is not finite")]
    NonFinite(f64, f64),
}

fn tract_error(e: impl std::fmt::Display) -> HeadError {
    HeadError::Tract(format!("{e:#}"))
}

/// The residual head, optimised for one feature vector per call.
#[derive(Debug)]
pub struct ResidualHead {
    state: TypedSimpleState,
    input: Arc<Tensor>,
}

impl ResidualHead {
    /// Loads a head from an ONNX file.
    ///
    /// # Errors
    /// [`HeadError`] naming the unreadable file, the metadata or shape mismatch, or tract's message.
    pub fn from_path(path: impl AsRef<Path>) -> Result<Self, HeadError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| HeadError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_bytes(&bytes)
    }

    /// Loads a head from ONNX bytes.
    ///
    /// # Errors
    /// As [`Self::from_path`].
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, HeadError> {
        let onnx = onnx();
        let proto = onnx
            .proto_model_for_read(&mut &bytes[..])
            .map_err(tract_error)?;
        let found = proto
            .metadata_props
            .iter()
            .find(|e| e.key == META_FEATURE_DIM)
            .map(|e| e.value.clone());
        if found.as_deref().map(str::trim) != Some(A2C2_DIM.to_string().as_str()) {
            return Err(HeadError::FeatureDim { found });
        }
        let mut model = onnx.model_for_proto_model(&proto).map_err(tract_error)?;
        if model.inputs.len() != 1 || model.outputs.len() != 1 {
            let found = format!(
                "{} inputs, {} outputs",
                model.inputs.len(),
                model.outputs.len()
            );
            return Err(HeadError::Shape {
                what: "graph",
                found,
                expected: "one input and one output",
            });
        }
        model
            .set_input_fact(0, f32::fact([1, A2C2_DIM]).into())
            .map_err(tract_error)?;
        let typed = model.into_optimized().map_err(tract_error)?;
        let output = typed.output_fact(0).map_err(tract_error)?;
        if output.datum_type != f32::datum_type()
            || output.shape.as_concrete() != Some(&[1usize, 2][..])
        {
            return Err(HeadError::Shape {
                what: "output",
                found: format!("{output:?}"),
                expected: "f32[1, 2]",
            });
        }
        let state = typed
            .into_runnable()
            .map_err(tract_error)?
            .spawn()
            .map_err(tract_error)?;
        let input = Arc::new(Tensor::zero::<f32>(&[1, A2C2_DIM]).map_err(tract_error)?);
        Ok(Self { state, input })
    }

    /// The residual for one feature vector, m.
    ///
    /// # Errors
    /// [`HeadError::Tract`] when inference fails, [`HeadError::NonFinite`] for a NaN/inf output.
    pub fn residual(&mut self, features: &[f32; A2C2_DIM]) -> Result<Subgoal, HeadError> {
        // Unique after the previous run (tract clears its values), so this writes in place.
        Arc::make_mut(&mut self.input)
            .try_as_plain_ram_mut()
            .and_then(|mut view| {
                view.as_slice_mut::<f32>()
                    .map(|s| s.copy_from_slice(features))
            })
            .map_err(tract_error)?;
        let outputs = self
            .state
            .run(tvec![TValue::from_const(Arc::clone(&self.input))])
            .map_err(tract_error)?;
        let (dx, dy) = outputs[0]
            .try_as_plain_ram()
            .and_then(|view| {
                view.as_slice::<f32>()
                    .map(|v| (f64::from(v[0]), f64::from(v[1])))
            })
            .map_err(tract_error)?;
        if !(dx.is_finite() && dy.is_finite()) {
            return Err(HeadError::NonFinite(dx, dy));
        }
        Ok(Subgoal { dx_m: dx, dy_m: dy })
    }
}

/// Naive base + residual head (see the module docs).
#[derive(Debug)]
pub struct A2c2 {
    name: &'static str,
    base: PathFollower,
    head: ResidualHead,
    binner: LidarBinner,
    bins: LidarBins,
    ticks_per_chunk: u64,
    ticks_in_chunk: u64,
}

impl A2c2 {
    /// The method with `head`.
    pub fn new(name: &'static str, head: ResidualHead) -> Self {
        Self {
            name,
            base: PathFollower::new(Anchoring::Arrival),
            head,
            binner: LidarBinner::default(),
            bins: [0.0; LIDAR_BINS],
            ticks_per_chunk: 1,
            ticks_in_chunk: 0,
        }
    }
}

impl Method for A2c2 {
    fn name(&self) -> &str {
        self.name
    }

    fn reset(&mut self, context: &MethodContext) {
        self.base.reset();
        self.ticks_per_chunk = crate::env::a2c2_ticks_per_chunk(context);
        self.ticks_in_chunk = 0;
    }

    fn tick(&mut self, input: &TickInput<'_>) -> Option<Subgoal> {
        let rejected_before = self.base.rejected();
        let base = self.base.update(input.odometry, input.arrivals);
        let adopted = input.arrivals.len() as u64 > self.base.rejected() - rejected_before;
        self.ticks_in_chunk = if adopted { 0 } else { self.ticks_in_chunk + 1 };
        let base = base?;
        let target = base.points[PURE_PURSUIT_LOOKAHEAD_INDEX];
        let base_subgoal = Subgoal {
            dx_m: target.x,
            dy_m: target.y,
        };
        self.binner
            .bins(input.scan, &ObservationConfig::default(), &mut self.bins)
            .ok()?;
        let features = a2c2_features(
            &self.bins,
            &input.odometry.twist,
            &base,
            base_subgoal,
            self.ticks_in_chunk,
            self.ticks_per_chunk,
        );
        let residual = self.head.residual(&features).ok()?;
        Some(Subgoal {
            dx_m: base_subgoal.dx_m + residual.dx_m,
            dy_m: base_subgoal.dy_m + residual.dy_m,
        })
    }

    fn executed_intent(&self, out: &mut Vec<Point>) {
        self.base.current_path(out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::method::{Anchoring, Odometry, PurePursuit};
    use crate::vla::WaypointPacket;
    use asyncshield_core::controller::{Chassis, Twist};
    use asyncshield_core::math::{Pose, pose};
    use asyncshield_core::scan::LaserScan;
    use asyncshield_core::stamp::Stamp;

    /// Committed fixture (random weights, `fixtures/make_a2c2_fixture.py`): not a trained head.
    const FIXTURE: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/fixtures/a2c2_head_fixture.onnx"
    );
    const FIXTURE_WRONG_DIM: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/fixtures/a2c2_head_dim_154.onnx"
    );

    #[test]
    fn head_loads_and_changes_the_naive_base_subgoal() {
        let mut a2c2 = A2c2::new("a2c2", ResidualHead::from_path(FIXTURE).unwrap());
        let mut naive = PurePursuit::new("Naive", Anchoring::Arrival);
        let context = MethodContext {
            chassis: Chassis::default(),
            control_period_s: 0.05,
            robot_radius_m: 0.3,
            vla_period_s: 1.0 / 3.0,
        };
        a2c2.reset(&context);
        naive.reset(&context);
        let ranges = [1.5f32; 144];
        let scan = LaserScan {
            angle_min_rad: -std::f32::consts::PI,
            angle_max_rad: std::f32::consts::PI - std::f32::consts::TAU / 144.0,
            angle_increment_rad: std::f32::consts::TAU / 144.0,
            range_min_m: 0.05,
            range_max_m: 10.0,
            ranges: &ranges,
            mount: Pose::identity(),
        };
        let packet = WaypointPacket {
            id: 0,
            anchor: Stamp(0),
            waypoints: (1..=8)
                .map(|i| Point::new(0.25 * i as f64, 0.1 * i as f64))
                .collect(),
        };
        let mut residuals = Vec::new();
        for (k, t_ms) in [0i64, 50, 100].into_iter().enumerate() {
            let odometry = Odometry {
                stamp: Stamp(t_ms * 1_000_000),
                pose: pose(0.0, 0.0, 0.0),
                twist: Twist::default(),
            };
            let arrivals = if k == 0 {
                std::slice::from_ref(&packet)
            } else {
                &[]
            };
            let input = TickInput {
                now: odometry.stamp,
                odometry: &odometry,
                scan: &scan,
                arrivals,
            };
            let base = naive.tick(&input).unwrap();
            let corrected = a2c2.tick(&input).unwrap();
            let residual = (corrected.dx_m - base.dx_m, corrected.dy_m - base.dy_m);
            assert!(
                residual.0.hypot(residual.1) > 1e-4,
                "the head changes the base: {residual:?}"
            );
            residuals.push(residual);
        }
        // Only the time-in-chunk feature changes between these ticks, and the head sees it.
        assert_ne!(residuals[0], residuals[1]);
        assert_eq!(a2c2.ticks_in_chunk, 2);
    }

    #[test]
    fn heads_for_another_feature_layout_are_refused() {
        let err = ResidualHead::from_path(FIXTURE_WRONG_DIM).unwrap_err();
        assert!(matches!(err, HeadError::FeatureDim { .. }), "{err}");
        assert!(err.to_string().contains("154"), "{err}");
        assert!(matches!(
            ResidualHead::from_path("/nonexistent.onnx"),
            Err(HeadError::Io { .. })
        ));
    }
}
