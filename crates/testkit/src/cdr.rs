//! The daemon's inputs as a robot and a cloud VLA send them, ROS 2 CDR-encoded, and its `cmd_vel` decoded.
//!
//! Stamps are nanoseconds on the robot clock; tests that run on a realistic clock start it at
//! [`ROBOT_EPOCH_NS`] (only differences matter to the daemon).

use asyncshield_core::stamp::Stamp;
use asyncshield_daemon::msg::{self, Message};

/// A realistic robot-clock origin (November 2023 since the Unix epoch), far from 1970 and from negative stamps.
pub const ROBOT_EPOCH_NS: i64 = 1_700_000_000_000_000_000;

/// A header at `stamp_ns` in `frame`.
///
/// # Panics
/// When the stamp is not a valid ROS time (negative, or beyond 2106).
#[must_use]
pub fn header(stamp_ns: i64, frame: &str) -> msg::Header {
    msg::Header::at(Stamp(stamp_ns), frame).expect("a stamp that is a ROS time")
}

/// `nav_msgs/Odometry` of a robot standing at `(x, y, yaw)` in `odom`, child frame `base_link`.
#[must_use]
pub fn odom(stamp_ns: i64, x: f64, y: f64, yaw: f64) -> Vec<u8> {
    msg::Odometry::planar(header(stamp_ns, "odom"), "base_link", x, y, yaw).to_cdr()
}

/// A full-turn `sensor_msgs/LaserScan` in `laser` with one beam per range, counter-clockwise from −π, 20 Hz
/// (`scan_time` 0.05 s), ranges valid from 0.05 to 10 m, no intensities.
#[must_use]
pub fn laser_scan(stamp_ns: i64, ranges: &[f32]) -> msg::LaserScan {
    let inc = std::f32::consts::TAU / ranges.len() as f32;
    msg::LaserScan {
        header: header(stamp_ns, "laser"),
        angle_min: -std::f32::consts::PI,
        angle_max: -std::f32::consts::PI + inc * (ranges.len() - 1) as f32,
        angle_increment: inc,
        scan_time: 0.05,
        range_min: 0.05,
        range_max: 10.0,
        ranges: ranges.to_vec(),
        ..Default::default()
    }
}

/// [`laser_scan`], encoded.
#[must_use]
pub fn scan(stamp_ns: i64, ranges: &[f32]) -> Vec<u8> {
    laser_scan(stamp_ns, ranges).to_cdr()
}

/// A `nav_msgs/Path` of planar waypoints in `base_link`, anchored (stamped) at `anchor_ns`.
#[must_use]
pub fn path(anchor_ns: i64, points: impl IntoIterator<Item = (f64, f64)>) -> Vec<u8> {
    msg::Path::planar(header(anchor_ns, "base_link"), points).to_cdr()
}

/// [`path`] of 12 waypoints 0.25 m apart straight ahead (3 m).
#[must_use]
pub fn straight_path(anchor_ns: i64) -> Vec<u8> {
    path(anchor_ns, (1..=12).map(|i| (0.25 * f64::from(i), 0.0)))
}

/// A `cmd_vel` payload (`geometry_msgs/Twist`) decoded.
///
/// # Panics
/// When it does not decode or any component is not finite: a daemon must never send such a command.
#[must_use]
pub fn twist(payload: &[u8]) -> msg::Twist {
    let t = msg::Twist::from_cdr(payload, 1024).expect("cmd_vel decodes as geometry_msgs/Twist");
    for v in [
        t.linear.x,
        t.linear.y,
        t.linear.z,
        t.angular.x,
        t.angular.y,
        t.angular.z,
    ] {
        assert!(v.is_finite(), "non-finite command {t:?}");
    }
    t
}
