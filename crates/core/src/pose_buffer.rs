//! Temporal pose buffer: odometry history with tf2 "time travel" lookup semantics (DESIGN §4.1).
//!
//! A waypoint packet is expressed in the robot frame at its anchor stamp `t_a`, which lies 0.2–1.5 s in the
//! past when it arrives. The buffer answers "where was the robot at `t_a`?" by interpolating the odometry
//! history (paper §III-A.1), and refuses clearly — with both the requested and the available stamps — when it
//! cannot answer, instead of extrapolating.

use crate::math::{Pose, interpolate};
use crate::stamp::{Stamp, StampDelta};
use std::collections::VecDeque;

/// Retention and tolerance knobs of a [`PoseBuffer`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PoseBufferConfig {
    /// History kept behind the newest sample (tf2's default cache time is 10 s).
    pub window: StampDelta,
    /// Hard cap on stored samples; the oldest go first. 4096 holds 10 s of 400 Hz odometry.
    pub max_samples: usize,
    /// A sample older than the newest by more than this clears the buffer (clock reset, bag loop).
    /// `None` disables clearing; such samples are then accepted inside the window or refused as too old.
    pub backward_jump_reset: Option<StampDelta>,
    /// A lookup up to this far past the newest sample returns the newest pose instead of failing
    /// (absorbs odometry arriving slightly after the stamp being resolved). Zero disables it.
    pub forward_tolerance: StampDelta,
}

impl Default for PoseBufferConfig {
    fn default() -> Self {
        Self {
            window: StampDelta::from_secs(10),
            max_samples: 4096,
            backward_jump_reset: Some(StampDelta::from_secs(1)),
            forward_tolerance: StampDelta::from_millis(50),
        }
    }
}

/// What an accepted insert did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum InsertOutcome {
    /// The sample was stored.
    Inserted,
    /// The sample jumped back by more than the reset threshold: the history was discarded and the buffer now
    /// holds only this sample. Callers should report it (clock reset, bag loop).
    ClearedAfterBackwardJump {
        /// The newest stamp before the reset.
        previous_newest: Stamp,
    },
}

/// Why a sample was refused. The buffer is unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum InsertError {
    /// The pose has a NaN or infinite component.
    #[error("pose at {stamp} is not finite")]
    NonFinite {
        /// The sample's stamp.
        stamp: Stamp,
    },
    /// The sample lies before the retention window.
    #[error("sample at {stamp} is older than the window (oldest kept: {oldest_allowed})")]
    TooOld {
        /// The sample's stamp.
        stamp: Stamp,
        /// Newest minus window.
        oldest_allowed: Stamp,
    },
    /// A sample with exactly this stamp is already stored (tf2 `TF_REPEATED_DATA`); the first one is kept.
    #[error("a sample at {stamp} already exists")]
    Duplicate {
        /// The repeated stamp.
        stamp: Stamp,
    },
}

/// Why a lookup could not be answered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum LookupError {
    /// No odometry has been received (or it was cleared).
    #[error("pose buffer is empty")]
    Empty,
    /// The stamp precedes the history; the buffer window may be too short for the link latency.
    #[error("requested {requested} is before the oldest pose {oldest}")]
    TooOld {
        /// The requested stamp.
        requested: Stamp,
        /// The oldest stored stamp.
        oldest: Stamp,
    },
    /// The stamp is newer than the newest pose (plus the forward tolerance); odometry lags or clocks differ.
    #[error("requested {requested} is after the newest pose {newest}")]
    InFuture {
        /// The requested stamp.
        requested: Stamp,
        /// The newest stored stamp.
        newest: Stamp,
    },
}

/// Time-indexed odometry history (robot pose in the odometry frame), sorted by stamp.
#[derive(Debug, Clone)]
pub struct PoseBuffer {
    config: PoseBufferConfig,
    samples: VecDeque<(Stamp, Pose)>,
}

impl PoseBuffer {
    /// An empty buffer.
    pub fn new(config: PoseBufferConfig) -> Self {
        Self {
            config,
            samples: VecDeque::with_capacity(config.max_samples.min(4096)),
        }
    }

    /// The configuration in use.
    pub fn config(&self) -> &PoseBufferConfig {
        &self.config
    }

    /// Stores a sample (out-of-order inside the window is fine), then prunes relative to the newest sample.
    ///
    /// # Errors
    /// [`InsertError`] for non-finite poses, samples before the window, or repeated stamps; the buffer is
    /// unchanged.
    pub fn insert(&mut self, stamp: Stamp, pose: Pose) -> Result<InsertOutcome, InsertError> {
        let finite = pose.translation.vector.iter().all(|c| c.is_finite())
            && pose.rotation.re.is_finite()
            && pose.rotation.im.is_finite();
        if !finite {
            return Err(InsertError::NonFinite { stamp });
        }
        let Some(&(newest, _)) = self.samples.back() else {
            self.samples.push_back((stamp, pose));
            return Ok(InsertOutcome::Inserted);
        };
        if let Some(reset) = self.config.backward_jump_reset
            && newest - stamp > reset
        {
            self.samples.clear();
            self.samples.push_back((stamp, pose));
            return Ok(InsertOutcome::ClearedAfterBackwardJump {
                previous_newest: newest,
            });
        }
        let oldest_allowed = newest - self.config.window;
        if stamp < oldest_allowed {
            return Err(InsertError::TooOld {
                stamp,
                oldest_allowed,
            });
        }
        let index = self.samples.partition_point(|&(s, _)| s < stamp);
        if self.samples.get(index).is_some_and(|&(s, _)| s == stamp) {
            return Err(InsertError::Duplicate { stamp });
        }
        self.samples.insert(index, (stamp, pose));
        self.prune();
        Ok(InsertOutcome::Inserted)
    }

