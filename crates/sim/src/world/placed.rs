//! World-frame copies of obstacle parts with exact analytic ray and point queries.
//!
//! The LiDAR, the occupancy grid and the collision prefilter ask the same two questions many thousand times
//! per step: where does a ray first enter a part, and how far is a point from it. Answering them on a cached
//! world-frame copy (discs, and polygons as half-planes) avoids transforming geometry per query; dynamic
//! obstacles refresh their copy in place after every move, without allocating.

use asyncshield_core::math::{Point, Pose};

use super::shape::Part;

/// A disc in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disc {
    /// Centre x in metres.
    pub x: f64,
    /// Centre y in metres.
    pub y: f64,
    /// Radius in metres.
    pub r: f64,
}

impl Disc {
    /// Whether two discs overlap (touching counts).
    pub fn overlaps(&self, other: &Disc) -> bool {
        self.is_near(other, 0.0)
    }

    /// Whether two discs overlap or come within `gap_m` of each other.
    pub(crate) fn is_near(&self, other: &Disc, gap_m: f64) -> bool {
        let (dx, dy) = (self.x - other.x, self.y - other.y);
        let reach = self.r + other.r + gap_m;
        dx * dx + dy * dy <= reach * reach
    }

    /// Distance from the disc's boundary to `p`, zero inside.
    pub fn distance_to(&self, p: &Point) -> f64 {
        ((p.x - self.x).hypot(p.y - self.y) - self.r).max(0.0)
    }

    /// Exactly `self.distance_to(p) <= radius_m`, bit for bit, but without `hypot` unless `p` lies within a
    /// relative `CLEAR_MARGIN` of the boundary (see `clearly_within`).
    #[inline]
    pub fn is_within(&self, p: &Point, radius_m: f64) -> bool {
        let (dx, dy) = (p.x - self.x, p.y - self.y);
        if radius_m >= 0.0
            && self.r >= 0.0
            && let Some(answer) = clearly_within(dx * dx + dy * dy, self.r + radius_m)
        {
            return answer;
        }
        (dx.hypot(dy) - self.r).max(0.0) <= radius_m
    }
}

/// Relative margin around a comparison boundary outside which a squared-distance comparison decides a
/// `hypot` comparison exactly.
///
/// The rounding errors of `hypot` (< 1 ulp), of the squares and of the subtractions are below 1e-15
/// relative, six orders of magnitude inside this margin, so a squared distance outside
/// `[(reach·(1 − m))², (reach·(1 + m))²]` gets the same answer as the `hypot` form; only points inside that
/// thin shell pay for the `hypot`.
pub(crate) const CLEAR_MARGIN: f64 = 1e-9;

/// Decides `sqrt(distance2) <= reach` (with `hypot` rounding) from the squared distance alone when the
/// answer is clear: `Some(true)` well inside, `Some(false)` well outside, `None` within [`CLEAR_MARGIN`] of
/// the boundary (or for a `reach` outside `[1e-100, 1e100]`, where squares could under- or overflow), where
/// the caller must use its exact formula.
///
/// For `hypot(dx, dy) - r <= radius` (with `radius ≥ 0`), pass `reach = r + radius`: `hypot − r` is
/// rounded once more, which the margin covers as long as `r ≥ 0`.
#[inline]
pub(crate) fn clearly_within(distance2: f64, reach: f64) -> Option<bool> {
    if !(1e-100..=1e100).contains(&reach) {
        return None;
    }
    let outer = reach * (1.0 + CLEAR_MARGIN);
    let inner = reach * (1.0 - CLEAR_MARGIN);
    if distance2 > outer * outer {
        Some(false)
    } else if distance2 < inner * inner {
        Some(true)
    } else {
        None
    }
}

/// The half-plane `nx·x + ny·y ≤ offset` bounding one polygon edge (unit outward normal).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct HalfPlane {
    nx: f64,
    ny: f64,
    offset: f64,
}

/// One convex part of an obstacle, placed in the world frame.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum PlacedPart {
    Circle(Disc),
    Polygon {
        bound: Disc,
        vertices: Vec<Point>,
        planes: Vec<HalfPlane>,
        /// The same polygon in its body frame, computed once: moving it is then a rigid transform of
        /// planes and centre, with no square roots.
        body: PolygonBody,
    },
}

