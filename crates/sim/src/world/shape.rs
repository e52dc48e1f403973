//! Obstacle geometry: cylinders, random convex polygons and irregular non-convex compounds.
//!
//! Every shape is a union of non-overlapping convex parts (circles or counter-clockwise convex polygons) in
//! its body frame, whose origin is the area centroid. Keeping parts convex is what lets the LiDAR use exact
//! analytic ray tests and the collision check use parry2d's convex queries; non-convex outlines come from
//! several parts. Sizes follow the paper's *equivalent radius*, read here as the radius of the circle with
//! the same area, `r_eq = sqrt(A / π)`.

use std::f64::consts::{PI, TAU};

use asyncshield_core::math::{Point, Vector};
use parry2d::math::{Pose as ParryPose, Vector as ParryVector};
use parry2d::shape::SharedShape;
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

/// The three geometry families of the paper's obstacles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ShapeKind {
    /// A circle (a cylinder seen from above).
    Cylinder,
    /// One random convex polygon with 3 to 8 vertices.
    ConvexPolygon,
    /// A non-convex compound: a star-shaped blob or an L/T-shaped pair of bars.
    Irregular,
}

/// One convex piece of a shape, in the shape's body frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Part {
    /// A disc.
    Circle {
        /// Centre in the body frame.
        center: Point,
        /// Radius in metres.
        radius_m: f64,
    },
    /// A convex polygon with counter-clockwise vertices.
    Polygon {
        /// Vertices in the body frame, counter-clockwise, no three collinear.
        vertices: Vec<Point>,
    },
}

impl Part {
    /// Area in square metres.
    pub fn area_m2(&self) -> f64 {
        match self {
            Self::Circle { radius_m, .. } => PI * radius_m * radius_m,
            Self::Polygon { vertices } => polygon_area(vertices),
        }
    }

    /// Radius of the smallest circle about the body origin that contains the part.
    fn reach_m(&self) -> f64 {
        match self {
            Self::Circle { center, radius_m } => center.coords.norm() + radius_m,
            Self::Polygon { vertices } => {
                vertices.iter().map(|v| v.coords.norm()).fold(0.0, f64::max)
            }
        }
    }

    /// The part as a parry2d shape and its offset in the body frame (parry works in `f32`).
    fn to_parry(&self) -> (ParryPose, SharedShape) {
        match self {
            Self::Circle { center, radius_m } => (
                ParryPose::translation(center.x as f32, center.y as f32),
                SharedShape::ball(*radius_m as f32),
            ),
            Self::Polygon { vertices } => {
                let points = vertices
                    .iter()
                    .map(|v| ParryVector::new(v.x as f32, v.y as f32))
                    .collect();
                let polygon = SharedShape::convex_polyline_unmodified(points)
                    .expect("parts are validated convex polygons with at least three vertices");
                (ParryPose::IDENTITY, polygon)
            }
        }
    }
}

/// An obstacle outline: a union of convex [`Part`]s about the area centroid.
#[derive(Clone)]
pub struct Shape {
    kind: ShapeKind,
    parts: Vec<Part>,
    area_m2: f64,
    bounding_radius_m: f64,
    parry: Vec<(ParryPose, SharedShape)>,
}

impl std::fmt::Debug for Shape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Shape")
            .field("kind", &self.kind)
            .field("parts", &self.parts)
            .field("area_m2", &self.area_m2)
            .field("bounding_radius_m", &self.bounding_radius_m)
            .finish_non_exhaustive()
    }
}

/// Why a shape could not be built from the given geometry.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ShapeError {
    /// A radius or coordinate is NaN, infinite, zero or negative where it must be positive.
    #[error("shape geometry must be finite with positive sizes")]
    InvalidSize,
    /// A polygon part has fewer than three vertices, is not convex, or is not counter-clockwise.
    #[error(
        "polygon part {index} is not a counter-clockwise convex polygon with at least 3 vertices"
    )]
    NotConvex {
        /// Index of the offending part.
        index: usize,
    },
    /// The shape has no parts.
    #[error("a shape needs at least one part")]
    Empty,
}

