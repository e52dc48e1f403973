//! The `tc qdisc … netem …` line equivalent to a profile, for reproducing a simulated condition on a real
//! interface, and an honest list of what netem cannot express (mixtures, Pareto with our parameters, blackouts,
//! per-episode ranges).

use std::fmt::Write as _;

use crate::dist::Distribution;
use crate::loss::Loss;
use crate::profile::{EpisodeModel, Profile};

/// A `tc netem` command line and the caveats of the translation.
#[derive(Clone, Debug, PartialEq)]
pub struct TcCommand {
    /// The command, e.g. `tc qdisc add dev eth0 root netem delay 200ms`.
    pub line: String,
    /// Where netem's behaviour differs slightly from the profile (empty when exact).
    pub notes: Vec<String>,
}

/// Why a profile has no `tc netem` equivalent.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("no tc netem equivalent: {}", reasons.join("; "))]
pub struct NoTcEquivalent {
    /// One reason per feature netem cannot express.
    pub reasons: Vec<String>,
}

impl Profile {
    /// The `tc netem` command for device `dev`, if every number is fixed and netem can express the model.
    ///
    /// # Errors
    /// [`NoTcEquivalent`] listing each feature netem lacks.
    pub fn tc_netem(&self, dev: &str) -> Result<TcCommand, NoTcEquivalent> {
        match self.fixed() {
            Some(model) => model.tc_netem(dev),
            None => Err(NoTcEquivalent {
                reasons: vec![
                    "per-episode ranges have no single netem setting; translate one drawn episode instead".into(),
                ],
            }),
        }
    }
}

impl EpisodeModel {
    /// The `tc netem` command for device `dev`, if netem can express this model.
    ///
    /// # Errors
    /// [`NoTcEquivalent`] listing each feature netem lacks.
    pub fn tc_netem(&self, dev: &str) -> Result<TcCommand, NoTcEquivalent> {
        let mut line = format!("tc qdisc add dev {dev} root netem");
        let mut notes = Vec::new();
        let mut reasons = Vec::new();
        let correlation = if self.delay_correlation > 0.0 {
            format!(" {}", percent(self.delay_correlation))
        } else {
            String::new()
        };
        match self.delay {
            Distribution::Constant { value_s } => {
                write!(line, " delay {}", duration(value_s)).expect("write to String");
                if self.delay_correlation > 0.0 {
                    notes.push("delay correlation has no effect on a constant delay".into());
                }
            }
            Distribution::Uniform { min_s, max_s } => {
                let (mean, half) = (0.5 * (min_s + max_s), 0.5 * (max_s - min_s));
                write!(line, " delay {} {}{correlation}", duration(mean), duration(half)).expect("write to String");
            }
            Distribution::Normal { mean_s, std_s } => {
                write!(line, " delay {} {}{correlation} distribution normal", duration(mean_s), duration(std_s))
                    .expect("write to String");
                if std_s > 0.0 {
                    notes.push(
                        "netem sends negative normal delays at once (clamps to 0) where the profile truncates \
                         the distribution at 0"
                            .into(),
                    );
                }
            }
            Distribution::Pareto { .. } => reasons.push(
                "netem's `pareto` table has a fixed shape and is scaled by jitter, not our (min_s, shape) Pareto"
                    .into(),
            ),
            Distribution::Mixture { .. } => reasons.push(
                "netem has no mixture delay (a custom table made with iproute2's `maketable` could approximate it)"
                    .into(),
            ),
        }
        match self.loss {
            Loss::None => {}
            Loss::Bernoulli { probability } => {
                write!(line, " loss random {}", percent(probability)).expect("write to String");
            }
            Loss::GilbertElliott {
                p_good_to_bad,
                p_bad_to_good,
                loss_in_good,
                loss_in_bad,
            } => {
                write!(
                    line,
                    " loss gemodel {} {} {} {}",
                    percent(p_good_to_bad),
                    percent(p_bad_to_good),
                    percent(loss_in_bad),
                    percent(loss_in_good)
                )
                .expect("write to String");
            }
        }
        if self
            .blackout
            .as_ref()
            .is_some_and(|b| b.outage_fraction > 0.0)
        {
            reasons.push(
                "blackouts are driven by time, not packets; netem cannot schedule them (toggle `loss 100%` with \
                 `tc qdisc change` on a timer, or run the relay)"
                    .into(),
            );
        }
        if reasons.is_empty() {
            Ok(TcCommand { line, notes })
        } else {
            Err(NoTcEquivalent { reasons })
        }
    }
}

/// A duration in netem's syntax, in milliseconds with up to microsecond precision (`200ms`, `0.15ms`).
fn duration(s: f64) -> String {
    trim(format!("{:.3}", s * 1e3)) + "ms"
}

/// A probability in netem's percent syntax (`15%`).
fn percent(p: f64) -> String {
    trim(format!("{:.4}", p * 100.0)) + "%"
}

fn trim(mut number: String) -> String {
    if number.contains('.') {
        while number.ends_with('0') {
            number.pop();
        }
        if number.ends_with('.') {
            number.pop();
        }
    }
    number
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ideal_and_jitter_translate_exactly() {
        let ideal = Profile::preset("ideal").unwrap().tc_netem("eth0").unwrap();
        assert_eq!(ideal.line, "tc qdisc add dev eth0 root netem delay 200ms");
        assert!(ideal.notes.is_empty());
        let jitter = Profile::preset("jitter")
            .unwrap()
            .tc_netem("wlan0")
            .unwrap();
        assert_eq!(
            jitter.line,
            "tc qdisc add dev wlan0 root netem delay 1200ms 500ms"
        );
    }

    #[test]
    fn loss_models_translate() {
        let p = Profile::parse(
            "delay = { kind = \"normal\", mean_s = 0.1, std_s = 0.02 }\ndelay_correlation = 0.25\n\
             loss = { kind = \"gilbert_elliott\", p_good_to_bad = 0.01, p_bad_to_good = 0.3, loss_in_bad = 0.9 }",
            "t",
        )
        .unwrap();
        let tc = p.tc_netem("eth0").unwrap();
        assert_eq!(
            tc.line,
            "tc qdisc add dev eth0 root netem delay 100ms 20ms 25% distribution normal loss gemodel 1% 30% 90% 0%"
        );
        assert_eq!(tc.notes.len(), 1);
        let p = Profile::parse(
            "delay = { kind = \"constant\", value_s = 0.00015 }\nloss = { kind = \"bernoulli\", probability = 0.15 }",
            "t",
        )
        .unwrap();
        assert_eq!(
            p.tc_netem("lo").unwrap().line,
            "tc qdisc add dev lo root netem delay 0.15ms loss random 15%"
        );
    }

    #[test]
    fn mixed_and_train_say_why_not() {
        let err = Profile::preset("mixed")
            .unwrap()
            .tc_netem("eth0")
            .unwrap_err();
        assert_eq!(err.reasons.len(), 2, "{err}");
        assert!(
            err.to_string().contains("mixture") && err.to_string().contains("blackouts"),
            "{err}"
        );
        let err = Profile::preset("train")
            .unwrap()
            .tc_netem("eth0")
            .unwrap_err();
        assert!(err.to_string().contains("per-episode"), "{err}");
        // One drawn training episode is constant delay + Bernoulli loss, but still has blackouts.
        let episode = Profile::preset("train").unwrap().episode(1);
        assert!(
            episode
                .tc_netem("eth0")
                .unwrap_err()
                .to_string()
                .contains("blackouts")
        );
    }
}
