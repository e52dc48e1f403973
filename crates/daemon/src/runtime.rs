//! The daemon's I/O shell around the [`Pipeline`]: a Zenoh session, non-blocking subscribers, a fixed-rate
//! control loop, systemd notifications and a clean stop.
//!
//! Subscriber callbacks only stamp the arrival time and `try_send` the payload into a bounded queue (a full
//! queue drops and counts, it never blocks Zenoh). The control loop drains the queue into the pipeline, ticks
//! it and publishes; it is the only place the pipeline is touched, so the pipeline needs no locks. With
//! `recorder.enabled`, every drained input (at its arrival time, in processing order) and every output (at
//! its tick time) goes to the flight recorder, in the order the pipeline saw them, which is what makes
//! `asyncshield replay` exact.

use crate::config::Config;
use crate::pipeline::{InputKind, MonoNs, Pipeline, TickOutput};
use crate::recorder::{Channel, Recorder};
use crate::status::LoopTiming;
use anyhow::{Context, anyhow};
use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use tokio::sync::mpsc;
use tokio::time::{Instant, MissedTickBehavior};
use zenoh::qos::{CongestionControl, Priority};

/// Payloads waiting for the next tick; beyond this, inputs are dropped and counted (`queue_full`).
const INPUT_QUEUE_LEN: usize = 1024;

/// Zero commands published on shutdown, one per tick period, so a lossy link still delivers one.
const SHUTDOWN_ZERO_COMMANDS: usize = 3;

/// One payload and when it arrived.
struct Arrival {
    kind: InputKind,
    at: MonoNs,
    payload: Vec<u8>,
}

/// Builds the Zenoh configuration: the user's file (if any) plus the endpoints and mode from our config.
///
/// # Errors
/// When the file cannot be read or a value is rejected by Zenoh.
pub fn zenoh_config(config: &Config) -> anyhow::Result<zenoh::Config> {
    let z = &config.zenoh;
    let mut zc = match &z.config_file {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| anyhow!("{e}"))
            .with_context(|| format!("zenoh config {}", path.display()))?,
        None => {
            let mut zc = zenoh::Config::default();
            zc.insert_json5("mode", &serde_json::to_string(&z.mode)?)
                .map_err(|e| anyhow!("zenoh.mode: {e}"))?;
            zc.insert_json5(
                "scouting/multicast/enabled",
                &z.multicast_scouting.to_string(),
            )
            .map_err(|e| anyhow!("zenoh.multicast_scouting: {e}"))?;
            zc
        }
    };
    if !z.connect.is_empty() {
        zc.insert_json5("connect/endpoints", &serde_json::to_string(&z.connect)?)
            .map_err(|e| anyhow!("zenoh.connect: {e}"))?;
    }
    if !z.listen.is_empty() {
        zc.insert_json5("listen/endpoints", &serde_json::to_string(&z.listen)?)
            .map_err(|e| anyhow!("zenoh.listen: {e}"))?;
    }
    Ok(zc)
}

