//! Blackouts: dead zones during which every packet is lost (paper §V-A, "Transient Outages").
//!
//! The link alternates between up periods, exponentially distributed (outages start as a Poisson process), and
//! outages whose lengths follow a given [`Distribution`]. The mean up time is chosen so that the long-run
//! fraction of time spent in outage is exactly `outage_fraction`:
//! `mean_up = mean_outage · (1 − r_out) / r_out`.
//!
//! The schedule is a function of time alone, drawn from its own random stream: whatever a method does, the
//! world's network trace is the same. It starts well before `t = 0` (a warm-up of 20 mean cycles), so the
//! state at `t = 0` is close to stationary instead of always "up".

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::dist::Distribution;
use crate::param::Param;
use crate::profile::Invalid;
use crate::rng::{Stream, stream, unit_open};

/// Blackout settings. `P` is [`Param`] in a profile and `f64` in an episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Blackout<P> {
    /// Long-run fraction of time in outage, `r_out ∈ [0, 1)`.
    pub outage_fraction: P,
    /// Distribution of one outage's length (s).
    pub duration: Distribution<P>,
}

impl Blackout<Param> {
    pub(crate) fn draw(&self, rng: &mut impl rand::Rng) -> Blackout<f64> {
        Blackout {
            outage_fraction: self.outage_fraction.draw(rng),
            duration: self.duration.draw(rng),
        }
    }

    pub(crate) fn fixed(&self) -> Option<Blackout<f64>> {
        Some(Blackout {
            outage_fraction: self.outage_fraction.fixed()?,
            duration: self.duration.fixed()?,
        })
    }

    pub(crate) fn validate(&self) -> Result<(), Invalid> {
        crate::dist::at_least("blackout", "outage_fraction", self.outage_fraction, 0.0)?;
        if self.outage_fraction.bounds().1 >= 1.0 {
            return Err(Invalid::new("blackout.outage_fraction", "must be < 1"));
        }
        self.duration.validate("blackout.duration", true)
    }
}

impl Blackout<f64> {
    /// Mean length of the up periods between outages (s), `f64::INFINITY` when `outage_fraction` is 0.
    pub fn mean_up_s(&self) -> f64 {
        self.duration.mean_s() * (1.0 - self.outage_fraction) / self.outage_fraction
    }
}

/// Converts seconds to nanoseconds, rounding to the nearest (saturating at the `i64` range).
pub(crate) fn s_to_ns(s: f64) -> i64 {
    (s * 1e9).round() as i64
}

/// The outage schedule of one link: answers "is the link out at `t_ns`?" for any time, drawing cycles lazily.
///
/// Queries in increasing time cost O(1) amortised; a query earlier than the current cycle replays the stream
/// from the start (the schedule is a pure function of the seed), so any order of queries gives the same answers.
#[derive(Clone, Debug)]
pub struct BlackoutSchedule {
    outage: Distribution<f64>,
    mean_up_s: f64,
    seed: u64,
    origin_ns: i64,
    rng: ChaCha8Rng,
    up_start_ns: i64,
    outage_start_ns: i64,
    outage_end_ns: i64,
}

impl BlackoutSchedule {
    /// The schedule of `model` for `seed`, or `None` when it never blacks out (fraction or mean length 0).
    pub fn new(model: &Blackout<f64>, seed: u64) -> Option<Self> {
        let mean_outage_s = model.duration.mean_s();
        if model.outage_fraction <= 0.0 || mean_outage_s <= 0.0 || !mean_outage_s.is_finite() {
            return None;
        }
        let mean_up_s = model.mean_up_s();
        let mut schedule = Self {
            outage: model.duration.clone(),
            mean_up_s,
            seed,
            origin_ns: -s_to_ns(WARM_UP_CYCLES * (mean_up_s + mean_outage_s)),
            rng: stream(seed, Stream::Blackout),
            up_start_ns: 0,
            outage_start_ns: 0,
            outage_end_ns: 0,
        };
        schedule.rewind();
        Some(schedule)
    }