    fn prune(&mut self) {
        let Some(&(newest, _)) = self.samples.back() else {
            return;
        };
        let oldest_allowed = newest - self.config.window;
        while self
            .samples
            .front()
            .is_some_and(|&(s, _)| s < oldest_allowed)
        {
            self.samples.pop_front();
        }
        while self.samples.len() > self.config.max_samples.max(1) {
            self.samples.pop_front();
        }
    }

    /// The pose at `stamp`: the exact sample, or an interpolation between its neighbours (linear
    /// translation, shortest-arc heading). Never extrapolates, except that a stamp within the forward
    /// tolerance past the newest sample gets the newest pose.
    ///
    /// # Errors
    /// [`LookupError`] naming the requested stamp and the stored range.
    pub fn lookup(&self, stamp: Stamp) -> Result<Pose, LookupError> {
        let (Some(&(oldest, oldest_pose)), Some(&(newest, newest_pose))) =
            (self.samples.front(), self.samples.back())
        else {
            return Err(LookupError::Empty);
        };
        if stamp < oldest {
            return Err(LookupError::TooOld {
                requested: stamp,
                oldest,
            });
        }
        if stamp >= newest {
            return if stamp - newest <= self.config.forward_tolerance {
                Ok(newest_pose)
            } else {
                Err(LookupError::InFuture {
                    requested: stamp,
                    newest,
                })
            };
        }
        if stamp == oldest {
            return Ok(oldest_pose);
        }
        // oldest < stamp < newest, so 1 ≤ index < len.
        let index = self.samples.partition_point(|&(s, _)| s < stamp);
        let (after_stamp, after) = self.samples[index];
        if after_stamp == stamp {
            return Ok(after);
        }
        let (before_stamp, before) = self.samples[index - 1];
        let fraction =
            (stamp - before_stamp).nanos() as f64 / (after_stamp - before_stamp).nanos() as f64;
        Ok(interpolate(&before, &after, fraction))
    }

    /// The newest sample, if any.
    pub fn newest(&self) -> Option<(Stamp, Pose)> {
        self.samples.back().copied()
    }

    /// The oldest sample, if any.
    pub fn oldest(&self) -> Option<(Stamp, Pose)> {
        self.samples.front().copied()
    }

    /// Number of stored samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether no sample is stored.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Drops every sample.
    pub fn clear(&mut self) {
        self.samples.clear();
    }
}

