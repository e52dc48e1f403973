//! Scenarios: everything an episode depends on besides its seed and its method, as one TOML file.
//!
//! A scenario names the map generator, the chassis and its actuator ranges, the LiDAR, the VLA emulator, the
//! network profile, the episode clock and the metric constants, and the seeds of its episodes. The paper's
//! setups ship as presets (embedded, so the binary needs no files); any other file path works the same way.
//! Every table rejects unknown keys, and validation errors name the key.

use std::path::Path;

use asyncshield_core::metrics::MetricConstants;
use asyncshield_netem::{Profile, ProfileError};
use serde::{Deserialize, Serialize};

use crate::chassis::ChassisSelection;
use crate::episode::EpisodeConfig;
use crate::lidar::LidarConfig;
use crate::robot::{ActuatorRanges, OdometryConfig, RobotError};
use crate::vla::VlaConfig;
use crate::world::{WorldConfig, WorldError};

/// The shipped presets, by name: the paper's training and evaluation setups, the four cross-embodiment
/// variants of Table III (the evaluation setup under the mixed profile, with the Doggo and Racecar bodies),
/// and the three stress presets that read the paper's obstacle size literally.
pub const PRESETS: [(&str, &str); 10] = [
    ("paper-train", include_str!("../scenarios/paper-train.toml")),
    (
        "paper-eval-ideal",
        include_str!("../scenarios/paper-eval-ideal.toml"),
    ),
    (
        "paper-eval-mixed",
        include_str!("../scenarios/paper-eval-mixed.toml"),
    ),
    (
        "paper-eval-doggo-a",
        include_str!("../scenarios/paper-eval-doggo-a.toml"),
    ),
    (
        "paper-eval-doggo-b",
        include_str!("../scenarios/paper-eval-doggo-b.toml"),
    ),
    (
        "paper-eval-racecar-a",
        include_str!("../scenarios/paper-eval-racecar-a.toml"),
    ),
    (
        "paper-eval-racecar-b",
        include_str!("../scenarios/paper-eval-racecar-b.toml"),
    ),
    (
        "paper-literal-train",
        include_str!("../scenarios/paper-literal-train.toml"),
    ),
    (
        "paper-literal-eval-ideal",
        include_str!("../scenarios/paper-literal-eval-ideal.toml"),
    ),
    (
        "paper-literal-eval-mixed",
        include_str!("../scenarios/paper-literal-eval-mixed.toml"),
    ),
];

/// A configuration value that is out of range; `key` is the dotted TOML path.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{key}` {reason}")]
pub struct InvalidKey {
    /// Dotted path of the key, e.g. `vla.rate_hz`.
    pub key: String,
    /// What is wrong with it.
    pub reason: String,
}

impl InvalidKey {
    /// An error for `key`.
    pub fn new(key: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            reason: reason.into(),
        }
    }
}

/// Why a scenario could not be loaded.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ScenarioError {
    /// Neither a preset name nor an existing file. Pass one of [`Scenario::preset_names`] or a path.
    #[error("unknown scenario `{0}`: not a preset ({presets}) and no such file", presets = Scenario::preset_names().join(", "))]
    Unknown(String),
    /// The file exists but could not be read.
    #[error("cannot read scenario {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Not valid scenario TOML: syntax, a wrong type, or an unknown key (the message names it and its line).
    #[error("scenario {origin}: {source}")]
    Parse {
        /// Preset name or file path.
        origin: String,
        /// The TOML error.
        source: Box<toml::de::Error>,
    },
    /// A value is out of range.
    #[error("scenario {origin}: {source}")]
    Invalid {
        /// Preset name or file path.
        origin: String,
        /// The key and the reason.
        source: InvalidKey,
    },
    /// A `--set` override is malformed.
    #[error("override `{assignment}`: {reason}")]
    Override {
        /// The override as given.
        assignment: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The network profile could not be loaded.
    #[error("scenario {origin}: network profile: {source}")]
    Network {
        /// Preset name or file path.
        origin: String,
        /// The netem error.
        source: ProfileError,
    },
}

/// `[network]`: a netem profile by preset name or path (relative paths resolve against the scenario file's
/// folder), or inline as `[network.inline]`. Exactly one of the two.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkSection {
    /// Preset name (`ideal`, `mixed`, `train`, `jitter`) or path of a profile TOML.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub profile: Option<String>,
    /// An inline profile.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inline: Option<Profile>,
}