/// Body-frame half-planes and bounding disc of a polygon part.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct PolygonBody {
    planes: Vec<HalfPlane>,
    centre: Point,
    radius_m: f64,
}

/// Added to a moved polygon's bounding radius so that the rounding of the rigid transform (≈1e-15 m on a
/// 10 m map) can never leave a vertex outside the disc the culling relies on.
const BOUND_PAD_M: f64 = 1e-9;

impl PolygonBody {
    /// Half-planes and bounding disc (about the vertex centroid) of counter-clockwise `vertices`.
    fn new(vertices: &[Point]) -> Self {
        let n = vertices.len();
        let planes = (0..n)
            .map(|i| {
                let (a, b) = (vertices[i], vertices[(i + 1) % n]);
                let (ex, ey) = (b.x - a.x, b.y - a.y);
                let length = ex.hypot(ey);
                // Counter-clockwise vertices: the outward normal is the edge turned clockwise.
                let (nx, ny) = (ey / length, -ex / length);
                HalfPlane {
                    nx,
                    ny,
                    offset: nx * a.x + ny * a.y,
                }
            })
            .collect();
        let (sx, sy) = vertices
            .iter()
            .fold((0.0, 0.0), |(sx, sy), v| (sx + v.x, sy + v.y));
        let centre = Point::new(sx / n as f64, sy / n as f64);
        Self {
            planes,
            radius_m: farthest_m(vertices, centre.x, centre.y) + BOUND_PAD_M,
            centre,
        }
    }
}

impl PlacedPart {
    /// The part `part` of a body at `pose`.
    pub(crate) fn new(part: &Part, pose: &Pose) -> Self {
        let mut placed = match part {
            Part::Circle { .. } => Self::Circle(Disc {
                x: 0.0,
                y: 0.0,
                r: 0.0,
            }),
            Part::Polygon { vertices } => {
                let body = PolygonBody::new(vertices);
                Self::Polygon {
                    bound: Disc {
                        x: 0.0,
                        y: 0.0,
                        r: 0.0,
                    },
                    vertices: vertices.clone(),
                    planes: body.planes.clone(),
                    body,
                }
            }
        };
        placed.update(part, pose);
        placed
    }

    /// Re-places the same part at a new body pose, reusing the buffers.
    pub(crate) fn update(&mut self, part: &Part, pose: &Pose) {
        match (self, part) {
            (Self::Circle(disc), Part::Circle { center, radius_m }) => {
                let c = pose * center;
                *disc = Disc {
                    x: c.x,
                    y: c.y,
                    r: *radius_m,
                };
            }
            (
                Self::Polygon {
                    bound,
                    vertices,
                    planes,
                    body,
                },
                Part::Polygon { vertices: local },
            ) => {
                for (world, local) in vertices.iter_mut().zip(local) {
                    *world = pose * local;
                }
                // `n·x ≤ o` in the body frame is `(R n)·x ≤ o + (R n)·t` in the world frame.
                let (cos, sin) = (pose.rotation.re, pose.rotation.im);
                let t = pose.translation.vector;
                for (plane, local) in planes.iter_mut().zip(&body.planes) {
                    let (nx, ny) = (
                        cos * local.nx - sin * local.ny,
                        sin * local.nx + cos * local.ny,
                    );
                    *plane = HalfPlane {
                        nx,
                        ny,
                        offset: local.offset + nx * t.x + ny * t.y,
                    };
                }
                let centre = pose * body.centre;
                *bound = Disc {
                    x: centre.x,
                    y: centre.y,
                    r: body.radius_m,
                };
            }
            _ => unreachable!("a placed part is always updated from the part it was made from"),
        }
    }