impl Shape {
    /// Builds a shape from convex parts given in the body frame.
    ///
    /// The parts must not overlap (the area is their sum); the body origin is kept as given.
    ///
    /// # Errors
    /// [`ShapeError`] when there are no parts, a size is not positive and finite, or a polygon part is not
    /// counter-clockwise convex.
    pub fn new(kind: ShapeKind, parts: Vec<Part>) -> Result<Self, ShapeError> {
        if parts.is_empty() {
            return Err(ShapeError::Empty);
        }
        for (index, part) in parts.iter().enumerate() {
            match part {
                Part::Circle { center, radius_m } => {
                    if !(center.x.is_finite()
                        && center.y.is_finite()
                        && radius_m.is_finite()
                        && *radius_m > 0.0)
                    {
                        return Err(ShapeError::InvalidSize);
                    }
                }
                Part::Polygon { vertices } => {
                    if vertices
                        .iter()
                        .any(|v| !(v.x.is_finite() && v.y.is_finite()))
                    {
                        return Err(ShapeError::InvalidSize);
                    }
                    if !is_ccw_convex(vertices) {
                        return Err(ShapeError::NotConvex { index });
                    }
                }
            }
        }
        let area_m2 = parts.iter().map(Part::area_m2).sum();
        let bounding_radius_m = parts.iter().map(Part::reach_m).fold(0.0, f64::max);
        let parry = parts.iter().map(Part::to_parry).collect();
        Ok(Self {
            kind,
            parts,
            area_m2,
            bounding_radius_m,
            parry,
        })
    }

    /// A cylinder of the given radius centred on the body origin.
    ///
    /// # Errors
    /// [`ShapeError::InvalidSize`] when the radius is not positive and finite.
    pub fn cylinder(radius_m: f64) -> Result<Self, ShapeError> {
        Self::new(
            ShapeKind::Cylinder,
            vec![Part::Circle {
                center: Point::origin(),
                radius_m,
            }],
        )
    }

    /// An axis-aligned box of the given size centred on the body origin.
    ///
    /// # Errors
    /// [`ShapeError::InvalidSize`] when a side is not positive and finite.
    pub fn rectangle(length_m: f64, width_m: f64) -> Result<Self, ShapeError> {
        if !(length_m.is_finite() && width_m.is_finite() && length_m > 0.0 && width_m > 0.0) {
            return Err(ShapeError::InvalidSize);
        }
        let vertices = rectangle(
            -0.5 * length_m,
            0.5 * length_m,
            -0.5 * width_m,
            0.5 * width_m,
        );
        Self::new(ShapeKind::ConvexPolygon, vec![Part::Polygon { vertices }])
    }

    /// A random shape of `kind` whose area equals that of a circle of `equivalent_radius_m`.
    ///
    /// # Panics
    /// When `equivalent_radius_m` is not positive and finite (callers validate their configuration).
    pub fn random(kind: ShapeKind, equivalent_radius_m: f64, rng: &mut impl Rng) -> Self {
        assert!(
            equivalent_radius_m.is_finite() && equivalent_radius_m > 0.0,
            "radius must be positive"
        );
        let parts = match kind {
            ShapeKind::Cylinder => vec![Part::Circle {
                center: Point::origin(),
                radius_m: equivalent_radius_m,
            }],
            ShapeKind::ConvexPolygon => vec![Part::Polygon {
                vertices: random_convex_polygon(rng),
            }],
            ShapeKind::Irregular => {
                if rng.random_bool(0.5) {
                    random_star(rng)
                } else {
                    random_bars(rng)
                }
            }
        };
        let parts = normalise(parts, equivalent_radius_m);
        Self::new(kind, parts).expect("generated parts are convex with positive size")
    }

    /// The geometry family.
    pub fn kind(&self) -> ShapeKind {
        self.kind
    }

    /// The convex parts in the body frame.
    pub fn parts(&self) -> &[Part] {
        &self.parts
    }

    /// Area in square metres.
    pub fn area_m2(&self) -> f64 {
        self.area_m2
    }

    /// The radius of the circle with the same area (the paper's equivalent radius).
    pub fn equivalent_radius_m(&self) -> f64 {
        (self.area_m2 / PI).sqrt()
    }

    /// Radius of the smallest circle about the body origin that contains the shape.
    pub fn bounding_radius_m(&self) -> f64 {
        self.bounding_radius_m
    }

    /// The parts as parry2d shapes with their body-frame offsets, in the order of [`Shape::parts`].
    pub fn parry_parts(&self) -> &[(ParryPose, SharedShape)] {
        &self.parry
    }
}

/// Counter-clockwise rectangle `[x0, x1] × [y0, y1]`.
pub(crate) fn rectangle(x0: f64, x1: f64, y0: f64, y1: f64) -> Vec<Point> {
    vec![
        Point::new(x0, y0),
        Point::new(x1, y0),
        Point::new(x1, y1),
        Point::new(x0, y1),
    ]
}

