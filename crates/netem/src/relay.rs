//! The real-time relay: subscribes to one Zenoh key expression and republishes every sample on another after
//! the profile's delay, or drops it, so a real cloud server and a real robot can be put behind the paper's
//! network conditions (e.g. the "Extreme Network Jitter" test).
//!
//! The relay runs the same [`Link`] as the simulator, on a clock that starts at 0 when the relay starts
//! (`now_ns` = nanoseconds since start), so a profile and seed give the same decision sequence for the same
//! sequence of samples. Payload, encoding, attachment and kind (put / delete) are forwarded unchanged.
//!
//! Overflow policy: at most `queue_limit` samples are in flight; a sample that arrives while the queue is full
//! is dropped (tail drop, as `tc netem limit`) and counted as `dropped_by_overflow`. Memory is therefore
//! bounded by `queue_limit` payloads. On shutdown, samples still in flight are discarded: releasing them early
//! would break the profile.

use std::future::Future;
use std::time::Duration;

use tokio::time::{Instant, MissedTickBehavior};
use tracing::{info, warn};
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::sample::{Sample, SampleKind};

use crate::link::{Link, LinkStats, SendDecision};
use crate::profile::Profile;

/// Everything the relay needs; see the `asyncshield-netem relay` flags.
#[derive(Debug)]
pub struct RelayConfig {
    /// Key expression to subscribe to.
    pub from: String,
    /// Key to republish on (a single key, not a pattern).
    pub to: String,
    /// The network conditions to apply.
    pub profile: Profile,
    /// Seed of the episode draw and of every decision.
    pub seed: u64,
    /// The Zenoh session configuration (mode, endpoints, scouting, TLS, …).
    pub zenoh: zenoh::Config,
    /// Most samples in flight; further arrivals are dropped.
    pub queue_limit: usize,
    /// Period of the stats line on stderr.
    pub stats_interval: Duration,
}

impl RelayConfig {
    /// A configuration with the default queue limit (10 000) and stats period (5 s).
    pub fn new(
        from: impl Into<String>,
        to: impl Into<String>,
        profile: Profile,
        zenoh: zenoh::Config,
    ) -> Self {
        Self {
            from: from.into(),
            to: to.into(),
            profile,
            seed: 0,
            zenoh,
            queue_limit: DEFAULT_QUEUE_LIMIT,
            stats_interval: Duration::from_secs(5),
        }
    }
}

/// Default in-flight cap: 1.5 s delay spikes at 1 kHz input keep 1 500 samples in flight; 10 000 leaves room
/// for bursts while bounding memory.
pub const DEFAULT_QUEUE_LIMIT: usize = 10_000;

/// Why the relay could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RelayError {
    /// A Zenoh operation failed: opening the session (bad config, endpoint in use) or declaring an entity
    /// (invalid key expression).
    #[error("zenoh: {context}: {source}")]
    Zenoh {
        /// What the relay was doing.
        context: String,
        /// Zenoh's error.
        source: zenoh::Error,
    },
}

fn zenoh_error(context: impl Into<String>) -> impl FnOnce(zenoh::Error) -> RelayError {
    let context = context.into();
    move |source| RelayError::Zenoh { context, source }
}

/// A sample in flight: what is needed to republish it unchanged.
#[derive(Debug)]
struct Forward {
    kind: SampleKind,
    payload: ZBytes,
    encoding: Encoding,
    attachment: Option<ZBytes>,
}

impl From<Sample> for Forward {
    fn from(sample: Sample) -> Self {
        Self {
            kind: sample.kind(),
            payload: sample.payload().clone(),
            encoding: sample.encoding().clone(),
            attachment: sample.attachment().cloned(),
        }
    }
}

