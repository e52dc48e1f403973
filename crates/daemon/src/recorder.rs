//! The MCAP flight recorder: every input and output, in processing order, with its arrival or tick time.
//!
//! Recording is not logging: the file holds the exact CDR bytes the pipeline consumed and produced, the
//! `ros2msg` schemas (so Foxglove decodes every channel) and the resolved configuration, which is what
//! `asyncshield replay` needs to re-run the pipeline and check it reproduces the outputs bit for bit.
//! `log_time` and `publish_time` are the daemon's monotonic nanoseconds since start (the pipeline's clock);
//! the wall-clock start time is in the metadata. Files rotate by size and age; the oldest are deleted so at
//! most `recorder.max_files` remain.

use crate::config::Config;
use crate::msg::{self, Message, MsgDef};
use crate::pipeline::{InputKind, MonoNs};
use anyhow::Context;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Metadata record holding the run's identity and resolved configuration.
pub const METADATA_NAME: &str = "asyncshield";
/// Channel metadata key telling why an output was sent (`tick` or `shutdown`).
pub const ORIGIN_KEY: &str = "origin";

/// A recorded stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Channel {
    /// Input `keys.odom`.
    Odom,
    /// Input `keys.scan`.
    Scan,
    /// Input `keys.intent`.
    Intent,
    /// Output `keys.cmd_vel`, one per tick.
    CmdVel,
    /// Output `keys.cmd_vel`, the zero commands sent on shutdown.
    ShutdownCmdVel,
    /// Output `keys.subgoal`.
    Subgoal,
    /// Output `keys.status` (JSON).
    Status,
}

impl From<InputKind> for Channel {
    fn from(kind: InputKind) -> Self {
        match kind {
            InputKind::Odometry => Self::Odom,
            InputKind::Scan => Self::Scan,
            InputKind::Intent => Self::Intent,
        }
    }
}

impl Channel {
    const ALL: [Self; 7] =
        [Self::Odom, Self::Scan, Self::Intent, Self::CmdVel, Self::ShutdownCmdVel, Self::Subgoal, Self::Status];

    fn topic(self, config: &Config) -> String {
        let k = &config.keys;
        config.key(match self {
            Self::Odom => &k.odom,
            Self::Scan => &k.scan,
            Self::Intent => &k.intent,
            Self::CmdVel | Self::ShutdownCmdVel => &k.cmd_vel,
            Self::Subgoal => &k.subgoal,
            Self::Status => &k.status,
        })
    }

    fn def(self, config: &Config) -> Option<&'static MsgDef> {
        Some(match self {
            Self::Odom => &msg::Odometry::DEF,
            Self::Scan => &msg::LaserScan::DEF,
            Self::Intent => &msg::Path::DEF,
            Self::CmdVel | Self::ShutdownCmdVel if config.control.cmd_vel_stamped => &msg::TwistStamped::DEF,
            Self::CmdVel | Self::ShutdownCmdVel => &msg::Twist::DEF,
            Self::Subgoal => &msg::PointStamped::DEF,
            Self::Status => return None,
        })
    }

    fn origin(self) -> &'static str {
        match self {
            Self::Odom | Self::Scan | Self::Intent => "input",
            Self::ShutdownCmdVel => "shutdown",
            Self::CmdVel | Self::Subgoal | Self::Status => "tick",
        }
    }

    /// Recovers the channel from a recording's topic and `origin` metadata.
    pub fn identify(config: &Config, topic: &str, origin: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.topic(config) == topic && c.origin() == origin)
    }
}

/// An open recording file.
struct Segment {
    writer: mcap::Writer<BufWriter<File>>,
    channel_ids: BTreeMap<Channel, u16>,
    bytes: u64,
    opened_at: MonoNs,
    sequence: u32,
}

/// Writes rotating MCAP files.
pub struct Recorder {
    config: Config,
    config_toml: String,
    run_id: String,
    segment_index: u32,
    segment: Option<Segment>,
    failed: bool,
}

impl Recorder {
    /// Creates the directory; the first file opens on the first write.
    ///
    /// # Errors
    /// When the directory cannot be created.
    pub fn new(config: &Config) -> anyhow::Result<Self> {
        std::fs::create_dir_all(&config.recorder.dir)
            .with_context(|| format!("creating recorder dir {}", config.recorder.dir.display()))?;
        let started = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
        Ok(Self {
            config: config.clone(),
            config_toml: config.to_toml(),
            run_id: format!("{}-{}", started.as_secs(), std::process::id()),
            segment_index: 0,
            segment: None,
            failed: false,
        })
    }