    /// Whether two parts overlap or come within `margin_m` of each other: discs by their centre distance,
    /// a disc and a polygon by the disc centre's distance to the polygon, two polygons by the
    /// separating-axis theorem over both polygons' edge normals (an axis separates when the gap along it
    /// exceeds `margin_m`, so near a corner-to-corner approach "within" reaches a little beyond
    /// `margin_m`).
    pub(crate) fn overlaps(&self, other: &PlacedPart, margin_m: f64) -> bool {
        if !self.bound().is_near(&other.bound(), margin_m) {
            return false;
        }
        match (self, other) {
            (Self::Circle(_), Self::Circle(_)) => true,
            (Self::Circle(disc), polygon) | (polygon, Self::Circle(disc)) => {
                polygon.is_within(&Point::new(disc.x, disc.y), disc.r + margin_m)
            }
            (
                Self::Polygon {
                    vertices: va,
                    planes: pa,
                    ..
                },
                Self::Polygon {
                    vertices: vb,
                    planes: pb,
                    ..
                },
            ) => {
                let separates = |planes: &[HalfPlane], vertices: &[Point]| {
                    planes.iter().any(|h| {
                        vertices
                            .iter()
                            .all(|v| h.nx * v.x + h.ny * v.y - h.offset > margin_m)
                    })
                };
                !(separates(pa, vb) || separates(pb, va))
            }
        }
    }

    /// A disc containing the part.
    pub(crate) fn bound(&self) -> Disc {
        match self {
            Self::Circle(disc) => *disc,
            Self::Polygon { bound, .. } => *bound,
        }
    }

    /// World-frame vertices of a polygon part (empty for a circle).
    pub(crate) fn vertices(&self) -> &[Point] {
        match self {
            Self::Circle(_) => &[],
            Self::Polygon { vertices, .. } => vertices,
        }
    }

    /// Distance along the unit ray `o + t·d` to where it first enters the part, if that is below `best`.
    ///
    /// A ray starting inside the part hits at `t = 0`.
    #[cfg(test)]
    pub(crate) fn ray_entry(&self, ox: f64, oy: f64, dx: f64, dy: f64, best: f64) -> Option<f64> {
        let mut slacks = Vec::new();
        self.rays_from(ox, oy, &mut slacks).entry(dx, dy, best)
    }

    /// The rays from `(ox, oy)` into this part, with what does not depend on the direction worked out once
    /// (`slacks` is the scratch buffer for a polygon's per-edge terms): a scan asks many beams.
    #[inline]
    pub(crate) fn rays_from<'a>(
        &'a self,
        ox: f64,
        oy: f64,
        slacks: &'a mut Vec<f64>,
    ) -> RayFan<'a> {
        match self {
            Self::Circle(disc) => {
                let (px, py) = (disc.x - ox, disc.y - oy);
                RayFan::Circle {
                    px,
                    py,
                    outside: px * px + py * py - disc.r * disc.r,
                }
            }
            Self::Polygon { planes, .. } => {
                slacks.clear();
                slacks.extend(planes.iter().map(|p| p.offset - (p.nx * ox + p.ny * oy)));
                RayFan::Polygon { planes, slacks }
            }
        }
    }

    /// Euclidean distance from `p` to the part, zero inside.
    pub(crate) fn distance_to(&self, p: &Point) -> f64 {
        match self {
            Self::Circle(disc) => disc.distance_to(p),
            Self::Polygon {
                vertices, planes, ..
            } => {
                let outside = planes
                    .iter()
                    .map(|h| h.nx * p.x + h.ny * p.y - h.offset)
                    .fold(f64::MIN, f64::max);
                if outside <= 0.0 {
                    return 0.0;
                }
                let n = vertices.len();
                (0..n)
                    .map(|i| segment_distance(p, &vertices[i], &vertices[(i + 1) % n]))
                    .fold(f64::MAX, f64::min)
            }
        }
    }

    /// Whether `p` lies within `radius_m` of the part: exactly `self.distance_to(p) <= radius_m`, bit for
    /// bit, but cheaper (half-plane rejection, and squared distances where they decide, see
    /// [`clearly_within`]).
    pub(crate) fn is_within(&self, p: &Point, radius_m: f64) -> bool {
        match self {
            Self::Circle(disc) => disc.is_within(p, radius_m),
            Self::Polygon {
                vertices, planes, ..
            } => {
                // The signed distance is at least the largest half-plane excess.
                let mut outside = f64::MIN;
                for h in planes {
                    let excess = h.nx * p.x + h.ny * p.y - h.offset;
                    if excess > radius_m {
                        return false;
                    }
                    outside = outside.max(excess);
                }
                if outside <= 0.0 {
                    return 0.0 <= radius_m;
                }
                if radius_m.is_nan() || radius_m < 0.0 {
                    return self.distance_to(p) <= radius_m;
                }
                // `min_i d_i <= r` is `any_i d_i <= r` (NaN distances count in neither).
                let n = vertices.len();
                (0..n).any(|i| segment_within(p, &vertices[i], &vertices[(i + 1) % n], radius_m))
            }
        }
    }
}

