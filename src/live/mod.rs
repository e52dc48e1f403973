//! The live loop over real Zenoh: the simulated robot, the simulated cloud VLA, the netem relay and the real
//! daemon, each on its own session, all clients of one Zenoh router — the way a fleet is deployed.
//!
//! ```text
//!  cloud VLA ──{ns}/cloud/asyncshield/intent──▶ netem relay ──{ns}/asyncshield/intent──▶ daemon
//!  robot ──{ns}/odom, {ns}/scan──▶ daemon ──{ns}/cmd_vel──▶ robot
//! ```
//!
//! The robot runs an [`Episode`] of the simulator in real time and executes whatever `cmd_vel` arrives; the
//! cloud publishes the plans the episode's VLA emulator makes (the same plans the offline evaluation uses);
//! the relay applies the network profile with the episode's network seed, so every mode sees the same
//! decisions for the same packet sequence. One [`run_episode`] starts and stops all of it.

pub mod cloud;
pub mod robot;
pub mod wire;

use std::path::PathBuf;
use std::time::Duration;

use asyncshield_core::metrics::EpisodeSummary;
use asyncshield_core::stamp::{Stamp, StampError};
use asyncshield_daemon::config::{Config as DaemonConfig, LaserConfig, Mode};
use asyncshield_daemon::pipeline::Pipeline;
use asyncshield_netem::relay::{self, RelayConfig};
use asyncshield_netem::{LinkStats, Profile};
use asyncshield_sim::episode::{Episode, EpisodeError, network_seed};
use asyncshield_sim::scenario::Scenario;
use tokio::sync::{mpsc, oneshot};

pub use robot::{RobotRun, RobotSettings};

