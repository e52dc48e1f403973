//! Observation v2: the 160-float policy input (DESIGN §4.3, extended).
//!
//! `[x1, y1, …, x5, y5]` (look-ahead points, metres, current ego frame), 144 LiDAR bins, then the robot's own
//! motion state `[vx, vy, ω, prev_dx, prev_dy, intent_age]` ([`MotionState`]). The bins are built from any
//! LaserScan geometry in the **base** frame so one policy serves any laser placement, and Collision Radius
//! Inflation (paper §V-D) lets a policy trained for a small robot serve a bigger one.
//!
//! v1 (154 floats, no motion state) could not tell a robot closing on an obstacle at 1 m/s from one creeping
//! at 0.2 m/s, nor a fresh intent from one a blackout left seconds old: the same picture asks for different
//! actions in each, and the rate-limited controller turns the same sub-goal into different motion.

use crate::controller::Twist;
use crate::intent::{LOOKAHEAD_POINTS, Lookahead};
use crate::math::Vector;
use crate::policy::Subgoal;
use crate::scan::{LaserScan, Reading, ScanError};
use std::f64::consts::{PI, TAU};

/// Version of this layout, stored in the model as `asyncshield.obs_version`.
pub const OBS_VERSION: u32 = 2;
/// Number of LiDAR bins.
pub const LIDAR_BINS: usize = 144;
/// Floats taken by the look-ahead points.
pub const WAYPOINT_FLOATS: usize = 2 * LOOKAHEAD_POINTS;
/// Floats taken by the motion state.
pub const MOTION_FLOATS: usize = 6;
/// Total observation length.
pub const OBS_LEN: usize = WAYPOINT_FLOATS + LIDAR_BINS + MOTION_FLOATS;
/// Intent ages are clipped to this, s: beyond it every intent is simply "old" (the daemon's default intent
/// timeout is shorter).
pub const INTENT_AGE_MAX_S: f64 = 5.0;
/// Angular width of one bin, radians.
pub const BIN_WIDTH_RAD: f64 = TAU / LIDAR_BINS as f64;

/// The policy input.
pub type Observation = [f32; OBS_LEN];
/// The LiDAR part of the observation.
pub type LidarBins = [f32; LIDAR_BINS];

/// What a bin holds when no beam says anything about it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UnobservedBin {
    /// Free up to `lidar_max_range_m` (the training distribution).
    MaxRange,
    /// Blocked: conservative for lasers with a partial field of view.
    Zero,
}

/// LiDAR binning knobs.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObservationConfig {
    /// Bins are clipped to `[0, lidar_max_range_m]`; must match the model's `asyncshield.lidar_max_range_m`.
    pub lidar_max_range_m: f64,
    /// Collision Radius Inflation: `robot_radius − trained_radius`, subtracted from every distance.
    /// Negative values (a smaller robot) are allowed.
    pub inflation_m: f64,
    /// Value of bins without any valid beam (outside the field of view, or only NaN / below-minimum
    /// readings). Bins whose beams all report "nothing" are `lidar_max_range_m` regardless.
    pub unobserved_bin: UnobservedBin,
}

impl Default for ObservationConfig {
    fn default() -> Self {
        Self {
            lidar_max_range_m: 5.0,
            inflation_m: 0.0,
            unobserved_bin: UnobservedBin::MaxRange,
        }
    }
}

impl ObservationConfig {
    /// The inflation for a robot of `robot_radius_m` running a policy trained at `trained_radius_m`.
    pub fn with_inflation_for(self, robot_radius_m: f64, trained_radius_m: f64) -> Self {
        Self {
            inflation_m: robot_radius_m - trained_radius_m,
            ..self
        }
    }
}

/// Index of the bin containing heading `heading_rad` (base frame), for headings in `[-π, π]`.
/// Bin `k` covers `[-π + kΔ, -π + (k+1)Δ)`; `+π` is the same direction as `-π`, so it lands in bin 0.
pub fn bin_index(heading_rad: f64) -> usize {
    let k = ((heading_rad + PI) / BIN_WIDTH_RAD).floor();
    // The modulo folds +π (k = 144) onto bin 0; the clamp guards rounding just below -π.
    (k.max(0.0) as usize) % LIDAR_BINS
}