    /// Whether the link is in an outage at `t_ns` (outages are half-open `[start, end)`).
    pub fn in_outage(&mut self, t_ns: i64) -> bool {
        if t_ns < self.origin_ns {
            return false;
        }
        if t_ns < self.up_start_ns {
            self.rewind();
        }
        while t_ns >= self.outage_end_ns {
            self.next_cycle(self.outage_end_ns);
        }
        t_ns >= self.outage_start_ns
    }

    /// The outages that overlap `[from_ns, to_ns)`, as `(start_ns, end_ns)`, for plots and tests.
    pub fn outages_between(&self, from_ns: i64, to_ns: i64) -> Vec<(i64, i64)> {
        let mut walker = self.clone();
        walker.rewind();
        let mut outages = Vec::new();
        while walker.outage_start_ns < to_ns {
            if walker.outage_end_ns > from_ns && walker.outage_end_ns > walker.outage_start_ns {
                outages.push((walker.outage_start_ns, walker.outage_end_ns));
            }
            walker.next_cycle(walker.outage_end_ns);
        }
        outages
    }

    fn rewind(&mut self) {
        self.rng = stream(self.seed, Stream::Blackout);
        self.next_cycle(self.origin_ns);
    }

    /// Draws the cycle that starts (up) at `up_start_ns`.
    fn next_cycle(&mut self, up_start_ns: i64) {
        let up_s = -self.mean_up_s * libm::log(unit_open(&mut self.rng));
        let outage_s = self.outage.quantile(unit_open(&mut self.rng));
        self.up_start_ns = up_start_ns;
        self.outage_start_ns = up_start_ns.saturating_add(s_to_ns(up_s));
        self.outage_end_ns = self.outage_start_ns.saturating_add(s_to_ns(outage_s));
    }
}

/// Mean cycles simulated before `t = 0`; the exponential up times forget the start after a few.
const WARM_UP_CYCLES: f64 = 20.0;

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> Blackout<f64> {
        Blackout {
            outage_fraction: 0.05,
            duration: Distribution::Uniform {
                min_s: 1.0,
                max_s: 2.0,
            },
        }
    }

    #[test]
    fn mean_up_time_gives_the_outage_fraction() {
        // 1.5 s mean outage at r_out = 0.05 → 28.5 s mean up time.
        assert!((paper().mean_up_s() - 28.5).abs() < 1e-12);
    }

    #[test]
    fn answers_do_not_depend_on_query_order() {
        let times: Vec<i64> = (0..2000).map(|i| i * 97_000_000).collect();
        let mut forward = BlackoutSchedule::new(&paper(), 5).unwrap();
        let expected: Vec<bool> = times.iter().map(|&t| forward.in_outage(t)).collect();
        assert!(expected.iter().any(|&b| b) && expected.iter().any(|&b| !b));
        let mut backward = BlackoutSchedule::new(&paper(), 5).unwrap();
        let mut got: Vec<bool> = times.iter().rev().map(|&t| backward.in_outage(t)).collect();
        got.reverse();
        assert_eq!(got, expected);
    }

    #[test]
    fn intervals_agree_with_point_queries() {
        let mut schedule = BlackoutSchedule::new(&paper(), 9).unwrap();
        let outages = schedule.outages_between(0, 600_000_000_000);
        assert!(!outages.is_empty());
        for &(start, end) in &outages {
            assert!(schedule.in_outage(start.max(0)));
            assert!(schedule.in_outage(end - 1));
            assert!(!schedule.in_outage(end) || outages.iter().any(|&(s, _)| s == end));
        }
    }

    #[test]
    fn zero_fraction_never_blacks_out() {
        let model = Blackout {
            outage_fraction: 0.0,
            ..paper()
        };
        assert!(BlackoutSchedule::new(&model, 1).is_none());
    }
}
