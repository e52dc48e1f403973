//! Robot-clock time stamps and signed durations.
//!
//! Odometry, LiDAR and the waypoint packet's anchor (echoed by the cloud) are all stamped on the robot
//! clock, so the core never needs clock sync and never reads a clock: callers pass stamps in. Nanoseconds in
//! an `i64`, like ROS `builtin_interfaces/Time`, keep arithmetic exact.

use std::fmt;
use std::ops::{Add, Neg, Sub};

const NANOS_PER_SEC: i64 = 1_000_000_000;

/// A robot-clock instant in nanoseconds.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    PartialOrd,
    Ord,
    Hash,
    Default,
    serde::Serialize,
    serde::Deserialize,
)]
#[serde(transparent)]
pub struct Stamp(pub i64);

/// A signed difference between two [`Stamp`]s, in nanoseconds.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    PartialOrd,
    Ord,
    Hash,
    Default,
    serde::Serialize,
    serde::Deserialize,
)]
#[serde(transparent)]
pub struct StampDelta(pub i64);

/// Why a ROS time could not be converted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum StampError {
    /// `nanosec` must be below 10⁹ (ROS `builtin_interfaces` invariant).
    #[error("nanosec {0} is not below 1e9")]
    NanosecOutOfRange(u32),
    /// The value does not fit the target representation.
    #[error("time out of range")]
    OutOfRange,
}

impl Stamp {
    /// Builds a stamp from ROS `builtin_interfaces/Time` fields.
    ///
    /// # Errors
    /// [`StampError::NanosecOutOfRange`] when `nanosec ≥ 10⁹`.
    pub fn from_ros(sec: i32, nanosec: u32) -> Result<Self, StampError> {
        if i64::from(nanosec) >= NANOS_PER_SEC {
            return Err(StampError::NanosecOutOfRange(nanosec));
        }
        Ok(Self(i64::from(sec) * NANOS_PER_SEC + i64::from(nanosec)))
    }

    /// The ROS `(sec, nanosec)` fields of this stamp (`nanosec` in `[0, 10⁹)`, `sec` floored).
    ///
    /// # Errors
    /// [`StampError::OutOfRange`] when the seconds do not fit an `i32` (beyond the year 2038).
    pub fn to_ros(self) -> Result<(i32, u32), StampError> {
        let sec =
            i32::try_from(self.0.div_euclid(NANOS_PER_SEC)).map_err(|_| StampError::OutOfRange)?;
        // rem_euclid of a positive modulus is in [0, 1e9), which fits u32.
        let nanosec = self.0.rem_euclid(NANOS_PER_SEC) as u32;
        Ok((sec, nanosec))
    }

    /// Builds a stamp from seconds (rounded to the nearest nanosecond, saturating).
    pub fn from_secs_f64(secs: f64) -> Self {
        Self(secs_to_nanos(secs))
    }

    /// This stamp in seconds.
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 / NANOS_PER_SEC as f64
    }

    /// Nanoseconds since the robot clock's epoch.
    pub fn nanos(self) -> i64 {
        self.0
    }
}

impl StampDelta {
    /// Zero length.
    pub const ZERO: Self = Self(0);

    /// From seconds (rounded to the nearest nanosecond, saturating).
    pub fn from_secs_f64(secs: f64) -> Self {
        Self(secs_to_nanos(secs))
    }

    /// From milliseconds.
    pub const fn from_millis(ms: i64) -> Self {
        Self(ms.saturating_mul(1_000_000))
    }

    /// From whole seconds.
    pub const fn from_secs(secs: i64) -> Self {
        Self(secs.saturating_mul(NANOS_PER_SEC))
    }

    /// This duration in seconds.
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 / NANOS_PER_SEC as f64
    }

    /// Length in nanoseconds.
    pub fn nanos(self) -> i64 {
        self.0
    }

    /// Builds a duration from ROS `builtin_interfaces/Duration` fields.
    ///
    /// # Errors
    /// [`StampError::NanosecOutOfRange`] when `nanosec ≥ 10⁹`.
    pub fn from_ros(sec: i32, nanosec: u32) -> Result<Self, StampError> {
        Stamp::from_ros(sec, nanosec).map(|s| Self(s.0))
    }
}

fn secs_to_nanos(secs: f64) -> i64 {
    // `as` saturates out-of-range values (and maps NaN to 0); callers validate non-finite input.
    (secs * NANOS_PER_SEC as f64).round() as i64
}

impl Sub for Stamp {
    type Output = StampDelta;
    fn sub(self, rhs: Self) -> StampDelta {
        StampDelta(self.0.saturating_sub(rhs.0))
    }
}

impl Add<StampDelta> for Stamp {
    type Output = Stamp;
    fn add(self, rhs: StampDelta) -> Stamp {
        Stamp(self.0.saturating_add(rhs.0))
    }
}

impl Sub<StampDelta> for Stamp {
    type Output = Stamp;
    fn sub(self, rhs: StampDelta) -> Stamp {
        Stamp(self.0.saturating_sub(rhs.0))
    }
}

impl Add for StampDelta {
    type Output = StampDelta;
    fn add(self, rhs: Self) -> Self {
        Self(self.0.saturating_add(rhs.0))
    }
}

impl Sub for StampDelta {
    type Output = StampDelta;
    fn sub(self, rhs: Self) -> Self {
        Self(self.0.saturating_sub(rhs.0))
    }
}

impl Neg for StampDelta {
    type Output = StampDelta;
    fn neg(self) -> Self {
        Self(self.0.saturating_neg())
    }
}

impl fmt::Display for Stamp {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let sign = if self.0 < 0 { "-" } else { "" };
        let abs = self.0.unsigned_abs();
        let per_sec = NANOS_PER_SEC as u64;
        write!(f, "{sign}{}.{:09}s", abs / per_sec, abs % per_sec)
    }
}

impl fmt::Display for StampDelta {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:.3} ms", self.0 as f64 / 1e6)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ros_round_trip_including_negative_times() {
        for (sec, nanosec) in [
            (0, 0),
            (1, 999_999_999),
            (-1, 5),
            (i32::MAX, 999_999_999),
            (i32::MIN, 0),
        ] {
            let stamp = Stamp::from_ros(sec, nanosec).unwrap();
            assert_eq!(stamp.to_ros().unwrap(), (sec, nanosec));
        }
        assert_eq!(Stamp::from_ros(-1, 5).unwrap().nanos(), -999_999_995);
    }

    #[test]
    fn ros_rejects_unnormalised_nanosec() {
        assert_eq!(
            Stamp::from_ros(3, 1_000_000_000),
            Err(StampError::NanosecOutOfRange(1_000_000_000))
        );
        assert_eq!(Stamp(i64::MAX).to_ros(), Err(StampError::OutOfRange));
    }

    #[test]
    fn arithmetic_and_display() {
        let a = Stamp::from_secs_f64(1.5);
        let b = a + StampDelta::from_millis(250);
        assert_eq!(b - a, StampDelta(250_000_000));
        assert_eq!(b - StampDelta::from_millis(250), a);
        assert_eq!(-StampDelta::from_secs(2), StampDelta(-2_000_000_000));
        assert_eq!(Stamp(1_750_000_000).to_string(), "1.750000000s");
        assert_eq!(Stamp(-1).to_string(), "-0.000000001s");
        assert_eq!(StampDelta::from_secs_f64(0.5).as_secs_f64(), 0.5);
        assert_eq!(Stamp(i64::MAX) + StampDelta(1), Stamp(i64::MAX));
    }
}
