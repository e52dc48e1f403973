//! ROS 2 message types the daemon speaks, byte-identical to ROS 2 CDR, with their `ros2msg` schemas.
//!
//! Each type is declared once (field names, Rust types and ROS types side by side); the declaration yields
//! the serde struct, its CDR codec and the `.msg` text that MCAP needs so Foxglove can decode recordings.
//! Golden vectors from the independent `rosbags` serializer pin the encoding (`tests/vectors/`).

pub mod cdr;

use asyncshield_core::math::quaternion_from_yaw;
use asyncshield_core::stamp::{Stamp, StampError};
use serde::{Deserialize, Serialize};

pub use cdr::{Cdr, CdrError, CdrReader, CdrWriter};

/// A message definition: its ROS 2 name, `.msg` text and the definitions it uses.
#[derive(Debug)]
pub struct MsgDef {
    /// Full ROS 2 type name, e.g. `nav_msgs/msg/Odometry`.
    pub type_name: &'static str,
    /// The `.msg` text (one `type name` line per field).
    pub text: &'static str,
    /// Definitions of the nested message types, in field order.
    pub deps: &'static [&'static MsgDef],
}

impl MsgDef {
    /// The name as `.msg` files and `MSG:` lines write it (`nav_msgs/Odometry`).
    pub fn short_name(&self) -> String {
        self.type_name.replacen("/msg/", "/", 1)
    }

    /// The MCAP `ros2msg` schema: this definition, then every nested definition once, depth first, each
    /// after a line of 80 `=` and `MSG: pkg/Name` (the format rosbag2 writes).
    pub fn schema_text(&self) -> String {
        let mut seen = Vec::new();
        let mut out = self.text.to_owned();
        self.append_deps(&mut seen, &mut out);
        out
    }

    fn append_deps(&self, seen: &mut Vec<&'static str>, out: &mut String) {
        for dep in self.deps {
            if seen.contains(&dep.type_name) {
                continue;
            }
            seen.push(dep.type_name);
            out.push_str(&"=".repeat(80));
            out.push_str("\nMSG: ");
            out.push_str(&dep.short_name());
            out.push('\n');
            out.push_str(dep.text);
            dep.append_deps(seen, out);
        }
    }
}

/// A top-level ROS 2 message: CDR codec plus its definition.
pub trait Message: Cdr {
    /// The definition (type name and schema).
    const DEF: MsgDef;

    /// Serialises to a ROS 2 payload (encapsulation header included).
    fn to_cdr(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.write(&mut w);
        w.into_bytes()
    }

    /// Decodes a ROS 2 payload of at most `max_len` bytes; the whole payload must be this message.
    ///
    /// # Errors
    /// Any [`CdrError`]: wrong header, truncation, absurd lengths, bad strings, trailing bytes.
    fn from_cdr(payload: &[u8], max_len: usize) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(payload, max_len)?;
        let msg = Self::read(&mut r)?;
        r.finish()?;
        Ok(msg)
    }
}

/// A row-major 6×6 covariance (`float64[36]`); serde sees it as a list (serde's arrays stop at 32).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(into = "Vec<f64>", try_from = "Vec<f64>")]
pub struct Covariance(pub [f64; 36]);

impl Default for Covariance {
    fn default() -> Self {
        Self([0.0; 36])
    }
}

impl From<Covariance> for Vec<f64> {
    fn from(c: Covariance) -> Self {
        c.0.to_vec()
    }
}

impl TryFrom<Vec<f64>> for Covariance {
    type Error = String;
    fn try_from(v: Vec<f64>) -> Result<Self, String> {
        let len = v.len();
        v.try_into()
            .map(Self)
            .map_err(|_| format!("covariance needs 36 values, got {len}"))
    }
}

impl Cdr for Covariance {
    const MIN_SIZE: usize = 36 * 8;
    fn write(&self, w: &mut CdrWriter) {
        self.0.write(w);
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        <[f64; 36]>::read(r).map(Self)
    }
}