/// `[seeds]`: which episodes the scenario means. Episode `k` (from 0) uses seed `first + k`; on the
/// validation split, `validation_first + k`.
///
/// The two splits keep tuning honest: presets, hyperparameters and models are chosen on validation seeds
/// only, and the evaluation seeds are used for nothing but the reported tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Seeds {
    /// Seed of the first episode.
    pub first: u64,
    /// Number of episodes of a full run (paper: 600 per method and profile).
    pub episodes: u64,
    /// Seed of the first validation episode; `validation_first..validation_first + episodes` must not
    /// overlap `first..first + episodes`.
    pub validation_first: u64,
}

impl Default for Seeds {
    fn default() -> Self {
        Self {
            first: 0,
            episodes: 600,
            validation_first: 10_000,
        }
    }
}

/// The TOML file, before the network profile is resolved.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    name: String,
    #[serde(default)]
    description: String,
    #[serde(default)]
    world: WorldConfig,
    #[serde(default)]
    chassis: ChassisSelection,
    #[serde(default)]
    actuator: ActuatorRanges,
    #[serde(default)]
    odometry: OdometryConfig,
    #[serde(default)]
    lidar: LidarConfig,
    #[serde(default)]
    vla: VlaConfig,
    network: NetworkSection,
    #[serde(default)]
    episode: EpisodeConfig,
    #[serde(default)]
    metrics: MetricConstants,
    #[serde(default)]
    seeds: Seeds,
}

/// A loaded, validated scenario.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Scenario {
    /// Short name (tables, file names).
    pub name: String,
    /// Free text.
    pub description: String,
    /// Map generation.
    pub world: WorldConfig,
    /// The robot body (family and variant).
    pub chassis: ChassisSelection,
    /// Per-episode actuator randomisation ranges.
    pub actuator: ActuatorRanges,
    /// Odometry error ranges.
    pub odometry: OdometryConfig,
    /// The LiDAR.
    pub lidar: LidarConfig,
    /// The cloud planner.
    pub vla: VlaConfig,
    /// How the profile was named in the file.
    pub network_source: NetworkSection,
    /// The resolved network profile.
    pub network: Profile,
    /// Control clock and physics sub-steps.
    pub episode: EpisodeConfig,
    /// Goal radius, time limit, reward/cost/RER constants (core's defaults unless overridden).
    pub metrics: MetricConstants,
    /// Episode seeds.
    pub seeds: Seeds,
}