fn notify(states: &[sd_notify::NotifyState<'_>]) {
    // Outside systemd NOTIFY_SOCKET is unset and this is a no-op; a failure to notify must not stop control.
    let _ = sd_notify::notify(states);
}

/// Runs the daemon until `shutdown` completes, then publishes zero commands and
/// closes the session.
///
/// # Errors
/// When the session cannot be opened or a key cannot be declared (exit code 1 in the binary). Per-tick
/// problems never end the loop.
pub async fn run(
    config: Config,
    mut pipeline: Pipeline,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<()> {
    let session = zenoh::open(zenoh_config(&config)?)
        .await
        .map_err(|e| anyhow!("opening zenoh session: {e}"))?;
    let start = Instant::now();
    let mut recorder = start_recorder(&config);
    let (tx, mut rx) = mpsc::channel::<Arrival>(INPUT_QUEUE_LEN);
    let dropped = Arc::new(AtomicU64::new(0));
    let mut subscribers = Vec::new();
    for (kind, key) in [
        (InputKind::Odometry, &config.keys.odom),
        (InputKind::Scan, &config.keys.scan),
        (InputKind::Intent, &config.keys.intent),
    ] {
        let (tx, dropped) = (tx.clone(), Arc::clone(&dropped));
        let key = config.key(key);
        let subscriber = session
            .declare_subscriber(key.clone())
            .callback(move |sample| {
                let at = start.elapsed().as_nanos() as MonoNs;
                let payload = sample.payload().to_bytes().into_owned();
                if tx.try_send(Arrival { kind, at, payload }).is_err() {
                    dropped.fetch_add(1, Ordering::Relaxed);
                }
            })
            .await
            .map_err(|e| anyhow!("subscribing to {key}: {e}"))?;
        subscribers.push(subscriber);
    }
    drop(tx);
    let cmd_vel_key = config.key(&config.keys.cmd_vel);
    let cmd_vel = session
        .declare_publisher(cmd_vel_key.clone())
        .congestion_control(CongestionControl::Drop)
        .priority(Priority::RealTime)
        .express(true)
        .await
        .map_err(|e| anyhow!("declaring {cmd_vel_key}: {e}"))?;
    let subgoal = session
        .declare_publisher(config.key(&config.keys.subgoal))
        .congestion_control(CongestionControl::Drop)
        .await
        .map_err(|e| anyhow!("declaring subgoal: {e}"))?;
    let status = session
        .declare_publisher(config.key(&config.keys.status))
        .await
        .map_err(|e| anyhow!("declaring status: {e}"))?;

    tracing::info!(zid = %session.zid(), mode = ?config.control.mode, rate_hz = config.control.rate_hz, "asyncshield running");
    notify(&[
        sd_notify::NotifyState::Ready,
        sd_notify::NotifyState::Status("running: starting"),
    ]);

    let period = config.tick_period();
    let status_every =
        ((config.control.status_period_s / period.as_secs_f64()).round() as u64).max(1);
    let mut interval = tokio::time::interval(period);
    interval.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let mut timing = LoopTiming::default();
    let mut last_state = pipeline.state();
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            biased;
            () = &mut shutdown => break,
            _ = interval.tick() => {
                let tick_start = Instant::now();
                let expected = (tick_start - start).as_nanos() / period.as_nanos();
                timing.missed_ticks = (expected as u64).saturating_sub(timing.ticks);
                while let Ok(input) = rx.try_recv() {
                    pipeline.on_input(input.kind, input.at, &input.payload);
                    if let Some(r) = &mut recorder {
                        r.record(input.kind.into(), input.at, input.payload);
                    }
                }
                // Read after draining, so every input this tick consumed arrived no later than `now`.
                let now = start.elapsed().as_nanos() as MonoNs;
                let TickOutput { state, cmd_vel: command, subgoal_msg, .. } = pipeline.tick(now);
                put(&cmd_vel, &command).await;
                if let Some(goal) = &subgoal_msg {
                    put(&subgoal, goal).await;
                }
                if let Some(r) = &mut recorder {
                    // The cmd_vel record marks the tick: replay ticks at its time.
                    r.record(Channel::CmdVel, now, command);
                    if let Some(goal) = subgoal_msg {
                        r.record(Channel::Subgoal, now, goal);
                    }
                }
                notify(&[sd_notify::NotifyState::Watchdog]);
                if state != last_state {
                    last_state = state;
                    notify(&[sd_notify::NotifyState::Status(&format!("running: {}", state.as_str()))]);
                }
                timing.ticks += 1;
                let compute_us = tick_start.elapsed().as_micros() as u64;
                timing.last_tick_us = compute_us;
                timing.max_tick_us = timing.max_tick_us.max(compute_us);
                if timing.ticks % status_every == 0 {
                    let mut s = pipeline.status(now, timing);
                    let queue_full = dropped.load(Ordering::Relaxed);
                    if queue_full > 0 {
                        s.rejected.entry("queue").or_default().insert("queue_full", queue_full);
                    }
                    if let Some(r) = &recorder {
                        let c = r.counters();
                        for (reason, n) in [("dropped", &c.dropped), ("io_errors", &c.io_errors)] {
                            let n = n.load(Ordering::Relaxed);
                            if n > 0 {
                                s.rejected.entry("recorder").or_default().insert(reason, n);
                            }
                        }
                    }
                    let json = s.to_json();
                    put(&status, &json).await;
                    if let Some(r) = &mut recorder {
                        r.record(Channel::Status, now, json);
                    }
                }
            }
        }
    }

    tracing::info!("shutting down: publishing zero commands");
    notify(&[
        sd_notify::NotifyState::Stopping,
        sd_notify::NotifyState::Status("stopping"),
    ]);
    for i in 0..SHUTDOWN_ZERO_COMMANDS {
        let now = start.elapsed().as_nanos() as MonoNs;
        let zero = pipeline.zero_cmd_vel(now);
        put(&cmd_vel, &zero).await;
        if let Some(r) = &mut recorder {
            r.record(Channel::ShutdownCmdVel, now, zero);
        }
        if i + 1 < SHUTDOWN_ZERO_COMMANDS {
            tokio::time::sleep(period).await;
        }
    }
    if let Some(r) = recorder {
        finish_recorder(r).await;
    }
    drop(subscribers);
    session
        .close()
        .await
        .map_err(|e| anyhow!("closing zenoh session: {e}"))?;
    Ok(())
}

/// The flight recorder, when enabled and its thread starts (a recorder that cannot start is logged and
/// skipped: it never keeps the robot from being controlled).
fn start_recorder(config: &Config) -> Option<Recorder> {
    if !config.recorder.enabled {
        return None;
    }
    let start_unix_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX));
    match Recorder::start(config, start_unix_ns) {
        Ok(r) => Some(r),
        Err(e) => {
            tracing::error!(cause = %e, "flight recorder disabled");
            None
        }
    }
}

/// Writes out the queue and finishes the file, off the async workers (it blocks on disk I/O).
async fn finish_recorder(recorder: Recorder) {
    match tokio::task::spawn_blocking(move || recorder.finish()).await {
        Ok(c) => tracing::info!(
            dropped = c.dropped.load(Ordering::Relaxed),
            io_errors = c.io_errors.load(Ordering::Relaxed),
            "flight recorder flushed"
        ),
        Err(e) => tracing::error!(cause = %e, "flight recorder did not finish"),
    }
}

async fn put(publisher: &zenoh::pubsub::Publisher<'_>, payload: &[u8]) {
    if let Err(e) = publisher.put(payload.to_vec()).await {
        tracing::warn!(key = %publisher.key_expr(), cause = %e, "publish failed");
    }
}