impl Default for PoseBuffer {
    fn default() -> Self {
        Self::new(PoseBufferConfig::default())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{pose, yaw};
    use approx::assert_relative_eq;

    fn ms(t: i64) -> Stamp {
        Stamp(t * 1_000_000)
    }

    fn buffer_with(samples: &[(i64, Pose)]) -> PoseBuffer {
        let mut buffer = PoseBuffer::default();
        for &(t, p) in samples {
            buffer.insert(ms(t), p).unwrap();
        }
        buffer
    }

    #[test]
    fn empty_buffer_reports_empty() {
        assert_eq!(PoseBuffer::default().lookup(ms(0)), Err(LookupError::Empty));
    }

    #[test]
    fn single_sample_answers_only_its_stamp_and_tolerance() {
        let p = pose(1.0, 2.0, 0.5);
        let buffer = buffer_with(&[(1000, p)]);
        assert_eq!(buffer.lookup(ms(1000)), Ok(p));
        assert_eq!(buffer.lookup(ms(1050)), Ok(p));
        assert_eq!(
            buffer.lookup(ms(1051)),
            Err(LookupError::InFuture {
                requested: ms(1051),
                newest: ms(1000)
            })
        );
        assert_eq!(
            buffer.lookup(ms(999)),
            Err(LookupError::TooOld {
                requested: ms(999),
                oldest: ms(1000)
            })
        );
    }

    #[test]
    fn exact_stamps_return_samples_and_between_interpolates() {
        let a = pose(0.0, 0.0, 0.0);
        let b = pose(1.0, 0.0, 1.0);
        let c = pose(1.0, 1.0, 3.0);
        let buffer = buffer_with(&[(0, a), (100, b), (200, c)]);
        assert_eq!(buffer.lookup(ms(0)), Ok(a));
        assert_eq!(buffer.lookup(ms(100)), Ok(b));
        assert_eq!(buffer.lookup(ms(200)), Ok(c));
        let mid = buffer.lookup(ms(25)).unwrap();
        assert_relative_eq!(mid.translation.x, 0.25, epsilon = 1e-12);
        assert_relative_eq!(yaw(&mid), 0.25, epsilon = 1e-12);
    }

    #[test]
    fn interpolation_takes_the_short_way_across_pi() {
        let buffer = buffer_with(&[(0, pose(0.0, 0.0, 3.0)), (100, pose(0.0, 0.0, -3.0))]);
        let mid = yaw(&buffer.lookup(ms(50)).unwrap());
        assert_relative_eq!(mid.abs(), std::f64::consts::PI, epsilon = 1e-12);
    }

    #[test]
    fn out_of_order_inserts_are_sorted() {
        let buffer = buffer_with(&[
            (200, pose(2.0, 0.0, 0.0)),
            (0, pose(0.0, 0.0, 0.0)),
            (100, pose(1.0, 0.0, 0.0)),
        ]);
        assert_eq!(buffer.oldest().unwrap().0, ms(0));
        assert_relative_eq!(
            buffer.lookup(ms(150)).unwrap().translation.x,
            1.5,
            epsilon = 1e-12
        );
    }

    #[test]
    fn duplicates_are_refused_and_keep_the_first() {
        let mut buffer = buffer_with(&[(0, pose(0.0, 0.0, 0.0)), (100, pose(1.0, 0.0, 0.0))]);
        assert_eq!(
            buffer.insert(ms(100), pose(9.0, 0.0, 0.0)),
            Err(InsertError::Duplicate { stamp: ms(100) })
        );
        assert_eq!(buffer.len(), 2);
        assert_relative_eq!(buffer.lookup(ms(100)).unwrap().translation.x, 1.0);
    }

    #[test]
    fn pruning_is_relative_to_newest_not_to_the_insert_order() {
        let mut config = PoseBufferConfig {
            backward_jump_reset: None,
            ..Default::default()
        };
        config.window = StampDelta::from_secs(1);
        let mut buffer = PoseBuffer::new(config);
        for t in (0..=1000).step_by(100) {
            buffer.insert(ms(t), pose(t as f64, 0.0, 0.0)).unwrap();
        }
        assert_eq!(buffer.len(), 11);
        buffer.insert(ms(1500), pose(0.0, 0.0, 0.0)).unwrap();
        assert_eq!(buffer.oldest().unwrap().0, ms(500));
        // A late sample inside the window is kept; one before it is refused with the bound.
        buffer.insert(ms(550), pose(0.0, 0.0, 0.0)).unwrap();
        assert_eq!(
            buffer.insert(ms(499), pose(0.0, 0.0, 0.0)),
            Err(InsertError::TooOld {
                stamp: ms(499),
                oldest_allowed: ms(500)
            })
        );
    }

    #[test]
    fn hard_cap_drops_oldest() {
        let mut buffer = PoseBuffer::new(PoseBufferConfig {
            max_samples: 3,
            ..Default::default()
        });
        for t in 0..5 {
            buffer.insert(ms(t), pose(0.0, 0.0, 0.0)).unwrap();
        }
        assert_eq!(buffer.len(), 3);
        assert_eq!(buffer.oldest().unwrap().0, ms(2));
    }

    #[test]
    fn too_old_and_in_future_name_the_stamps() {
        let buffer = buffer_with(&[(1000, pose(0.0, 0.0, 0.0)), (2000, pose(1.0, 0.0, 0.0))]);
        assert_eq!(
            buffer.lookup(ms(10)),
            Err(LookupError::TooOld {
                requested: ms(10),
                oldest: ms(1000)
            })
        );
        assert_eq!(
            buffer.lookup(ms(2100)),
            Err(LookupError::InFuture {
                requested: ms(2100),
                newest: ms(2000)
            })
        );
        assert_eq!(buffer.lookup(ms(2040)).unwrap().translation.x, 1.0);
    }

    #[test]
    fn non_finite_poses_are_refused_without_change() {
        let mut buffer = buffer_with(&[(0, pose(0.0, 0.0, 0.0))]);
        for bad in [
            pose(f64::NAN, 0.0, 0.0),
            pose(0.0, f64::INFINITY, 0.0),
            pose(0.0, 0.0, f64::NAN),
        ] {
            assert_eq!(
                buffer.insert(ms(10), bad),
                Err(InsertError::NonFinite { stamp: ms(10) })
            );
        }
        assert_eq!(buffer.len(), 1);
    }

    #[test]
    fn backward_jump_clears_and_reports() {
        let mut buffer = buffer_with(&[(5000, pose(0.0, 0.0, 0.0)), (6000, pose(1.0, 0.0, 0.0))]);
        // 0.9 s back is a late sample, kept.
        assert_eq!(
            buffer.insert(ms(5100), pose(0.1, 0.0, 0.0)),
            Ok(InsertOutcome::Inserted)
        );
        let outcome = buffer.insert(ms(10), pose(7.0, 0.0, 0.0));
        assert_eq!(
            outcome,
            Ok(InsertOutcome::ClearedAfterBackwardJump {
                previous_newest: ms(6000)
            })
        );
        assert_eq!(buffer.len(), 1);
        assert_eq!(buffer.lookup(ms(10)).unwrap().translation.x, 7.0);
    }
}
