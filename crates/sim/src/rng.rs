//! Seeded, independent random streams, one per source of randomness.
//!
//! An episode seed fans out into ChaCha8 streams that share the key and differ in the stream id, so the
//! map, the obstacle motion, the actuator, the sensors, the VLA emulator, the network and the method each
//! draw from their own sequence. A method that consumes more random numbers therefore never shifts the
//! world a competing method sees for the same seed.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The sources of randomness in one episode. Each maps to a fixed ChaCha stream id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Stream {
    /// Map layout: start, goal, obstacle shapes and placements.
    Map,
    /// Random walk of the dynamic obstacles.
    ObstacleMotion,
    /// Per-episode actuator parameters (τ, acceleration and velocity limits, σ, bias).
    Actuator,
    /// Per-step actuator noise.
    ActuatorNoise,
    /// LiDAR range noise and dropouts.
    Lidar,
    /// Odometry drift and slip.
    Odometry,
    /// The VLA emulator (waypoint noise, intent errors).
    Vla,
    /// The network link (delay, loss, blackouts).
    Network,
    /// The method under test, for methods that draw random numbers.
    Method,
}

impl Stream {
    /// The ChaCha stream id of this source. Ids are part of the determinism contract: never renumber.
    pub const fn id(self) -> u64 {
        match self {
            Self::Map => 1,
            Self::ObstacleMotion => 2,
            Self::Actuator => 3,
            Self::ActuatorNoise => 4,
            Self::Lidar => 5,
            Self::Odometry => 6,
            Self::Vla => 7,
            Self::Network => 8,
            Self::Method => 9,
        }
    }
}

/// The random stream of `source` for the episode `seed`.
pub fn stream(seed: u64, source: Stream) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(source.id());
    rng
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let draw = |mut rng: ChaCha8Rng| -> Vec<u64> { (0..8).map(|_| rng.random()).collect() };
        assert_eq!(draw(stream(7, Stream::Map)), draw(stream(7, Stream::Map)));
        assert_ne!(
            draw(stream(7, Stream::Map)),
            draw(stream(7, Stream::ObstacleMotion))
        );
        assert_ne!(draw(stream(7, Stream::Map)), draw(stream(8, Stream::Map)));
    }
}
