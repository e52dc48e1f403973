//! `asyncshield-netem`: the network degradation tool.
//!
//! - `relay`: republish a Zenoh key on another through a profile (real time).
//! - `tc`: print the equivalent `tc qdisc … netem …` line, or why there is none.
//! - `trace`: print the virtual-time decisions of a profile and seed as CSV (for plots).
//!
//! Exit codes: 0 success; 1 runtime failure (Zenoh), or `tc` found no equivalent; 2 bad flags or profile.

use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context as _;
use asyncshield_netem::relay::{self, DEFAULT_QUEUE_LIMIT, RelayConfig};
use asyncshield_netem::{Link, Profile, SendDecision};
use clap::{Args, Parser, Subcommand};
use tracing_subscriber::EnvFilter;

#[derive(Debug, Parser)]
#[command(
    version,
    about = "Seeded network degradation: Zenoh relay, tc netem translation, traces"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Subscribe to one key expression and republish each sample on another after the profile's delay.
    Relay(RelayArgs),
    /// Print the `tc qdisc add … netem …` line equivalent to a profile.
    Tc {
        #[command(flatten)]
        profile: ProfileArgs,
        /// Network device of the printed command.
        #[arg(long, default_value = "eth0")]
        dev: String,
    },
    /// Print one message's fate per line as CSV: seq,sent_s,decision,arrival_s,delay_s.
    Trace {
        #[command(flatten)]
        profile: ProfileArgs,
        /// Number of messages.
        #[arg(long, default_value_t = 1000)]
        count: u32,
        /// Send period (s).
        #[arg(long, default_value_t = 0.1)]
        period_s: f64,
    },
}

