//! Per-packet random loss: independent (Bernoulli) or bursty (Gilbert–Elliott), as `tc netem loss random` and
//! `tc netem loss gemodel`.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::dist::check_probability;
use crate::param::Param;
use crate::profile::Invalid;
use crate::rng::unit_open;

/// How packets are lost, independently of blackouts. `P` is [`Param`] in a profile and `f64` in an episode.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
#[serde(bound(deserialize = "P: Deserialize<'de> + From<f64>"))]
pub enum Loss<P> {
    /// No random loss.
    #[default]
    None,
    /// Each packet is lost independently with `probability` (`tc netem loss random`).
    Bernoulli {
        /// Loss probability per packet, in `[0, 1]`.
        probability: P,
    },
    /// Two-state Markov loss (`tc netem loss gemodel p r 1-h 1-k`). The chain steps once per packet; a packet is
    /// lost with the loss probability of the state it finds.
    GilbertElliott {
        /// Per-packet transition probability good → bad (tc's `p`).
        p_good_to_bad: P,
        /// Per-packet transition probability bad → good (tc's `r`).
        p_bad_to_good: P,
        /// Loss probability in the good state (tc's `1-k`), default 0.
        #[serde(default = "zero")]
        loss_in_good: P,
        /// Loss probability in the bad state (tc's `1-h`), default 1.
        #[serde(default = "one")]
        loss_in_bad: P,
    },
}

fn zero<P: From<f64>>() -> P {
    P::from(0.0)
}

fn one<P: From<f64>>() -> P {
    P::from(1.0)
}

impl Loss<f64> {
    /// The long-run fraction of packets lost.
    pub fn stationary_loss(&self) -> f64 {
        match *self {
            Loss::None => 0.0,
            Loss::Bernoulli { probability } => probability,
            Loss::GilbertElliott {
                p_good_to_bad,
                p_bad_to_good,
                loss_in_good,
                loss_in_bad,
            } => {
                let flow = p_good_to_bad + p_bad_to_good;
                // A chain that never leaves the good state (both transitions 0) stays where it started.
                let in_bad = if flow == 0.0 {
                    0.0
                } else {
                    p_good_to_bad / flow
                };
                (1.0 - in_bad) * loss_in_good + in_bad * loss_in_bad
            }
        }
    }
}

impl Loss<Param> {
    pub(crate) fn draw(&self, rng: &mut impl Rng) -> Loss<f64> {
        match self {
            Loss::None => Loss::None,
            Loss::Bernoulli { probability } => Loss::Bernoulli {
                probability: probability.draw(rng),
            },
            Loss::GilbertElliott {
                p_good_to_bad,
                p_bad_to_good,
                loss_in_good,
                loss_in_bad,
            } => Loss::GilbertElliott {
                p_good_to_bad: p_good_to_bad.draw(rng),
                p_bad_to_good: p_bad_to_good.draw(rng),
                loss_in_good: loss_in_good.draw(rng),
                loss_in_bad: loss_in_bad.draw(rng),
            },
        }
    }

    pub(crate) fn fixed(&self) -> Option<Loss<f64>> {
        Some(match self {
            Loss::None => Loss::None,
            Loss::Bernoulli { probability } => Loss::Bernoulli {
                probability: probability.fixed()?,
            },
            Loss::GilbertElliott {
                p_good_to_bad,
                p_bad_to_good,
                loss_in_good,
                loss_in_bad,
            } => Loss::GilbertElliott {
                p_good_to_bad: p_good_to_bad.fixed()?,
                p_bad_to_good: p_bad_to_good.fixed()?,
                loss_in_good: loss_in_good.fixed()?,
                loss_in_bad: loss_in_bad.fixed()?,
            },
        })
    }

    pub(crate) fn validate(&self) -> Result<(), Invalid> {
        match self {
            Loss::None => Ok(()),
            Loss::Bernoulli { probability } => {
                check_probability("loss", "probability", *probability)
            }
            Loss::GilbertElliott {
                p_good_to_bad,
                p_bad_to_good,
                loss_in_good,
                loss_in_bad,
            } => {
                check_probability("loss", "p_good_to_bad", *p_good_to_bad)?;
                check_probability("loss", "p_bad_to_good", *p_bad_to_good)?;
                check_probability("loss", "loss_in_good", *loss_in_good)?;
                check_probability("loss", "loss_in_bad", *loss_in_bad)
            }
        }
    }
}

/// The running loss decision of one link: the model, its own random stream and the Gilbert–Elliott state.
#[derive(Clone, Debug)]
pub(crate) struct LossProcess {
    model: Loss<f64>,
    rng: ChaCha8Rng,
    in_bad_state: bool,
}

impl LossProcess {
    pub(crate) fn new(model: Loss<f64>, rng: ChaCha8Rng) -> Self {
        Self {
            model,
            rng,
            in_bad_state: false,
        }
    }

    /// Whether the next packet is lost. Draws the same number of random values whatever the outcome, so the
    /// stream stays aligned packet by packet.
    pub(crate) fn next_is_lost(&mut self) -> bool {
        match self.model {
            Loss::None => false,
            Loss::Bernoulli { probability } => unit_open(&mut self.rng) < probability,
            Loss::GilbertElliott {
                p_good_to_bad,
                p_bad_to_good,
                loss_in_good,
                loss_in_bad,
            } => {
                let (loss, leave) = if self.in_bad_state {
                    (loss_in_bad, p_bad_to_good)
                } else {
                    (loss_in_good, p_good_to_bad)
                };
                let lost = unit_open(&mut self.rng) < loss;
                if unit_open(&mut self.rng) < leave {
                    self.in_bad_state = !self.in_bad_state;
                }
                lost
            }
        }
    }
}
