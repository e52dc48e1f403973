//! A one-way network link in virtual time: `send` decides each message's fate from the episode model, and
//! `deliver` hands out the messages whose arrival time has passed, in arrival order. Differing delays reorder
//! messages, as on a real network.
//!
//! Loss is decided when a message is sent (as in `tc netem`): a blackout drops what is sent during the outage,
//! random loss drops independently of it. Each decision draws the same random numbers whatever the outcome, so
//! two profiles that differ only in loss give the same delays to the same messages.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use rand_chacha::ChaCha8Rng;

use crate::blackout::{BlackoutSchedule, s_to_ns};
use crate::loss::LossProcess;
use crate::profile::{EpisodeModel, Profile};
use crate::rng::{Stream, stream, unit_open};

/// What happened to one sent message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SendDecision {
    /// In flight; [`Link::deliver`] yields it once `now_ns ≥ arrival_ns`.
    Delivered {
        /// Arrival time on the same clock as the send time (ns).
        arrival_ns: i64,
    },
    /// Dropped by random loss ([`crate::Loss`]).
    DroppedByLoss,
    /// Dropped because the link was in a blackout when it was sent.
    DroppedByBlackout,
    /// Dropped because the in-flight queue was full (see [`Link::with_queue_limit`]).
    DroppedByOverflow,
}

/// One line of a link's decision trace.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct TraceEntry {
    /// When the message was sent (ns).
    pub sent_ns: i64,
    /// What happened to it.
    pub decision: SendDecision,
}

/// Counters of a link since it was created.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Messages passed to [`Link::send`].
    pub sent: u64,
    /// Messages handed out by [`Link::deliver`].
    pub delivered: u64,
    /// Messages dropped by random loss.
    pub dropped_by_loss: u64,
    /// Messages dropped by a blackout.
    pub dropped_by_blackout: u64,
    /// Messages dropped because the in-flight queue was full.
    pub dropped_by_overflow: u64,
}

/// A seeded, virtual-time, one-way link carrying messages of type `T`.
///
/// ```
/// use asyncshield_netem::{Link, Profile, SendDecision};
///
/// let mut link = Link::new(&Profile::preset("ideal").unwrap(), 7);
/// assert_eq!(link.send(0, "hello"), SendDecision::Delivered { arrival_ns: 200_000_000 });
/// assert_eq!(link.deliver(199_999_999).count(), 0);
/// assert_eq!(link.deliver(200_000_000).collect::<Vec<_>>(), ["hello"]);
/// ```
#[derive(Debug)]
pub struct Link<T> {
    model: EpisodeModel,
    delay_rng: ChaCha8Rng,
    last_delay_draw: f64,
    loss: LossProcess,
    blackout: Option<BlackoutSchedule>,
    in_flight: BinaryHeap<InFlight<T>>,
    queue_limit: usize,
    next_seq: u64,
    stats: LinkStats,
    trace: Option<Vec<TraceEntry>>,
}

impl<T> Link<T> {
    /// The link of the episode with `seed`: draws the episode model from `profile`, then the per-message
    /// decisions, all from `seed`.
    pub fn new(profile: &Profile, seed: u64) -> Self {
        Self::from_model(profile.episode(seed), seed)
    }

    /// A link with a given episode model; `seed` drives the per-message decisions and the blackout schedule.
    pub fn from_model(model: EpisodeModel, seed: u64) -> Self {
        let mut delay_rng = stream(seed, Stream::Delay);
        let last_delay_draw = unit_open(&mut delay_rng);
        Self {
            loss: LossProcess::new(model.loss.clone(), stream(seed, Stream::Loss)),
            blackout: model
                .blackout
                .as_ref()
                .and_then(|b| BlackoutSchedule::new(b, seed)),
            model,
            delay_rng,
            last_delay_draw,
            in_flight: BinaryHeap::new(),
            queue_limit: usize::MAX,
            next_seq: 0,
            stats: LinkStats::default(),
            trace: None,
        }
    }

    /// Caps the messages in flight; a message sent while the queue is full is dropped (tail drop, like
    /// `tc netem limit`). Unlimited by default.
    #[must_use]
    pub fn with_queue_limit(mut self, max_in_flight: usize) -> Self {
        self.queue_limit = max_in_flight;
        self
    }

    /// Records every decision, readable with [`Link::trace`]. Off by default (it grows with every send).
    #[must_use]
    pub fn with_trace(mut self) -> Self {
        self.trace = Some(Vec::new());
        self
    }

    /// Sends `msg` at `now_ns` and returns its fate.
    pub fn send(&mut self, now_ns: i64, msg: T) -> SendDecision {
        self.send_with(now_ns, || msg)
    }

