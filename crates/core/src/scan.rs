//! A borrowed view of a ROS `sensor_msgs/LaserScan` plus its mounting pose, and its hit points in the
//! base frame.
//!
//! Every LiDAR consumer (observation binning, the governor, DWA, the cost) needs the same two things: the
//! geometry validated once, and each beam classified by the ROS rules (REP 117). Doing it here keeps those
//! rules in one place.

use crate::math::{Point, Pose, Vector};

/// One LaserScan and where the laser sits on the robot.
#[derive(Debug, Clone, Copy)]
pub struct LaserScan<'a> {
    /// Angle of the first beam in the laser frame, radians.
    pub angle_min_rad: f32,
    /// Angle of the last beam in the laser frame, radians.
    pub angle_max_rad: f32,
    /// Angle between consecutive beams, radians (negative for clockwise scanners).
    pub angle_increment_rad: f32,
    /// Readings below this are invalid.
    pub range_min_m: f32,
    /// Readings above this mean "nothing within range".
    pub range_max_m: f32,
    /// One range per beam.
    pub ranges: &'a [f32],
    /// Pose of the laser frame in the robot base frame.
    pub mount: Pose,
}

/// Why a scan's geometry is unusable. Nothing is guessed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ScanError {
    /// An angle or range limit is NaN or infinite, or the mount pose is not finite.
    #[error("scan geometry has a non-finite field")]
    NonFiniteGeometry,
    /// The increment is zero or points away from `angle_max`.
    #[error(
        "angle increment {increment_rad} does not step from {angle_min_rad} to {angle_max_rad}"
    )]
    BadIncrement {
        /// `angle_min`.
        angle_min_rad: f32,
        /// `angle_max`.
        angle_max_rad: f32,
        /// `angle_increment`.
        increment_rad: f32,
    },
    /// `range_min` is negative or above `range_max`.
    #[error("range limits [{range_min_m}, {range_max_m}] are invalid")]
    BadRangeLimits {
        /// `range_min`.
        range_min_m: f32,
        /// `range_max`.
        range_max_m: f32,
    },
    /// The angles imply a different number of beams than `ranges` holds.
    #[error("angles imply {expected} beams but ranges has {actual}")]
    LengthMismatch {
        /// `round((angle_max − angle_min) / increment) + 1`.
        expected: usize,
        /// `ranges.len()`.
        actual: usize,
    },
    /// The scan has more beams than a full turn could hold at its increment (absurd size).
    #[error("scan has {beams} beams, more than {limit}")]
    TooManyBeams {
        /// Beams in the scan.
        beams: usize,
        /// The limit.
        limit: usize,
    },
}

/// Upper bound on beams per scan (a 0.01° scanner over 360° has 36 000).
pub const MAX_BEAMS: usize = 65_536;

/// A ROS range reading, classified (REP 117).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reading {
    /// A return at this range (metres from the laser). `-inf` ("closer than `range_min`") is reported as a
    /// return at `range_min`, the closest distance the sensor vouches for.
    Hit(f64),
    /// `+inf` or above `range_max`: nothing along the beam within range.
    Nothing,
    /// NaN or below `range_min`: no information.
    Invalid,
}

