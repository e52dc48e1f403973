//! Simulator state ↔ ROS 2 messages, written the way a robot driver and a cloud client write them.

use asyncshield_core::controller::{Chassis, Command};
use asyncshield_core::math::yaw;
use asyncshield_core::scan::LaserScan;
use asyncshield_core::stamp::{Stamp, StampError};
use asyncshield_daemon::msg;
use asyncshield_sim::method::Odometry;
use asyncshield_sim::vla::WaypointPacket;

/// Frame of the odometry pose (REP 105).
pub const ODOM_FRAME: &str = "odom";
/// The robot's base frame, in which the cloud expresses its waypoints at `t_a`.
pub const BASE_FRAME: &str = "base_link";
/// The laser's frame.
pub const LASER_FRAME: &str = "laser";

/// `nav_msgs/Odometry` of the simulated robot's report, stamped `stamp` on the robot clock.
///
/// # Errors
/// When `stamp` does not fit a ROS time.
pub fn odometry(odom: &Odometry, stamp: Stamp) -> Result<msg::Odometry, StampError> {
    let t = odom.pose.translation.vector;
    let mut m = msg::Odometry::planar(
        msg::Header::at(stamp, ODOM_FRAME)?,
        BASE_FRAME,
        t.x,
        t.y,
        yaw(&odom.pose),
    );
    m.twist.twist.linear = msg::Vector3 {
        x: odom.twist.vx_mps,
        y: odom.twist.vy_mps,
        z: 0.0,
    };
    m.twist.twist.angular.z = odom.twist.omega_radps;
    Ok(m)
}

/// `sensor_msgs/LaserScan` of a simulated scan taken at `stamp`, one revolution per `scan_time_s`.
///
/// # Errors
/// When `stamp` does not fit a ROS time.
pub fn laser_scan(
    scan: &LaserScan<'_>,
    stamp: Stamp,
    scan_time_s: f32,
) -> Result<msg::LaserScan, StampError> {
    Ok(msg::LaserScan {
        header: msg::Header::at(stamp, LASER_FRAME)?,
        angle_min: scan.angle_min_rad,
        angle_max: scan.angle_max_rad,
        angle_increment: scan.angle_increment_rad,
        // The simulated LiDAR takes every beam at the same instant.
        time_increment: 0.0,
        scan_time: scan_time_s,
        range_min: scan.range_min_m,
        range_max: scan.range_max_m,
        ranges: scan.ranges.to_vec(),
        intensities: Vec::new(),
    })
}

/// The cloud's `nav_msgs/Path`: the packet's waypoints in the base frame at `t_a`, `header.stamp` = `anchor`
/// (the robot-clock `t_a`, echoed unchanged).
///
/// # Errors
/// When `anchor` does not fit a ROS time.
pub fn path(packet: &WaypointPacket, anchor: Stamp) -> Result<msg::Path, StampError> {
    Ok(msg::Path::planar(
        msg::Header::at(anchor, BASE_FRAME)?,
        packet.waypoints.iter().map(|p| (p.x, p.y)),
    ))
}

/// The chassis command a `geometry_msgs/Twist` asks of `chassis` (what a base driver does with `cmd_vel`).
/// A car-like base turns the yaw rate into a steering angle; at standstill the steering is centred.
pub fn command(chassis: &Chassis, twist: &msg::Twist) -> Command {
    let (vx, vy, omega) = (twist.linear.x, twist.linear.y, twist.angular.z);
    match chassis {
        Chassis::Unicycle(_) => Command::Unicycle {
            v_mps: vx,
            omega_radps: omega,
        },
        Chassis::Holonomic(_) => Command::Holonomic {
            vx_mps: vx,
            vy_mps: vy,
            omega_radps: omega,
        },
        Chassis::Ackermann(limits) => Command::Ackermann {
            v_mps: vx,
            steering_rad: if vx.abs() > 1e-6 {
                (omega * limits.wheelbase_m / vx).atan()
            } else {
                0.0
            },
            wheelbase_m: limits.wheelbase_m,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use asyncshield_core::controller::Twist;
    use asyncshield_core::controller::{AckermannLimits, UnicycleLimits};
    use asyncshield_daemon::msg::Message;

    fn twist(vx: f64, omega: f64) -> msg::Twist {
        msg::Twist {
            linear: msg::Vector3 {
                x: vx,
                y: 0.0,
                z: 0.0,
            },
            angular: msg::Vector3 {
                x: 0.0,
                y: 0.0,
                z: omega,
            },
        }
    }

    #[test]
    fn commands_ask_for_the_twist_they_were_made_from() {
        let unicycle = command(
            &Chassis::Unicycle(UnicycleLimits::default()),
            &twist(0.8, 0.3),
        );
        assert_eq!(
            unicycle.twist(),
            Twist {
                vx_mps: 0.8,
                vy_mps: 0.0,
                omega_radps: 0.3
            }
        );
        let car = command(
            &Chassis::Ackermann(AckermannLimits::default()),
            &twist(0.8, 0.3),
        );
        let t = car.twist();
        assert!(
            (t.vx_mps - 0.8).abs() < 1e-12 && (t.omega_radps - 0.3).abs() < 1e-9,
            "{t:?}"
        );
        let parked = command(
            &Chassis::Ackermann(AckermannLimits::default()),
            &twist(0.0, 0.3),
        );
        assert_eq!(parked.twist().omega_radps, 0.0);
    }

    #[test]
    fn the_path_echoes_the_anchor_and_keeps_the_waypoints() {
        let packet = WaypointPacket {
            id: 3,
            anchor: Stamp(0),
            waypoints: vec![
                asyncshield_core::math::Point::new(0.25, 0.0),
                asyncshield_core::math::Point::new(0.5, -0.1),
            ],
        };
        let anchor = Stamp(1_700_000_000_123_456_789);
        let bytes = path(&packet, anchor).unwrap().to_cdr();
        let back = msg::Path::from_cdr(&bytes, 1 << 16).unwrap();
        assert_eq!(
            (back.header.stamp.sec, back.header.stamp.nanosec),
            (1_700_000_000, 123_456_789)
        );
        assert_eq!(back.header.frame_id, BASE_FRAME);
        let xy: Vec<(f64, f64)> = back
            .poses
            .iter()
            .map(|p| (p.pose.position.x, p.pose.position.y))
            .collect();
        assert_eq!(xy, vec![(0.25, 0.0), (0.5, -0.1)]);
    }
}