impl Scenario {
    /// Names of the shipped presets.
    pub fn preset_names() -> Vec<&'static str> {
        PRESETS.iter().map(|(name, _)| *name).collect()
    }

    /// A shipped preset.
    ///
    /// # Errors
    /// [`ScenarioError::Unknown`] for a name not in [`PRESETS`].
    pub fn preset(name: &str) -> Result<Self, ScenarioError> {
        let (_, text) = PRESETS
            .iter()
            .find(|(n, _)| *n == name)
            .ok_or_else(|| ScenarioError::Unknown(name.to_owned()))?;
        Self::from_toml_str(text, name, None)
    }

    /// A preset by name, or else a scenario file by path.
    ///
    /// # Errors
    /// [`ScenarioError`] when the name is unknown or the file is unreadable or invalid.
    pub fn load(name_or_path: &str) -> Result<Self, ScenarioError> {
        Self::load_with(name_or_path, &[])
    }

    /// [`Self::load`] with `overrides` applied to the TOML before it is validated, in order: each
    /// `dotted.key=value` with `value` in TOML syntax (`world.dynamic_yield_to_robot=false`,
    /// `vla.camera_fov_deg=120.0`, `world.equivalent_radius_m=[0.2, 2.0]`). How a calibration sweep varies
    /// one knob of a preset without copying it.
    ///
    /// # Errors
    /// [`ScenarioError`] when the name is unknown, the file is unreadable, an override is malformed
    /// ([`ScenarioError::Override`]) or the result is invalid (an unknown key is named as usual).
    pub fn load_with(name_or_path: &str, overrides: &[String]) -> Result<Self, ScenarioError> {
        let (text, base_dir) = match PRESETS.iter().find(|(n, _)| *n == name_or_path) {
            Some((_, text)) => ((*text).to_owned(), None),
            None => {
                let path = Path::new(name_or_path);
                if !path.exists() {
                    return Err(ScenarioError::Unknown(name_or_path.to_owned()));
                }
                let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
                    path: path.display().to_string(),
                    source,
                })?;
                (text, path.parent())
            }
        };
        if overrides.is_empty() {
            return Self::from_toml_str(&text, name_or_path, base_dir);
        }
        let mut table: toml::Table =
            toml::from_str(&text).map_err(|source| ScenarioError::Parse {
                origin: name_or_path.to_owned(),
                source: Box::new(source),
            })?;
        for assignment in overrides {
            apply_override(&mut table, assignment).map_err(|reason| ScenarioError::Override {
                assignment: assignment.clone(),
                reason,
            })?;
        }
        let origin = format!("{name_or_path} with {}", overrides.join(", "));
        let text = toml::to_string(&table).expect("a TOML table serialises");
        Self::from_toml_str(&text, &origin, base_dir)
    }

    /// A scenario file.
    ///
    /// # Errors
    /// [`ScenarioError`] when the file is unreadable or invalid.
    pub fn from_toml_path(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string(), path.parent())
    }

    /// Parses scenario TOML; `origin` names it in errors, and relative network profile paths resolve against
    /// `base_dir` (the working directory when `None`).
    ///
    /// # Errors
    /// [`ScenarioError::Parse`], [`ScenarioError::Invalid`] or [`ScenarioError::Network`].
    pub fn from_toml_str(
        text: &str,
        origin: &str,
        base_dir: Option<&Path>,
    ) -> Result<Self, ScenarioError> {
        let file: ScenarioFile = toml::from_str(text).map_err(|source| ScenarioError::Parse {
            origin: origin.to_owned(),
            source: Box::new(source),
        })?;
        let invalid = |source: InvalidKey| ScenarioError::Invalid {
            origin: origin.to_owned(),
            source,
        };
        let network = match (&file.network.profile, &file.network.inline) {
            (Some(name), None) => {
                let resolved = match base_dir {
                    Some(dir)
                        if !asyncshield_netem::PRESETS.contains(&name.as_str())
                            && Path::new(name).is_relative() =>
                    {
                        dir.join(name).display().to_string()
                    }
                    _ => name.clone(),
                };
                Profile::load(&resolved).map_err(|source| ScenarioError::Network {
                    origin: origin.to_owned(),
                    source,
                })?
            }
            (None, Some(inline)) => Profile::parse(
                &toml::to_string(inline).expect("a parsed profile serialises"),
                &format!("{origin} [network.inline]"),
            )
            .map_err(|source| ScenarioError::Network {
                origin: origin.to_owned(),
                source,
            })?,
            _ => {
                return Err(invalid(InvalidKey::new(
                    "network",
                    "needs exactly one of `profile` or `inline`",
                )));
            }
        };
        file.world.validate().map_err(|e| match e {
            WorldError::InvalidConfig { key, reason } => {
                invalid(InvalidKey::new(format!("world.{key}"), reason))
            }
            other => invalid(InvalidKey::new("world", other.to_string())),
        })?;
        file.actuator.validate().map_err(|e| match e {
            RobotError::InvalidConfig { key, reason } => {
                invalid(InvalidKey::new(format!("actuator.{key}"), reason))
            }
            other => invalid(InvalidKey::new("actuator", other.to_string())),
        })?;
        file.vla.validate().map_err(invalid)?;
        if file.world.feasibility_margin_m < file.vla.margin_m {
            return Err(invalid(InvalidKey::new(
                "world.feasibility_margin_m",
                "must be at least vla.margin_m, or worlds are accepted in which the VLA emulator cannot plan",
            )));
        }
        file.episode.validate().map_err(invalid)?;
        let seeds = file.seeds;
        let (evaluation, validation) = (
            seeds.first..seeds.first.saturating_add(seeds.episodes),
            seeds.validation_first..seeds.validation_first.saturating_add(seeds.episodes),
        );
        if evaluation.start < validation.end && validation.start < evaluation.end {
            return Err(invalid(InvalidKey::new(
                "seeds.validation_first",
                "the validation seeds must not overlap the evaluation seeds",
            )));
        }
        validate_metrics(&file.metrics).map_err(invalid)?;
        Ok(Self {
            name: file.name,
            description: file.description,
            world: file.world,
            chassis: file.chassis,
            actuator: file.actuator,
            odometry: file.odometry,
            lidar: file.lidar,
            vla: file.vla,
            network_source: file.network,
            network,
            episode: file.episode,
            metrics: file.metrics,
            seeds: file.seeds,
        })
    }

    /// Control period, s.
    pub fn control_period_s(&self) -> f64 {
        1.0 / self.episode.control_hz
    }

    /// Control steps before the time limit truncates an episode.
    pub fn max_steps(&self) -> u64 {
        (self.metrics.time_limit_s * self.episode.control_hz).round() as u64
    }

    /// The seed of episode `index` (0-based) of this scenario.
    pub fn episode_seed(&self, index: u64) -> u64 {
        self.seeds.first.wrapping_add(index)
    }

    /// The seed of validation episode `index` (0-based) of this scenario.
    pub fn validation_seed(&self, index: u64) -> u64 {
        self.seeds.validation_first.wrapping_add(index)
    }

    /// The resolved scenario as TOML-like JSON (recorded in MCAP headers and reports).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("scenarios serialise")
    }
}