impl LaserScan<'_> {
    /// Checks the geometry and that `ranges` has exactly the number of beams the angles imply.
    ///
    /// # Errors
    /// [`ScanError`] naming what is inconsistent.
    pub fn validate(&self) -> Result<(), ScanError> {
        let fields = [
            self.angle_min_rad,
            self.angle_max_rad,
            self.angle_increment_rad,
            self.range_min_m,
            self.range_max_m,
        ];
        let mount_finite = self.mount.translation.vector.iter().all(|c| c.is_finite())
            && self.mount.rotation.re.is_finite()
            && self.mount.rotation.im.is_finite();
        if !fields.iter().all(|f| f.is_finite()) || !mount_finite {
            return Err(ScanError::NonFiniteGeometry);
        }
        if self.range_min_m < 0.0 || self.range_min_m > self.range_max_m {
            return Err(ScanError::BadRangeLimits {
                range_min_m: self.range_min_m,
                range_max_m: self.range_max_m,
            });
        }
        if self.ranges.len() > MAX_BEAMS {
            return Err(ScanError::TooManyBeams {
                beams: self.ranges.len(),
                limit: MAX_BEAMS,
            });
        }
        let span = f64::from(self.angle_max_rad) - f64::from(self.angle_min_rad);
        let increment = f64::from(self.angle_increment_rad);
        let steps = span / increment;
        let single_beam = span == 0.0;
        // `steps` is NaN or negative when the increment is zero or points the wrong way.
        let steps_ok = steps.is_finite() && steps > 0.0 && steps <= MAX_BEAMS as f64;
        if !single_beam && !steps_ok {
            return Err(ScanError::BadIncrement {
                angle_min_rad: self.angle_min_rad,
                angle_max_rad: self.angle_max_rad,
                increment_rad: self.angle_increment_rad,
            });
        }
        let expected = if single_beam {
            1
        } else {
            steps.round() as usize + 1
        };
        if expected != self.ranges.len() {
            return Err(ScanError::LengthMismatch {
                expected,
                actual: self.ranges.len(),
            });
        }
        Ok(())
    }

    /// Classifies one raw reading by the ROS rules.
    pub fn classify(&self, range_m: f32) -> Reading {
        if range_m.is_nan() {
            Reading::Invalid
        } else if range_m == f32::NEG_INFINITY {
            Reading::Hit(f64::from(self.range_min_m))
        } else if range_m > self.range_max_m {
            Reading::Nothing
        } else if range_m < self.range_min_m {
            Reading::Invalid
        } else {
            Reading::Hit(f64::from(range_m))
        }
    }

    /// Angle of beam `index` in the laser frame, radians.
    pub fn beam_angle_rad(&self, index: usize) -> f64 {
        f64::from(self.angle_min_rad) + f64::from(self.angle_increment_rad) * index as f64
    }

    /// Each beam's unit direction in the **base** frame with its reading. A return at range `r` is the base
    /// point `mount.translation + r · direction`. Call [`Self::validate`] first.
    ///
    /// Directions come from one rotation per beam instead of a `sin_cos` each (the hot loop of binning),
    /// re-seeded exactly every [`RESEED_BEAMS`] beams so rounding cannot accumulate.
    pub fn beams_in_base(&self) -> impl Iterator<Item = (Vector, Reading)> + '_ {
        let start_rad = self.mount.rotation.angle() + f64::from(self.angle_min_rad);
        let step_rad = f64::from(self.angle_increment_rad);
        let (step_sin, step_cos) = step_rad.sin_cos();
        let mut direction = Vector::zeros();
        self.ranges.iter().enumerate().map(move |(i, &range)| {
            direction = if i % RESEED_BEAMS == 0 {
                let (sin, cos) = (start_rad + step_rad * i as f64).sin_cos();
                Vector::new(cos, sin)
            } else {
                Vector::new(
                    direction.x * step_cos - direction.y * step_sin,
                    direction.x * step_sin + direction.y * step_cos,
                )
            };
            (direction, self.classify(range))
        })
    }

    /// Appends every return ([`Reading::Hit`]) as a point in the base frame to `out` (cleared first).
    /// Reuse `out` across ticks to avoid allocation.
    ///
    /// # Errors
    /// [`ScanError`] from [`Self::validate`]; `out` is then left empty.
    pub fn hit_points_in_base(&self, out: &mut Vec<Point>) -> Result<(), ScanError> {
        out.clear();
        self.validate()?;
        let origin = self.mount.translation.vector;
        out.extend(
            self.beams_in_base()
                .filter_map(|(direction, reading)| match reading {
                    Reading::Hit(r) => Some(Point::from(origin + direction * r)),
                    Reading::Nothing | Reading::Invalid => None,
                }),
        );
        Ok(())
    }
}