/// Rays from one origin into one part ([`PlacedPart::rays_from`]).
pub(crate) enum RayFan<'a> {
    /// The disc centre relative to the origin and `|p|² − r²` (≤ 0: the origin is inside).
    Circle { px: f64, py: f64, outside: f64 },
    /// Edge half-planes and each one's `offset − n·o`.
    Polygon {
        planes: &'a [HalfPlane],
        slacks: &'a [f64],
    },
}

impl RayFan<'_> {
    /// Distance along the unit direction `d` to where the ray first enters the part, if below `best`; a
    /// ray starting inside hits at `t = 0`.
    #[inline]
    pub(crate) fn entry(&self, dx: f64, dy: f64, best: f64) -> Option<f64> {
        match *self {
            RayFan::Circle { px, py, outside } => {
                if outside <= 0.0 {
                    return Some(0.0);
                }
                let along = px * dx + py * dy;
                let discriminant = along * along - outside;
                if along <= 0.0 || discriminant < 0.0 {
                    return None;
                }
                let t = along - discriminant.sqrt();
                (t < best).then_some(t)
            }
            RayFan::Polygon { planes, slacks } => {
                // Cyrus–Beck clipping of the segment [0, best] against every half-plane.
                let (mut enter, mut exit) = (0.0f64, best);
                for (plane, &slack) in planes.iter().zip(slacks) {
                    let rate = plane.nx * dx + plane.ny * dy;
                    if rate > 0.0 {
                        exit = exit.min(slack / rate);
                    } else if rate < 0.0 {
                        enter = enter.max(slack / rate);
                    } else if slack < 0.0 {
                        return None;
                    }
                    if enter > exit {
                        return None;
                    }
                }
                (enter < best).then_some(enter)
            }
        }
    }
}

/// `max_i hypot(v_i − c)` (NaN distances ignored, like `f64::max`), with `hypot` only for the vertices whose
/// squared distance is within [`CLEAR_MARGIN`] of the largest: the rest are clearly nearer, whatever the
/// rounding (the argument of [`clearly_within`]).
fn farthest_m(vertices: &[Point], cx: f64, cy: f64) -> f64 {
    let d2 = |v: &Point| (v.x - cx) * (v.x - cx) + (v.y - cy) * (v.y - cy);
    let far2 = vertices.iter().map(d2).fold(0.0, f64::max);
    // Where squares could under- or overflow, every vertex pays for its `hypot`.
    let cut = if (1e-200..=1e200).contains(&far2) {
        far2 * (1.0 - CLEAR_MARGIN)
    } else {
        f64::NEG_INFINITY
    };
    vertices
        .iter()
        // A NaN square (a non-finite coordinate) still gets its `hypot`, which may be infinite.
        .filter(|v| {
            let d = d2(v);
            d >= cut || d.is_nan()
        })
        .map(|v| (v.x - cx).hypot(v.y - cy))
        .fold(0.0, f64::max)
}

