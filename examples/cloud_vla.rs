//! A cloud VLA stand-in over Zenoh, in Rust: the twin of `examples/cloud_vla.py` and the same three rules.
//!
//! 1. Subscribe to the robot's odometry (`odom`, nav_msgs/Odometry, ROS 2 CDR); the stamp of the observation
//!    your model consumes is `t_a` (here the odometry itself is the "camera frame").
//! 2. Express the waypoints in the robot's base frame *at `t_a`* (x forward, y left, metres); any count and
//!    spacing work, the daemon resamples them.
//! 3. Publish a nav_msgs/Path on `asyncshield/intent` whose `header.stamp` is `t_a`, echoed unchanged. The
//!    robot's clock is the only clock: cloud and robot never need synchronising.
//!
//! Its "model" plans a straight line towards a goal in the odometry frame, after a fixed thinking time:
//!
//! ```text
//! cargo run --example cloud_vla -- --connect tcp/127.0.0.1:7447 --goal 8 8
//! ```

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use asyncshield::core::math::{Point, QuaternionCheck, pose, yaw_from_quaternion};
use asyncshield::daemon::msg::{self, Message};
use clap::Parser;

/// Cloud VLA stand-in publishing waypoint paths over Zenoh.
#[derive(Parser)]
#[command(version)]
struct Args {
    /// Zenoh endpoint to connect to (repeatable), e.g. tcp/127.0.0.1:7447.
    #[arg(long)]
    connect: Vec<String>,
    /// Robot namespace prefix, e.g. robot1.
    #[arg(long, default_value = "")]
    namespace: String,
    /// Key to publish on, under the namespace (`cloud/asyncshield/intent` when a netem relay sits between).
    #[arg(long, default_value = "asyncshield/intent")]
    key: String,
    /// Goal in the robot's odometry frame, m.
    #[arg(long, num_args = 2, value_names = ["X_M", "Y_M"], default_values_t = [8.0, 8.0], allow_negative_numbers = true)]
    goal: Vec<f64>,
    /// Planning rate, Hz.
    #[arg(long, default_value_t = 3.0)]
    rate_hz: f64,
    /// Simulated inference time, s.
    #[arg(long, default_value_t = 0.3)]
    think_s: f64,
    /// How far the waypoints reach, m.
    #[arg(long, default_value_t = 2.5)]
    horizon_m: f64,
    /// Waypoint spacing, m.
    #[arg(long, default_value_t = 0.25)]
    spacing_m: f64,
    /// Stop after this long (0: run until killed), s.
    #[arg(long, default_value_t = 0.0)]
    duration_s: f64,
}

/// Largest odometry payload decoded.
const MAX_ODOM_BYTES: usize = 4096;

/// Waypoints towards `goal` (odometry frame) in the robot frame at `t_a`, where the robot was at `x, y, yaw`.
fn plan_in_anchor_frame(
    at: (f64, f64, f64),
    goal: Point,
    horizon_m: f64,
    spacing_m: f64,
) -> Vec<Point> {
    let local = pose(at.0, at.1, at.2).inverse() * goal;
    let distance = local.coords.norm();
    if distance < spacing_m {
        return vec![local]; // almost there: the goal itself
    }
    let direction = local.coords / distance;
    let count = (horizon_m.min(distance) / spacing_m) as usize;
    (1..=count)
        .map(|i| Point::from(direction * (i as f64 * spacing_m)))
        .collect()
}

fn path_msg(stamp: msg::Time, points: &[Point]) -> msg::Path {
    // `stamp` = t_a, echoed unchanged; the frame is the base frame at t_a. The daemon uses positions only.
    let header = msg::Header {
        stamp,
        frame_id: "base_link".into(),
    };
    msg::Path::planar(header, points.iter().map(|p| (p.x, p.y)))
}

type Observation = (msg::Time, (f64, f64, f64));

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    anyhow::ensure!(args.rate_hz > 0.0, "--rate-hz must be positive");
    let prefix = if args.namespace.is_empty() {
        String::new()
    } else {
        format!("{}/", args.namespace.trim_matches('/'))
    };
    let mut zc = zenoh::Config::default();
    zc.insert_json5("scouting/multicast/enabled", "false")
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    if !args.connect.is_empty() {
        zc.insert_json5("connect/endpoints", &serde_json::to_string(&args.connect)?)
            .map_err(|e| anyhow::anyhow!("--connect: {e}"))?;
    }
    let session = zenoh::open(zc)
        .await
        .map_err(|e| anyhow::anyhow!("opening the session: {e}"))?;

    let latest: Arc<Mutex<Option<Observation>>> = Arc::default();
    let sink = latest.clone();
    let _odom = session
        .declare_subscriber(format!("{prefix}odom"))
        .callback(move |sample| {
            let Ok(odom) = msg::Odometry::from_cdr(&sample.payload().to_bytes(), MAX_ODOM_BYTES)
            else {
                return; // not odometry: nothing to think about
            };
            let p = &odom.pose.pose;
            let q = &p.orientation;
            let Ok(yaw) = yaw_from_quaternion(q.x, q.y, q.z, q.w, &QuaternionCheck::default())
            else {
                return; // not a planar unit quaternion: skip this observation
            };
            if let Ok(mut slot) = sink.lock() {
                *slot = Some((odom.header.stamp, (p.position.x, p.position.y, yaw)));
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("subscribing to odom: {e}"))?;
    let publisher = session
        .declare_publisher(format!("{prefix}{}", args.key))
        .await
        .map_err(|e| anyhow::anyhow!("declaring {}: {e}", args.key))?;

    let goal = Point::new(args.goal[0], args.goal[1]);
    let started = Instant::now();
    let mut sent = 0_u64;
    let mut interval = tokio::time::interval(Duration::from_secs_f64(1.0 / args.rate_hz));
    while args.duration_s <= 0.0 || started.elapsed().as_secs_f64() < args.duration_s {
        interval.tick().await;
        let observation = latest
            .lock()
            .map_err(|_| anyhow::anyhow!("poisoned"))?
            .clone();
        let Some((stamp, at)) = observation else {
            continue; // no observation yet
        };
        tokio::time::sleep(Duration::from_secs_f64(args.think_s)).await; // the robot keeps moving
        let points = plan_in_anchor_frame(at, goal, args.horizon_m, args.spacing_m);
        publisher
            .put(path_msg(stamp, &points).to_cdr())
            .await
            .map_err(|e| anyhow::anyhow!("publishing: {e}"))?;
        sent += 1;
    }
    println!("published {sent} paths");
    session
        .close()
        .await
        .map_err(|e| anyhow::anyhow!("closing: {e}"))?;
    Ok(())
}
