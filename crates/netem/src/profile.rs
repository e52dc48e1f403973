//! Network profiles: the TOML description of a link (delay, loss, blackouts), the shipped presets, and the
//! per-episode draw that turns a profile into a concrete [`EpisodeModel`].

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::blackout::Blackout;
use crate::dist::{Distribution, check_probability};
use crate::loss::Loss;
use crate::param::Param;
use crate::rng::{Stream, stream};

/// A network profile. `P` is [`Param`] (numbers may be per-episode ranges) when loaded from TOML, and `f64` in
/// the [`EpisodeModel`] drawn from it.
///
/// ```toml
/// description = "paper §V-A mixed degradation"
/// delay = { kind = "uniform", min_s = 0.15, max_s = 0.25 }
/// delay_correlation = 0.0
/// loss = { kind = "bernoulli", probability = 0.15 }
/// blackout = { outage_fraction = 0.05, duration = { kind = "uniform", min_s = 1.0, max_s = 2.0 } }
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[serde(bound(deserialize = "P: Deserialize<'de> + From<f64> + Default"))]
pub struct Profile<P = Param> {
    /// Free text shown by the tools.
    #[serde(default)]
    pub description: String,
    /// One-way delay of each packet (s).
    pub delay: Distribution<P>,
    /// `tc netem` delay correlation `ρ ∈ [0, 1]`: each packet's uniform draw is `(1 − ρ)·fresh + ρ·previous`
    /// before it goes through the delay distribution. Like netem's, this narrows the spread for large ρ.
    #[serde(default)]
    pub delay_correlation: P,
    /// Random per-packet loss (default none).
    #[serde(default)]
    pub loss: Loss<P>,
    /// Time-driven outages during which every packet is lost (default none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub blackout: Option<Blackout<P>>,
}

/// The concrete network model of one episode: a profile whose per-episode ranges have been drawn.
pub type EpisodeModel = Profile<f64>;

/// Names of the shipped presets (`crates/netem/profiles/<name>.toml`).
pub const PRESETS: [&str; 4] = ["ideal", "mixed", "train", "jitter"];

fn preset_text(name: &str) -> Option<&'static str> {
    Some(match name {
        "ideal" => include_str!("../profiles/ideal.toml"),
        "mixed" => include_str!("../profiles/mixed.toml"),
        "train" => include_str!("../profiles/train.toml"),
        "jitter" => include_str!("../profiles/jitter.toml"),
        _ => return None,
    })
}

/// Why a profile could not be loaded.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ProfileError {
    /// The name is neither a preset nor an existing file. Pass a preset name or a path to a TOML file.
    #[error("unknown profile `{0}`: not a preset (ideal, mixed, train, jitter) and no such file")]
    Unknown(String),
    /// The file exists but could not be read.
    #[error("cannot read profile {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The text is not valid profile TOML (syntax, an unknown key, a wrong type); the message names the key.
    #[error("profile {origin}: {source}")]
    Parse {
        /// The preset name or file path.
        origin: String,
        /// The TOML error, with line and key.
        source: Box<toml::de::Error>,
    },
    /// A value is out of range, e.g. a probability above 1 or a range whose `min` exceeds its `max`.
    #[error("profile {origin}: `{key}` {reason}")]
    Invalid {
        /// The preset name or file path.
        origin: String,
        /// The offending key, as a dotted path (`delay.components[1].weight`).
        key: String,
        /// What is wrong with it.
        reason: String,
    },
}

/// A validation failure before it is attached to its origin.
#[derive(Debug)]
pub(crate) struct Invalid {
    key: String,
    reason: String,
}

impl Invalid {
    pub(crate) fn new(key: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            reason: reason.into(),
        }
    }
}