/// How far from a bin edge a beam's nominal angle must be for [`clear_bin`] to decide its bin, radians.
///
/// A return's `atan2` heading differs from its beam's nominal angle only by rounding: the direction
/// recurrence of [`LaserScan::beams_in_base`] (< 1e-12 rad), the product with the range and `atan2` itself
/// (a few ulps), all far below this margin.
const EDGE_MARGIN_RAD: f64 = 1e-9;

/// The bin of every heading within [`EDGE_MARGIN_RAD`] of `angle_rad` (wrapped like [`bin_index`]), or `None`
/// when a bin edge is that close or the angle is too large for the margin to cover its rounding.
fn clear_bin(angle_rad: f64) -> Option<usize> {
    let q = (angle_rad + PI) / BIN_WIDTH_RAD;
    let k = q.floor();
    let margin = EDGE_MARGIN_RAD / BIN_WIDTH_RAD;
    (angle_rad.abs() <= 4.0 * TAU && q - k > margin && k + 1.0 - q > margin)
        .then(|| (k as i64).rem_euclid(LIDAR_BINS as i64) as usize)
}

/// Min-pools a scan into 144 bins by heading in the base frame (DESIGN §4.3).
///
/// Each return is placed at its base-frame point; its bin value is the point's distance from the base
/// origin minus the inflation, clipped to `[0, r_max]`. A caller that bins scan after scan of one laser keeps
/// a [`LidarBinner`] instead, which gives the same bins without recomputing the beams' geometry.
///
/// # Errors
/// [`ScanError`] when the scan geometry is inconsistent; `out` is untouched.
pub fn lidar_bins(
    scan: &LaserScan<'_>,
    config: &ObservationConfig,
    out: &mut LidarBins,
) -> Result<(), ScanError> {
    LidarBinner::default().bins(scan, config, out)
}

/// [`lidar_bins`] for a stream of scans: it keeps what depends only on the scan's geometry (each beam's
/// base-frame direction and, away from bin edges, its bin) and recomputes it only when the geometry changes,
/// so its bins are exactly those of [`lidar_bins`].
#[derive(Debug, Clone, Default)]
pub struct LidarBinner {
    /// The geometry `beams` was computed for.
    geometry: Option<BeamGeometry>,
    beams: Vec<Beam>,
}

/// What a beam's direction and nominal bin depend on, compared bit for bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct BeamGeometry {
    angle_min: u32,
    angle_increment: u32,
    beams: usize,
    /// Mount translation x, y and rotation re, im.
    mount: [u64; 4],
}

