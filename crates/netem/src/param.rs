//! A profile number that is either fixed or drawn once per episode.
//!
//! Training randomises the network per episode (paper §IV-B: `δ ~ U(0.3, 1.5)` s, `p_loss ∈ [0, 0.2]`), so any
//! knob of a [`crate::Profile`] may be written `0.2` (fixed) or `{ min = 0.3, max = 1.5 }` (uniform per
//! episode).

use std::fmt;

use rand::Rng;
use serde::de::{self, MapAccess, Visitor};
use serde::ser::SerializeMap;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::rng::unit_open;

/// A fixed number, or a range that an episode draws a value from uniformly.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Param {
    /// The same value in every episode.
    Fixed(f64),
    /// A value drawn once per episode from `U(min, max)`.
    Uniform {
        /// Lower bound (inclusive).
        min: f64,
        /// Upper bound (inclusive).
        max: f64,
    },
}

impl Default for Param {
    fn default() -> Self {
        Param::Fixed(0.0)
    }
}

impl From<f64> for Param {
    fn from(value: f64) -> Self {
        Param::Fixed(value)
    }
}

impl Param {
    /// The smallest and largest value an episode can get.
    pub fn bounds(self) -> (f64, f64) {
        match self {
            Param::Fixed(v) => (v, v),
            Param::Uniform { min, max } => (min, max),
        }
    }

    /// The value if it is fixed.
    pub fn fixed(self) -> Option<f64> {
        match self {
            Param::Fixed(v) => Some(v),
            Param::Uniform { .. } => None,
        }
    }

    /// This episode's value. A fixed value draws nothing from `rng`.
    pub(crate) fn draw(self, rng: &mut impl Rng) -> f64 {
        match self {
            Param::Fixed(v) => v,
            Param::Uniform { min, max } => min + (max - min) * unit_open(rng),
        }
    }
}

impl Serialize for Param {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        match *self {
            Param::Fixed(v) => serializer.serialize_f64(v),
            Param::Uniform { min, max } => {
                let mut map = serializer.serialize_map(Some(2))?;
                map.serialize_entry("min", &min)?;
                map.serialize_entry("max", &max)?;
                map.end()
            }
        }
    }
}

impl<'de> Deserialize<'de> for Param {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        deserializer.deserialize_any(ParamVisitor)
    }
}

struct ParamVisitor;

impl<'de> Visitor<'de> for ParamVisitor {
    type Value = Param;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a number or a per-episode range `{ min = …, max = … }`")
    }

    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Param, E> {
        Ok(Param::Fixed(v))
    }

    fn visit_i64<E: de::Error>(self, v: i64) -> Result<Param, E> {
        Ok(Param::Fixed(v as f64))
    }

    fn visit_u64<E: de::Error>(self, v: u64) -> Result<Param, E> {
        Ok(Param::Fixed(v as f64))
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Param, A::Error> {
        let (mut min, mut max) = (None, None);
        while let Some(key) = map.next_key::<String>()? {
            let slot = match key.as_str() {
                "min" => &mut min,
                "max" => &mut max,
                other => return Err(de::Error::unknown_field(other, &["min", "max"])),
            };
            if slot.is_some() {
                return Err(de::Error::custom(format_args!("duplicate field `{key}`")));
            }
            *slot = Some(map.next_value::<f64>()?);
        }
        let min = min.ok_or_else(|| de::Error::missing_field("min"))?;
        let max = max.ok_or_else(|| de::Error::missing_field("max"))?;
        Ok(Param::Uniform { min, max })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Deserialize, Serialize, PartialEq)]
    struct Holder {
        x: Param,
    }

    #[test]
    fn parses_numbers_and_ranges() {
        let h: Holder = toml::from_str("x = 3").unwrap();
        assert_eq!(h.x, Param::Fixed(3.0));
        let h: Holder = toml::from_str("x = 0.25").unwrap();
        assert_eq!(h.x, Param::Fixed(0.25));
        let h: Holder = toml::from_str("x = { min = 0.3, max = 1.5 }").unwrap();
        assert_eq!(h.x, Param::Uniform { min: 0.3, max: 1.5 });
    }

    #[test]
    fn unknown_range_key_is_named() {
        let err = toml::from_str::<Holder>("x = { min = 0.3, mx = 1.5 }").unwrap_err();
        assert!(err.to_string().contains("unknown field `mx`"), "{err}");
        let err = toml::from_str::<Holder>("x = { min = 0.3 }").unwrap_err();
        assert!(err.to_string().contains("missing field `max`"), "{err}");
    }

    #[test]
    fn round_trips_through_toml() {
        for x in [Param::Fixed(0.5), Param::Uniform { min: 0.0, max: 0.2 }] {
            let text = toml::to_string(&Holder { x }).unwrap();
            assert_eq!(toml::from_str::<Holder>(&text).unwrap().x, x);
        }
    }

    #[test]
    fn draws_stay_inside_the_range() {
        let mut rng = crate::rng::stream(3, crate::rng::Stream::Episode);
        let p = Param::Uniform { min: 0.3, max: 1.5 };
        for _ in 0..1000 {
            let v = p.draw(&mut rng);
            assert!((0.3..=1.5).contains(&v));
        }
        assert_eq!(Param::Fixed(2.0).draw(&mut rng), 2.0);
    }
}
