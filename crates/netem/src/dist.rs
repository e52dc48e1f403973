//! Distributions of durations in seconds (packet delays, outage lengths), all sampled by inverse CDF.
//!
//! Every distribution maps one uniform draw `u ∈ (0, 1)` to a value through [`Distribution::quantile`]. That is
//! what makes `tc netem`-style correlation possible (netem correlates the uniform draw, then looks it up in the
//! distribution table) and keeps a trace a pure function of the random stream.

use serde::{Deserialize, Serialize};

use crate::param::Param;
use crate::profile::Invalid;

/// A distribution of non-negative durations, in seconds.
///
/// `P` is [`Param`] in a profile (any number may be a per-episode range) and `f64` in an episode model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
#[serde(bound(deserialize = "P: Deserialize<'de>"))]
pub enum Distribution<P> {
    /// Always `value_s`.
    Constant {
        /// The duration (s).
        value_s: P,
    },
    /// `U(min_s, max_s)`.
    Uniform {
        /// Lower bound (s).
        min_s: P,
        /// Upper bound (s).
        max_s: P,
    },
    /// Normal `N(mean_s, std_s²)` truncated to `[0, ∞)` (conditioned on being non-negative, not clamped).
    Normal {
        /// Mean before truncation (s).
        mean_s: P,
        /// Standard deviation before truncation (s).
        std_s: P,
    },
    /// Pareto (heavy tail) with minimum `min_s` and tail index `shape`: `P(X > x) = (min_s / x)^shape`,
    /// optionally truncated at `max_s`.
    Pareto {
        /// Scale: the smallest value (s).
        min_s: P,
        /// Tail index α; smaller is heavier, the mean is infinite for α ≤ 1 unless `max_s` is set.
        shape: P,
        /// Optional upper truncation (s).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        max_s: Option<P>,
    },
    /// A mixture: component `i` is chosen with probability `weight_i / Σ weight`.
    Mixture {
        /// The components and their relative weights.
        components: Vec<Component<P>>,
    },
}

/// One weighted component of a [`Distribution::Mixture`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Component<P> {
    /// Relative weight (normalised over the mixture).
    pub weight: P,
    /// The component's distribution.
    pub dist: Distribution<P>,
}

impl Distribution<f64> {
    /// The value at cumulative probability `u ∈ (0, 1)` (for a mixture: of the component picked by `u`, which is
    /// the true inverse CDF when the components' supports are ordered and disjoint, as in the paper's spikes).
    pub fn quantile(&self, u: f64) -> f64 {
        match *self {
            Distribution::Constant { value_s } => value_s,
            Distribution::Uniform { min_s, max_s } => min_s + (max_s - min_s) * u,
            Distribution::Normal { mean_s, std_s } => {
                if std_s == 0.0 {
                    return mean_s.max(0.0);
                }
                let below_zero = normal_cdf(-mean_s / std_s);
                let p = below_zero + u * (1.0 - below_zero);
                (mean_s + std_s * normal_quantile(p)).max(0.0)
            }
            Distribution::Pareto {
                min_s,
                shape,
                max_s,
            } => {
                let top = max_s.map_or(1.0, |max_s| 1.0 - libm::pow(min_s / max_s, shape));
                min_s * libm::pow(1.0 - u * top, -1.0 / shape)
            }
            Distribution::Mixture { ref components } => {
                let total: f64 = components.iter().map(|c| c.weight).sum();
                let mut target = u * total;
                for (i, c) in components.iter().enumerate() {
                    if target < c.weight || i + 1 == components.len() {
                        // Re-use the draw inside the component, kept strictly inside (0, 1).
                        let inner = (target / c.weight).clamp(f64::EPSILON, 1.0 - f64::EPSILON);
                        return c.dist.quantile(inner);
                    }
                    target -= c.weight;
                }
                unreachable!("validated mixtures have at least one component")
            }
        }
    }