impl BeamGeometry {
    fn of(scan: &LaserScan<'_>) -> Self {
        let (t, r) = (scan.mount.translation.vector, scan.mount.rotation);
        Self {
            angle_min: scan.angle_min_rad.to_bits(),
            angle_increment: scan.angle_increment_rad.to_bits(),
            beams: scan.ranges.len(),
            mount: [t.x.to_bits(), t.y.to_bits(), r.re.to_bits(), r.im.to_bits()],
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Beam {
    /// Unit direction in the base frame.
    direction: Vector,
    /// The bin of every return on this beam, when the laser sits at the base origin and the beam's nominal
    /// angle is clear of a bin edge ([`clear_bin`]); otherwise `atan2` of the return decides.
    bin: Option<usize>,
}

impl LidarBinner {
    /// Min-pools `scan` into `out` exactly as [`lidar_bins`] does.
    ///
    /// # Errors
    /// [`ScanError`] when the scan geometry is inconsistent; `out` and the kept geometry are untouched.
    pub fn bins(
        &mut self,
        scan: &LaserScan<'_>,
        config: &ObservationConfig,
        out: &mut LidarBins,
    ) -> Result<(), ScanError> {
        scan.validate()?;
        let geometry = BeamGeometry::of(scan);
        if self.geometry != Some(geometry) {
            self.learn(scan);
            self.geometry = Some(geometry);
        }
        // f64::INFINITY = "some beam saw nothing", NaN = "no valid beam yet".
        let mut nearest = [f64::NAN; LIDAR_BINS];
        let origin = scan.mount.translation.vector;
        for (&range, beam) in scan.ranges.iter().zip(&self.beams) {
            let (distance, point, bin) = match scan.classify(range) {
                Reading::Invalid => continue,
                Reading::Nothing => (f64::INFINITY, beam.direction, beam.bin),
                Reading::Hit(range) => {
                    let point = origin + beam.direction * range;
                    (point.norm(), point, beam.bin.filter(|_| range > 0.0))
                }
            };
            // atan2 is already in [-π, π].
            let index = bin.unwrap_or_else(|| bin_index(point.y.atan2(point.x)));
            let bin = &mut nearest[index];
            if bin.is_nan() || distance < *bin {
                *bin = distance;
            }
        }
        let r_max = config.lidar_max_range_m;
        let unobserved = match config.unobserved_bin {
            UnobservedBin::MaxRange => r_max,
            UnobservedBin::Zero => 0.0,
        };
        for (value, distance) in out.iter_mut().zip(nearest) {
            let metres = if distance.is_nan() {
                unobserved
            } else {
                (distance - config.inflation_m).clamp(0.0, r_max)
            };
            *value = metres as f32;
        }
        Ok(())
    }

    /// Recomputes every beam of `scan`'s (validated) geometry.
    fn learn(&mut self, scan: &LaserScan<'_>) {
        let origin = scan.mount.translation.vector;
        // With the laser at the base origin every return lies on its beam, so the beam's nominal angle gives
        // the bin wherever it is clear of a bin edge and `atan2` is only needed near one.
        let centred = origin.x == 0.0 && origin.y == 0.0;
        let start_rad = scan.mount.rotation.angle() + f64::from(scan.angle_min_rad);
        let step_rad = f64::from(scan.angle_increment_rad);
        self.beams.clear();
        self.beams
            .extend(scan.beams_in_base().enumerate().map(|(i, (direction, _))| {
                Beam {
                    direction,
                    bin: centred
                        .then(|| clear_bin(start_rad + step_rad * i as f64))
                        .flatten(),
                }
            }));
    }
}

/// The robot's own motion in the observation: what it is doing, what it was last told, how old its plan is.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotionState {
    /// Measured body velocity (odometry twist, base frame).
    pub twist: Twist,
    /// The sub-goal the policy returned on the previous tick (zero before the first and after a stop).
    pub previous_subgoal: Subgoal,
    /// Age of the intent in force, `now − t_a` on the robot clock, s (0 without one); clipped to
    /// `[0, INTENT_AGE_MAX_S]` when assembled.
    pub intent_age_s: f64,
}

/// Assembles the observation from the look-ahead points, the bins and the motion state. Non-finite motion
/// values become 0 (the policy refuses non-finite observations; a glitching odometry twist must not stop the
/// robot's adapter).
pub fn observation(lookahead: &Lookahead, bins: &LidarBins, motion: &MotionState) -> Observation {
    let mut obs = [0.0f32; OBS_LEN];
    for (pair, point) in obs[..WAYPOINT_FLOATS]
        .chunks_exact_mut(2)
        .zip(&lookahead.points)
    {
        pair[0] = point.x as f32;
        pair[1] = point.y as f32;
    }
    obs[WAYPOINT_FLOATS..WAYPOINT_FLOATS + LIDAR_BINS].copy_from_slice(bins);
    let finite = |v: f64| if v.is_finite() { v as f32 } else { 0.0 };
    let age_s = if motion.intent_age_s.is_finite() {
        motion.intent_age_s.clamp(0.0, INTENT_AGE_MAX_S)
    } else {
        INTENT_AGE_MAX_S
    };
    obs[WAYPOINT_FLOATS + LIDAR_BINS..].copy_from_slice(&[
        finite(motion.twist.vx_mps),
        finite(motion.twist.vy_mps),
        finite(motion.twist.omega_radps),
        finite(motion.previous_subgoal.dx_m),
        finite(motion.previous_subgoal.dy_m),
        age_s as f32,
    ]);
    obs
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{Point, pose};
    use crate::scan::tests::full_scan;
    use approx::assert_relative_eq;

    fn bins_of(scan: &LaserScan<'_>, config: &ObservationConfig) -> LidarBins {
        let mut out = [f32::NAN; LIDAR_BINS];
        lidar_bins(scan, config, &mut out).unwrap();
        out
    }

    #[test]
    fn bin_boundaries_are_half_open_and_pi_wraps_to_bin_zero() {
        assert_eq!(bin_index(-PI), 0);
        assert_eq!(bin_index(-PI + BIN_WIDTH_RAD * 0.999), 0);
        assert_eq!(bin_index(-PI + BIN_WIDTH_RAD * 1.001), 1);
        assert_eq!(bin_index(0.0), 72);
        assert_eq!(bin_index(-1e-12), 71);
        assert_eq!(bin_index(PI - 1e-9), 143);
        assert_eq!(bin_index(PI), 0);
    }

    #[test]
    fn a_144_beam_scan_aligned_with_bins_maps_one_to_one() {
        // Beam k at -π + (k + 0.5)Δ: the centre of bin k.
        let ranges: Vec<f32> = (0..LIDAR_BINS).map(|k| 0.5 + 0.01 * k as f32).collect();
        let mut scan = full_scan(&ranges);
        scan.angle_min_rad += (BIN_WIDTH_RAD / 2.0) as f32;
        scan.angle_max_rad += (BIN_WIDTH_RAD / 2.0) as f32;
        let bins = bins_of(&scan, &ObservationConfig::default());
        for (k, value) in bins.iter().enumerate() {
            assert_relative_eq!(*value, ranges[k], epsilon = 1e-6);
        }
    }

    /// The trainer's mirror-symmetric actor (training/asyncshield_train/networks.py) relies on reflection
    /// about the x axis (heading θ → −θ) mapping bin k to bin 143 − k.
    #[test]
    fn binning_commutes_with_reflection() {
        let n = 1000;
        // Ranges growing with the beam's heading: a scan that is not its own mirror image.
        let ranges: Vec<f32> = (0..n).map(|i| 0.5 + 0.004 * i as f32).collect();
        let mut scan = full_scan(&ranges);
        scan.angle_min_rad += 0.0013;
        scan.angle_max_rad += 0.0013;
        let reversed: Vec<f32> = ranges.iter().rev().copied().collect();
        let mirrored = LaserScan {
            angle_min_rad: -scan.angle_max_rad,
            angle_max_rad: -scan.angle_min_rad,
            ranges: &reversed,
            ..scan
        };
        let config = ObservationConfig::default();
        let (bins, mirrored_bins) = (bins_of(&scan, &config), bins_of(&mirrored, &config));
        assert!(bins.iter().any(|&b| b < 1.0) && bins.iter().any(|&b| b > 3.0));
        for k in 0..LIDAR_BINS {
            assert_eq!(mirrored_bins[k], bins[LIDAR_BINS - 1 - k], "bin {k}");
        }
    }

    #[test]
    fn beams_on_bin_boundaries_land_in_exactly_one_bin() {
        // Heading 0 is exactly representable and opens bin 72.
        let one = [1.0f32];
        let at = |angle: f32| LaserScan {
            angle_min_rad: angle,
            angle_max_rad: angle,
            ..full_scan(&one)
        };
        let bins = bins_of(&at(0.0), &ObservationConfig::default());
        assert_eq!(bins[72], 1.0);
        assert_eq!(bins.iter().filter(|&&v| v < 5.0).count(), 1);
        // Every other boundary, as close as f32 gets: exactly one bin, the one the f32 heading lies in,
        // which is the boundary's upper or lower neighbour.
        for k in 0..LIDAR_BINS {
            let angle = (-PI + k as f64 * BIN_WIDTH_RAD) as f32;
            let bins = bins_of(&at(angle), &ObservationConfig::default());
            let hit: Vec<usize> = (0..LIDAR_BINS).filter(|&b| bins[b] < 5.0).collect();
            assert_eq!(
                hit,
                vec![bin_index(crate::math::normalize_yaw(f64::from(angle)))],
                "boundary {k}"
            );
            assert!(
                hit[0] == k || hit[0] == (k + LIDAR_BINS - 1) % LIDAR_BINS,
                "boundary {k} → bin {}",
                hit[0]
            );
        }
    }

    /// `lidar_bins` as it was before the `clear_bin` shortcut: `atan2` for every beam.
    fn atan2_bins(scan: &LaserScan<'_>, config: &ObservationConfig) -> LidarBins {
        let mut nearest = [f64::NAN; LIDAR_BINS];
        let origin = scan.mount.translation.vector;
        for (direction, reading) in scan.beams_in_base() {
            let (distance, heading) = match reading {
                Reading::Invalid => continue,
                Reading::Nothing => (f64::INFINITY, direction.y.atan2(direction.x)),
                Reading::Hit(range) => {
                    let point = origin + direction * range;
                    (point.norm(), point.y.atan2(point.x))
                }
            };
            let bin = &mut nearest[bin_index(heading)];
            if bin.is_nan() || distance < *bin {
                *bin = distance;
            }
        }
        nearest.map(|d| {
            if d.is_nan() {
                config.lidar_max_range_m as f32
            } else {
                (d - config.inflation_m).clamp(0.0, config.lidar_max_range_m) as f32
            }
        })
    }

    #[test]
    fn bins_match_atan2_binning_bit_for_bit() {
        // splitmix64 as a dependency-free generator of scan geometries and readings.
        let mut state = 7u64;
        let mut next = move || {
            state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        };
        let config = ObservationConfig::default();
        // One binner for every case: its kept geometry changes from case to case, is reused within one, and
        // must survive the refused scans in between.
        let mut binner = LidarBinner::default();
        let mut checked = 0;
        for case in 0..400 {
            let beams = [144, 360, 1081, 7][case % 4];
            let ranges: Vec<f32> = (0..beams)
                .map(|_| match (next() * 12.0) as u32 {
                    0 => f32::NAN,
                    1 => f32::INFINITY,
                    2 => f32::NEG_INFINITY,
                    3 => 0.0,
                    _ => (next() * 12.0) as f32,
                })
                .collect();
            let increment = if case % 3 == 0 {
                BIN_WIDTH_RAD as f32
            } else {
                (next() * 0.05) as f32 + 1e-4
            };
            let angle_min = if case % 5 == 0 {
                (-PI + BIN_WIDTH_RAD / 2.0) as f32
            } else {
                ((next() - 0.5) * 4.0 * PI) as f32
            };
            let (x, y) = if case % 2 == 0 {
                (0.0, 0.0)
            } else {
                (next() - 0.5, next() - 0.5)
            };
            let yaw = if case % 7 == 0 {
                0.0
            } else {
                (next() - 0.5) * TAU
            };
            let scan = LaserScan {
                angle_min_rad: angle_min,
                angle_max_rad: angle_min + increment * (beams - 1) as f32,
                angle_increment_rad: increment,
                range_min_m: if case % 6 == 0 { 0.0 } else { 0.1 },
                range_max_m: 10.0,
                ranges: &ranges,
                mount: pose(x, y, yaw),
            };
            if scan.validate().is_err() {
                let mut out = [f32::NAN; LIDAR_BINS];
                assert!(binner.bins(&scan, &config, &mut out).is_err());
                assert!(
                    out.iter().all(|v| v.is_nan()),
                    "case {case}: output touched"
                );
                continue;
            }
            let fast = bins_of(&scan, &config);
            assert_eq!(
                fast.map(f32::to_bits),
                atan2_bins(&scan, &config).map(f32::to_bits),
                "case {case}"
            );
            // The same laser's next scan (other readings) through the kept geometry, this one again, then
            // the laser turned and moved: each changes only what the binner must notice.
            let reversed: Vec<f32> = ranges.iter().rev().copied().collect();
            let next_scan = LaserScan {
                ranges: &reversed,
                ..scan
            };
            let turned = LaserScan {
                mount: pose(x, y, yaw + 0.3),
                ..scan
            };
            let moved = LaserScan {
                mount: pose(x + 0.2, y, yaw + 0.3),
                ..scan
            };
            for (variant, scan) in [&next_scan, &scan, &turned, &moved].into_iter().enumerate() {
                let mut kept = [f32::NAN; LIDAR_BINS];
                binner.bins(scan, &config, &mut kept).unwrap();
                assert_eq!(
                    kept.map(f32::to_bits),
                    atan2_bins(scan, &config).map(f32::to_bits),
                    "case {case}, variant {variant}"
                );
            }
            checked += 1;
        }
        assert!(checked > 300, "only {checked} valid scans");
    }

    #[test]
    fn min_pooling_and_ros_special_values() {
        // 360 beams, beam i at -π + i°; bin k covers [2.5k°, 2.5(k+1)°) from -π.
        let mut ranges = vec![f32::INFINITY; 360];
        ranges[1] = 3.0; // bin 0
        ranges[2] = 2.0; // bin 0, nearer: wins
        ranges[11] = 0.05; // bin 4: below range_min, ignored; its other beams say "nothing"
        ranges[21] = f32::NEG_INFINITY; // bin 8: closer than range_min = 0.1
        ranges[31] = f32::NAN; // bin 12: NaN ignored, the +inf beams make it free
        ranges[101] = 50.0; // bin 40: above range_max, nothing
        let scan = LaserScan {
            angle_increment_rad: 1f32.to_radians(),
            ..full_scan(&ranges)
        };
        let bins = bins_of(&scan, &ObservationConfig::default());
        assert_relative_eq!(bins[0], 2.0, epsilon = 1e-6);
        assert_relative_eq!(bins[4], 5.0);
        assert_relative_eq!(bins[8], 0.1, epsilon = 1e-6);
        assert_relative_eq!(bins[12], 5.0);
        assert_relative_eq!(bins[40], 5.0);
        assert_eq!(bins.iter().filter(|&&v| v < 5.0).count(), 2);
        // A bin whose only beams are NaN is unobserved, not free.
        let mut ranges = vec![1.0f32; 360];
        for r in &mut ranges[43..=45] {
            *r = f32::NAN;
        }
        let scan = LaserScan {
            angle_increment_rad: 1f32.to_radians(),
            ..full_scan(&ranges)
        };
        let conservative = ObservationConfig {
            unobserved_bin: UnobservedBin::Zero,
            ..Default::default()
        };
        let bins = bins_of(&scan, &conservative);
        assert_eq!(bins[16], 1.0);
        assert_eq!(bins[17], 0.0);
    }

    #[test]
    fn partial_field_of_view_270_degrees_and_unobserved_policy() {
        // 270° scan, forward-facing: headings in [-135°, 135°]; the 90° behind is unobserved.
        let ranges = vec![1.0f32; 1081];
        let inc = 270f32.to_radians() / 1080.0;
        let scan = LaserScan {
            angle_min_rad: -135f32.to_radians(),
            angle_max_rad: 135f32.to_radians(),
            angle_increment_rad: inc,
            ..full_scan(&ranges)
        };
        let behind = bin_index(PI - 0.01);
        let ahead = bin_index(0.0);
        let default = bins_of(&scan, &ObservationConfig::default());
        assert_relative_eq!(default[ahead], 1.0);
        assert_relative_eq!(default[behind], 5.0);
        let conservative = bins_of(
            &scan,
            &ObservationConfig {
                unobserved_bin: UnobservedBin::Zero,
                ..Default::default()
            },
        );
        assert_relative_eq!(conservative[ahead], 1.0);
        assert_eq!(conservative[behind], 0.0);
        let covered = default.iter().filter(|&&v| v == 1.0).count();
        // 270° of 360° → 108 of 144 bins (boundary bins included).
        assert!((108..=110).contains(&covered), "{covered}");
    }

    #[test]
    fn backwards_offset_laser_is_binned_in_the_base_frame() {
        // Laser 0.3 m behind the base, facing backwards, 36 beams every 10° from laser angle 0.
        let mut ranges = vec![f32::INFINITY; 36];
        ranges[1] = 1.0; // laser 10° → base heading 190°
        ranges[9] = 1.0; // laser 90° (its left) → the base's right: point (-0.3, -1.0)
        let increment = 10f32.to_radians();
        let scan = LaserScan {
            angle_min_rad: 0.0,
            angle_max_rad: 35.0 * increment,
            angle_increment_rad: increment,
            mount: pose(-0.3, 0.0, PI),
            ..full_scan(&ranges)
        };
        let bins = bins_of(&scan, &ObservationConfig::default());
        let beam = 190f64.to_radians();
        let behind = Point::new(-0.3 + beam.cos(), beam.sin());
        assert_relative_eq!(
            bins[bin_index(behind.y.atan2(behind.x))],
            behind.coords.norm() as f32,
            epsilon = 1e-5
        );
        let side = bin_index((-1.0f64).atan2(-0.3));
        assert_relative_eq!(bins[side], 0.3f64.hypot(1.0) as f32, epsilon = 1e-5);
        assert_eq!(bins.iter().filter(|&&v| v < 5.0).count(), 2);
    }

    #[test]
    fn a_1080_beam_scan_matches_the_360_beam_scan_of_the_same_circle() {
        let round = |n: usize| {
            let ranges = vec![2.0f32; n];
            bins_of(&full_scan(&ranges), &ObservationConfig::default())
        };
        assert_eq!(round(360), [2.0; LIDAR_BINS]);
        assert_eq!(round(1080), [2.0; LIDAR_BINS]);
    }

    #[test]
    fn inflation_subtracts_and_clamps_at_zero() {
        let mut ranges = vec![f32::INFINITY; 360];
        ranges[1] = 0.2; // bin 0
        ranges[91] = 1.0; // heading -89°
        let scan = LaserScan {
            angle_increment_rad: 1f32.to_radians(),
            ..full_scan(&ranges)
        };
        let config = ObservationConfig::default().with_inflation_for(0.55, 0.25);
        let bins = bins_of(&scan, &config);
        assert_eq!(bins[0], 0.0);
        assert_relative_eq!(bins[bin_index(-89f64.to_radians())], 0.7, epsilon = 1e-6);
        assert_relative_eq!(bins[72], 5.0);
    }

    #[test]
    fn mismatched_scan_leaves_output_untouched() {
        let ranges = vec![1.0f32; 100];
        let scan = LaserScan {
            angle_increment_rad: 1f32.to_radians(),
            ..full_scan(&ranges)
        };
        let mut out = [7.0f32; LIDAR_BINS];
        assert!(matches!(
            lidar_bins(&scan, &ObservationConfig::default(), &mut out),
            Err(ScanError::LengthMismatch { .. })
        ));
        assert_eq!(out, [7.0; LIDAR_BINS]);
    }

    #[test]
    fn observation_layout_is_points_then_bins_then_motion() {
        let points = std::array::from_fn(|i| Point::new(i as f64, -(i as f64)));
        let look = Lookahead {
            on_path: Point::origin(),
            points,
        };
        let bins = std::array::from_fn(|k| k as f32);
        let motion = MotionState {
            twist: Twist {
                vx_mps: 0.5,
                vy_mps: -0.25,
                omega_radps: f64::NAN,
            },
            previous_subgoal: Subgoal {
                dx_m: 0.75,
                dy_m: -0.5,
            },
            intent_age_s: 1.5,
        };
        let obs = observation(&look, &bins, &motion);
        assert_eq!(OBS_LEN, 160);
        assert_eq!(&obs[..4], &[0.0, -0.0, 1.0, -1.0]);
        assert_eq!(obs[8], 4.0);
        assert_eq!(obs[9], -4.0);
        assert_eq!(obs[10], 0.0);
        assert_eq!(obs[153], 143.0);
        assert_eq!(&obs[154..], &[0.5, -0.25, 0.0, 0.75, -0.5, 1.5]);
        let stale = MotionState {
            intent_age_s: 60.0,
            ..motion
        };
        assert_eq!(observation(&look, &bins, &stale)[159], 5.0);
        let unknown = MotionState {
            intent_age_s: f64::NAN,
            ..motion
        };
        assert_eq!(observation(&look, &bins, &unknown)[159], 5.0);
    }
}