#[derive(Debug, Args)]
struct ProfileArgs {
    /// Preset (ideal, mixed, train, jitter) or path to a profile TOML file.
    #[arg(long)]
    profile: String,
    /// Seed of the episode draw and of every decision.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

#[derive(Debug, Args)]
struct RelayArgs {
    /// Key expression to subscribe to.
    #[arg(long)]
    from: String,
    /// Key to republish on.
    #[arg(long)]
    to: String,
    #[command(flatten)]
    profile: ProfileArgs,
    /// Zenoh configuration file (JSON5); the flags below are applied on top of it.
    #[arg(long)]
    zenoh_config: Option<std::path::PathBuf>,
    /// Endpoint to connect to, e.g. tcp/192.168.1.10:7447 (repeatable).
    #[arg(long)]
    connect: Vec<String>,
    /// Endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable).
    #[arg(long)]
    listen: Vec<String>,
    /// Disable multicast scouting (use with explicit --connect / --listen).
    #[arg(long)]
    no_multicast_scouting: bool,
    /// Most samples in flight; samples arriving while it is full are dropped.
    #[arg(long, default_value_t = DEFAULT_QUEUE_LIMIT)]
    queue_limit: usize,
    /// Period of the stats line on stderr (s).
    #[arg(long, default_value_t = 5.0)]
    stats_interval_s: f64,
}

/// How a command failed, which decides the exit code.
enum Failure {
    /// Bad flags or profile: exit 2.
    BadConfig(anyhow::Error),
    /// The command ran and failed: exit 1.
    Runtime(anyhow::Error),
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(err) => {
            let _ = err.print();
            return if err.use_stderr() {
                ExitCode::from(2)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .init();
    let result = match cli.command {
        Command::Relay(args) => relay_config(args)
            .map_err(Failure::BadConfig)
            .and_then(run_relay),
        Command::Tc { profile, dev } => tc(&profile, &dev),
        Command::Trace {
            profile,
            count,
            period_s,
        } => trace(&profile, count, period_s),
    };
    match result {
        Ok(code) => code,
        Err(Failure::BadConfig(err)) => {
            tracing::error!("{err:#}");
            ExitCode::from(2)
        }
        Err(Failure::Runtime(err)) => {
            tracing::error!("{err:#}");
            ExitCode::from(1)
        }
    }
}

fn load(args: &ProfileArgs) -> Result<Profile, Failure> {
    Profile::load(&args.profile).map_err(|e| Failure::BadConfig(e.into()))
}

fn tc(args: &ProfileArgs, dev: &str) -> Result<ExitCode, Failure> {
    let profile = load(args)?;
    match profile.episode(args.seed).tc_netem(dev) {
        Ok(tc) => {
            println!("{}", tc.line);
            for note in tc.notes {
                eprintln!("note: {note}");
            }
            if profile.fixed().is_none() {
                eprintln!(
                    "note: `{}` is randomised per episode; this is the episode of seed {}",
                    args.profile, args.seed
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Err(none) => {
            eprintln!("`{}` has no tc netem equivalent:", args.profile);
            for reason in none.reasons {
                eprintln!("  - {reason}");
            }
            Ok(ExitCode::from(1))
        }
    }
}

fn trace(args: &ProfileArgs, count: u32, period_s: f64) -> Result<ExitCode, Failure> {
    if !(period_s.is_finite() && period_s > 0.0) {
        return Err(Failure::BadConfig(anyhow::anyhow!(
            "--period-s must be a positive number of seconds"
        )));
    }
    let mut link: Link<()> = Link::new(&load(args)?, args.seed);
    println!("seq,sent_s,decision,arrival_s,delay_s");
    for seq in 0..count {
        let sent_s = f64::from(seq) * period_s;
        let (decision, arrival) = match link.send((sent_s * 1e9).round() as i64, ()) {
            SendDecision::Delivered { arrival_ns } => {
                let arrival_s = arrival_ns as f64 * 1e-9;
                (
                    "delivered",
                    format!("{arrival_s:.9},{:.9}", arrival_s - sent_s),
                )
            }
            SendDecision::DroppedByLoss => ("loss", ",".to_owned()),
            SendDecision::DroppedByBlackout => ("blackout", ",".to_owned()),
            SendDecision::DroppedByOverflow => ("overflow", ",".to_owned()),
        };
        println!("{seq},{sent_s:.9},{decision},{arrival}");
        link.deliver(i64::MAX).for_each(drop);
    }
    Ok(ExitCode::SUCCESS)
}

fn relay_config(args: RelayArgs) -> anyhow::Result<RelayConfig> {
    let profile = Profile::load(&args.profile.profile)?;
    let mut zenoh = match &args.zenoh_config {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("reading zenoh config {}", path.display()))?,
        None => zenoh::Config::default(),
    };
    for (key, flag, endpoints) in [
        ("connect/endpoints", "--connect", &args.connect),
        ("listen/endpoints", "--listen", &args.listen),
    ] {
        if !endpoints.is_empty() {
            zenoh
                .insert_json5(key, &serde_json::to_string(endpoints)?)
                .map_err(|e| anyhow::anyhow!("{e}"))
                .with_context(|| format!("{flag} {endpoints:?}"))?;
        }
    }
    if args.no_multicast_scouting {
        zenoh
            .insert_json5("scouting/multicast/enabled", "false")
            .map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    anyhow::ensure!(
        args.stats_interval_s.is_finite() && args.stats_interval_s > 0.0,
        "--stats-interval-s must be a positive number of seconds"
    );
    anyhow::ensure!(args.queue_limit > 0, "--queue-limit must be at least 1");
    Ok(RelayConfig {
        seed: args.profile.seed,
        queue_limit: args.queue_limit,
        stats_interval: Duration::from_secs_f64(args.stats_interval_s),
        ..RelayConfig::new(args.from, args.to, profile, zenoh)
    })
}

fn run_relay(config: RelayConfig) -> Result<ExitCode, Failure> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting tokio")
        .map_err(Failure::Runtime)?;
    runtime.block_on(async {
        let mut terminate =
            tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
                .context("installing the SIGTERM handler")
                .map_err(Failure::Runtime)?;
        let shutdown = async move {
            tokio::select! {
                _ = tokio::signal::ctrl_c() => tracing::info!("SIGINT: shutting down"),
                _ = terminate.recv() => tracing::info!("SIGTERM: shutting down"),
            }
        };
        relay::run(config, shutdown)
            .await
            .map_err(|e| Failure::Runtime(e.into()))?;
        Ok(ExitCode::SUCCESS)
    })
}