fn cross(o: &Point, a: &Point, b: &Point) -> f64 {
    (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
}

fn is_ccw_convex(vertices: &[Point]) -> bool {
    let n = vertices.len();
    n >= 3
        && (0..n)
            .all(|i| cross(&vertices[i], &vertices[(i + 1) % n], &vertices[(i + 2) % n]) > 1e-12)
}

fn polygon_area(vertices: &[Point]) -> f64 {
    let n = vertices.len();
    0.5 * (0..n)
        .map(|i| vertices[i].coords.perp(&vertices[(i + 1) % n].coords))
        .sum::<f64>()
}

/// Area-weighted centroid of the parts.
fn centroid(parts: &[Part]) -> Point {
    let (mut area, mut moment) = (0.0, Vector::zeros());
    for part in parts {
        let (a, c) = match part {
            Part::Circle { center, .. } => (part.area_m2(), center.coords),
            Part::Polygon { vertices } => {
                let n = vertices.len();
                let mut c = Vector::zeros();
                for i in 0..n {
                    let (p, q) = (vertices[i].coords, vertices[(i + 1) % n].coords);
                    c += (p + q) * p.perp(&q);
                }
                let a = polygon_area(vertices);
                (a, c / (6.0 * a))
            }
        };
        area += a;
        moment += c * a;
    }
    Point::from(moment / area)
}

/// Moves the parts so the centroid is the origin and scales them to the area of a circle of `radius_m`.
fn normalise(parts: Vec<Part>, radius_m: f64) -> Vec<Part> {
    let c = centroid(&parts).coords;
    let area: f64 = parts.iter().map(Part::area_m2).sum();
    let scale = (PI * radius_m * radius_m / area).sqrt();
    parts
        .into_iter()
        .map(|part| match part {
            Part::Circle { center, radius_m } => Part::Circle {
                center: Point::from((center.coords - c) * scale),
                radius_m: radius_m * scale,
            },
            Part::Polygon { vertices } => Part::Polygon {
                vertices: vertices
                    .iter()
                    .map(|v| Point::from((v.coords - c) * scale))
                    .collect(),
            },
        })
        .collect()
}

/// Convex hull (Andrew's monotone chain), counter-clockwise, collinear points dropped.
fn convex_hull(mut points: Vec<Point>) -> Vec<Point> {
    points.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    let mut hull: Vec<Point> = Vec::with_capacity(2 * points.len());
    for pass in 0..2 {
        let start = hull.len();
        for p in &points {
            while hull.len() >= start + 2
                && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], p) <= 1e-12
            {
                hull.pop();
            }
            hull.push(*p);
        }
        hull.pop();
        if pass == 0 {
            points.reverse();
        }
    }
    hull
}

/// Vertices of a random convex polygon of unit scale: jittered angles, radii in `[0.6, 1]`, hull.
fn random_convex_polygon(rng: &mut impl Rng) -> Vec<Point> {
    loop {
        let n = rng.random_range(3..=8usize);
        let offset = rng.random_range(0.0..TAU);
        let points = (0..n)
            .map(|i| {
                let angle = offset + TAU * (i as f64 + rng.random_range(-0.3..0.3)) / n as f64;
                let radius = rng.random_range(0.6..1.0);
                Point::new(radius * angle.cos(), radius * angle.sin())
            })
            .collect();
        let hull = convex_hull(points);
        // Reject slivers: a usable obstacle is at least a fifth as large as its circumscribed disc.
        if hull.len() >= 3 && polygon_area(&hull) > 0.2 * PI {
            return hull;
        }
    }
}

/// A star-shaped non-convex blob, split into convex fans about its centre.
fn random_star(rng: &mut impl Rng) -> Vec<Part> {
    let n = rng.random_range(7..=11usize);
    let offset = rng.random_range(0.0..TAU);
    let rim: Vec<Point> = (0..n)
        .map(|i| {
            let angle = offset + TAU * (i as f64 + rng.random_range(-0.25..0.25)) / n as f64;
            // Alternating outer and inner rim radii make the blob reliably non-convex.
            let radius = if i % 2 == 0 {
                rng.random_range(0.75..1.0)
            } else {
                rng.random_range(0.3..0.65)
            };
            Point::new(radius * angle.cos(), radius * angle.sin())
        })
        .collect();
    convex_fans(&rim)
}