    /// [`Link::send`] for a message that is costly to make: `make` runs only when the message is delivered
    /// (a fate never depends on the message, so it is the same decision, drawn from the same numbers).
    pub fn send_with(&mut self, now_ns: i64, make: impl FnOnce() -> T) -> SendDecision {
        let draw = self.next_delay_draw();
        let delay_ns = s_to_ns(self.model.delay.quantile(draw));
        let randomly_lost = self.loss.next_is_lost();
        let decision = if self.blackout.as_mut().is_some_and(|b| b.in_outage(now_ns)) {
            SendDecision::DroppedByBlackout
        } else if randomly_lost {
            SendDecision::DroppedByLoss
        } else if self.in_flight.len() >= self.queue_limit {
            SendDecision::DroppedByOverflow
        } else {
            let arrival_ns = now_ns.saturating_add(delay_ns);
            self.in_flight.push(InFlight {
                arrival_ns,
                seq: self.next_seq,
                msg: make(),
            });
            SendDecision::Delivered { arrival_ns }
        };
        self.next_seq += 1;
        self.stats.sent += 1;
        match decision {
            SendDecision::Delivered { .. } => {}
            SendDecision::DroppedByLoss => self.stats.dropped_by_loss += 1,
            SendDecision::DroppedByBlackout => self.stats.dropped_by_blackout += 1,
            SendDecision::DroppedByOverflow => self.stats.dropped_by_overflow += 1,
        }
        if let Some(trace) = &mut self.trace {
            trace.push(TraceEntry {
                sent_ns: now_ns,
                decision,
            });
        }
        decision
    }

    /// The messages whose arrival time is `≤ now_ns`, earliest first (ties in send order). Messages the
    /// iterator does not reach stay in flight.
    pub fn deliver(&mut self, now_ns: i64) -> Deliver<'_, T> {
        Deliver { link: self, now_ns }
    }

    /// The earliest arrival time in flight, to schedule the next [`Link::deliver`].
    pub fn next_arrival_ns(&self) -> Option<i64> {
        self.in_flight.peek().map(|m| m.arrival_ns)
    }

    /// Messages sent but not yet delivered.
    pub fn in_flight(&self) -> usize {
        self.in_flight.len()
    }

    /// Counters since creation.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// The episode model this link runs.
    pub fn model(&self) -> &EpisodeModel {
        &self.model
    }

    /// The blackout schedule, if the model has blackouts (query it for plots: `outages_between`).
    pub fn blackouts(&self) -> Option<&BlackoutSchedule> {
        self.blackout.as_ref()
    }

    /// Every decision so far, if recording was enabled with [`Link::with_trace`] (empty otherwise).
    pub fn trace(&self) -> &[TraceEntry] {
        self.trace.as_deref().unwrap_or_default()
    }

    /// The `tc netem` correlated uniform draw: `(1 − ρ)·fresh + ρ·previous`.
    fn next_delay_draw(&mut self) -> f64 {
        let fresh = unit_open(&mut self.delay_rng);
        let rho = self.model.delay_correlation;
        let u = if rho == 0.0 {
            fresh
        } else {
            (1.0 - rho) * fresh + rho * self.last_delay_draw
        };
        self.last_delay_draw = u;
        u
    }
}

/// Iterator returned by [`Link::deliver`].
#[derive(Debug)]
pub struct Deliver<'a, T> {
    link: &'a mut Link<T>,
    now_ns: i64,
}

impl<T> Iterator for Deliver<'_, T> {
    type Item = T;

    fn next(&mut self) -> Option<T> {
        if self.link.in_flight.peek()?.arrival_ns > self.now_ns {
            return None;
        }
        let message = self.link.in_flight.pop()?;
        self.link.stats.delivered += 1;
        Some(message.msg)
    }
}

/// A message in flight, ordered so that the max-heap pops the earliest arrival (then the earliest send) first.
#[derive(Debug)]
struct InFlight<T> {
    arrival_ns: i64,
    seq: u64,
    msg: T,
}

impl<T> Ord for InFlight<T> {
    fn cmp(&self, other: &Self) -> Ordering {
        (other.arrival_ns, other.seq).cmp(&(self.arrival_ns, self.seq))
    }
}

impl<T> PartialOrd for InFlight<T> {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl<T> PartialEq for InFlight<T> {
    fn eq(&self, other: &Self) -> bool {
        (self.arrival_ns, self.seq) == (other.arrival_ns, other.seq)
    }
}

impl<T> Eq for InFlight<T> {}
