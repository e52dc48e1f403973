//! The simulated robot as a Zenoh node: publishes `odom` and `scan` in real time and executes `cmd_vel`, like
//! a base driver and a LiDAR driver would. Robot-clock stamps are `epoch + episode time`.

use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use asyncshield_core::controller::{Chassis, Command};
use asyncshield_core::stamp::{Stamp, StampDelta};
use asyncshield_daemon::msg::{self, Message};
use asyncshield_sim::episode::Episode;
use asyncshield_sim::trace::EpisodeTrace;
use asyncshield_sim::vla::WaypointPacket;
use tokio::sync::mpsc;
use tokio::time::Instant;

use super::{LiveError, Topics, wire, zenoh_error};

/// Largest `cmd_vel` payload accepted (a `Twist` is 52 bytes, a `TwistStamped` a few more).
const MAX_CMD_VEL_BYTES: usize = 1024;
/// Largest `Path` payload the robot decodes to measure latency.
const MAX_PATH_BYTES: usize = 1 << 20;

/// Knobs of the simulated robot.
#[derive(Debug, Clone, Copy)]
pub struct RobotSettings {
    /// LiDAR publication rate, Hz (odometry goes out every physics tick of the scenario's `control_hz`).
    pub scan_hz: f64,
    /// A base driver stops when the newest `cmd_vel` is older than this (ROS base controllers' usual
    /// command time-out), s.
    pub cmd_timeout_s: f64,
}

impl Default for RobotSettings {
    fn default() -> Self {
        Self {
            scan_hz: 20.0,
            cmd_timeout_s: 0.5,
        }
    }
}

/// What the robot saw during one episode.
#[derive(Debug)]
pub struct RobotRun {
    /// Every tick: ground truth, odometry, scan, the executed command.
    pub trace: EpisodeTrace,
    /// Latency of every intent packet that reached the robot's side of the link: robot time at arrival
    /// minus its echoed `t_a`, s.
    pub packet_latencies_s: Vec<f64>,
    /// `cmd_vel` messages received.
    pub commands_received: u64,
    /// `cmd_vel` messages that did not decode (never executed).
    pub commands_rejected: u64,
}

/// The newest command and when it arrived.
type LatestCommand = Arc<Mutex<Option<(Command, Instant)>>>;

/// Runs `episode` in real time until it ends, publishing on `topics` and executing `cmd_vel`. Each new VLA
/// plan is handed to `plans` at its capture tick (the in-process cloud; `None` when the cloud is elsewhere).
/// `on_tick` sees the episode after every tick (progress display).
///
/// # Errors
/// [`LiveError`] when a key cannot be declared or a stamp does not fit a ROS time.
pub async fn run(
    session: &zenoh::Session,
    topics: &Topics,
    mut episode: Episode,
    epoch: Stamp,
    plans: Option<mpsc::UnboundedSender<WaypointPacket>>,
    settings: RobotSettings,
    mut on_tick: impl FnMut(&Episode),
) -> Result<RobotRun, LiveError> {
    let chassis: Chassis = episode.method_context().chassis;
    let odom_pub = session
        .declare_publisher(topics.odom.clone())
        .await
        .map_err(zenoh_error("declaring odom"))?;
    let scan_pub = session
        .declare_publisher(topics.scan.clone())
        .await
        .map_err(zenoh_error("declaring scan"))?;

    let latest: LatestCommand = Arc::default();
    let received = Arc::new(AtomicU64::new(0));
    let rejected = Arc::new(AtomicU64::new(0));
    let _cmd_sub = {
        let (latest, received, rejected) = (latest.clone(), received.clone(), rejected.clone());
        session
            .declare_subscriber(topics.cmd_vel.clone())
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                match msg::Twist::from_cdr(&bytes, MAX_CMD_VEL_BYTES) {
                    Ok(twist) => {
                        received.fetch_add(1, Ordering::Relaxed);
                        let command = wire::command(&chassis, &twist);
                        if let Ok(mut slot) = latest.lock() {
                            *slot = Some((command, Instant::now()));
                        }
                    }
                    Err(_) => {
                        rejected.fetch_add(1, Ordering::Relaxed);
                    }
                }
            })
            .await
            .map_err(zenoh_error("subscribing to cmd_vel"))?
    };
    // Latency as the robot sees it: its clock at arrival minus the echoed anchor.
    let robot_now_ns = Arc::new(AtomicI64::new(epoch.0));
    let latencies: Arc<Mutex<Vec<f64>>> = Arc::default();
    let _intent_sub = {
        let (now, latencies) = (robot_now_ns.clone(), latencies.clone());
        session
            .declare_subscriber(topics.intent.clone())
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                if let Ok(path) = msg::Path::from_cdr(&bytes, MAX_PATH_BYTES)
                    && let Ok(anchor) =
                        Stamp::from_ros(path.header.stamp.sec, path.header.stamp.nanosec)
                    && let Ok(mut l) = latencies.lock()
                {
                    l.push((now.load(Ordering::Relaxed) - anchor.0) as f64 * 1e-9);
                }
            })
            .await
            .map_err(zenoh_error("subscribing to the intent"))?
    };

    let period_s = episode.scenario().control_period_s();
    let scan_every = (1.0 / (settings.scan_hz * period_s)).max(1.0);
    let cmd_timeout = Duration::from_secs_f64(settings.cmd_timeout_s);
    let mut trace = EpisodeTrace::begin(&episode, "live");
    let mut last_plan = None;
    let mut next_scan = 0.0_f64;
    let mut interval = tokio::time::interval(Duration::from_secs_f64(period_s));
    loop {
        interval.tick().await;
        let stamp = epoch + StampDelta(episode.now().0);
        robot_now_ns.store(stamp.0, Ordering::Relaxed);
        let odom = wire::odometry(episode.odometry(), stamp)?;
        put(&odom_pub, odom.to_cdr()).await;
        let tick = episode.steps() as f64;
        if tick >= next_scan {
            next_scan += scan_every;
            let scan = wire::laser_scan(&episode.scan(), stamp, (1.0 / settings.scan_hz) as f32)?;
            put(&scan_pub, scan.to_cdr()).await;
        }
        if let (Some(plans), Some(plan)) = (&plans, episode.latest_plan())
            && last_plan != Some(plan.packet.id)
        {
            last_plan = Some(plan.packet.id);
            let mut packet = plan.packet.clone();
            packet.anchor = epoch + StampDelta(packet.anchor.0);
            // The cloud ends with the episode; a closed channel only means it stopped first.
            let _ = plans.send(packet);
        }
        let command = match *latest.lock().map_err(|_| LiveError::Poisoned)? {
            Some((command, at)) if at.elapsed() <= cmd_timeout => command,
            _ => chassis.zero_command(),
        };
        trace.record_tick(&episode, None, &[], &command);
        let report = episode.execute(command);
        on_tick(&episode);
        if report.outcome.is_some() {
            break;
        }
    }
    trace.finish(&episode);
    let packet_latencies_s = latencies.lock().map_err(|_| LiveError::Poisoned)?.clone();
    Ok(RobotRun {
        trace,
        packet_latencies_s,
        commands_received: received.load(Ordering::Relaxed),
        commands_rejected: rejected.load(Ordering::Relaxed),
    })
}

async fn put(publisher: &zenoh::pubsub::Publisher<'_>, payload: Vec<u8>) {
    if let Err(e) = publisher.put(payload).await {
        tracing::warn!(key = %publisher.key_expr(), cause = %e, "publish failed");
    }
}