/// Sets `dotted.key=value` in `table`, creating the tables on the way; the reason when it is malformed.
fn apply_override(table: &mut toml::Table, assignment: &str) -> Result<(), String> {
    let (key, value) = assignment
        .split_once('=')
        .ok_or_else(|| "expected `dotted.key=value`".to_owned())?;
    let value: toml::Table = toml::from_str(&format!("value = {}", value.trim()))
        .map_err(|e| format!("the value is not TOML: {}", e.message()))?;
    let value = value["value"].clone();
    let mut path: Vec<&str> = key.trim().split('.').collect();
    let last = path.pop().filter(|k| !k.is_empty()).ok_or("empty key")?;
    let mut current = table;
    for part in path {
        current = current
            .entry(part)
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or_else(|| format!("`{part}` is not a table"))?;
    }
    current.insert(last.to_owned(), value);
    Ok(())
}

fn validate_metrics(m: &MetricConstants) -> Result<(), InvalidKey> {
    let checks = [
        ("metrics.goal_radius_m", m.goal_radius_m),
        ("metrics.time_limit_s", m.time_limit_s),
        ("metrics.r_safe_m", m.r_safe_m),
        ("metrics.d_risk_m", m.d_risk_m),
    ];
    for (key, value) in checks {
        if !(value.is_finite() && value > 0.0) {
            return Err(InvalidKey::new(key, "must be positive"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_loads_and_names_itself() {
        for name in Scenario::preset_names() {
            let scenario = Scenario::preset(name).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(scenario.name, name);
            assert!(
                !scenario.description.is_empty(),
                "{name} has no description"
            );
        }
    }

    #[test]
    fn presets_follow_the_paper() {
        let train = Scenario::preset("paper-train").unwrap();
        assert_eq!(
            (train.world.static_obstacles, train.world.dynamic_obstacles),
            (6, 6)
        );
        assert_eq!(train.network, Profile::preset("train").unwrap());
        for (name, profile) in [("paper-eval-ideal", "ideal"), ("paper-eval-mixed", "mixed")] {
            let eval = Scenario::preset(name).unwrap();
            assert_eq!(
                (eval.world.static_obstacles, eval.world.dynamic_obstacles),
                (7, 4)
            );
            assert_eq!(eval.network, Profile::preset(profile).unwrap());
            assert_eq!(eval.seeds.episodes, 600);
        }
        // The size ruling: equal-area radius U(0.1, 1.0) m; the literal reading only in the stress presets,
        // which differ from their paper preset in nothing else.
        for name in Scenario::preset_names() {
            let scenario = Scenario::preset(name).unwrap();
            let expected = if name.starts_with("paper-literal-") {
                [0.2, 2.0]
            } else {
                [0.1, 1.0]
            };
            assert_eq!(scenario.world.equivalent_radius_m, expected, "{name}");
            // The calibrated, frozen yielding (README#calibration): turn away 5 cm before touching.
            assert_eq!(
                (
                    scenario.world.dynamic_yield_to_robot,
                    scenario.world.dynamic_yield_distance_m
                ),
                (true, 0.05),
                "{name}"
            );
            if let Some(base) = name.strip_prefix("paper-literal-") {
                let mut paper = Scenario::preset(&format!("paper-{base}")).unwrap();
                paper.world.equivalent_radius_m = expected;
                assert_eq!(
                    (
                        paper.world,
                        paper.vla,
                        paper.network,
                        paper.actuator,
                        paper.seeds
                    ),
                    (
                        scenario.world,
                        scenario.vla,
                        scenario.network,
                        scenario.actuator,
                        scenario.seeds
                    ),
                    "{name}"
                );
            }
        }
    }

    #[test]
    fn unknown_keys_are_errors_naming_the_key() {
        let text = "name = \"x\"\n[network]\nprofile = \"ideal\"\n[vla]\nrate_hz = 3.0\nrate_hertz = 3.0\n";
        let err = Scenario::from_toml_str(text, "test", None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("rate_hertz"), "{err}");
        let text = "name = \"x\"\nmap = 1\n[network]\nprofile = \"ideal\"\n";
        let err = Scenario::from_toml_str(text, "test", None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("map"), "{err}");
    }

    #[test]
    fn invalid_values_name_the_key() {
        let text = "name = \"x\"\n[network]\nprofile = \"ideal\"\n[vla]\nrate_hz = 0.0\n";
        let err = Scenario::from_toml_str(text, "test", None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("vla.rate_hz"), "{err}");
        let text = "name = \"x\"\n[network]\n";
        let err = Scenario::from_toml_str(text, "test", None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("network"), "{err}");
    }

    #[test]
    fn validation_seeds_never_overlap_evaluation_seeds() {
        for name in Scenario::preset_names() {
            let s = Scenario::preset(name).unwrap();
            let last = s.validation_seed(s.seeds.episodes - 1);
            assert!(
                last < s.seeds.first || s.validation_seed(0) >= s.episode_seed(s.seeds.episodes)
            );
        }
        let text =
            "name = \"x\"\n[network]\nprofile = \"ideal\"\n[seeds]\nvalidation_first = 599\n";
        let err = Scenario::from_toml_str(text, "test", None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("seeds.validation_first"), "{err}");
    }

    #[test]
    fn a_world_the_cloud_cannot_plan_in_is_refused() {
        let text =
            "name = \"x\"\n[network]\nprofile = \"ideal\"\n[world]\nfeasibility_margin_m = 0.08\n";
        let err = Scenario::from_toml_str(text, "test", None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("world.feasibility_margin_m"), "{err}");
        let text = "name = \"x\"\n[network]\nprofile = \"ideal\"\n[world]\nfeasibility_margin_m = 0.08\n\
                    [vla]\nmargin_m = 0.08\n";
        assert!(Scenario::from_toml_str(text, "test", None).is_ok());
    }

    #[test]
    fn overrides_change_one_key_and_are_checked_like_the_file() {
        let set = |o: &[&str]| {
            let overrides: Vec<String> = o.iter().map(|s| (*s).to_owned()).collect();
            Scenario::load_with("paper-eval-ideal", &overrides)
        };
        let base = Scenario::preset("paper-eval-ideal").unwrap();
        let s = set(&[
            "world.dynamic_yield_to_robot=false",
            "vla.camera_fov_deg = 120.0",
        ])
        .unwrap();
        assert!(!s.world.dynamic_yield_to_robot && s.vla.camera_fov_deg == 120.0);
        assert_eq!((s.network, s.seeds), (base.network, base.seeds));
        let err = set(&["world.dynamic_yeld_to_robot=false"])
            .unwrap_err()
            .to_string();
        assert!(err.contains("dynamic_yeld_to_robot"), "{err}");
        let err = set(&["vla.rate_hz=0.0"]).unwrap_err().to_string();
        assert!(err.contains("vla.rate_hz"), "{err}");
        assert!(matches!(
            set(&["no_equals"]),
            Err(ScenarioError::Override { .. })
        ));
        assert!(matches!(
            set(&["world.size_m=[1"]),
            Err(ScenarioError::Override { .. })
        ));
    }

    #[test]
    fn inline_and_file_profiles_work() {
        let text =
            "name = \"x\"\n[network.inline]\ndelay = { kind = \"constant\", value_s = 0.8 }\n";
        let scenario = Scenario::from_toml_str(text, "test", None).unwrap();
        assert_eq!(
            scenario.network.delay,
            asyncshield_netem::Distribution::Constant {
                value_s: 0.8.into()
            }
        );
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("slow.toml"),
            "delay = { kind = \"constant\", value_s = 1.5 }\n",
        )
        .unwrap();
        let path = dir.path().join("s.toml");
        std::fs::write(&path, "name = \"x\"\n[network]\nprofile = \"slow.toml\"\n").unwrap();
        let scenario = Scenario::load(path.to_str().unwrap()).unwrap();
        assert_eq!(
            scenario.network.delay,
            asyncshield_netem::Distribution::Constant {
                value_s: 1.5.into()
            }
        );
        assert!(matches!(
            Scenario::load("no-such-scenario"),
            Err(ScenarioError::Unknown(_))
        ));
    }
}
