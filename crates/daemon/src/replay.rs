//! `asyncshield replay`: re-runs a flight recording through the same pipeline in virtual time.
//!
//! Inputs are fed in recorded order with their recorded arrival times and the pipeline is ticked at each
//! recorded `cmd_vel` time, so for the same binary, configuration and model the outputs must match the
//! recording bit for bit. A recording is self-describing: the resolved configuration is in its metadata.

use crate::config::Config;
use crate::pipeline::{InputKind, MonoNs, Pipeline};
use crate::recorder::{Channel, METADATA_NAME, ORIGIN_KEY};
use anyhow::{Context, bail};

/// The first output that differed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mismatch {
    /// Tick time (monotonic ns) of the output.
    pub at: MonoNs,
    /// `cmd_vel` or `subgoal`.
    pub output: &'static str,
    /// What happened.
    pub detail: String,
}

/// What a replay found.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReplayReport {
    /// Inputs fed.
    pub inputs: u64,
    /// Ticks re-run (recorded `cmd_vel` messages).
    pub ticks: u64,
    /// Outputs compared (`cmd_vel` and `subgoal`).
    pub outputs_compared: u64,
    /// Outputs that differed.
    pub mismatches: u64,
    /// The first few differences.
    pub first_mismatches: Vec<Mismatch>,
}

impl ReplayReport {
    /// Whether every output matched bit for bit.
    pub fn matches(&self) -> bool {
        self.mismatches == 0 && self.ticks > 0
    }
}

/// The resolved configuration stored in a recording.
///
/// # Errors
/// When the file is not an MCAP written by this daemon.
pub fn recorded_config(mcap_bytes: &[u8]) -> anyhow::Result<Config> {
    let summary = mcap::Summary::read(mcap_bytes)?.context("recording has no summary (was it finished?)")?;
    for index in &summary.metadata_indexes {
        if index.name == METADATA_NAME {
            let meta = mcap::read::metadata(mcap_bytes, index)?;
            let toml = meta.metadata.get("config_toml").context("metadata lacks config_toml")?;
            return Config::from_toml(toml).context("recorded config");
        }
    }
    bail!("no `{METADATA_NAME}` metadata: not an asyncshield recording")
}

const KEPT_MISMATCHES: usize = 10;

impl ReplayReport {
    fn mismatch(&mut self, at: MonoNs, output: &'static str, detail: String) {
        self.mismatches += 1;
        if self.first_mismatches.len() < KEPT_MISMATCHES {
            self.first_mismatches.push(Mismatch { at, output, detail });
        }
    }
}

/// Feeds a recording through `pipeline` (built from [`recorded_config`]) and compares its outputs.
///
/// # Errors
/// When the file cannot be parsed as MCAP.
pub fn replay(mcap_bytes: &[u8], config: &Config, pipeline: &mut Pipeline) -> anyhow::Result<ReplayReport> {
    let mut report = ReplayReport::default();
    let mut pending_subgoal: Option<(MonoNs, Vec<u8>)> = None;
    for message in mcap::MessageStream::new(mcap_bytes)? {
        let message = message?;
        let origin = message.channel.metadata.get(ORIGIN_KEY).map_or("", String::as_str);
        let Some(channel) = Channel::identify(config, &message.channel.topic, origin) else { continue };
        let at = i64::try_from(message.log_time).unwrap_or(i64::MAX);
        let data = &message.data[..];
        match channel {
            Channel::Odom => pipeline.on_input(InputKind::Odometry, at, data),
            Channel::Scan => pipeline.on_input(InputKind::Scan, at, data),
            Channel::Intent => pipeline.on_input(InputKind::Intent, at, data),
            Channel::CmdVel => {
                if let Some((t, _)) = pending_subgoal.take() {
                    report.mismatch(t, "subgoal", "replay produced a sub-goal the recording lacks".into());
                }
                let out = pipeline.tick(at);
                report.ticks += 1;
                report.outputs_compared += 1;
                if out.cmd_vel != data {
                    report.mismatch(at, "cmd_vel", format!("replayed {:02x?} recorded {:02x?}", out.cmd_vel, data));
                }
                pending_subgoal = out.subgoal_msg.map(|m| (at, m));
            }
            Channel::Subgoal => {
                report.outputs_compared += 1;
                match pending_subgoal.take() {
                    Some((_, replayed)) if replayed == data => {}
                    Some(_) => report.mismatch(at, "subgoal", "sub-goal bytes differ".into()),
                    None => report.mismatch(at, "subgoal", "recording has a sub-goal the replay lacks".into()),
                }
            }
            Channel::ShutdownCmdVel | Channel::Status => continue,
        }
        if matches!(channel, Channel::Odom | Channel::Scan | Channel::Intent) {
            report.inputs += 1;
        }
    }
    if let Some((t, _)) = pending_subgoal {
        report.mismatch(t, "subgoal", "replay produced a sub-goal the recording lacks".into());
    }
    Ok(report)
}