impl Profile {
    /// Loads a preset by name ([`PRESETS`]), or else a TOML file by path.
    ///
    /// # Errors
    /// [`ProfileError`] when the name is unknown, the file cannot be read, or its content is invalid.
    pub fn load(name_or_path: &str) -> Result<Self, ProfileError> {
        if let Some(text) = preset_text(name_or_path) {
            return Self::parse(text, name_or_path);
        }
        let path = Path::new(name_or_path);
        if !path.exists() {
            return Err(ProfileError::Unknown(name_or_path.to_owned()));
        }
        let text = std::fs::read_to_string(path).map_err(|source| ProfileError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// A shipped preset, or `None` for a name not in [`PRESETS`].
    pub fn preset(name: &str) -> Option<Self> {
        let text = preset_text(name)?;
        Some(Self::parse(text, name).expect("shipped presets are valid (tested)"))
    }

    /// Parses and validates profile TOML; `origin` names it in errors.
    ///
    /// # Errors
    /// [`ProfileError::Parse`] for bad TOML or unknown keys, [`ProfileError::Invalid`] for bad values.
    pub fn parse(text: &str, origin: &str) -> Result<Self, ProfileError> {
        let profile: Self = toml::from_str(text).map_err(|source| ProfileError::Parse {
            origin: origin.to_owned(),
            source: Box::new(source),
        })?;
        profile
            .validate()
            .map_err(|Invalid { key, reason }| ProfileError::Invalid {
                origin: origin.to_owned(),
                key,
                reason,
            })?;
        Ok(profile)
    }

    /// The concrete model of the episode with `seed`. A profile without ranges gives the same model for every
    /// seed; the draws use their own stream, so they do not shift the per-packet decisions.
    pub fn episode(&self, seed: u64) -> EpisodeModel {
        let mut rng = stream(seed, Stream::Episode);
        Profile {
            description: self.description.clone(),
            delay: self.delay.draw(&mut rng),
            delay_correlation: self.delay_correlation.draw(&mut rng),
            loss: self.loss.draw(&mut rng),
            blackout: self.blackout.as_ref().map(|b| b.draw(&mut rng)),
        }
    }

    /// The model if no number is a per-episode range (every episode is then the same).
    pub fn fixed(&self) -> Option<EpisodeModel> {
        Some(Profile {
            description: self.description.clone(),
            delay: self.delay.fixed()?,
            delay_correlation: self.delay_correlation.fixed()?,
            loss: self.loss.fixed()?,
            blackout: match &self.blackout {
                Some(b) => Some(b.fixed()?),
                None => None,
            },
        })
    }

    fn validate(&self) -> Result<(), Invalid> {
        self.delay.validate("delay", false)?;
        check_probability("profile", "delay_correlation", self.delay_correlation)
            .map_err(|Invalid { reason, .. }| Invalid::new("delay_correlation", reason))?;
        self.loss.validate()?;
        if let Some(blackout) = &self.blackout {
            blackout.validate()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_load_and_match_the_paper() {
        for name in PRESETS {
            let profile = Profile::load(name).unwrap_or_else(|e| panic!("{e}"));
            assert!(!profile.description.is_empty(), "{name} has no description");
        }
        let ideal = Profile::preset("ideal").unwrap().fixed().unwrap();
        assert_eq!(ideal.delay, Distribution::Constant { value_s: 0.2 });
        assert_eq!(ideal.loss, Loss::None);
        assert!(ideal.blackout.is_none());

        let mixed = Profile::preset("mixed").unwrap().fixed().unwrap();
        assert!((mixed.delay.mean_s() - (0.9 * 0.2 + 0.1 * 1.0)).abs() < 1e-12);
        assert_eq!(mixed.loss, Loss::Bernoulli { probability: 0.15 });
        let blackout = mixed.blackout.unwrap();
        assert_eq!(blackout.outage_fraction, 0.05);
        assert_eq!(
            blackout.duration,
            Distribution::Uniform {
                min_s: 1.0,
                max_s: 2.0
            }
        );

        let jitter = Profile::preset("jitter").unwrap().fixed().unwrap();
        assert_eq!(
            jitter.delay,
            Distribution::Uniform {
                min_s: 0.7,
                max_s: 1.7
            }
        );
    }

    #[test]
    fn train_profile_randomises_per_episode() {
        let train = Profile::preset("train").unwrap();
        assert!(train.fixed().is_none());
        let mut delays = Vec::new();
        for seed in 0..200 {
            let episode = train.episode(seed);
            let Distribution::Constant { value_s } = episode.delay else {
                panic!("{:?}", episode.delay)
            };
            assert!((0.3..=1.5).contains(&value_s));
            let Loss::Bernoulli { probability } = episode.loss else {
                panic!("{:?}", episode.loss)
            };
            assert!((0.0..=0.2).contains(&probability));
            delays.push(value_s);
        }
        let (lo, hi) = delays
            .iter()
            .fold((f64::MAX, f64::MIN), |(lo, hi), &d| (lo.min(d), hi.max(d)));
        assert!(
            lo < 0.4 && hi > 1.4,
            "episodes cover δ ~ U(0.3, 1.5): {lo}..{hi}"
        );
        assert_eq!(train.episode(3), train.episode(3));
    }

    #[test]
    fn profiles_and_episodes_round_trip_through_toml() {
        for name in PRESETS {
            let profile = Profile::preset(name).unwrap();
            let text = toml::to_string(&profile).unwrap();
            assert_eq!(Profile::parse(&text, name).unwrap(), profile, "{text}");
            let episode = profile.episode(9);
            let text = toml::to_string(&episode).unwrap();
            assert_eq!(
                toml::from_str::<EpisodeModel>(&text).unwrap(),
                episode,
                "{text}"
            );
        }
    }

    #[test]
    fn unknown_keys_are_named() {
        let err = Profile::parse(
            "delay = { kind = \"constant\", value_s = 0.2 }\nlos = 1",
            "t",
        )
        .unwrap_err();
        assert!(err.to_string().contains("unknown field `los`"), "{err}");
        let err = Profile::parse(
            "delay = { kind = \"uniform\", min_s = 0.1, maxs = 0.2 }",
            "t",
        )
        .unwrap_err();
        assert!(err.to_string().contains("unknown field `maxs`"), "{err}");
        let err = Profile::parse("delay = { kind = \"gamma\", value_s = 0.2 }", "t").unwrap_err();
        assert!(err.to_string().contains("gamma"), "{err}");
    }

    #[test]
    fn invalid_values_name_the_key() {
        let cases = [
            (
                "delay = { kind = \"uniform\", min_s = 0.3, max_s = 0.2 }",
                "delay.min_s",
            ),
            (
                "delay = { kind = \"constant\", value_s = 0.2 }\nloss = { kind = \"bernoulli\", probability = 1.5 }",
                "loss.probability",
            ),
            (
                "delay = { kind = \"constant\", value_s = -1.0 }",
                "delay.value_s",
            ),
            (
                "delay = { kind = \"constant\", value_s = 0.1 }\ndelay_correlation = 2",
                "delay_correlation",
            ),
            (
                "delay = { kind = \"constant\", value_s = 0.1 }\n\
                 blackout = { outage_fraction = 1.0, duration = { kind = \"constant\", value_s = 1 } }",
                "blackout.outage_fraction",
            ),
            (
                "delay = { kind = \"constant\", value_s = 0.1 }\n\
                 blackout = { outage_fraction = 0.1, duration = { kind = \"pareto\", min_s = 1, shape = 0.9 } }",
                "blackout.duration.shape",
            ),
            (
                "delay = { kind = \"mixture\", components = [{ weight = -1, dist = { kind = \"constant\", value_s = 1 } }] }",
                "delay.components[0].weight",
            ),
            (
                "delay = { kind = \"constant\", value_s = { min = 0.5, max = 0.1 } }",
                "delay.value_s",
            ),
        ];
        for (text, key) in cases {
            match Profile::parse(text, "t") {
                Err(ProfileError::Invalid { key: got, .. }) => assert_eq!(got, key, "{text}"),
                other => panic!("{text}: expected Invalid({key}), got {other:?}"),
            }
        }
    }

    #[test]
    fn unknown_name_and_missing_file_are_reported() {
        assert!(matches!(
            Profile::load("no-such-profile"),
            Err(ProfileError::Unknown(_))
        ));
        let dir = std::env::temp_dir().join(format!("netem-profile-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("p.toml");
        std::fs::write(&path, "delay = { kind = \"constant\", value_s = 0.05 }\n").unwrap();
        let profile = Profile::load(path.to_str().unwrap()).unwrap();
        assert_eq!(
            profile.fixed().unwrap().delay,
            Distribution::Constant { value_s: 0.05 }
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