macro_rules! ros_message {
    ($(
        $(#[$doc:meta])*
        $name:ident = $type_name:literal, deps [$($dep:ident),*] {
            $( $(#[$fdoc:meta])* $field:ident : $ty:ty = $ros_ty:literal ),* $(,)?
        }
    )*) => {$(
        $(#[$doc])*
        #[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
        pub struct $name {
            $( $(#[$fdoc])* pub $field: $ty, )*
        }

        impl Cdr for $name {
            const MIN_SIZE: usize = 0 $(+ <$ty as Cdr>::MIN_SIZE)*;
            fn write(&self, w: &mut CdrWriter) {
                $( self.$field.write(w); )*
            }
            fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
                Ok(Self { $( $field: <$ty>::read(r)?, )* })
            }
        }

        impl Message for $name {
            const DEF: MsgDef = MsgDef {
                type_name: $type_name,
                text: concat!($( $ros_ty, " ", stringify!($field), "\n", )*),
                deps: &[$( &<$dep as Message>::DEF ),*],
            };
        }
    )*};
}

ros_message! {
    /// `builtin_interfaces/msg/Time`: robot-clock time as seconds and nanoseconds.
    Time = "builtin_interfaces/msg/Time", deps [] {
        /// Whole seconds.
        sec: i32 = "int32",
        /// Nanoseconds within the second, `0..1e9`.
        nanosec: u32 = "uint32",
    }

    /// `std_msgs/msg/Header`: stamp and coordinate frame.
    Header = "std_msgs/msg/Header", deps [Time] {
        /// When the data was taken (robot clock).
        stamp: Time = "builtin_interfaces/Time",
        /// Coordinate frame of the data.
        frame_id: String = "string",
    }

    /// `geometry_msgs/msg/Point`, metres.
    Point = "geometry_msgs/msg/Point", deps [] {
        /// x, m.
        x: f64 = "float64",
        /// y, m.
        y: f64 = "float64",
        /// z, m.
        z: f64 = "float64",
    }

    /// `geometry_msgs/msg/Quaternion`.
    Quaternion = "geometry_msgs/msg/Quaternion", deps [] {
        /// x.
        x: f64 = "float64",
        /// y.
        y: f64 = "float64",
        /// z.
        z: f64 = "float64",
        /// w.
        w: f64 = "float64",
    }

    /// `geometry_msgs/msg/Vector3`.
    Vector3 = "geometry_msgs/msg/Vector3", deps [] {
        /// x.
        x: f64 = "float64",
        /// y.
        y: f64 = "float64",
        /// z.
        z: f64 = "float64",
    }

    /// `geometry_msgs/msg/Pose`.
    Pose = "geometry_msgs/msg/Pose", deps [Point, Quaternion] {
        /// Position, m.
        position: Point = "geometry_msgs/Point",
        /// Orientation.
        orientation: Quaternion = "geometry_msgs/Quaternion",
    }

    /// `geometry_msgs/msg/PoseStamped`.
    PoseStamped = "geometry_msgs/msg/PoseStamped", deps [Header, Pose] {
        /// Stamp and frame.
        header: Header = "std_msgs/Header",
        /// The pose.
        pose: Pose = "geometry_msgs/Pose",
    }

    /// `geometry_msgs/msg/PointStamped`.
    PointStamped = "geometry_msgs/msg/PointStamped", deps [Header, Point] {
        /// Stamp and frame.
        header: Header = "std_msgs/Header",
        /// The point, m.
        point: Point = "geometry_msgs/Point",
    }

    /// `geometry_msgs/msg/Twist`: linear (m/s) and angular (rad/s) velocity.
    Twist = "geometry_msgs/msg/Twist", deps [Vector3] {
        /// Linear velocity, m/s.
        linear: Vector3 = "geometry_msgs/Vector3",
        /// Angular velocity, rad/s.
        angular: Vector3 = "geometry_msgs/Vector3",
    }

    /// `geometry_msgs/msg/TwistStamped`.
    TwistStamped = "geometry_msgs/msg/TwistStamped", deps [Header, Twist] {
        /// Stamp and frame.
        header: Header = "std_msgs/Header",
        /// The velocity.
        twist: Twist = "geometry_msgs/Twist",
    }

    /// `geometry_msgs/msg/PoseWithCovariance`.
    PoseWithCovariance = "geometry_msgs/msg/PoseWithCovariance", deps [Pose] {
        /// The pose.
        pose: Pose = "geometry_msgs/Pose",
        /// Row-major 6×6 covariance of (x, y, z, roll, pitch, yaw).
        covariance: Covariance = "float64[36]",
    }

    /// `geometry_msgs/msg/TwistWithCovariance`.
    TwistWithCovariance = "geometry_msgs/msg/TwistWithCovariance", deps [Twist] {
        /// The velocity.
        twist: Twist = "geometry_msgs/Twist",
        /// Row-major 6×6 covariance.
        covariance: Covariance = "float64[36]",
    }

    /// `nav_msgs/msg/Odometry`: pose in `header.frame_id`, twist in `child_frame_id`.
    Odometry = "nav_msgs/msg/Odometry", deps [Header, PoseWithCovariance, TwistWithCovariance] {
        /// Stamp and the odometry frame.
        header: Header = "std_msgs/Header",
        /// Frame of the twist (the robot base).
        child_frame_id: String = "string",
        /// Pose of the base in the odometry frame.
        pose: PoseWithCovariance = "geometry_msgs/PoseWithCovariance",
        /// Velocity of the base.
        twist: TwistWithCovariance = "geometry_msgs/TwistWithCovariance",
    }

    /// `nav_msgs/msg/Path`: the waypoint packet (`header.stamp` is the anchor `t_a`).
    Path = "nav_msgs/msg/Path", deps [Header, PoseStamped] {
        /// Stamp and frame of the path.
        header: Header = "std_msgs/Header",
        /// The waypoints.
        poses: Vec<PoseStamped> = "geometry_msgs/PoseStamped[]",
    }

    /// `sensor_msgs/msg/LaserScan`: one planar LiDAR sweep.
    LaserScan = "sensor_msgs/msg/LaserScan", deps [Header] {
        /// Acquisition time of the first ray and the laser frame.
        header: Header = "std_msgs/Header",
        /// Angle of the first ray, rad.
        angle_min: f32 = "float32",
        /// Angle of the last ray, rad.
        angle_max: f32 = "float32",
        /// Angle between rays, rad.
        angle_increment: f32 = "float32",
        /// Time between rays, s.
        time_increment: f32 = "float32",
        /// Time between scans, s.
        scan_time: f32 = "float32",
        /// Smallest valid range, m.
        range_min: f32 = "float32",
        /// Largest valid range, m.
        range_max: f32 = "float32",
        /// Ranges, m.
        ranges: Vec<f32> = "float32[]",
        /// Intensities (device units), empty or one per range.
        intensities: Vec<f32> = "float32[]",
    }
}

// Planar constructors: how a robot driver or a cloud client writes these messages (robot on the ground,
// yaw only). The daemon's peers, tests and benches build their messages with these.

impl Header {
    /// A header stamped `stamp` (robot clock) in `frame_id`.
    ///
    /// # Errors
    /// When `stamp` does not fit a ROS time.
    pub fn at(stamp: Stamp, frame_id: &str) -> Result<Self, StampError> {
        let (sec, nanosec) = stamp.to_ros()?;
        Ok(Self {
            stamp: Time { sec, nanosec },
            frame_id: frame_id.to_owned(),
        })
    }
}

impl Quaternion {
    /// The rotation by `yaw_rad` about z.
    pub fn from_yaw(yaw_rad: f64) -> Self {
        let [x, y, z, w] = quaternion_from_yaw(yaw_rad);
        Self { x, y, z, w }
    }
}

impl Pose {
    /// At `(x, y, 0)`, turned by `yaw_rad` about z.
    pub fn planar(x: f64, y: f64, yaw_rad: f64) -> Self {
        Self {
            position: Point { x, y, z: 0.0 },
            orientation: Quaternion::from_yaw(yaw_rad),
        }
    }
}

impl Path {
    /// Waypoints `(x, y)` in `header`'s frame, each pose stamped with `header` and not turned.
    pub fn planar(header: Header, points: impl IntoIterator<Item = (f64, f64)>) -> Self {
        let poses = points
            .into_iter()
            .map(|(x, y)| PoseStamped {
                header: header.clone(),
                pose: Pose::planar(x, y, 0.0),
            })
            .collect();
        Self { header, poses }
    }
}

impl Odometry {
    /// `child_frame_id` at `(x, y)` with heading `yaw_rad` in `header`'s frame, at rest, covariances zero.
    pub fn planar(header: Header, child_frame_id: &str, x: f64, y: f64, yaw_rad: f64) -> Self {
        let mut odometry = Self {
            header,
            child_frame_id: child_frame_id.to_owned(),
            ..Default::default()
        };
        odometry.pose.pose = Pose::planar(x, y, yaw_rad);
        odometry
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schema_lists_each_dependency_once() {
        let schema = Path::DEF.schema_text();
        assert!(schema.starts_with("std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n"));
        assert_eq!(schema.matches("MSG: std_msgs/Header\n").count(), 1);
        assert_eq!(schema.matches("MSG: builtin_interfaces/Time\n").count(), 1);
    }

    #[test]
    fn min_size_bounds_sequences() {
        assert_eq!(<PoseStamped as Cdr>::MIN_SIZE, 8 + 5 + 7 * 8);
    }
}

/// Golden vectors from the independent `rosbags` serializer (`tests/vectors/generate.py`).
#[cfg(test)]
mod golden {
    use super::*;
    use serde::de::DeserializeOwned;

    #[derive(Deserialize)]
    struct Vectors {
        vectors: Vec<Vector>,
    }

    #[derive(Deserialize)]
    struct Vector {
        name: String,
        #[serde(rename = "type")]
        type_name: String,
        hex: String,
        msgdef: String,
        value: Option<serde_json::Value>,
    }

    fn vectors() -> &'static [Vector] {
        static VECTORS: std::sync::OnceLock<Vec<Vector>> = std::sync::OnceLock::new();
        VECTORS.get_or_init(|| {
            let text = include_str!("../../tests/vectors/cdr_vectors.json");
            serde_json::from_str::<Vectors>(text)
                .expect("vectors parse")
                .vectors
        })
    }

    fn unhex(hex: &str) -> Vec<u8> {
        (0..hex.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap())
            .collect()
    }

    /// rosbags writes the ROS 1 builtin `time` where ROS 2 names `builtin_interfaces/Time`; map ours onto it.
    fn as_rosbags_writes_it(schema: &str) -> String {
        let time_section = format!(
            "{}\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n",
            "=".repeat(80)
        );
        schema
            .replace(&time_section, "")
            .replace("builtin_interfaces/Time stamp", "time stamp")
    }

    /// Decodes, compares with the expected fields, re-encodes byte for byte, checks the schema.
    fn check<M: Message + DeserializeOwned + PartialEq + std::fmt::Debug>(v: &Vector) -> M {
        assert_eq!(v.type_name, M::DEF.type_name, "{}", v.name);
        let bytes = unhex(&v.hex);
        let decoded = M::from_cdr(&bytes, 1 << 20).unwrap_or_else(|e| panic!("{}: {e}", v.name));
        if let Some(value) = &v.value {
            let expected: M = serde_json::from_value(value.clone()).unwrap();
            assert_eq!(decoded, expected, "{}", v.name);
        }
        assert_eq!(decoded.to_cdr(), bytes, "{}: re-encoding differs", v.name);
        if M::DEF.type_name != "builtin_interfaces/msg/Time" {
            assert_eq!(
                as_rosbags_writes_it(&M::DEF.schema_text()),
                v.msgdef,
                "{}: schema",
                v.name
            );
        }
        decoded
    }

    #[test]
    fn every_vector_decodes_and_re_encodes_byte_identically() {
        let vectors = vectors();
        assert_eq!(vectors.len(), 19);
        for v in vectors {
            match v.type_name.as_str() {
                "builtin_interfaces/msg/Time" => drop(check::<Time>(v)),
                "std_msgs/msg/Header" => drop(check::<Header>(v)),
                "geometry_msgs/msg/Point" => drop(check::<Point>(v)),
                "geometry_msgs/msg/Quaternion" => drop(check::<Quaternion>(v)),
                "geometry_msgs/msg/Pose" => drop(check::<Pose>(v)),
                "geometry_msgs/msg/PoseStamped" => drop(check::<PoseStamped>(v)),
                "geometry_msgs/msg/PointStamped" => drop(check::<PointStamped>(v)),
                "geometry_msgs/msg/Vector3" => drop(check::<Vector3>(v)),
                "geometry_msgs/msg/Twist" => drop(check::<Twist>(v)),
                "geometry_msgs/msg/TwistStamped" => drop(check::<TwistStamped>(v)),
                "geometry_msgs/msg/PoseWithCovariance" => drop(check::<PoseWithCovariance>(v)),
                "geometry_msgs/msg/TwistWithCovariance" => drop(check::<TwistWithCovariance>(v)),
                "nav_msgs/msg/Odometry" => drop(check::<Odometry>(v)),
                "nav_msgs/msg/Path" => drop(check::<Path>(v)),
                "sensor_msgs/msg/LaserScan" => {
                    let scan = check::<LaserScan>(v);
                    if v.value.is_none() {
                        let r = &scan.ranges;
                        assert!(
                            r[0] == f32::INFINITY && r[1] == f32::NEG_INFINITY && r[2].is_nan(),
                            "{r:?}"
                        );
                    }
                }
                other => panic!("no Rust type for {other}"),
            }
        }
    }

    #[test]
    fn every_truncation_of_every_vector_is_an_error_not_a_panic() {
        for v in vectors() {
            let bytes = unhex(&v.hex);
            for cut in 0..bytes.len().saturating_sub(3) {
                let partial = &bytes[..cut];
                let failed = match v.type_name.as_str() {
                    "nav_msgs/msg/Odometry" => Odometry::from_cdr(partial, 1 << 20).is_err(),
                    "nav_msgs/msg/Path" => Path::from_cdr(partial, 1 << 20).is_err(),
                    "sensor_msgs/msg/LaserScan" => LaserScan::from_cdr(partial, 1 << 20).is_err(),
                    _ => true,
                };
                assert!(failed, "{} cut at {cut} decoded", v.name);
            }
        }
    }
}