/// Runs the relay until `shutdown` completes or the session closes; returns the final counters.
///
/// # Errors
/// [`RelayError`] when the session cannot be opened or the keys cannot be declared. Failures to republish
/// one sample are logged (rate-limited to one line per stats period) and counted, not returned.
pub async fn run(config: RelayConfig, shutdown: impl Future) -> Result<LinkStats, RelayError> {
    let session = zenoh::open(config.zenoh)
        .await
        .map_err(zenoh_error("opening the session"))?;
    let subscriber = session
        .declare_subscriber(config.from.as_str())
        .await
        .map_err(zenoh_error(format!("subscribing to `{}`", config.from)))?;
    let publisher = session
        .declare_publisher(config.to.as_str())
        .await
        .map_err(zenoh_error(format!(
            "declaring a publisher on `{}`",
            config.to
        )))?;

    let mut link: Link<Forward> =
        Link::new(&config.profile, config.seed).with_queue_limit(config.queue_limit);
    info!(
        from = %config.from,
        to = %config.to,
        seed = config.seed,
        profile = %config.profile.description,
        queue_limit = config.queue_limit,
        "relay running"
    );
    let start = Instant::now();
    let mut stats = StatsWindow::default();
    let mut ticker = tokio::time::interval_at(start + config.stats_interval, config.stats_interval);
    ticker.set_missed_tick_behavior(MissedTickBehavior::Skip);
    tokio::pin!(shutdown);

    loop {
        let next_due = link
            .next_arrival_ns()
            .map(|ns| start + Duration::from_nanos(ns.max(0) as u64));
        tokio::select! {
            _ = &mut shutdown => break,
            received = subscriber.recv_async() => {
                let Ok(sample) = received else { break };
                let now_ns = elapsed_ns(start);
                if let SendDecision::Delivered { arrival_ns } = link.send(now_ns, Forward::from(sample)) {
                    stats.delays_ns.push(arrival_ns - now_ns);
                }
            }
            () = sleep_until(next_due) => {
                for forward in link.deliver(elapsed_ns(start)) {
                    let result = match forward.kind {
                        SampleKind::Put => {
                            publisher
                                .put(forward.payload)
                                .encoding(forward.encoding)
                                .attachment(forward.attachment)
                                .await
                        }
                        SampleKind::Delete => publisher.delete().attachment(forward.attachment).await,
                    };
                    if let Err(cause) = result {
                        stats.publish_failures += 1;
                        stats.last_failure = Some(cause.to_string());
                    }
                }
            }
            _ = ticker.tick() => stats.log(&link),
        }
    }
    stats.log(&link);
    let final_stats = link.stats();
    info!(in_flight_discarded = link.in_flight(), "relay stopped");
    drop((subscriber, publisher));
    if let Err(cause) = session.close().await {
        warn!(%cause, "closing the zenoh session");
    }
    Ok(final_stats)
}

fn elapsed_ns(start: Instant) -> i64 {
    i64::try_from(start.elapsed().as_nanos()).unwrap_or(i64::MAX)
}

async fn sleep_until(deadline: Option<Instant>) {
    match deadline {
        Some(deadline) => tokio::time::sleep_until(deadline).await,
        None => std::future::pending().await,
    }
}

/// What happened since the last stats line.
#[derive(Debug, Default)]
struct StatsWindow {
    delays_ns: Vec<i64>,
    publish_failures: u64,
    last_failure: Option<String>,
}

impl StatsWindow {
    /// Logs the totals and this window's delay percentiles, then starts a new window.
    fn log<T>(&mut self, link: &Link<T>) {
        let s = link.stats();
        let p50_ms = percentile_ms(&mut self.delays_ns, 0.50);
        let p99_ms = percentile_ms(&mut self.delays_ns, 0.99);
        info!(
            received = s.sent,
            forwarded = s.delivered,
            dropped_by_loss = s.dropped_by_loss,
            dropped_by_blackout = s.dropped_by_blackout,
            dropped_by_overflow = s.dropped_by_overflow,
            in_flight = link.in_flight(),
            window_delayed = self.delays_ns.len(),
            p50_delay_ms = p50_ms.map(tracing::field::display),
            p99_delay_ms = p99_ms.map(tracing::field::display),
            "relay stats"
        );
        if let Some(cause) = self.last_failure.take() {
            warn!(failures = self.publish_failures, %cause, "republishing failed");
        }
        self.delays_ns.clear();
        self.publish_failures = 0;
    }
}

/// The `p`-quantile of `delays_ns` in milliseconds (nearest rank), `None` when empty.
fn percentile_ms(delays_ns: &mut [i64], p: f64) -> Option<String> {
    if delays_ns.is_empty() {
        return None;
    }
    let rank = ((delays_ns.len() - 1) as f64 * p).round() as usize;
    let (_, value, _) = delays_ns.select_nth_unstable(rank);
    Some(format!("{:.1}", *value as f64 * 1e-6))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_use_nearest_rank() {
        let mut delays: Vec<i64> = (1..=100).rev().map(|ms| ms * 1_000_000).collect();
        assert_eq!(percentile_ms(&mut delays, 0.5).as_deref(), Some("51.0"));
        assert_eq!(percentile_ms(&mut delays, 0.99).as_deref(), Some("99.0"));
        assert_eq!(percentile_ms(&mut [], 0.5), None);
    }
}