/// Why a live episode could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LiveError {
    /// The simulator could not set the episode up.
    #[error("episode: {0}")]
    Episode(#[from] EpisodeError),
    /// The daemon's configuration or policy was rejected, or the daemon failed.
    #[error("daemon: {0}")]
    Daemon(String),
    /// The netem relay failed.
    #[error("relay: {0}")]
    Relay(#[from] relay::RelayError),
    /// A Zenoh operation failed.
    #[error("zenoh: {context}: {message}")]
    Zenoh {
        /// What was being done.
        context: &'static str,
        /// Zenoh's message.
        message: String,
    },
    /// The daemon or the relay did not come up in time.
    #[error("{0} did not subscribe within {1:?}")]
    NotReady(&'static str, Duration),
    /// A robot-clock stamp does not fit a ROS time.
    #[error("stamp: {0}")]
    Stamp(#[from] StampError),
    /// A node's task panicked or a lock was poisoned by one.
    #[error("a node stopped abnormally")]
    Poisoned,
}

fn zenoh_error(context: &'static str) -> impl Fn(zenoh::Error) -> LiveError {
    move |e| LiveError::Zenoh {
        context,
        message: e.to_string(),
    }
}

/// The keys of one robot (daemon defaults under a namespace).
#[derive(Debug, Clone)]
pub struct Topics {
    /// Robot → daemon odometry.
    pub odom: String,
    /// Robot → daemon LiDAR.
    pub scan: String,
    /// Relay → daemon intent (what survived the link).
    pub intent: String,
    /// Cloud → relay intent.
    pub cloud_intent: String,
    /// Daemon → robot command.
    pub cmd_vel: String,
    /// Daemon status (JSON).
    pub status: String,
}

impl Topics {
    /// The keys of `config` (its namespace included); the cloud publishes under `cloud/` ahead of the relay.
    pub fn of(config: &DaemonConfig) -> Self {
        let k = &config.keys;
        Self {
            odom: config.key(&k.odom),
            scan: config.key(&k.scan),
            intent: config.key(&k.intent),
            cloud_intent: config.key(&format!("cloud/{}", k.intent)),
            cmd_vel: config.key(&k.cmd_vel),
            status: config.key(&k.status),
        }
    }
}

fn zenoh_config(entries: &[(&str, String)]) -> Result<zenoh::Config, LiveError> {
    let mut zc = zenoh::Config::default();
    for (key, value) in entries {
        zc.insert_json5(key, value).map_err(|e| LiveError::Zenoh {
            context: "building a session config",
            message: format!("{key}: {e}"),
        })?;
    }
    Ok(zc)
}

/// A Zenoh client configuration for `router` (no scouting: the endpoint is explicit).
///
/// # Errors
/// [`LiveError::Zenoh`] when the endpoint is not a valid JSON string.
pub fn client_config(router: &str) -> Result<zenoh::Config, LiveError> {
    zenoh_config(&[
        ("mode", "\"client\"".into()),
        ("scouting/multicast/enabled", "false".into()),
        ("connect/endpoints", serde_json::json!([router]).to_string()),
    ])
}

/// Opens a Zenoh router listening on `endpoint` (e.g. `tcp/127.0.0.1:7447`), multicast scouting off.
///
/// # Errors
/// [`LiveError::Zenoh`] when the endpoint is taken or invalid.
pub async fn open_router(endpoint: &str) -> Result<zenoh::Session, LiveError> {
    let zc = zenoh_config(&[
        ("mode", "\"router\"".into()),
        ("scouting/multicast/enabled", "false".into()),
        (
            "listen/endpoints",
            serde_json::json!([endpoint]).to_string(),
        ),
    ])?;
    zenoh::open(zc)
        .await
        .map_err(zenoh_error("opening the router"))
}

/// One live episode's setup.
#[derive(Debug, Clone)]
pub struct LiveSettings {
    /// The world, robot, VLA and metrics (its `control_hz` is the odometry rate).
    pub scenario: Scenario,
    /// Network conditions of the relay between cloud and daemon.
    pub profile: Profile,
    /// The daemon's method.
    pub mode: Mode,
    /// Key prefix of this robot (two robots on one router need two).
    pub namespace: String,
    /// The router's endpoint every node connects to.
    pub router: String,
    /// The cloud's thinking time between capture and publication, s.
    pub think_s: f64,
    /// The simulated robot's rates and command time-out.
    pub robot: RobotSettings,
    /// The daemon's braking-distance governor (its default: on; the paper's configuration: off).
    pub governor: bool,
    /// The daemon's ONNX policy (`None`: the embedded default).
    pub policy: Option<PathBuf>,
    /// Record the daemon's MCAP flight log under this directory.
    pub recordings: Option<PathBuf>,
    /// How long the daemon and relay may take to come up.
    pub startup_timeout: Duration,
}

/// The outcome of one live episode.
#[derive(Debug)]
pub struct LiveEpisode {
    /// Episode seed.
    pub seed: u64,
    /// The daemon's method.
    pub mode: Mode,
    /// What the robot saw and did.
    pub robot: RobotRun,
    /// Plans the cloud published.
    pub plans_published: u64,
    /// The relay's counters.
    pub link: LinkStats,
}

impl LiveEpisode {
    /// Outcome and metrics, on the ground truth.
    pub fn summary(&self) -> &EpisodeSummary {
        &self.robot.trace.summary
    }
}

/// The daemon configuration that fits `episode`'s robot — chassis, radius (policy and governor footprint),
/// laser mount — as a client of `router` under `namespace`; everything else at the daemon's defaults.
pub fn robot_daemon_config(episode: &Episode, router: &str, namespace: &str) -> DaemonConfig {
    let context = episode.method_context();
    let lidar = &episode.scenario().lidar;
    let mut c = DaemonConfig::default();
    c.zenoh.mode = "client".into();
    c.zenoh.connect = vec![router.to_owned()];
    c.zenoh.multicast_scouting = false;
    c.zenoh.namespace = namespace.to_owned();
    c.chassis = context.chassis;
    c.policy.robot_radius_m = context.robot_radius_m;
    c.governor.footprint_radius_m = context.robot_radius_m;
    c.laser = LaserConfig {
        x_m: lidar.mount_x_m,
        y_m: lidar.mount_y_m,
        yaw_rad: lidar.mount_yaw_rad,
    };
    c
}

/// [`robot_daemon_config`] with the settings' mode, governor, policy and recorder.
pub fn daemon_config(settings: &LiveSettings, episode: &Episode) -> DaemonConfig {
    let mut c = robot_daemon_config(episode, &settings.router, &settings.namespace);
    c.control.mode = settings.mode;
    c.governor.enabled = settings.governor;
    c.policy.file = settings.policy.clone();
    if let Some(dir) = &settings.recordings {
        c.recorder.enabled = true;
        c.recorder.dir = dir.clone();
    }
    c
}

/// Runs episode `seed` live: starts the daemon and the relay, waits until they subscribe, runs robot and
/// cloud until the episode ends, then stops everything. `on_tick` sees the episode after every tick.
///
/// # Errors
/// [`LiveError`] when any node cannot start or fails.
pub async fn run_episode(
    settings: &LiveSettings,
    seed: u64,
    on_tick: impl FnMut(&Episode),
) -> Result<LiveEpisode, LiveError> {
    let episode = Episode::new(&settings.scenario, seed)?;
    let config = daemon_config(settings, &episode);
    config
        .validate()
        .map_err(|e| LiveError::Daemon(e.to_string()))?;
    let topics = Topics::of(&config);
    let pipeline = Pipeline::from_config(&config).map_err(|e| LiveError::Daemon(e.to_string()))?;

    let (stop_daemon, daemon_stopped) = oneshot::channel::<()>();
    let daemon = tokio::spawn(asyncshield_daemon::runtime::run(config, pipeline, async {
        let _ = daemon_stopped.await;
    }));
    let mut relay_config = RelayConfig::new(
        topics.cloud_intent.clone(),
        topics.intent.clone(),
        settings.profile.clone(),
        client_config(&settings.router)?,
    );
    relay_config.seed = network_seed(seed);
    relay_config.stats_interval = Duration::from_secs(3600);
    let (stop_relay, relay_stopped) = oneshot::channel::<()>();
    let relay = tokio::spawn(relay::run(relay_config, async {
        let _ = relay_stopped.await;
    }));

    let robot_session = zenoh::open(client_config(&settings.router)?)
        .await
        .map_err(zenoh_error("opening the robot session"))?;
    let cloud_session = zenoh::open(client_config(&settings.router)?)
        .await
        .map_err(zenoh_error("opening the cloud session"))?;
    wait_for_subscriber(
        &robot_session,
        &topics.odom,
        "the daemon",
        settings.startup_timeout,
    )
    .await?;
    wait_for_subscriber(
        &cloud_session,
        &topics.cloud_intent,
        "the relay",
        settings.startup_timeout,
    )
    .await?;

    let epoch = robot_epoch();
    let (plans, plan_inbox) = mpsc::unbounded_channel();
    let think = Duration::from_secs_f64(settings.think_s);
    let (robot_run, published) = tokio::join!(
        robot::run(
            &robot_session,
            &topics,
            episode,
            epoch,
            Some(plans),
            settings.robot,
            on_tick
        ),
        cloud::run(&cloud_session, &topics.cloud_intent, plan_inbox, think),
    );
    let _ = stop_daemon.send(());
    let _ = stop_relay.send(());
    let daemon_result = daemon.await.map_err(|_| LiveError::Poisoned)?;
    let link = relay.await.map_err(|_| LiveError::Poisoned)??;
    daemon_result.map_err(|e| LiveError::Daemon(format!("{e:#}")))?;
    let robot = robot_run?;
    let plans_published = published?;
    for session in [robot_session, cloud_session] {
        session
            .close()
            .await
            .map_err(zenoh_error("closing a session"))?;
    }
    Ok(LiveEpisode {
        seed,
        mode: settings.mode,
        robot,
        plans_published,
        link,
    })
}

/// Waits until a subscriber to `key` is known to `session`, for at most `timeout`; `who` names it in the
/// error.
///
/// # Errors
/// [`LiveError::NotReady`] on time-out, [`LiveError::Zenoh`] when the probe cannot be declared.
pub async fn wait_for_subscriber(
    session: &zenoh::Session,
    key: &str,
    who: &'static str,
    timeout: Duration,
) -> Result<(), LiveError> {
    let probe = session
        .declare_publisher(key.to_owned())
        .await
        .map_err(zenoh_error("declaring a readiness probe"))?;
    let deadline = tokio::time::Instant::now() + timeout;
    loop {
        let status = probe
            .matching_status()
            .await
            .map_err(zenoh_error("reading the matching status"))?;
        if status.matching() {
            return Ok(());
        }
        if tokio::time::Instant::now() >= deadline {
            return Err(LiveError::NotReady(who, timeout));
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// The robot clock's origin: the wall clock now (a real robot stamps with its system time).
pub fn robot_epoch() -> Stamp {
    let since_unix = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    Stamp(i64::try_from(since_unix.as_nanos()).unwrap_or(i64::MAX / 2))
}
