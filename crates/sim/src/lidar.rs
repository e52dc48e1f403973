//! A planar LiDAR that writes ROS `sensor_msgs/LaserScan` ranges, fast enough for millions of scans.
//!
//! This is the simulator's hot loop. Each obstacle only visits the beams inside its angular sector
//! (`bearing ± asin(r / d)` of its bounding disc, then of each part, from a fast arctangent widened by more
//! than its error), and every visit is an exact analytic
//! ray–disc or ray–convex-polygon test; the walls are one ray–box exit per beam. DESIGN §6 measured the
//! alternatives here for 12 obstacles: brute-force parry2d `cast_ray` 102 µs per scan, parry's BVH 23 µs,
//! sector culling with parry 15 µs, sector culling with analytic tests 3.4 µs. parry2d stays the reference
//! in the tests. The output is plain LaserScan geometry, so the simulator's scans go through exactly the
//! same core observation code as a real robot's.

use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::ops::Range;

use asyncshield_core::math::Pose;
use asyncshield_core::scan::LaserScan;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::rng::{Stream, stream};
use crate::world::{Disc, World};

/// LiDAR knobs. Defaults: 144 beams over 360°, 0.05–10 m, 1 cm range noise, no dropouts, mounted at the
/// base origin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarConfig {
    /// Number of beams.
    pub beams: usize,
    /// Field of view, radians, centred on the laser's x axis; `2π` is a full turn.
    pub fov_rad: f64,
    /// Readings below this are invalid (ROS `range_min`), metres.
    pub range_min_m: f64,
    /// Nothing is reported beyond this (ROS `range_max`), metres.
    pub range_max_m: f64,
    /// Standard deviation of the Gaussian range noise on every return, metres.
    pub noise_std_m: f64,
    /// Probability that a beam returns NaN (an invalid measurement, REP 117) instead of a range.
    pub dropout_probability: f64,
    /// Laser position ahead of the base origin, metres.
    pub mount_x_m: f64,
    /// Laser position left of the base origin, metres.
    pub mount_y_m: f64,
    /// Laser heading relative to the base, radians.
    pub mount_yaw_rad: f64,
}

impl Default for LidarConfig {
    fn default() -> Self {
        Self {
            beams: 144,
            fov_rad: TAU,
            range_min_m: 0.05,
            range_max_m: 10.0,
            noise_std_m: 0.01,
            dropout_probability: 0.0,
            mount_x_m: 0.0,
            mount_y_m: 0.0,
            mount_yaw_rad: 0.0,
        }
    }
}

/// Why a LiDAR configuration is unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LidarError {
    /// A configuration value is out of range.
    #[error("lidar config `{key}` {reason}")]
    InvalidConfig {
        /// The TOML key.
        key: &'static str,
        /// What is wrong with it.
        reason: &'static str,
    },
}

/// A simulated LiDAR with its own noise stream ([`Stream::Lidar`]).
#[derive(Debug, Clone)]
pub struct Lidar {
    config: LidarConfig,
    mount: Pose,
    angle_min_rad: f64,
    increment_rad: f64,
    /// Beam directions in the laser frame.
    directions: Vec<(f64, f64)>,
    /// Per-scan world-frame beam directions (scratch).
    world_directions: Vec<(f64, f64)>,
    /// Per-scan exact ranges in f64 (scratch).
    scratch: Vec<f64>,
    /// Per-part edge terms of a polygon (scratch, see `PlacedPart::rays_from`).
    slacks: Vec<f64>,
    /// Per-scan obstacles, nearest first, with their [`nearest_return_m`] (scratch).
    order: Vec<(f64, usize)>,
    /// Per-beam index of the obstacle that returned, [`NO_OBSTACLE`] for a wall (scratch of
    /// [`Lidar::first_hits`]; plain scans leave it alone).
    hit_ids: Vec<u32>,
    rng: ChaCha8Rng,
}

/// [`Lidar::first_hits`]'s mark of a beam that no obstacle stopped.
const NO_OBSTACLE: u32 = u32::MAX;

