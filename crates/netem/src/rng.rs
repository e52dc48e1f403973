//! Seeded random streams. Each concern (episode parameters, delay, loss, blackouts) draws from its own ChaCha8
//! stream of the same seed, so changing one knob of a profile leaves the other decisions of a trace unchanged,
//! and the blackout schedule never depends on how many packets were sent.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The independent random streams of one seed.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Stream {
    /// Per-episode parameter draws ([`crate::Profile::episode`]).
    Episode = 0,
    /// Per-packet delay.
    Delay = 1,
    /// Per-packet loss.
    Loss = 2,
    /// The blackout on/off schedule (a function of time only).
    Blackout = 3,
}

/// The generator of `stream` for `seed`. ChaCha8 and `seed_from_u64` are value-stable across platforms and
/// rand versions of the same major line.
pub(crate) fn stream(seed: u64, stream: Stream) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream as u64);
    rng
}

/// A uniform draw in the open interval (0, 1), so that inverse CDFs and logarithms stay finite.
pub(crate) fn unit_open(rng: &mut impl Rng) -> f64 {
    open_unit_from_bits(rng.next_u64())
}

/// The top 52 bits, centred in their bucket: `(k + ½)·2⁻⁵²` is exact in an `f64` for every `k < 2⁵²`, so the
/// result lies in `[2⁻⁵³, 1 − 2⁻⁵³]`. (With 53 bits, `2⁵³ − ½` would round up to 1.)
fn open_unit_from_bits(bits: u64) -> f64 {
    const SCALE: f64 = 1.0 / (1u64 << 52) as f64;
    ((bits >> 12) as f64 + 0.5) * SCALE
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unit_open_stays_inside_the_open_interval() {
        let mut rng = stream(1, Stream::Delay);
        for _ in 0..10_000 {
            let u = unit_open(&mut rng);
            assert!(u > 0.0 && u < 1.0, "{u}");
        }
        // The extreme bit patterns map strictly inside (0, 1).
        assert_eq!(open_unit_from_bits(0), f64::EPSILON / 2.0);
        assert_eq!(open_unit_from_bits(u64::MAX), 1.0 - f64::EPSILON / 2.0);
    }

    #[test]
    fn streams_of_one_seed_differ() {
        let a = stream(7, Stream::Delay).next_u64();
        let b = stream(7, Stream::Loss).next_u64();
        assert_ne!(a, b);
        assert_eq!(a, stream(7, Stream::Delay).next_u64());
    }

    #[test]
    fn chacha8_stream_is_value_stable() {
        // Pins the generator: if a dependency update changes these bits, every recorded trace changes too.
        let mut rng = stream(42, Stream::Episode);
        let first = rng.next_u64();
        assert_eq!(first, PINNED_FIRST_U64);
    }

    const PINNED_FIRST_U64: u64 = 12_578_764_544_318_200_737;
}
