//! The JSON status the daemon publishes on `asyncshield/status` (schema version 1, documented in the README).
//!
//! A status message answers the operator's first three questions without a debugger: what state is the
//! daemon in, how fresh is each input, and what has it refused and why.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Version of the status schema; bumped on any incompatible change.
pub const STATUS_SCHEMA_VERSION: u32 = 1;

/// The daemon's control state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum State {
    /// No odometry or no scan received yet: zero command.
    Starting,
    /// Inputs are alive but no packet has been adopted: zero command.
    WaitingForIntent,
    /// Following the adopted packet.
    Tracking,
    /// The packet is older than `watchdog.intent_timeout_s`: decelerating to a stop.
    IntentExpired,
    /// Odometry older than `watchdog.odom_timeout_s` (by arrival): zero command.
    OdometryStale,
    /// LiDAR older than `watchdog.scan_timeout_s` (by arrival): zero command.
    ScanStale,
    /// This tick could not compute a command (policy or look-up failure): zero command.
    Fault,
}

impl State {
    /// The snake_case name used in status and logs.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Starting => "starting",
            Self::WaitingForIntent => "waiting_for_intent",
            Self::Tracking => "tracking",
            Self::IntentExpired => "intent_expired",
            Self::OdometryStale => "odometry_stale",
            Self::ScanStale => "scan_stale",
            Self::Fault => "fault",
        }
    }
}

/// Seconds since each input last arrived (monotonic daemon clock); `null` if never.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct InputAges {
    /// Last accepted odometry.
    pub odom_s: Option<f64>,
    /// Last accepted scan.
    pub scan_s: Option<f64>,
    /// Last adopted packet.
    pub intent_s: Option<f64>,
}

/// Rejected-input counters: input (`odom`, `scan`, `intent`) → reason → count.
pub type Rejections = BTreeMap<&'static str, BTreeMap<&'static str, u64>>;

/// Timing of the control loop.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LoopTiming {
    /// Ticks run since start.
    pub ticks: u64,
    /// Ticks skipped because the loop fell behind.
    pub missed_ticks: u64,
    /// Compute time of the last tick (inputs drained, command published), µs.
    pub last_tick_us: u64,
    /// Largest tick compute time since start, µs.
    pub max_tick_us: u64,
}

/// One status message.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Status {
    /// [`STATUS_SCHEMA_VERSION`].
    pub schema_version: u32,
    /// Current state.
    pub state: State,
    /// `asyncshield` or `no_temporal_alignment`.
    pub mode: crate::config::Mode,
    /// Monotonic daemon time of this status, s since start.
    pub uptime_s: f64,
    /// Input freshness.
    pub input_age_s: InputAges,
    /// `now − t_a` of the adopted packet, on the robot clock (estimated as the newest odometry stamp plus
    /// the time since it arrived), s; `null` before the first packet.
    pub intent_latency_s: Option<f64>,
    /// Anchor `t_a` of the adopted packet, robot-clock ns.
    pub intent_anchor_ns: Option<i64>,
    /// Packets adopted since start.
    pub packets_adopted: u64,
    /// Rejected inputs by input and reason.
    pub rejected: Rejections,
    /// The last published command: `[vx_mps, vy_mps, wz_radps]`.
    pub command: [f64; 3],
    /// Loop timing.
    #[serde(rename = "loop")]
    pub loop_timing: LoopTiming,
}

impl Status {
    /// The JSON payload.
    pub fn to_json(&self) -> Vec<u8> {
        // Only finite numbers, strings and maps: serialisation cannot fail.
        serde_json::to_vec(self).unwrap_or_default()
    }
}