    /// The mean (s); `f64::INFINITY` for an untruncated Pareto with `shape ≤ 1`.
    pub fn mean_s(&self) -> f64 {
        match *self {
            Distribution::Constant { value_s } => value_s,
            Distribution::Uniform { min_s, max_s } => 0.5 * (min_s + max_s),
            Distribution::Normal { mean_s, std_s } => {
                if std_s == 0.0 {
                    return mean_s.max(0.0);
                }
                // Mean of a normal truncated below at 0: μ + σ·φ(α)/(1 − Φ(α)), α = −μ/σ.
                let alpha = -mean_s / std_s;
                let pdf = libm::exp(-0.5 * alpha * alpha) / SQRT_2PI;
                mean_s + std_s * pdf / (1.0 - normal_cdf(alpha))
            }
            Distribution::Pareto {
                min_s,
                shape,
                max_s: None,
            } => {
                if shape <= 1.0 {
                    f64::INFINITY
                } else {
                    shape * min_s / (shape - 1.0)
                }
            }
            Distribution::Pareto {
                min_s,
                shape,
                max_s: Some(max_s),
            } => {
                let mass = 1.0 - libm::pow(min_s / max_s, shape);
                let integral = if (shape - 1.0).abs() < 1e-12 {
                    min_s * libm::log(max_s / min_s)
                } else {
                    libm::pow(min_s, shape)
                        * (libm::pow(max_s, 1.0 - shape) - libm::pow(min_s, 1.0 - shape))
                        / (1.0 - shape)
                };
                shape * integral / mass
            }
            Distribution::Mixture { ref components } => {
                let total: f64 = components.iter().map(|c| c.weight).sum();
                components
                    .iter()
                    .map(|c| c.weight * c.dist.mean_s())
                    .sum::<f64>()
                    / total
            }
        }
    }
}

impl Distribution<Param> {
    /// This episode's concrete distribution; fixed numbers draw nothing from `rng`.
    pub(crate) fn draw(&self, rng: &mut impl rand::Rng) -> Distribution<f64> {
        match self {
            Distribution::Constant { value_s } => Distribution::Constant {
                value_s: value_s.draw(rng),
            },
            Distribution::Uniform { min_s, max_s } => Distribution::Uniform {
                min_s: min_s.draw(rng),
                max_s: max_s.draw(rng),
            },
            Distribution::Normal { mean_s, std_s } => Distribution::Normal {
                mean_s: mean_s.draw(rng),
                std_s: std_s.draw(rng),
            },
            Distribution::Pareto {
                min_s,
                shape,
                max_s,
            } => Distribution::Pareto {
                min_s: min_s.draw(rng),
                shape: shape.draw(rng),
                max_s: max_s.map(|m| m.draw(rng)),
            },
            Distribution::Mixture { components } => Distribution::Mixture {
                components: components
                    .iter()
                    .map(|c| Component {
                        weight: c.weight.draw(rng),
                        dist: c.dist.draw(rng),
                    })
                    .collect(),
            },
        }
    }

    /// The distribution if none of its numbers is a per-episode range.
    pub(crate) fn fixed(&self) -> Option<Distribution<f64>> {
        Some(match self {
            Distribution::Constant { value_s } => Distribution::Constant {
                value_s: value_s.fixed()?,
            },
            Distribution::Uniform { min_s, max_s } => Distribution::Uniform {
                min_s: min_s.fixed()?,
                max_s: max_s.fixed()?,
            },
            Distribution::Normal { mean_s, std_s } => Distribution::Normal {
                mean_s: mean_s.fixed()?,
                std_s: std_s.fixed()?,
            },
            Distribution::Pareto {
                min_s,
                shape,
                max_s,
            } => Distribution::Pareto {
                min_s: min_s.fixed()?,
                shape: shape.fixed()?,
                max_s: match max_s {
                    Some(m) => Some(m.fixed()?),
                    None => None,
                },
            },
            Distribution::Mixture { components } => Distribution::Mixture {
                components: components
                    .iter()
                    .map(|c| {
                        Some(Component {
                            weight: c.weight.fixed()?,
                            dist: c.dist.fixed()?,
                        })
                    })
                    .collect::<Option<_>>()?,
            },
        })
    }