impl Lidar {
    /// A LiDAR whose noise and dropouts draw from `Stream::Lidar` of `seed`.
    ///
    /// Beams sit at the centres of `beams` equal sectors of the field of view: beam `k` points at
    /// `-fov/2 + (k + ½)·fov/beams`, so with the defaults beam `k` is exactly observation bin `k`.
    ///
    /// # Errors
    /// [`LidarError::InvalidConfig`] naming the offending key.
    pub fn new(config: LidarConfig, seed: u64) -> Result<Self, LidarError> {
        let bad = |key: &'static str, reason: &'static str| {
            Err(LidarError::InvalidConfig { key, reason })
        };
        if config.beams == 0 || config.beams > asyncshield_core::scan::MAX_BEAMS {
            return bad("beams", "must be between 1 and 65536");
        }
        if !(config.fov_rad.is_finite() && config.fov_rad > 0.0 && config.fov_rad <= TAU) {
            return bad("fov_rad", "must be in (0, 2π]");
        }
        if !(config.range_min_m.is_finite() && config.range_min_m >= 0.0) {
            return bad("range_min_m", "must be non-negative and finite");
        }
        if !(config.range_max_m.is_finite() && config.range_max_m > config.range_min_m) {
            return bad("range_max_m", "must be finite and above range_min_m");
        }
        if !(config.noise_std_m.is_finite() && config.noise_std_m >= 0.0) {
            return bad("noise_std_m", "must be non-negative and finite");
        }
        if !(0.0..=1.0).contains(&config.dropout_probability) {
            return bad("dropout_probability", "must be in [0, 1]");
        }
        if ![config.mount_x_m, config.mount_y_m, config.mount_yaw_rad]
            .iter()
            .all(|v| v.is_finite())
        {
            return bad("mount_x_m", "mount pose must be finite");
        }
        let increment_rad = config.fov_rad / config.beams as f64;
        let angle_min_rad = -0.5 * config.fov_rad + 0.5 * increment_rad;
        let directions = (0..config.beams)
            .map(|k| {
                let a = angle_min_rad + k as f64 * increment_rad;
                (a.cos(), a.sin())
            })
            .collect();
        Ok(Self {
            mount: asyncshield_core::math::pose(
                config.mount_x_m,
                config.mount_y_m,
                config.mount_yaw_rad,
            ),
            angle_min_rad,
            increment_rad,
            directions,
            world_directions: vec![(0.0, 0.0); config.beams],
            scratch: vec![0.0; config.beams],
            slacks: Vec::new(),
            order: Vec::new(),
            hit_ids: vec![NO_OBSTACLE; config.beams],
            rng: stream(seed, Stream::Lidar),
            config,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &LidarConfig {
        &self.config
    }

    /// Number of beams (the length `scan` expects).
    pub fn beams(&self) -> usize {
        self.config.beams
    }

    /// The laser's pose in the base frame.
    pub fn mount(&self) -> Pose {
        self.mount
    }

    /// Angle of beam `k` in the laser frame, radians.
    pub fn beam_angle_rad(&self, k: usize) -> f64 {
        let a = self.angle_min_rad + k as f64 * self.increment_rad;
        if a > PI { a - TAU } else { a }
    }

    /// The scan `ranges` as the core's ROS LaserScan view (angles in the laser frame, plus the mount).
    pub fn laser_scan<'a>(&self, ranges: &'a [f32]) -> LaserScan<'a> {
        LaserScan {
            angle_min_rad: self.angle_min_rad as f32,
            angle_max_rad: (self.angle_min_rad
                + (self.config.beams - 1) as f64 * self.increment_rad)
                as f32,
            angle_increment_rad: self.increment_rad as f32,
            range_min_m: self.config.range_min_m as f32,
            range_max_m: self.config.range_max_m as f32,
            ranges,
            mount: self.mount,
        }
    }

    /// Scans `world` from a robot whose base is at `base` (world frame), writing one range per beam.
    ///
    /// Ranges are metres from the laser; `+inf` means no return within `range_max_m`, NaN a dropout.
    /// Allocates nothing.
    ///
    /// # Panics
    /// When `ranges.len() != self.beams()` (a programming error in the caller).
    pub fn scan(&mut self, world: &World, base: &Pose, ranges: &mut [f32]) {
        assert_eq!(ranges.len(), self.config.beams, "one range per beam");
        let laser = base * self.mount;
        self.trace::<false>(world, &laser);
        let range_max = self.config.range_max_m;
        let noisy = self.config.noise_std_m > 0.0;
        let dropouts = self.config.dropout_probability > 0.0;
        for (out, &exact) in ranges.iter_mut().zip(&self.scratch) {
            let mut range = exact;
            if noisy {
                let n: f64 = self.rng.sample(StandardNormal);
                range = (range + self.config.noise_std_m * n).max(0.0);
            }
            *out = if dropouts && self.rng.random_bool(self.config.dropout_probability) {
                f32::NAN
            } else if range > range_max {
                f32::INFINITY
            } else {
                range as f32
            };
        }
    }

    /// Which obstacles some beam sees first, within `range_max_m` of the laser at `base`: `seen[i]` is set
    /// for every obstacle `i` of `world.obstacles()` that stops at least one beam before anything else
    /// does (walls and other obstacles occlude). Exact geometry, no noise, no dropouts, no random draw.
    /// `seen` is resized to the obstacle count and cleared first.
    pub fn first_hits(&mut self, world: &World, base: &Pose, seen: &mut Vec<bool>) {
        seen.clear();
        seen.resize(world.obstacles().len(), false);
        let laser = base * self.mount;
        self.trace::<true>(world, &laser);
        for (&range, &id) in self.scratch.iter().zip(&self.hit_ids) {
            if id != NO_OBSTACLE && range <= self.config.range_max_m {
                seen[id as usize] = true;
            }
        }
    }

    /// Exact ranges (no noise, no range limit) from the laser pose into `self.scratch`; with `IDS`, also
    /// which obstacle returned each beam, into `self.hit_ids` (a separate instance of the hot loop, so the
    /// plain scan pays nothing for it).
    fn trace<const IDS: bool>(&mut self, world: &World, laser: &Pose) {
        let (ox, oy) = (laser.translation.x, laser.translation.y);
        let yaw = laser.rotation.angle();
        let (c, s) = (yaw.cos(), yaw.sin());
        let bounds = world.bounds();
        for ((world_dir, range), &(dx, dy)) in self
            .world_directions
            .iter_mut()
            .zip(&mut self.scratch)
            .zip(&self.directions)
        {
            let dir = (c * dx - s * dy, s * dx + c * dy);
            *world_dir = dir;
            *range = bounds.ray_exit(ox, oy, dir.0, dir.1);
        }
        if IDS {
            self.hit_ids.fill(NO_OBSTACLE);
        }
        let range_max = self.config.range_max_m;
        // Nearest obstacles first, so that a beam already stopped closer than a part can reach skips that
        // part's ray test. A range is the minimum over every part's entry, whatever the order: bit-identical.
        let mut order = std::mem::take(&mut self.order);
        order.clear();
        order.extend(
            world
                .obstacles()
                .iter()
                .enumerate()
                .map(|(i, o)| (nearest_return_m(&o.bound(), ox, oy), i)),
        );
        order.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        for &(near_obstacle, index) in &order {
            let obstacle = &world.obstacles()[index];
            let bound = obstacle.bound();
            let Some(sector) = self.sector(&bound, ox, oy, yaw, range_max) else {
                continue;
            };
            let parts = obstacle.placed();
            let single = parts.len() == 1;
            // Hidden behind nearer returns on every beam of its sector: nothing of it can be seen, and a
            // compound's parts need not even have their sectors worked out.
            if !single
                && sector
                    .clone()
                    .into_iter()
                    .flatten()
                    .all(|beam| self.scratch[beam] <= near_obstacle)
            {
                continue;
            }
            for part in parts {
                // A single part's sector and nearest return are the obstacle's; compound parts get their
                // own, tighter ones.
                let (ranges, near) = if single {
                    (sector.clone(), near_obstacle)
                } else {
                    let part_bound = part.bound();
                    let Some(ranges) = self.sector(&part_bound, ox, oy, yaw, range_max) else {
                        continue;
                    };
                    (ranges, nearest_return_m(&part_bound, ox, oy))
                };
                let fan = part.rays_from(ox, oy, &mut self.slacks);
                for beam in ranges.into_iter().flatten() {
                    if self.scratch[beam] <= near {
                        continue;
                    }
                    let (dx, dy) = self.world_directions[beam];
                    if let Some(t) = fan.entry(dx, dy, self.scratch[beam]) {
                        self.scratch[beam] = t;
                        if IDS {
                            self.hit_ids[beam] = index as u32;
                        }
                    }
                }
            }
        }
        self.order = order;
    }

    /// The beams that can hit `disc` (at most two index ranges, the second for a sector that wraps past
    /// the last beam), or `None` when the disc is out of range.
    #[inline]
    fn sector(
        &self,
        disc: &Disc,
        ox: f64,
        oy: f64,
        yaw: f64,
        range_max: f64,
    ) -> Option<[Range<usize>; 2]> {
        let (px, py) = (disc.x - ox, disc.y - oy);
        let (d2, r2) = (px * px + py * py, disc.r * disc.r);
        // Both tests lean towards testing the obstacle: squares round differently from `hypot`.
        let reach = disc.r + range_max;
        if d2 > reach * reach * (1.0 + 1e-9) {
            return None;
        }
        if d2 <= r2 * (1.0 + 1e-9) {
            return Some([0..self.config.beams, 0..0]);
        }
        // `asin(r / d)` is `atan2(r, √(d² − r²))`; the approximate arctangent is widened by more than its
        // error, so the sector holds every beam that can touch the disc (the ray tests decide exactly).
        let half = approx_atan2(disc.r, (d2 - r2).sqrt()) + SECTOR_SLACK_RAD;
        // Sector start measured from beam 0, wrapped into [0, 2π).
        let start = (approx_atan2(py, px) - yaw - half - self.angle_min_rad).rem_euclid(TAU);
        let end = start + 2.0 * half;
        Some([
            self.beam_range(start, end),
            self.beam_range(start - TAU, end - TAU),
        ])
    }

    /// Indices of the beams whose angle from beam 0 lies in `[lo, hi]`.
    #[inline]
    fn beam_range(&self, lo: f64, hi: f64) -> Range<usize> {
        let first = (lo / self.increment_rad).ceil().max(0.0);
        let last = (hi / self.increment_rad)
            .floor()
            .min(self.config.beams as f64 - 1.0);
        if last < first {
            0..0
        } else {
            first as usize..last as usize + 1
        }
    }
}

/// Absolute slack below a bounding disc's nearest point in [`nearest_return_m`], m: far above the
/// rounding of a ray entry (≈ 1e-14 m at these distances), far below anything a beam resolves.
const NEAR_SLACK_M: f64 = 1e-9;

/// A distance from `(ox, oy)` below every ray entry into anything inside `disc` (negative from inside it):
/// a beam whose range is already at most this cannot be shortened by what the disc holds.
#[inline]
fn nearest_return_m(disc: &Disc, ox: f64, oy: f64) -> f64 {
    let (px, py) = (disc.x - ox, disc.y - oy);
    (px * px + py * py).sqrt() - disc.r - NEAR_SLACK_M
}

/// Largest error of [`approx_atan2`], radians (measured bound 1.7e-6; the test checks this one).
const APPROX_ATAN2_ERROR_RAD: f64 = 2e-6;

/// Slack on each side of a culling sector: the error of its two arctangents, with room to spare.
const SECTOR_SLACK_RAD: f64 = 10.0 * APPROX_ATAN2_ERROR_RAD;

/// `atan2(y, x)` within [`APPROX_ATAN2_ERROR_RAD`], several times cheaper than libm's: sector culling needs
/// conservative bounds, not correctly rounded angles. Octant reduction onto a degree-11 odd minimax
/// polynomial for `atan` on `[0, 1]` (Hastings' coefficients, Abramowitz & Stegun 4.4.49's family).
#[inline]
fn approx_atan2(y: f64, x: f64) -> f64 {
    const C: [f64; 6] = [
        0.999_977_26,
        -0.332_623_47,
        0.193_543_46,
        -0.116_432_87,
        0.052_653_32,
        -0.011_721_20,
    ];
    let (ax, ay) = (x.abs(), y.abs());
    let steep = ay > ax;
    let z = if steep { ax / ay } else { ay / ax };
    let z2 = z * z;
    // Plain multiply-adds: `f64::mul_add` is a slow libm call on targets without FMA.
    let p = ((((C[5] * z2 + C[4]) * z2 + C[3]) * z2 + C[2]) * z2 + C[1]) * z2 + C[0];
    let mut angle = z * p;
    if steep {
        angle = FRAC_PI_2 - angle;
    }
    if x < 0.0 {
        angle = PI - angle;
    }
    if y < 0.0 { -angle } else { angle }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{Obstacle, Shape, WorldConfig};
    use approx::assert_relative_eq;
    use asyncshield_core::math::{Point, pose};
    use parry2d::math::{Pose as ParryPose, Vector as ParryVector};
    use parry2d::query::{Ray, RayCast};
    use parry2d::shape::Cuboid;
    use std::sync::Arc;

    /// A pose anywhere inside the 10 m map, clear of the walls, heading anywhere.
    fn random_pose(rng: &mut ChaCha8Rng) -> Pose {
        pose(
            rng.random_range(0.1..9.9),
            rng.random_range(0.1..9.9),
            rng.random_range(-PI..PI),
        )
    }

    fn exact() -> LidarConfig {
        LidarConfig {
            noise_std_m: 0.0,
            range_max_m: 100.0,
            ..LidarConfig::default()
        }
    }

    /// Ray–circle distance by the textbook quadratic (independent of the implementation under test).
    fn ray_circle(o: (f64, f64), d: (f64, f64), c: (f64, f64), r: f64) -> Option<f64> {
        let (fx, fy) = (o.0 - c.0, o.1 - c.1);
        let b = fx * d.0 + fy * d.1;
        let disc = b * b - (fx * fx + fy * fy - r * r);
        if disc < 0.0 {
            return None;
        }
        let t = -b - disc.sqrt();
        (t >= 0.0).then_some(t)
    }

    /// Ray–axis-aligned-box distance by the slab method.
    fn ray_box(o: (f64, f64), d: (f64, f64), min: (f64, f64), max: (f64, f64)) -> Option<f64> {
        let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
        for (o, d, lo, hi) in [(o.0, d.0, min.0, max.0), (o.1, d.1, min.1, max.1)] {
            if d.abs() < 1e-15 {
                if o < lo || o > hi {
                    return None;
                }
                continue;
            }
            let (a, b) = ((lo - o) / d, (hi - o) / d);
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
        (t0 <= t1).then_some(t0)
    }

    #[test]
    fn approx_atan2_stays_within_its_error_bound_everywhere() {
        let mut worst = 0.0f64;
        for i in 0..100_000 {
            let angle = -PI + TAU * f64::from(i) / 100_000.0;
            for scale in [1e-3, 1.0, 7.0] {
                let (y, x) = (scale * angle.sin(), scale * angle.cos());
                let error = (approx_atan2(y, x) - y.atan2(x)).abs();
                // ±π are the same direction.
                worst = worst.max(error.min((error - TAU).abs()));
            }
        }
        for (y, x) in [(0.0, 1.0), (1.0, 0.0), (0.0, -1.0), (-1.0, 0.0), (1.0, 1.0)] {
            assert!((approx_atan2(y, x) - f64::atan2(y, x)).abs() <= APPROX_ATAN2_ERROR_RAD);
        }
        assert!(worst <= APPROX_ATAN2_ERROR_RAD, "worst error {worst:e} rad");
    }

    /// The beams whose direction passes within `r` of the disc centre, from exact trigonometry.
    fn beams_touching(lidar: &Lidar, disc: &Disc, ox: f64, oy: f64, yaw: f64) -> Vec<usize> {
        (0..lidar.beams())
            .filter(|&k| {
                let angle = yaw + lidar.beam_angle_rad(k);
                let (dx, dy) = (angle.cos(), angle.sin());
                let (px, py) = (disc.x - ox, disc.y - oy);
                let along = px * dx + py * dy;
                let off_axis = (px * dy - py * dx).abs();
                (along >= 0.0 && off_axis <= disc.r) || px.hypot(py) <= disc.r
            })
            .collect()
    }

    #[test]
    fn culling_sectors_hold_every_beam_that_can_touch_the_disc() {
        let lidar = Lidar::new(exact(), 0).unwrap();
        let mut rng = stream(11, Stream::Method);
        for _ in 0..20_000 {
            let disc = Disc {
                x: rng.random_range(-6.0..6.0),
                y: rng.random_range(-6.0..6.0),
                r: rng.random_range(0.01..2.0),
            };
            let yaw = rng.random_range(-PI..PI);
            let sector: Vec<usize> = match lidar.sector(&disc, 0.0, 0.0, yaw, f64::INFINITY) {
                Some(ranges) => ranges.into_iter().flatten().collect(),
                None => Vec::new(),
            };
            for k in beams_touching(&lidar, &disc, 0.0, 0.0, yaw) {
                assert!(sector.contains(&k), "beam {k} misses {disc:?} at yaw {yaw}");
            }
        }
    }

    #[test]
    fn ranges_match_analytic_circle_box_and_wall_distances() {
        let cylinder = Obstacle::new(Arc::new(Shape::cylinder(0.8).unwrap()), pose(3.0, 7.0, 0.0));
        let square = Obstacle::new(
            Arc::new(Shape::rectangle(2.0, 1.0).unwrap()),
            pose(7.0, 3.0, 0.0),
        );
        let world = World::from_parts(
            WorldConfig::default(),
            pose(1.0, 1.0, 0.0),
            Point::new(9.0, 9.0),
            vec![(cylinder, None), (square, None)],
            0,
        );
        let mut lidar = Lidar::new(exact(), 0).unwrap();
        let mut ranges = vec![0.0f32; lidar.beams()];
        let mut rng = stream(1, Stream::Method);
        let mut hits = [0usize; 3];
        for _ in 0..500 {
            let base = random_pose(&mut rng);
            let o = (base.translation.x, base.translation.y);
            if (o.0 - 3.0).hypot(o.1 - 7.0) < 0.8
                || ((o.0 - 7.0).abs() < 1.0 && (o.1 - 3.0).abs() < 0.5)
            {
                continue;
            }
            lidar.scan(&world, &base, &mut ranges);
            for (k, &range) in ranges.iter().enumerate() {
                let a = base.rotation.angle() + lidar.beam_angle_rad(k);
                let d = (a.cos(), a.sin());
                let wall = world.bounds().ray_exit(o.0, o.1, d.0, d.1);
                let circle = ray_circle(o, d, (3.0, 7.0), 0.8).unwrap_or(f64::INFINITY);
                let rect = ray_box(o, d, (6.0, 2.5), (8.0, 3.5)).unwrap_or(f64::INFINITY);
                let expected = wall.min(circle).min(rect);
                hits[if expected == circle {
                    0
                } else if expected == rect {
                    1
                } else {
                    2
                }] += 1;
                assert_relative_eq!(f64::from(range), expected, max_relative = 1e-6);
            }
        }
        assert!(
            hits.iter().all(|&n| n > 1000),
            "beams on circle, box, walls: {hits:?}"
        );
    }

    /// Parry2d's `cast_ray` against every part and the four walls: the reference for the fast path.
    fn parry_range(world: &World, origin: ParryVector, dir: ParryVector) -> f32 {
        let ray = Ray::new(origin, dir);
        let size = world.bounds().size_m as f32;
        let half = 0.5 * size;
        let walls = [
            (
                ParryPose::translation(-0.5, half),
                Cuboid::new(ParryVector::new(0.5, size)),
            ),
            (
                ParryPose::translation(size + 0.5, half),
                Cuboid::new(ParryVector::new(0.5, size)),
            ),
            (
                ParryPose::translation(half, -0.5),
                Cuboid::new(ParryVector::new(size, 0.5)),
            ),
            (
                ParryPose::translation(half, size + 0.5),
                Cuboid::new(ParryVector::new(size, 0.5)),
            ),
        ];
        let mut best = f32::INFINITY;
        for (at, wall) in &walls {
            if let Some(t) = wall.cast_ray(at, &ray, 100.0, true) {
                best = best.min(t);
            }
        }
        for obstacle in world.obstacles() {
            let t = obstacle.pose().translation.vector;
            let body = ParryPose::new(
                ParryVector::new(t.x as f32, t.y as f32),
                obstacle.pose().rotation.angle() as f32,
            );
            for (offset, shape) in obstacle.shape().parry_parts() {
                if let Some(t) = shape
                    .as_ref()
                    .cast_ray(&(body * *offset), &ray, 100.0, true)
                {
                    best = best.min(t);
                }
            }
        }
        best
    }

    #[test]
    fn ranges_match_parry_cast_ray_in_generated_worlds() {
        let mut lidar = Lidar::new(exact(), 0).unwrap();
        let mut ranges = vec![0.0f32; lidar.beams()];
        let mut rng = stream(2, Stream::Method);
        let footprint = crate::footprint::Footprint::circle(0.05).unwrap();
        let (mut beams, mut off, mut worst) = (0usize, 0usize, 0.0f32);
        for seed in 0..30 {
            let mut world = World::generate(&WorldConfig::paper_train(), seed).unwrap();
            for _ in 0..20 {
                world.step(0.25, None);
                let base = random_pose(&mut rng);
                if world.footprint_collides(&footprint, &base) {
                    continue;
                }
                lidar.scan(&world, &base, &mut ranges);
                let origin = ParryVector::new(base.translation.x as f32, base.translation.y as f32);
                for (k, &range) in ranges.iter().enumerate() {
                    let a = base.rotation.angle() + lidar.beam_angle_rad(k);
                    let reference = parry_range(
                        &world,
                        origin,
                        ParryVector::new(a.cos() as f32, a.sin() as f32),
                    );
                    let difference = (range - reference).abs();
                    worst = worst.max(difference);
                    off += usize::from(difference > 5e-3);
                    beams += 1;
                }
            }
        }
        assert!(beams > 50_000, "{beams} beams compared");
        // parry's polygon ray cast is GJK-based in f32 with a tolerance of a few millimetres (DESIGN §6); a
        // beam that grazes a corner exactly may be a hit for one test and a miss for the other, so one in
        // 10^4 may differ by more. Anything systematic (a wrong sector, a missed part) fails.
        assert!(
            off * 10_000 <= beams,
            "{off} of {beams} beams differ from parry2d by > 5 mm (worst {worst} m)"
        );
        eprintln!("lidar vs parry2d: {off} of {beams} beams differ by > 5 mm; worst {worst} m");
    }

    #[test]
    fn culling_and_occlusion_change_no_range_by_a_single_bit() {
        // The reference tests every beam against every part, in the world's order, with no sector culling
        // and no occlusion skip: the fast path must give exactly the same `f64` for every beam.
        let mut lidar = Lidar::new(exact(), 0).unwrap();
        let mut ranges = vec![0.0f32; lidar.beams()];
        let mut rng = stream(3, Stream::Method);
        let mut compared = 0usize;
        for seed in 0..20 {
            let mut world = World::generate(&WorldConfig::paper_train(), seed).unwrap();
            for _ in 0..10 {
                world.step(0.25, None);
                let base = random_pose(&mut rng);
                lidar.scan(&world, &base, &mut ranges);
                let (ox, oy) = (base.translation.x, base.translation.y);
                let (c, s) = (base.rotation.angle().cos(), base.rotation.angle().sin());
                for (k, &(dx, dy)) in lidar.directions.iter().enumerate() {
                    let (wx, wy) = (c * dx - s * dy, s * dx + c * dy);
                    let mut reference = world.bounds().ray_exit(ox, oy, wx, wy);
                    for part in world.obstacles().iter().flat_map(|o| o.placed()) {
                        if let Some(t) = part.ray_entry(ox, oy, wx, wy, reference) {
                            reference = t;
                        }
                    }
                    assert_eq!(
                        lidar.scratch[k].to_bits(),
                        reference.to_bits(),
                        "beam {k} of world {seed}: {} vs {reference}",
                        lidar.scratch[k]
                    );
                    compared += 1;
                }
            }
        }
        assert_eq!(compared, 20 * 10 * 144);
    }

    #[test]
    fn partial_field_of_view_and_mount_offset_see_the_same_world() {
        let disc = Obstacle::new(Arc::new(Shape::cylinder(0.5).unwrap()), pose(5.0, 5.0, 0.0));
        let world = World::from_parts(
            WorldConfig::default(),
            pose(1.0, 1.0, 0.0),
            Point::new(9.0, 9.0),
            vec![(disc, None)],
            0,
        );
        let config = LidarConfig {
            beams: 90,
            fov_rad: 1.5 * PI,
            mount_x_m: 0.2,
            mount_yaw_rad: 0.3,
            ..exact()
        };
        let mut lidar = Lidar::new(config, 0).unwrap();
        let mut ranges = vec![0.0f32; 90];
        let base = pose(2.0, 4.0, 0.4);
        lidar.scan(&world, &base, &mut ranges);
        let laser = base * lidar.mount();
        let o = (laser.translation.x, laser.translation.y);
        for (k, &range) in ranges.iter().enumerate() {
            let a = laser.rotation.angle() + lidar.beam_angle_rad(k);
            let d = (a.cos(), a.sin());
            let expected = ray_circle(o, d, (5.0, 5.0), 0.5)
                .unwrap_or(f64::INFINITY)
                .min(world.bounds().ray_exit(o.0, o.1, d.0, d.1));
            assert_relative_eq!(f64::from(range), expected, max_relative = 1e-6);
        }
        // The scan's geometry passes the core's LaserScan checks unchanged.
        lidar.laser_scan(&ranges).validate().unwrap();
    }

    #[test]
    fn default_scan_geometry_puts_beam_k_in_observation_bin_k() {
        let lidar = Lidar::new(LidarConfig::default(), 0).unwrap();
        let ranges = vec![1.0f32; 144];
        let scan = lidar.laser_scan(&ranges);
        scan.validate().unwrap();
        let bin = TAU / 144.0;
        for k in 0..144 {
            let angle = scan.beam_angle_rad(k);
            assert_eq!(((angle + PI) / bin).floor() as usize, k);
        }
    }

    #[test]
    fn noise_dropout_and_range_limit_follow_the_config() {
        let world = World::from_parts(
            WorldConfig::default(),
            pose(5.0, 5.0, 0.0),
            Point::new(9.0, 9.0),
            vec![],
            0,
        );
        let config = LidarConfig {
            noise_std_m: 0.05,
            dropout_probability: 0.1,
            range_max_m: 100.0,
            ..LidarConfig::default()
        };
        let mut lidar = Lidar::new(config, 9).unwrap();
        let mut exact_lidar = Lidar::new(exact(), 0).unwrap();
        let (mut ranges, mut truth) = (vec![0.0f32; 144], vec![0.0f32; 144]);
        let base = pose(5.0, 5.0, 0.0);
        exact_lidar.scan(&world, &base, &mut truth);
        let (mut n, mut dropped, mut sum, mut sum2) = (0usize, 0usize, 0.0, 0.0);
        for _ in 0..200 {
            lidar.scan(&world, &base, &mut ranges);
            for (r, t) in ranges.iter().zip(&truth) {
                n += 1;
                if r.is_nan() {
                    dropped += 1;
                } else {
                    let e = f64::from(r - t);
                    sum += e;
                    sum2 += e * e;
                }
            }
        }
        let valid = (n - dropped) as f64;
        let (mean, std) = (sum / valid, (sum2 / valid - (sum / valid).powi(2)).sqrt());
        assert!(
            mean.abs() < 0.002 && (std - 0.05).abs() < 0.002,
            "noise mean {mean}, std {std}"
        );
        let rate = dropped as f64 / n as f64;
        assert!((rate - 0.1).abs() < 0.01, "dropout rate {rate}");
        // Walls 5 m away are beyond a 4 m range: no return.
        let mut short = Lidar::new(
            LidarConfig {
                range_max_m: 4.0,
                ..exact()
            },
            0,
        )
        .unwrap();
        short.scan(&world, &base, &mut ranges);
        assert!(ranges.iter().all(|r| *r == f32::INFINITY));
        assert!(matches!(
            Lidar::new(
                LidarConfig {
                    beams: 0,
                    ..LidarConfig::default()
                },
                0
            ),
            Err(LidarError::InvalidConfig { key: "beams", .. })
        ));
    }
}