/// Beams between exact `sin_cos` evaluations in [`LaserScan::beams_in_base`] (direction error stays
/// below 1e-12; tested over 36 000 beams).
pub const RESEED_BEAMS: usize = 64;

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::math::pose;
    use approx::assert_relative_eq;
    use std::f32::consts::PI;

    pub(crate) fn full_scan(ranges: &[f32]) -> LaserScan<'_> {
        let n = ranges.len() as f32;
        LaserScan {
            angle_min_rad: -PI,
            angle_max_rad: -PI + 2.0 * PI * (n - 1.0) / n,
            angle_increment_rad: 2.0 * PI / n,
            range_min_m: 0.1,
            range_max_m: 10.0,
            ranges,
            mount: Pose::identity(),
        }
    }

    #[test]
    fn beam_counts_for_common_scanners_validate() {
        for n in [360, 1080, 1] {
            let ranges = vec![1.0; n];
            let scan = if n == 1 {
                LaserScan {
                    angle_min_rad: 0.0,
                    angle_max_rad: 0.0,
                    ..full_scan(&ranges)
                }
            } else {
                full_scan(&ranges)
            };
            scan.validate().unwrap();
        }
        // 270° Hokuyo-style, 1081 beams, clockwise variant too.
        let ranges = vec![1.0; 1081];
        let inc = (270f32).to_radians() / 1080.0;
        let ccw = LaserScan {
            angle_min_rad: -(135f32).to_radians(),
            angle_max_rad: (135f32).to_radians(),
            angle_increment_rad: inc,
            ..full_scan(&ranges)
        };
        ccw.validate().unwrap();
        let cw = LaserScan {
            angle_min_rad: ccw.angle_max_rad,
            angle_max_rad: ccw.angle_min_rad,
            angle_increment_rad: -inc,
            ..ccw
        };
        cw.validate().unwrap();
    }

    #[test]
    fn mismatched_lengths_and_bad_geometry_are_errors() {
        let ranges = vec![1.0; 359];
        let mut scan = full_scan(&ranges);
        scan.angle_increment_rad = 2.0 * PI / 360.0;
        scan.angle_max_rad = -PI + 359.0 * scan.angle_increment_rad;
        assert_eq!(
            scan.validate(),
            Err(ScanError::LengthMismatch {
                expected: 360,
                actual: 359
            })
        );
        let mut points = vec![Point::origin()];
        assert!(scan.hit_points_in_base(&mut points).is_err());
        assert!(points.is_empty());

        let ranges = vec![1.0; 360];
        let good = full_scan(&ranges);
        assert!(matches!(
            LaserScan {
                angle_increment_rad: 0.0,
                ..good
            }
            .validate(),
            Err(ScanError::BadIncrement { .. })
        ));
        assert!(matches!(
            LaserScan {
                angle_increment_rad: -good.angle_increment_rad,
                ..good
            }
            .validate(),
            Err(ScanError::BadIncrement { .. })
        ));
        assert_eq!(
            LaserScan {
                angle_min_rad: f32::NAN,
                ..good
            }
            .validate(),
            Err(ScanError::NonFiniteGeometry)
        );
        assert!(matches!(
            LaserScan {
                range_min_m: 20.0,
                ..good
            }
            .validate(),
            Err(ScanError::BadRangeLimits { .. })
        ));
    }

    #[test]
    fn readings_follow_ros_rules() {
        let ranges = [1.0];
        let scan = LaserScan {
            angle_min_rad: 0.0,
            angle_max_rad: 0.0,
            ..full_scan(&ranges)
        };
        assert_eq!(scan.classify(f32::NAN), Reading::Invalid);
        assert_eq!(scan.classify(0.05), Reading::Invalid);
        assert_eq!(scan.classify(f32::INFINITY), Reading::Nothing);
        assert_eq!(scan.classify(10.5), Reading::Nothing);
        assert_eq!(
            scan.classify(f32::NEG_INFINITY),
            Reading::Hit(f64::from(0.1f32))
        );
        assert_eq!(scan.classify(10.0), Reading::Hit(10.0));
    }

    #[test]
    fn beam_directions_match_exact_trigonometry_over_a_long_scan() {
        let ranges = vec![1.0f32; 36_000];
        let increment = 0.01f32.to_radians();
        let scan = LaserScan {
            angle_min_rad: -PI,
            angle_max_rad: -PI + increment * 35_999.0,
            angle_increment_rad: increment,
            mount: pose(0.0, 0.0, 0.3),
            ..full_scan(&ranges)
        };
        scan.validate().unwrap();
        for (i, (direction, _)) in scan.beams_in_base().enumerate() {
            let angle = 0.3 + scan.beam_angle_rad(i);
            assert!(
                (direction.x - angle.cos()).abs() < 1e-12
                    && (direction.y - angle.sin()).abs() < 1e-12,
                "beam {i}"
            );
        }
    }

    #[test]
    fn hit_points_apply_a_backwards_offset_mount() {
        // Laser 0.3 m behind the base origin, facing backwards: a 1 m return straight ahead of the laser
        // is 1.3 m behind the base; one at +90° (laser left) is the base's right.
        let ranges = [1.0, 1.0];
        let scan = LaserScan {
            angle_min_rad: 0.0,
            angle_max_rad: PI / 2.0,
            angle_increment_rad: PI / 2.0,
            mount: pose(-0.3, 0.0, std::f64::consts::PI),
            ..full_scan(&ranges)
        };
        let mut points = Vec::new();
        scan.hit_points_in_base(&mut points).unwrap();
        assert_relative_eq!(points[0], Point::new(-1.3, 0.0), epsilon = 1e-6);
        assert_relative_eq!(points[1], Point::new(-0.3, -1.0), epsilon = 1e-6);
    }
}