    /// Checks that every episode drawn from this distribution is well defined; `key` names it in errors.
    /// With `finite_mean`, also rejects distributions whose mean can be infinite (outage durations).
    pub(crate) fn validate(&self, key: &str, finite_mean: bool) -> Result<(), Invalid> {
        match self {
            Distribution::Constant { value_s } => at_least(key, "value_s", *value_s, 0.0),
            Distribution::Uniform { min_s, max_s } => {
                at_least(key, "min_s", *min_s, 0.0)?;
                at_least(key, "max_s", *max_s, 0.0)?;
                if min_s.bounds().1 > max_s.bounds().0 {
                    return Err(Invalid::new(format!("{key}.min_s"), "can exceed max_s"));
                }
                Ok(())
            }
            Distribution::Normal { mean_s, std_s } => {
                at_least(key, "mean_s", *mean_s, 0.0)?;
                at_least(key, "std_s", *std_s, 0.0)
            }
            Distribution::Pareto {
                min_s,
                shape,
                max_s,
            } => {
                positive(key, "min_s", *min_s)?;
                positive(key, "shape", *shape)?;
                match max_s {
                    Some(max_s) => {
                        finite(key, "max_s", *max_s)?;
                        if min_s.bounds().1 >= max_s.bounds().0 {
                            return Err(Invalid::new(format!("{key}.max_s"), "must exceed min_s"));
                        }
                    }
                    None if finite_mean && shape.bounds().0 <= 1.0 => {
                        return Err(Invalid::new(
                            format!("{key}.shape"),
                            "must exceed 1 (finite mean) unless max_s is set",
                        ));
                    }
                    None => {}
                }
                Ok(())
            }
            Distribution::Mixture { components } => {
                if components.is_empty() {
                    return Err(Invalid::new(
                        format!("{key}.components"),
                        "must not be empty",
                    ));
                }
                let mut smallest_total = 0.0;
                for (i, c) in components.iter().enumerate() {
                    let key = format!("{key}.components[{i}]");
                    at_least(&key, "weight", c.weight, 0.0)?;
                    smallest_total += c.weight.bounds().0;
                    c.dist.validate(&format!("{key}.dist"), finite_mean)?;
                }
                if smallest_total <= 0.0 {
                    return Err(Invalid::new(
                        format!("{key}.components"),
                        "weights must not all be 0",
                    ));
                }
                Ok(())
            }
        }
    }
}

fn finite(key: &str, field: &str, p: Param) -> Result<(), Invalid> {
    let (lo, hi) = p.bounds();
    if !lo.is_finite() || !hi.is_finite() {
        return Err(Invalid::new(format!("{key}.{field}"), "must be finite"));
    }
    if lo > hi {
        return Err(Invalid::new(
            format!("{key}.{field}"),
            "range has min > max",
        ));
    }
    Ok(())
}

/// Checks `p ≥ floor` for every value a per-episode range can take.
pub(crate) fn at_least(key: &str, field: &str, p: Param, floor: f64) -> Result<(), Invalid> {
    finite(key, field, p)?;
    if p.bounds().0 < floor {
        return Err(Invalid::new(
            format!("{key}.{field}"),
            format!("must be ≥ {floor}"),
        ));
    }
    Ok(())
}

fn positive(key: &str, field: &str, p: Param) -> Result<(), Invalid> {
    finite(key, field, p)?;
    if p.bounds().0 <= 0.0 {
        return Err(Invalid::new(format!("{key}.{field}"), "must be > 0"));
    }
    Ok(())
}

/// Checks `0 ≤ p ≤ 1` for every value a per-episode range can take.
pub(crate) fn check_probability(key: &str, field: &str, p: Param) -> Result<(), Invalid> {
    at_least(key, field, p, 0.0)?;
    if p.bounds().1 > 1.0 {
        return Err(Invalid::new(format!("{key}.{field}"), "must be ≤ 1"));
    }
    Ok(())
}

const SQRT_2PI: f64 = 2.506_628_274_631_000_5;

/// Standard normal CDF Φ(z).
fn normal_cdf(z: f64) -> f64 {
    0.5 * libm::erfc(-z / std::f64::consts::SQRT_2)
}