    /// Records one message. I/O errors are logged once and recording stops; control goes on.
    pub fn write(&mut self, channel: Channel, at: MonoNs, payload: &[u8]) {
        if self.failed {
            return;
        }
        if let Err(e) = self.try_write(channel, at, payload) {
            tracing::error!(cause = %format!("{e:#}"), "flight recorder failed; recording stopped");
            self.failed = true;
            self.segment = None;
        }
    }

    fn try_write(&mut self, channel: Channel, at: MonoNs, payload: &[u8]) -> anyhow::Result<()> {
        let r = &self.config.recorder;
        let rotate = self.segment.as_ref().is_some_and(|s| {
            s.bytes >= r.max_file_bytes || (at - s.opened_at) as f64 * 1e-9 >= r.max_file_duration_s
        });
        if rotate {
            self.close_segment()?;
        }
        if self.segment.is_none() {
            self.segment = Some(self.open_segment(at)?);
        }
        let Some(segment) = self.segment.as_mut() else { return Ok(()) };
        let time = u64::try_from(at).unwrap_or(0);
        segment.writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: segment.channel_ids[&channel],
                sequence: segment.sequence,
                log_time: time,
                publish_time: time,
            },
            payload,
        )?;
        segment.sequence = segment.sequence.wrapping_add(1);
        segment.bytes += payload.len() as u64 + 31;
        Ok(())
    }

    fn open_segment(&mut self, at: MonoNs) -> anyhow::Result<Segment> {
        let dir = &self.config.recorder.dir;
        let path = dir.join(format!("asyncshield-{}-{:05}.mcap", self.run_id, self.segment_index));
        let file = File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        let mut writer = mcap::WriteOptions::new().profile("ros2").create(BufWriter::new(file))?;
        let mut meta = BTreeMap::new();
        meta.insert("run_id".to_owned(), self.run_id.clone());
        meta.insert("segment".to_owned(), self.segment_index.to_string());
        meta.insert("config_toml".to_owned(), self.config_toml.clone());
        meta.insert("daemon_version".to_owned(), env!("CARGO_PKG_VERSION").to_owned());
        meta.insert("time_base".to_owned(), "monotonic ns since daemon start".to_owned());
        writer.write_metadata(&mcap::records::Metadata { name: METADATA_NAME.to_owned(), metadata: meta })?;
        let mut channel_ids = BTreeMap::new();
        for channel in Channel::ALL {
            let (schema_id, encoding) = match channel.def(&self.config) {
                Some(def) => (writer.add_schema(def.type_name, "ros2msg", def.schema_text().as_bytes())?, "cdr"),
                None => (0, "json"),
            };
            let metadata = BTreeMap::from([(ORIGIN_KEY.to_owned(), channel.origin().to_owned())]);
            let id = writer.add_channel(schema_id, &channel.topic(&self.config), encoding, &metadata)?;
            channel_ids.insert(channel, id);
        }
        self.segment_index += 1;
        self.prune(dir)?;
        tracing::info!(path = %path.display(), "recording");
        Ok(Segment { writer, channel_ids, bytes: 0, opened_at: at, sequence: 0 })
    }

    fn close_segment(&mut self) -> anyhow::Result<()> {
        if let Some(mut s) = self.segment.take() {
            s.writer.finish()?;
        }
        Ok(())
    }

    /// Deletes the oldest files of this directory beyond `max_files` (names sort by start time).
    fn prune(&self, dir: &Path) -> anyhow::Result<()> {
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("asyncshield-") && n.ends_with(".mcap"))
            })
            .collect();
        files.sort();
        let excess = files.len().saturating_sub(self.config.recorder.max_files);
        for old in &files[..excess] {
            std::fs::remove_file(old).with_context(|| format!("removing {}", old.display()))?;
        }
        Ok(())
    }

    /// Finishes the current file (summary and index written).
    ///
    /// # Errors
    /// When the file cannot be finished.
    pub fn finish(mut self) -> anyhow::Result<()> {
        self.close_segment()
    }
}
