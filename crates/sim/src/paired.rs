//! Paired comparison of two methods' successes on the same seeds: the exact McNemar test.
//!
//! Every method sees the same worlds and network traces per seed, so two methods' outcomes pair up. Only
//! the discordant seeds (one method succeeded, the other did not) carry information about which is better;
//! under "no difference" each discordant seed is a fair coin. The test is far sharper than comparing two
//! Wilson intervals, which treats the samples as independent.

use serde::Serialize;

/// Discordant counts of method A against method B on the seeds both ran, and the exact two-sided p-value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Paired {
    /// Seeds both methods ran.
    pub pairs: usize,
    /// Seeds only A solved.
    pub only_a: usize,
    /// Seeds only B solved.
    pub only_b: usize,
    /// Exact two-sided McNemar (binomial) p-value of "A and B succeed equally often".
    pub p_value: f64,
}

impl Paired {
    /// From `(a_succeeded, b_succeeded)` per shared seed.
    pub fn of(outcomes: impl IntoIterator<Item = (bool, bool)>) -> Self {
        let (mut pairs, mut only_a, mut only_b) = (0, 0, 0);
        for (a, b) in outcomes {
            pairs += 1;
            only_a += usize::from(a && !b);
            only_b += usize::from(b && !a);
        }
        Self {
            pairs,
            only_a,
            only_b,
            p_value: exact_mcnemar_p(only_a, only_b),
        }
    }
}

/// `min(1, 2·P[X ≤ min(b, c)])` for `X ~ Binomial(b + c, ½)`; 1 when there is no discordant pair.
pub fn exact_mcnemar_p(b: usize, c: usize) -> f64 {
    let n = b + c;
    let k = b.min(c);
    // ln P[X = i] by the recurrence C(n, i) = C(n, i − 1)·(n − i + 1)/i, from ln 2⁻ⁿ: no overflow for any n.
    let mut ln_pmf = -(n as f64) * std::f64::consts::LN_2;
    let mut tail = ln_pmf.exp();
    for i in 1..=k {
        ln_pmf += ((n - i + 1) as f64 / i as f64).ln();
        tail += ln_pmf.exp();
    }
    (2.0 * tail).min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_exact_binomial_reference_values() {
        // Reference: 2·Σ_{i ≤ k} C(n, i)/2ⁿ in exact integer arithmetic (Python `math.comb`).
        for (b, c, want) in [
            (62, 45, 0.121_512_421_876_244_1),
            (99, 53, 2.374_269_201_797_731_7e-4),
            (92, 40, 6.974_666_252_127_661e-6),
            (5, 0, 0.0625),
            (0, 5, 0.0625),
        ] {
            let p = exact_mcnemar_p(b, c);
            assert!(
                (p - want).abs() <= 1e-12 * want.max(1e-300) + 1e-15,
                "b = {b}, c = {c}: {p} vs {want}"
            );
        }
    }

    #[test]
    fn no_or_balanced_discord_is_no_evidence_and_large_counts_stay_finite() {
        assert_eq!(exact_mcnemar_p(0, 0), 1.0);
        assert_eq!(exact_mcnemar_p(40, 40), 1.0);
        let p = exact_mcnemar_p(3000, 1000);
        assert!(p.is_finite() && (0.0..1e-100).contains(&p), "{p}");
    }

    #[test]
    fn counts_only_the_discordant_seeds() {
        let paired = Paired::of([
            (true, true),
            (true, false),
            (false, true),
            (false, false),
            (true, false),
        ]);
        assert_eq!((paired.pairs, paired.only_a, paired.only_b), (5, 2, 1));
        assert_eq!(paired.p_value, 1.0);
    }
}
