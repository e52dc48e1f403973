//! The simulated robot alone over Zenoh: `odom` (50 Hz) and `scan` (20 Hz) out, `cmd_vel` in, in real time —
//! so robot, daemon, netem relay and cloud can run as separate processes, the way they are deployed.
//!
//! ```text
//! cargo run --example sim_robot -- --listen tcp/127.0.0.1:7447 --daemon-config /tmp/robot.toml
//! cargo run -p asyncshield-daemon --bin asyncshield -- run -c /tmp/robot.toml
//! cargo run -p asyncshield-netem -- relay --profile mixed --from cloud/asyncshield/intent \
//!     --to asyncshield/intent --connect tcp/127.0.0.1:7447 --no-multicast-scouting
//! .venv/bin/python examples/cloud_vla.py --connect tcp/127.0.0.1:7447 --key cloud/asyncshield/intent --goal X Y
//! ```
//!
//! With `--listen` the robot hosts the Zenoh router everyone connects to; with `--connect` it joins one.
//! It prints the goal in its odometry frame (what a cloud planner aims for) and, per episode, the outcome.
//! Each episode starts when a daemon subscribes to its odometry.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, bail};
use asyncshield::core::math::Point;
use asyncshield::live::{self, RobotSettings, Topics};
use asyncshield::sim::episode::Episode;
use asyncshield::sim::scenario::Scenario;
use clap::Parser;

/// The simulated robot over Zenoh.
#[derive(Parser)]
#[command(version)]
struct Args {
    /// Scenario: preset name or TOML path.
    #[arg(long, default_value = "paper-eval-mixed")]
    scenario: String,
    /// Index of the first episode in the scenario's seed list.
    #[arg(long, default_value_t = 0)]
    first_episode: u64,
    /// Episodes to run, one after the other.
    #[arg(long, default_value_t = 1)]
    episodes: u64,
    /// Host a Zenoh router on this endpoint.
    #[arg(long, conflicts_with = "connect")]
    listen: Option<String>,
    /// Join the Zenoh router at this endpoint as a client.
    #[arg(long)]
    connect: Option<String>,
    /// Key prefix of this robot.
    #[arg(long, default_value = "")]
    namespace: String,
    /// Odometry and physics rate, Hz.
    #[arg(long, default_value_t = 50.0)]
    odom_hz: f64,
    /// LiDAR rate, Hz.
    #[arg(long, default_value_t = 20.0)]
    scan_hz: f64,
    /// Write the daemon configuration that fits this robot (chassis, radius, laser, router, namespace).
    #[arg(long)]
    daemon_config: Option<PathBuf>,
    /// Write the outcome of every episode here as JSON lines.
    #[arg(long)]
    summary_json: Option<PathBuf>,
    /// How long to wait for a daemon before each episode, s.
    #[arg(long, default_value_t = 120.0)]
    wait_s: f64,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    let Some(router) = args.listen.clone().or(args.connect.clone()) else {
        bail!("give --listen ENDPOINT (host the router) or --connect ENDPOINT (join one)");
    };
    let mut scenario = Scenario::load(&args.scenario)?;
    scenario.episode.control_hz = args.odom_hz;
    scenario.episode.physics_substeps = (40.0 / args.odom_hz).ceil().max(1.0) as u32;
    scenario
        .episode
        .validate()
        .context("--odom-hz gives an invalid episode clock")?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async {
        let _router = match &args.listen {
            Some(endpoint) => Some(live::open_router(endpoint).await?),
            None => None,
        };
        let session = zenoh::open(live::client_config(&router)?)
            .await
            .map_err(|e| anyhow::anyhow!("joining {router}: {e}"))?;
        let mut lines = String::new();
        for k in 0..args.episodes {
            let seed = scenario.episode_seed(args.first_episode + k);
            let episode = Episode::new(&scenario, seed)?;
            let config = live::robot_daemon_config(&episode, &router, &args.namespace);
            if let Some(path) = &args.daemon_config {
                std::fs::write(path, config.to_toml())
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            let topics = Topics::of(&config);
            let start = episode.world().start();
            let goal = start.inverse() * Point::from(episode.world().goal().coords);
            println!(
                "episode {k}: seed {seed}, goal_odom_m {:.3} {:.3}",
                goal.x, goal.y
            );
            println!("waiting for a daemon on {} …", topics.odom);
            let wait = Duration::from_secs_f64(args.wait_s);
            live::wait_for_subscriber(&session, &topics.odom, "a daemon", wait).await?;
            let run = live::robot::run(
                &session,
                &topics,
                episode,
                live::robot_epoch(),
                None,
                RobotSettings {
                    scan_hz: args.scan_hz,
                    ..RobotSettings::default()
                },
                |_| {},
            )
            .await?;
            let s = run.trace.summary;
            println!(
                "episode {k}: {:?} after {:.2} s · {} commands received · mean CTE {:.3} m",
                s.outcome, s.duration_s, run.commands_received, s.mean_cte_m
            );
            lines.push_str(&format!(
                "{}\n",
                serde_json::json!({
                    "seed": seed,
                    "outcome": format!("{:?}", s.outcome).to_lowercase(),
                    "duration_s": s.duration_s,
                    "commands_received": run.commands_received,
                    "commands_rejected": run.commands_rejected,
                    "mean_cte_m": s.mean_cte_m,
                })
            ));
        }
        if let Some(path) = &args.summary_json {
            std::fs::write(path, lines).with_context(|| format!("writing {}", path.display()))?;
        }
        session
            .close()
            .await
            .map_err(|e| anyhow::anyhow!("closing the session: {e}"))?;
        anyhow::Ok(())
    })
}