/// Splits a polygon that is star-shaped about the origin into convex pieces, each the origin plus a run of
/// consecutive rim vertices grown greedily while it stays convex.
fn convex_fans(rim: &[Point]) -> Vec<Part> {
    let n = rim.len();
    let origin = Point::origin();
    let mut parts = Vec::new();
    let mut first = 0;
    while first < n {
        let mut last = first + 1;
        while last < n {
            let mut piece = vec![origin];
            piece.extend((first..=last + 1).map(|i| rim[i % n]));
            if !is_ccw_convex(&piece) {
                break;
            }
            last += 1;
        }
        let mut piece = vec![origin];
        piece.extend((first..=last).map(|i| rim[i % n]));
        parts.push(Part::Polygon { vertices: piece });
        first = last;
    }
    parts
}

/// An L- or T-shaped pair of non-overlapping bars.
fn random_bars(rng: &mut impl Rng) -> Vec<Part> {
    let long = rng.random_range(1.0..2.0);
    let stem = rng.random_range(0.8..1.8);
    let thick = rng.random_range(0.3..0.6);
    // An L hangs its leg under one end of the bar, a T under its middle.
    let (bar_x0, leg_x0) = if rng.random_bool(0.5) {
        (0.0, 0.0)
    } else {
        (-0.5 * long, -0.5 * thick)
    };
    let bar = rectangle(bar_x0, bar_x0 + long, 0.0, thick);
    let leg = rectangle(leg_x0, leg_x0 + thick, -stem, 0.0);
    vec![
        Part::Polygon { vertices: bar },
        Part::Polygon { vertices: leg },
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Stream, stream};
    use approx::assert_relative_eq;

    #[test]
    fn random_shapes_have_the_requested_equivalent_radius_and_convex_parts() {
        let mut rng = stream(3, Stream::Map);
        for kind in [
            ShapeKind::Cylinder,
            ShapeKind::ConvexPolygon,
            ShapeKind::Irregular,
        ] {
            for _ in 0..200 {
                let r = rng.random_range(0.2..2.0);
                let shape = Shape::random(kind, r, &mut rng);
                assert_relative_eq!(shape.equivalent_radius_m(), r, max_relative = 1e-9);
                assert!(
                    shape.bounding_radius_m() >= r - 1e-9,
                    "a disc is the most compact shape"
                );
                assert_relative_eq!(centroid(shape.parts()).coords.norm(), 0.0, epsilon = 1e-9);
                for part in shape.parts() {
                    if let Part::Polygon { vertices } = part {
                        assert!(is_ccw_convex(vertices));
                    }
                }
            }
        }
    }

    #[test]
    fn irregular_shapes_are_not_convex() {
        // The union of the parts is non-convex when its hull is strictly larger than its area.
        let mut rng = stream(4, Stream::Map);
        let mut non_convex = 0;
        for _ in 0..100 {
            let shape = Shape::random(ShapeKind::Irregular, 1.0, &mut rng);
            let points: Vec<Point> = shape
                .parts()
                .iter()
                .flat_map(|p| match p {
                    Part::Polygon { vertices } => vertices.clone(),
                    Part::Circle { .. } => unreachable!("irregular shapes are polygons"),
                })
                .collect();
            if polygon_area(&convex_hull(points)) > shape.area_m2() * 1.02 {
                non_convex += 1;
            }
        }
        assert!(
            non_convex >= 90,
            "only {non_convex}/100 irregular shapes are non-convex"
        );
    }

    #[test]
    fn star_fans_tile_the_star_exactly() {
        let rim: Vec<Point> = (0..9)
            .map(|i| {
                let a = TAU * i as f64 / 9.0;
                let r = if i % 2 == 0 { 1.0 } else { 0.5 };
                Point::new(r * a.cos(), r * a.sin())
            })
            .collect();
        let parts = convex_fans(&rim);
        let area: f64 = parts.iter().map(Part::area_m2).sum();
        assert_relative_eq!(area, polygon_area(&rim), max_relative = 1e-12);
        assert!(
            parts.len() < rim.len(),
            "fans are merged, not one triangle per edge"
        );
    }

    #[test]
    fn bad_geometry_is_refused() {
        assert_eq!(Shape::cylinder(-1.0).unwrap_err(), ShapeError::InvalidSize);
        assert_eq!(
            Shape::cylinder(f64::NAN).unwrap_err(),
            ShapeError::InvalidSize
        );
        let clockwise = vec![
            Point::new(0.0, 0.0),
            Point::new(0.0, 1.0),
            Point::new(1.0, 0.0),
        ];
        assert_eq!(
            Shape::new(
                ShapeKind::ConvexPolygon,
                vec![Part::Polygon {
                    vertices: clockwise
                }]
            )
            .unwrap_err(),
            ShapeError::NotConvex { index: 0 }
        );
        assert_eq!(
            Shape::new(ShapeKind::Irregular, vec![]).unwrap_err(),
            ShapeError::Empty
        );
    }
}
