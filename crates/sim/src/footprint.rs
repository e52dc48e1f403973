//! The robot's collision outline in its base frame.
//!
//! Collision ends an episode, so the footprint is tested exactly (parry2d) against every obstacle part;
//! its circumscribed radius is what Collision Radius Inflation and the planners' inflation use.

use asyncshield_core::math::{Point, Pose};
use parry2d::math::Pose as ParryPose;
use parry2d::shape::SharedShape;
use serde::{Deserialize, Serialize};

use crate::world::{Disc, ShapeError};

/// The outline of a robot in its base frame (x forward, y left).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum FootprintGeometry {
    /// A disc centred on the base origin.
    Circle {
        /// Radius in metres.
        radius_m: f64,
    },
    /// A rectangle from `-rear_m` to `front_m` along x and `±half_width_m` along y.
    Rectangle {
        /// Extent ahead of the base origin, metres.
        front_m: f64,
        /// Extent behind the base origin, metres.
        rear_m: f64,
        /// Half the width, metres.
        half_width_m: f64,
    },
}

/// A validated footprint with its parry2d shape built once.
#[derive(Clone)]
pub struct Footprint {
    geometry: FootprintGeometry,
    shape: SharedShape,
    /// Centre of the shape in the base frame.
    center_x_m: f64,
    /// Radius of the disc about `center_x_m` that contains the footprint.
    bound_radius_m: f64,
}

impl std::fmt::Debug for Footprint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_tuple("Footprint").field(&self.geometry).finish()
    }
}

impl PartialEq for Footprint {
    fn eq(&self, other: &Self) -> bool {
        self.geometry == other.geometry
    }
}

impl Footprint {
    /// Builds a footprint from its geometry.
    ///
    /// # Errors
    /// [`ShapeError::InvalidSize`] when a size is not finite, a radius or width is not positive, or the
    /// rectangle has no length.
    pub fn new(geometry: FootprintGeometry) -> Result<Self, ShapeError> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        match geometry {
            FootprintGeometry::Circle { radius_m } if positive(radius_m) => Ok(Self {
                geometry,
                shape: SharedShape::ball(radius_m as f32),
                center_x_m: 0.0,
                bound_radius_m: radius_m,
            }),
            FootprintGeometry::Rectangle {
                front_m,
                rear_m,
                half_width_m,
            } if front_m.is_finite()
                && rear_m.is_finite()
                && positive(front_m + rear_m)
                && positive(half_width_m) =>
            {
                let half_length_m = 0.5 * (front_m + rear_m);
                Ok(Self {
                    geometry,
                    shape: SharedShape::cuboid(half_length_m as f32, half_width_m as f32),
                    center_x_m: 0.5 * (front_m - rear_m),
                    bound_radius_m: half_length_m.hypot(half_width_m),
                })
            }
            _ => Err(ShapeError::InvalidSize),
        }
    }

    /// A disc footprint.
    ///
    /// # Errors
    /// [`ShapeError::InvalidSize`] when the radius is not positive and finite.
    pub fn circle(radius_m: f64) -> Result<Self, ShapeError> {
        Self::new(FootprintGeometry::Circle { radius_m })
    }

    /// The geometry this footprint was built from.
    pub fn geometry(&self) -> FootprintGeometry {
        self.geometry
    }

    /// Radius of the smallest disc about the base origin that contains the footprint: the robot radius of
    /// Collision Radius Inflation and of planner inflation.
    pub fn circumscribed_radius_m(&self) -> f64 {
        match self.geometry {
            FootprintGeometry::Circle { radius_m } => radius_m,
            FootprintGeometry::Rectangle {
                front_m,
                rear_m,
                half_width_m,
            } => front_m.max(rear_m).hypot(half_width_m),
        }
    }

    /// The parry2d shape and its world pose when the base is at `base`.
    pub fn parry(&self, base: &Pose) -> (ParryPose, &SharedShape) {
        let center = base * Point::new(self.center_x_m, 0.0);
        (
            ParryPose::new(glam_vec(center), base.rotation.angle() as f32),
            &self.shape,
        )
    }

    /// A disc containing the footprint when the base is at `base`.
    pub fn bound(&self, base: &Pose) -> Disc {
        let center = base * Point::new(self.center_x_m, 0.0);
        Disc {
            x: center.x,
            y: center.y,
            r: self.bound_radius_m,
        }
    }

    /// The footprint's extreme points in the world: the corners of a rectangle, or the centre of a disc
    /// (with the radius to add). Used for the exact wall test.
    pub(crate) fn wall_reach(&self, base: &Pose) -> ([Point; 4], f64) {
        match self.geometry {
            FootprintGeometry::Circle { radius_m } => {
                let c = Point::from(base.translation.vector);
                ([c; 4], radius_m)
            }
            FootprintGeometry::Rectangle {
                front_m,
                rear_m,
                half_width_m,
            } => (
                [
                    base * Point::new(front_m, half_width_m),
                    base * Point::new(-rear_m, half_width_m),
                    base * Point::new(-rear_m, -half_width_m),
                    base * Point::new(front_m, -half_width_m),
                ],
                0.0,
            ),
        }
    }
}

/// An `f64` point as parry's `f32` vector.
pub(crate) fn glam_vec(p: Point) -> parry2d::math::Vector {
    parry2d::math::Vector::new(p.x as f32, p.y as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn radii_of_an_offset_rectangle() {
        let fp = Footprint::new(FootprintGeometry::Rectangle {
            front_m: 0.4,
            rear_m: 0.1,
            half_width_m: 0.15,
        })
        .unwrap();
        assert_relative_eq!(
            fp.circumscribed_radius_m(),
            0.4f64.hypot(0.15),
            epsilon = 1e-12
        );
        let bound = fp.bound(&Pose::identity());
        assert_relative_eq!(bound.x, 0.15, epsilon = 1e-12);
        assert_relative_eq!(bound.r, 0.25f64.hypot(0.15), epsilon = 1e-12);
        assert!(Footprint::circle(0.0).is_err());
        assert!(
            Footprint::new(FootprintGeometry::Rectangle {
                front_m: 0.1,
                rear_m: -0.1,
                half_width_m: 0.1
            })
            .is_err()
        );
    }
}
