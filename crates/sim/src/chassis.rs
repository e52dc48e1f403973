//! The simulated robots: unicycle (the training robot), Doggo (holonomic quadruped) and Racecar
//! (Ackermann), each in an A and a B variant.
//!
//! The paper's Table III names the variants but gives no numbers, so the table below picks plausible ones:
//! A is the smaller, nimbler body and B the larger, slower one, so Collision Radius Inflation has a real gap
//! to bridge. Limits are the nominal ones the shared core controller is configured with; the per-episode
//! actuator randomisation ([`crate::robot`]) scales them. Racecars have their base frame on the rear axle
//! (the reference point of the kinematic bicycle model and of pure pursuit), so their footprint reaches
//! further forward than back.

use asyncshield_core::controller::{AckermannLimits, Chassis, HolonomicLimits, UnicycleLimits};
use serde::{Deserialize, Serialize};

use crate::footprint::{Footprint, FootprintGeometry};

/// The three robot families of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ChassisKind {
    /// Differential drive (the training robot).
    #[default]
    Unicycle,
    /// Holonomic quadruped.
    Doggo,
    /// Car-like with a minimum turning radius.
    Racecar,
}

/// The size/limit variant of a chassis family (paper Table III).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Variant {
    /// The smaller, nimbler body.
    #[default]
    A,
    /// The larger, slower body.
    B,
}

/// Which robot an episode uses; the TOML table `[chassis]` with `kind` and `variant`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ChassisSelection {
    /// The family.
    pub kind: ChassisKind,
    /// The variant.
    pub variant: Variant,
}

/// A concrete robot body: its footprint and nominal limits.
#[derive(Debug, Clone, PartialEq)]
pub struct ChassisSpec {
    /// The selection this spec was built from.
    pub selection: ChassisSelection,
    /// The collision outline in the base frame.
    pub footprint: FootprintGeometry,
    /// Nominal limits, in the core controller's vocabulary.
    pub limits: Chassis,
}

impl ChassisSpec {
    /// The spec of a family and variant (the table in the crate README).
    pub fn of(selection: ChassisSelection) -> Self {
        use ChassisKind::{Doggo, Racecar, Unicycle};
        use Variant::{A, B};
        let (footprint, limits) = match (selection.kind, selection.variant) {
            (Unicycle, A) => (
                FootprintGeometry::Circle { radius_m: 0.20 },
                Chassis::Unicycle(UnicycleLimits {
                    max_speed_mps: 1.0,
                    max_yaw_rate_radps: 2.0,
                    max_accel_mps2: 1.0,
                    max_yaw_accel_radps2: 4.0,
                }),
            ),
            (Unicycle, B) => (
                FootprintGeometry::Circle { radius_m: 0.30 },
                Chassis::Unicycle(UnicycleLimits {
                    max_speed_mps: 0.7,
                    max_yaw_rate_radps: 1.5,
                    max_accel_mps2: 0.7,
                    max_yaw_accel_radps2: 3.0,
                }),
            ),
            (Doggo, A) => (
                FootprintGeometry::Rectangle {
                    front_m: 0.30,
                    rear_m: 0.30,
                    half_width_m: 0.15,
                },
                Chassis::Holonomic(HolonomicLimits {
                    max_speed_mps: 0.8,
                    max_yaw_rate_radps: 1.5,
                    max_accel_mps2: 1.0,
                    max_yaw_accel_radps2: 3.0,
                }),
            ),
            (Doggo, B) => (
                FootprintGeometry::Rectangle {
                    front_m: 0.45,
                    rear_m: 0.45,
                    half_width_m: 0.225,
                },
                Chassis::Holonomic(HolonomicLimits {
                    max_speed_mps: 1.0,
                    max_yaw_rate_radps: 1.2,
                    max_accel_mps2: 0.8,
                    max_yaw_accel_radps2: 2.5,
                }),
            ),
            (Racecar, A) => (
                FootprintGeometry::Rectangle {
                    front_m: 0.47,
                    rear_m: 0.08,
                    half_width_m: 0.15,
                },
                Chassis::Ackermann(AckermannLimits {
                    wheelbase_m: 0.33,
                    min_turning_radius_m: 0.8,
                    max_speed_mps: 1.0,
                    max_accel_mps2: 1.0,
                    max_steering_rate_radps: 3.0,
                }),
            ),
            (Racecar, B) => (
                FootprintGeometry::Rectangle {
                    front_m: 0.68,
                    rear_m: 0.12,
                    half_width_m: 0.225,
                },
                Chassis::Ackermann(AckermannLimits {
                    wheelbase_m: 0.50,
                    min_turning_radius_m: 1.4,
                    max_speed_mps: 1.2,
                    max_accel_mps2: 0.8,
                    max_steering_rate_radps: 2.0,
                }),
            ),
        };
        Self {
            selection,
            footprint,
            limits,
        }
    }

    /// The footprint, ready for collision queries.
    pub fn footprint(&self) -> Footprint {
        Footprint::new(self.footprint).expect("the chassis table holds valid footprints")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_variant_b_is_larger_than_its_a() {
        for kind in [
            ChassisKind::Unicycle,
            ChassisKind::Doggo,
            ChassisKind::Racecar,
        ] {
            let radius = |variant| {
                ChassisSpec::of(ChassisSelection { kind, variant })
                    .footprint()
                    .circumscribed_radius_m()
            };
            assert!(radius(Variant::B) > radius(Variant::A), "{kind:?}");
            let spec = ChassisSpec::of(ChassisSelection {
                kind,
                variant: Variant::A,
            });
            let matches = matches!(
                (kind, spec.limits),
                (ChassisKind::Unicycle, Chassis::Unicycle(_))
                    | (ChassisKind::Doggo, Chassis::Holonomic(_))
                    | (ChassisKind::Racecar, Chassis::Ackermann(_))
            );
            assert!(matches, "{kind:?} has the controller of its family");
        }
    }

    #[test]
    fn selection_reads_from_toml_and_refuses_unknown_keys() {
        let s: ChassisSelection = toml::from_str("kind = \"racecar\"\nvariant = \"b\"").unwrap();
        assert_eq!(
            s,
            ChassisSelection {
                kind: ChassisKind::Racecar,
                variant: Variant::B
            }
        );
        assert!(toml::from_str::<ChassisSelection>("kind = \"racecar\"\nwheels = 4").is_err());
    }
}