/// The closest point of the segment `[a, b]` to `p`, relative to `p`: the vector whose length is
/// [`segment_distance`].
#[inline]
fn segment_offset(p: &Point, a: &Point, b: &Point) -> (f64, f64) {
    let (ex, ey) = (b.x - a.x, b.y - a.y);
    let (px, py) = (p.x - a.x, p.y - a.y);
    let length2 = ex * ex + ey * ey;
    let t = if length2 > 0.0 {
        ((px * ex + py * ey) / length2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (px - t * ex, py - t * ey)
}

/// Exactly `segment_distance(p, a, b) <= radius_m` for `radius_m ≥ 0`, usually without `hypot`.
#[inline]
fn segment_within(p: &Point, a: &Point, b: &Point, radius_m: f64) -> bool {
    let (qx, qy) = segment_offset(p, a, b);
    clearly_within(qx * qx + qy * qy, radius_m).unwrap_or_else(|| qx.hypot(qy) <= radius_m)
}

/// Distance from `p` to the segment `[a, b]`.
pub(crate) fn segment_distance(p: &Point, a: &Point, b: &Point) -> f64 {
    let (qx, qy) = segment_offset(p, a, b);
    qx.hypot(qy)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::shape::rectangle;
    use approx::assert_relative_eq;
    use asyncshield_core::math::pose;

    fn unit_box_at(x: f64, y: f64) -> PlacedPart {
        PlacedPart::new(
            &Part::Polygon {
                vertices: rectangle(-0.5, 0.5, -0.5, 0.5),
            },
            &pose(x, y, 0.0),
        )
    }

    #[test]
    fn ray_enters_box_and_circle_where_expected() {
        let square = unit_box_at(3.0, 0.0);
        assert_relative_eq!(
            square.ray_entry(0.0, 0.0, 1.0, 0.0, 10.0).unwrap(),
            2.5,
            epsilon = 1e-12
        );
        assert!(square.ray_entry(0.0, 0.0, -1.0, 0.0, 10.0).is_none());
        assert!(
            square.ray_entry(0.0, 0.0, 1.0, 0.0, 2.0).is_none(),
            "farther than best"
        );
        assert_eq!(
            square.ray_entry(3.0, 0.0, 0.0, 1.0, 10.0),
            Some(0.0),
            "inside"
        );
        let circle = PlacedPart::new(
            &Part::Circle {
                center: Point::new(1.0, 0.0),
                radius_m: 1.0,
            },
            &pose(3.0, 0.0, 0.0),
        );
        assert_relative_eq!(
            circle.ray_entry(0.0, 0.0, 1.0, 0.0, 10.0).unwrap(),
            3.0,
            epsilon = 1e-12
        );
        let diagonal = std::f64::consts::FRAC_1_SQRT_2;
        assert!(
            circle
                .ray_entry(0.0, 0.0, diagonal, diagonal, 10.0)
                .is_none()
        );
    }

    #[test]
    fn farthest_vertex_matches_the_hypot_maximum_bit_for_bit() {
        use rand::RngExt;
        let reference = |vertices: &[Point], cx: f64, cy: f64| {
            vertices
                .iter()
                .map(|v| (v.x - cx).hypot(v.y - cy))
                .fold(0.0, f64::max)
        };
        let mut rng = crate::rng::stream(5, crate::rng::Stream::Method);
        for case in 0..20_000 {
            let scale = [1.0, 1e-180, 1e180, 1e-160][case % 4];
            let n = 3 + case % 6;
            let mut vertices: Vec<Point> = (0..n)
                .map(|_| {
                    Point::new(
                        rng.random_range(-1.0..1.0) * scale,
                        rng.random_range(-1.0..1.0) * scale,
                    )
                })
                .collect();
            // Near-ties: a vertex mirrored or nudged by an ulp.
            let v = vertices[0];
            vertices[1] = Point::new(-v.x, v.y.next_up());
            let cx = if case % 8 < 4 {
                0.0
            } else {
                rng.random_range(-0.1..0.1) * scale
            };
            let cy = 0.0;
            assert_eq!(
                farthest_m(&vertices, cx, cy).to_bits(),
                reference(&vertices, cx, cy).to_bits(),
                "case {case}"
            );
        }
        for special in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let vertices = [
                Point::new(1.0, 0.0),
                Point::new(special, 2.0),
                Point::new(0.0, special),
            ];
            assert_eq!(
                farthest_m(&vertices, 0.0, 0.0).to_bits(),
                reference(&vertices, 0.0, 0.0).to_bits()
            );
        }
    }

    #[test]
    fn point_distance_to_a_rotated_box() {
        let square = PlacedPart::new(
            &Part::Polygon {
                vertices: rectangle(-0.5, 0.5, -0.5, 0.5),
            },
            &pose(0.0, 0.0, 0.3),
        );
        assert_eq!(square.distance_to(&Point::new(0.1, 0.1)), 0.0);
        // A corner of the rotated box, moved outward along its diagonal by 1 m.
        let corner = pose(0.0, 0.0, 0.3) * Point::new(0.5, 0.5);
        let away = Point::from(corner.coords * (1.0 + 1.0 / corner.coords.norm()));
        assert_relative_eq!(square.distance_to(&away), 1.0, epsilon = 1e-12);
        assert!(square.is_within(&away, 1.0 + 1e-9));
        assert!(!square.is_within(&away, 0.99));
    }
}