/// Standard normal quantile Φ⁻¹(p) for `p ∈ (0, 1)`: Acklam's rational approximation (relative error 1.15e-9)
/// refined by one Halley step on `erfc`, which brings it to about machine precision.
fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    const P_LOW: f64 = 0.024_25;

    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    let x = if p < P_LOW {
        tail(libm::sqrt(-2.0 * libm::log(p)))
    } else if p > 1.0 - P_LOW {
        -tail(libm::sqrt(-2.0 * libm::log(1.0 - p)))
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    };
    let e = normal_cdf(x) - p;
    let u = e * SQRT_2PI * libm::exp(0.5 * x * x);
    x - u / (1.0 + 0.5 * x * u)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_quantile_matches_reference_values() {
        // Reference values from scipy.stats.norm.ppf.
        for (p, z) in [
            (0.5, 0.0),
            (0.975, 1.959_963_984_540_054),
            (0.841_344_746_068_542_9, 1.0),
            (0.001, -3.090_232_306_167_813_5),
            (1e-10, -6.361_340_902_404_056),
        ] {
            assert!(
                (normal_quantile(p) - z).abs() < 1e-12,
                "p={p}: {} vs {z}",
                normal_quantile(p)
            );
        }
        for i in 1..1000 {
            let p = i as f64 / 1000.0;
            assert!((normal_cdf(normal_quantile(p)) - p).abs() < 1e-14, "p={p}");
        }
    }

    #[test]
    fn uniform_and_constant_quantiles() {
        let u = Distribution::Uniform {
            min_s: 0.15,
            max_s: 0.25,
        };
        assert!((u.quantile(0.5) - 0.2).abs() < 1e-15);
        assert_eq!(Distribution::Constant { value_s: 0.2 }.quantile(0.9), 0.2);
    }

    #[test]
    fn truncated_normal_is_non_negative_and_conditioned() {
        let d = Distribution::Normal {
            mean_s: 0.1,
            std_s: 0.1,
        };
        // Truncation at 0 keeps the lower tail at 0 and puts the median at Φ⁻¹((1 + Φ(−1)) / 2).
        assert!(d.quantile(1e-12) >= 0.0);
        let median = 0.1 + 0.1 * normal_quantile(0.5 * (1.0 + normal_cdf(-1.0)));
        assert!((d.quantile(0.5) - median).abs() < 1e-12);
        // Mean of N(0.1, 0.1²) truncated at 0: 0.1 + 0.1·φ(1)/Φ(1) = 0.128_760_...
        assert!(
            (d.mean_s() - 0.128_759_997_105_776_2).abs() < 1e-9,
            "{}",
            d.mean_s()
        );
    }

    #[test]
    fn pareto_respects_bounds_and_tail() {
        let d = Distribution::Pareto {
            min_s: 0.1,
            shape: 2.0,
            max_s: None,
        };
        assert!((d.quantile(1e-12) - 0.1).abs() < 1e-9);
        // P(X > x) = (0.1/x)² → the 0.99 quantile is 1.0.
        assert!((d.quantile(0.99) - 1.0).abs() < 1e-9);
        assert!((d.mean_s() - 0.2).abs() < 1e-12);
        let capped = Distribution::Pareto {
            min_s: 0.1,
            shape: 1.0,
            max_s: Some(2.0),
        };
        assert!(capped.quantile(1.0 - 1e-16) <= 2.0 + 1e-9);
        // Mean of the truncated α = 1 Pareto: m·ln(H/m)/(1 − m/H).
        let expected = 0.1 * (20.0f64).ln() / (1.0 - 0.05);
        assert!((capped.mean_s() - expected).abs() < 1e-12);
    }

    #[test]
    fn mixture_picks_components_by_weight() {
        let d = Distribution::Mixture {
            components: vec![
                Component {
                    weight: 0.9,
                    dist: Distribution::Uniform {
                        min_s: 0.15,
                        max_s: 0.25,
                    },
                },
                Component {
                    weight: 0.1,
                    dist: Distribution::Uniform {
                        min_s: 0.5,
                        max_s: 1.5,
                    },
                },
            ],
        };
        assert!((d.quantile(0.45) - 0.2).abs() < 1e-12);
        assert!((d.quantile(0.95) - 1.0).abs() < 1e-12);
        assert!((d.mean_s() - (0.9 * 0.2 + 0.1 * 1.0)).abs() < 1e-12);
    }
}
