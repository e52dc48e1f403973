//! The 10 m × 10 m walled world: layout generation, dynamic-obstacle motion and collision queries.
//!
//! A [`World`] is a deterministic function of its [`WorldConfig`] and an episode seed. The layout (start,
//! goal, obstacle shapes and placements) draws from [`Stream::Map`], the obstacles' random walk from
//! [`Stream::ObstacleMotion`], so nothing a method does can change the world it is measured in. A layout is
//! accepted only when the goal is reachable from the start on the static map (A* on an inflated occupancy
//! grid); dynamic obstacles are excluded from that check because they move.

mod placed;
mod shape;
#[cfg(test)]
mod tests;

use std::f64::consts::{PI, TAU};
use std::sync::Arc;

use asyncshield_core::math::{Point, Pose, Vector, normalize_yaw, pose};
use parry2d::math::Pose as ParryPose;
use parry2d::query;
use rand::{Rng, RngExt};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::footprint::{Footprint, glam_vec};
use crate::grid::{AStar, OccupancyGrid};
use crate::rng::{Stream, stream};
pub use placed::Disc;
pub(crate) use placed::PlacedPart;
pub use shape::{Part, Shape, ShapeError, ShapeKind};

/// Relative frequencies of the three obstacle geometry families.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShapeWeights {
    /// Weight of cylinders.
    pub cylinder: f64,
    /// Weight of random convex polygons.
    pub convex_polygon: f64,
    /// Weight of irregular non-convex compounds.
    pub irregular: f64,
}

impl Default for ShapeWeights {
    fn default() -> Self {
        Self {
            cylinder: 1.0,
            convex_polygon: 1.0,
            irregular: 1.0,
        }
    }
}

/// How worlds are generated. Defaults are the paper's training environment (§IV-C): 6 static and 6 dynamic
/// obstacles; [`WorldConfig::paper_eval`] is the evaluation setup (§V-A): 7 static and 4 dynamic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorldConfig {
    /// Side of the square walled map, metres. The map spans `[0, size_m]²`.
    pub size_m: f64,
    /// Number of static obstacles.
    pub static_obstacles: usize,
    /// Number of dynamic (random-walking) obstacles.
    pub dynamic_obstacles: usize,
    /// Range `[lo, hi)` of the equal-area radius, metres. The paper's "equivalent radius U(0.2, 2.0) m" is
    /// read as the equivalent *diameter*, so `U(0.1, 1.0)`: read as a radius, 11 shapes cover ≈ 51 m² of the
    /// 100 m² map and no method, privileged or not, reaches the paper's numbers. The literal reading ships
    /// as the `paper-literal-*` stress presets.
    pub equivalent_radius_m: [f64; 2],
    /// Mix of geometry families.
    pub shape_weights: ShapeWeights,
    /// Range of the dynamic obstacles' speed, m/s. Paper: `[0.2, 1.0]`.
    pub dynamic_speed_mps: [f64; 2],
    /// Range of the magnitude of the dynamic obstacles' turn rate, rad/s (sign random). Paper: `[0.1, 1.0]`.
    pub dynamic_turn_rate_rps: [f64; 2],
    /// Range of the time between a dynamic obstacle's re-draws of speed and turn rate, seconds.
    pub dynamic_segment_s: [f64; 2],
    /// Robot radius the layout must accommodate (the chassis' circumscribed radius), metres.
    pub robot_radius_m: f64,
    /// Start and goal keep at least `robot_radius_m + wall_clearance_m` from the walls, metres.
    pub wall_clearance_m: f64,
    /// Static obstacles keep at least `robot_radius_m + static_clearance_m` from start and goal, metres.
    pub static_clearance_m: f64,
    /// Dynamic obstacles start and stay at least `robot_radius_m + dynamic_clearance_m` from the start and
    /// the goal, metres: a move that would enter either disc is not taken. Paper worlds are meant to be
    /// solvable; an obstacle parked on the goal would make them not.
    pub dynamic_clearance_m: f64,
    /// Start and goal are at least this far apart (straight line), metres.
    pub min_start_goal_distance_m: f64,
    /// Largest deviation of the start heading from the bearing to the goal, radians.
    pub start_heading_spread_rad: f64,
    /// Cell size of the feasibility grid, metres.
    pub feasibility_resolution_m: f64,
    /// Extra inflation beyond `robot_radius_m` on the feasibility grid, metres. At least
    /// `feasibility_resolution_m / √2` guarantees that the robot's disc fits everywhere along the path
    /// between the free cell centres A* connects. A scenario requires at least the VLA emulator's
    /// `vla.margin_m` (0.1 m): with a smaller one, worlds are accepted whose only passage is narrower than
    /// the cloud's inflated map, where every plan is empty and every method times out standing still
    /// (measured at 0.15 m on `paper-eval-ideal` without dynamic obstacles and with a clean actuator,
    /// 200 episodes, the zero-latency planner tracked by pure pursuit: 15 such time-outs, none at 0.3 m).
    pub feasibility_margin_m: f64,
    /// Layouts tried before giving up.
    pub max_attempts: usize,
    /// Whether dynamic obstacles yield to the robot: a move that would bring an obstacle closer than
    /// `robot_radius_m + dynamic_yield_distance_m` to the robot's centre is not taken, and the obstacle turns
    /// around — the way people turn away when about to touch a robot. Chosen on validation seeds
    /// (crates/sim/README.md#calibration): without it a random walk also runs into a robot that has stopped,
    /// which no method reacting to one LiDAR frame can avoid; with it, stopping is always safe and every
    /// contact is the robot's own motion into an obstacle. `false` is the literal random walk.
    pub dynamic_yield_to_robot: bool,
    /// How close to the robot's circumscribed disc a yielding obstacle comes before it turns, metres: 0.05,
    /// "about to touch", the least yielding of the calibration sweep under which the oracle solves ≥ 95 %
    /// and a reactive LiDAR method (DWA) is not worse than the blind ones.
    pub dynamic_yield_distance_m: f64,
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self {
            size_m: 10.0,
            static_obstacles: 6,
            dynamic_obstacles: 6,
            equivalent_radius_m: [0.1, 1.0],
            shape_weights: ShapeWeights::default(),
            dynamic_speed_mps: [0.2, 1.0],
            dynamic_turn_rate_rps: [0.1, 1.0],
            dynamic_segment_s: [1.0, 3.0],
            robot_radius_m: 0.2,
            wall_clearance_m: 0.3,
            static_clearance_m: 0.3,
            dynamic_clearance_m: 1.0,
            min_start_goal_distance_m: 7.0,
            start_heading_spread_rad: PI / 4.0,
            feasibility_resolution_m: 0.2,
            feasibility_margin_m: 0.3,
            max_attempts: 500,
            dynamic_yield_to_robot: true,
            dynamic_yield_distance_m: 0.05,
        }
    }
}

impl WorldConfig {
    /// The paper's training environment (§IV-C): 6 static + 6 dynamic obstacles.
    pub fn paper_train() -> Self {
        Self::default()
    }

    /// The paper's evaluation environment (§V-A): 7 static + 4 dynamic obstacles.
    pub fn paper_eval() -> Self {
        Self {
            static_obstacles: 7,
            dynamic_obstacles: 4,
            ..Self::default()
        }
    }

    /// Checks every field; the error names the first offending key.
    ///
    /// # Errors
    /// [`WorldError::InvalidConfig`] naming the key and why.
    pub fn validate(&self) -> Result<(), WorldError> {
        let bad = |key: &'static str, reason: &'static str| {
            Err(WorldError::InvalidConfig { key, reason })
        };
        let range_ok = |r: [f64; 2], min: f64| {
            r[0].is_finite() && r[1].is_finite() && r[0] >= min && r[0] <= r[1]
        };
        let non_negative = |v: f64| v.is_finite() && v >= 0.0;
        if !(self.size_m.is_finite() && self.size_m > 0.0) {
            return bad("size_m", "must be positive and finite");
        }
        if !range_ok(self.equivalent_radius_m, 0.0) || self.equivalent_radius_m[0] <= 0.0 {
            return bad(
                "equivalent_radius_m",
                "must be an increasing range of positive radii",
            );
        }
        if 2.0 * self.equivalent_radius_m[1] >= self.size_m {
            return bad("equivalent_radius_m", "obstacles must fit in the map");
        }
        let w = self.shape_weights;
        if ![w.cylinder, w.convex_polygon, w.irregular]
            .into_iter()
            .all(non_negative)
            || w.cylinder + w.convex_polygon + w.irregular <= 0.0
        {
            return bad("shape_weights", "must be non-negative with a positive sum");
        }
        if !range_ok(self.dynamic_speed_mps, 0.0) {
            return bad(
                "dynamic_speed_mps",
                "must be an increasing range of non-negative speeds",
            );
        }
        if !range_ok(self.dynamic_turn_rate_rps, 0.0) {
            return bad(
                "dynamic_turn_rate_rps",
                "must be an increasing range of non-negative rates",
            );
        }
        if !range_ok(self.dynamic_segment_s, 0.0) || self.dynamic_segment_s[1] <= 0.0 {
            return bad(
                "dynamic_segment_s",
                "must be an increasing range with a positive end",
            );
        }
        if !(self.robot_radius_m.is_finite() && self.robot_radius_m > 0.0) {
            return bad("robot_radius_m", "must be positive and finite");
        }
        for (key, value) in [
            ("wall_clearance_m", self.wall_clearance_m),
            ("static_clearance_m", self.static_clearance_m),
            ("dynamic_clearance_m", self.dynamic_clearance_m),
            ("min_start_goal_distance_m", self.min_start_goal_distance_m),
            ("start_heading_spread_rad", self.start_heading_spread_rad),
            ("feasibility_margin_m", self.feasibility_margin_m),
            ("dynamic_yield_distance_m", self.dynamic_yield_distance_m),
        ] {
            if !non_negative(value) {
                return bad(key, "must be non-negative and finite");
            }
        }
        let free_side = self.size_m - 2.0 * (self.robot_radius_m + self.wall_clearance_m);
        if free_side <= 0.0 || self.min_start_goal_distance_m > free_side * std::f64::consts::SQRT_2
        {
            return bad(
                "min_start_goal_distance_m",
                "start and goal cannot be that far apart in this map",
            );
        }
        if !(self.feasibility_resolution_m.is_finite()
            && self.feasibility_resolution_m > 0.0
            && self.feasibility_resolution_m <= 0.25 * self.size_m)
        {
            return bad(
                "feasibility_resolution_m",
                "must be positive and at most a quarter of the map",
            );
        }
        if self.max_attempts == 0 {
            return bad("max_attempts", "must be at least 1");
        }
        Ok(())
    }
}

/// Why a world could not be generated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum WorldError {
    /// A configuration value is out of range.
    #[error("world config `{key}` {reason}")]
    InvalidConfig {
        /// The TOML key.
        key: &'static str,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// No layout met the rules within `max_attempts`; the map is too crowded for the robot. Reduce the
    /// obstacle counts or sizes, or raise `max_attempts`.
    #[error("no feasible layout in {attempts} attempts")]
    NoFeasibleLayout {
        /// Layouts tried.
        attempts: usize,
    },
}

/// The random-walk state of a dynamic obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RandomWalk {
    /// Direction of travel in the world frame, radians.
    pub heading_rad: f64,
    /// Speed along the heading, m/s.
    pub speed_mps: f64,
    /// Signed turn rate of both the heading and the body, rad/s.
    pub turn_rate_rps: f64,
    /// Time until speed and turn rate are drawn again, seconds.
    pub segment_left_s: f64,
}

impl RandomWalk {
    /// Velocity along the heading, world frame, m/s.
    pub fn velocity(&self) -> Vector {
        self.speed_mps * Vector::new(self.heading_rad.cos(), self.heading_rad.sin())
    }
}

/// One obstacle: a shape at a pose, static or random-walking.
#[derive(Debug, Clone)]
pub struct Obstacle {
    shape: Arc<Shape>,
    pose: Pose,
    walk: Option<RandomWalk>,
    placed: Vec<PlacedPart>,
}

impl Obstacle {
    /// A static obstacle.
    pub fn new(shape: Arc<Shape>, pose: Pose) -> Self {
        let placed = shape
            .parts()
            .iter()
            .map(|part| PlacedPart::new(part, &pose))
            .collect();
        Self {
            shape,
            pose,
            walk: None,
            placed,
        }
    }

    /// The outline.
    pub fn shape(&self) -> &Shape {
        &self.shape
    }

    /// Pose of the shape's body frame (its area centroid) in the world.
    pub fn pose(&self) -> Pose {
        self.pose
    }

    /// Whether the obstacle random-walks.
    pub fn is_dynamic(&self) -> bool {
        self.walk.is_some()
    }

    /// The random-walk state of a dynamic obstacle.
    pub fn walk(&self) -> Option<&RandomWalk> {
        self.walk.as_ref()
    }

    /// Radius of a circle about `pose().translation` that contains the shape.
    pub fn bounding_radius_m(&self) -> f64 {
        self.shape.bounding_radius_m()
    }

    /// The world-frame disc that contains the shape.
    pub fn bound(&self) -> Disc {
        let t = self.pose.translation.vector;
        Disc {
            x: t.x,
            y: t.y,
            r: self.shape.bounding_radius_m(),
        }
    }

    /// Euclidean distance from `p` to the obstacle, zero inside.
    pub fn distance_to_point(&self, p: &Point) -> f64 {
        self.placed
            .iter()
            .map(|part| part.distance_to(p))
            .fold(f64::MAX, f64::min)
    }

    /// Whether `p` is within `radius_m` of the obstacle.
    pub fn is_within(&self, p: &Point, radius_m: f64) -> bool {
        self.bound().is_within(p, radius_m)
            && self.placed.iter().any(|part| part.is_within(p, radius_m))
    }

    pub(crate) fn placed(&self) -> &[PlacedPart] {
        &self.placed
    }

    fn set_pose(&mut self, pose: Pose) {
        self.pose = pose;
        for (placed, part) in self.placed.iter_mut().zip(self.shape.parts()) {
            placed.update(part, &pose);
        }
    }

    fn parry_pose(&self, index: usize) -> ParryPose {
        let (offset, _) = &self.shape.parry_parts()[index];
        let t = self.pose.translation.vector;
        ParryPose::new(
            glam_vec(Point::new(t.x, t.y)),
            self.pose.rotation.angle() as f32,
        ) * *offset
    }

    /// Whether this obstacle overlaps `other` or comes within [`OBSTACLE_GAP_M`] of it: any pair of parts
    /// does, tested analytically on the world-frame copies ([`PlacedPart::overlaps`]; parry2d is the
    /// reference in tests).
    fn intersects(&self, other: &Obstacle) -> bool {
        self.bound().is_near(&other.bound(), OBSTACLE_GAP_M)
            && self
                .placed
                .iter()
                .any(|a| other.placed.iter().any(|b| a.overlaps(b, OBSTACLE_GAP_M)))
    }
}

/// The least gap kept between obstacles, metres: layouts and dynamic-obstacle moves treat anything nearer
/// as an overlap. parry2d (f32) reports contact for gaps up to a few tenths of a millimetre, so without
/// this the reference and the analytic test would disagree on grazing moves.
const OBSTACLE_GAP_M: f64 = 1e-3;

fn parry_intersects(
    pose_a: &ParryPose,
    a: &parry2d::shape::SharedShape,
    pose_b: &ParryPose,
    b: &parry2d::shape::SharedShape,
) -> bool {
    query::intersection_test(pose_a, a.as_ref(), pose_b, b.as_ref())
        .map(|hit| hit.intersecting)
        .expect("parry2d supports every pair of balls, cuboids and convex polygons")
}

/// The walled square `[0, size_m]²`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Side length, metres.
    pub size_m: f64,
}

impl Bounds {
    /// Whether the disc lies entirely inside the walls.
    pub fn contains_disc(&self, d: &Disc) -> bool {
        d.x - d.r >= 0.0 && d.y - d.r >= 0.0 && d.x + d.r <= self.size_m && d.y + d.r <= self.size_m
    }

    /// Whether the point lies inside the walls, at least `margin_m` from every wall.
    pub fn contains(&self, p: &Point, margin_m: f64) -> bool {
        p.x >= margin_m
            && p.y >= margin_m
            && p.x <= self.size_m - margin_m
            && p.y <= self.size_m - margin_m
    }

    /// Distance from an interior point to the nearest wall (negative outside).
    pub fn wall_distance(&self, p: &Point) -> f64 {
        p.x.min(p.y).min(self.size_m - p.x).min(self.size_m - p.y)
    }

    /// Distance along the unit ray `o + t·d` from an interior point to the wall it hits.
    #[inline]
    pub fn ray_exit(&self, ox: f64, oy: f64, dx: f64, dy: f64) -> f64 {
        let tx = if dx > 0.0 {
            (self.size_m - ox) / dx
        } else if dx < 0.0 {
            -ox / dx
        } else {
            f64::INFINITY
        };
        let ty = if dy > 0.0 {
            (self.size_m - oy) / dy
        } else if dy < 0.0 {
            -oy / dy
        } else {
            f64::INFINITY
        };
        tx.min(ty).max(0.0)
    }

    fn contains_obstacle(&self, obstacle: &Obstacle) -> bool {
        self.contains_disc(&obstacle.bound())
            || obstacle.placed.iter().all(|part| match part {
                PlacedPart::Circle(disc) => self.contains_disc(disc),
                PlacedPart::Polygon { .. } => part.vertices().iter().all(|v| self.contains(v, 0.0)),
            })
    }
}

/// The simulated world: walls, obstacles, start and goal, and the obstacles' own random stream.
#[derive(Debug, Clone)]
pub struct World {
    config: WorldConfig,
    bounds: Bounds,
    start: Pose,
    goal: Point,
    obstacles: Vec<Obstacle>,
    motion_rng: ChaCha8Rng,
    time_s: f64,
    yields: u64,
}

impl World {
    /// Generates the world of episode `seed`, retrying layouts until one is feasible.
    ///
    /// Rules (documented in the crate README): start uniform at least `robot_radius_m + wall_clearance_m`
    /// from the walls; goal uniform under the same rule and at least `min_start_goal_distance_m` from the
    /// start; start heading = bearing to the goal ± `start_heading_spread_rad`; static obstacles uniform over
    /// the map (they may cross the walls), at least `robot_radius_m + static_clearance_m` from start and
    /// goal, overlaps allowed; the layout is accepted when A* finds a path on the static map inflated by
    /// `robot_radius_m + feasibility_margin_m`; dynamic obstacles then start fully inside the map, clear of
    /// every static obstacle and at least `robot_radius_m + dynamic_clearance_m` from the start and the goal.
    ///
    /// # Errors
    /// [`WorldError::InvalidConfig`] for a bad configuration, [`WorldError::NoFeasibleLayout`] when every
    /// attempt failed.
    pub fn generate(config: &WorldConfig, seed: u64) -> Result<Self, WorldError> {
        config.validate()?;
        let mut layout_rng = stream(seed, Stream::Map);
        let mut motion_rng = stream(seed, Stream::ObstacleMotion);
        let bounds = Bounds {
            size_m: config.size_m,
        };
        let mut planner = AStar::default();
        let mut grid = OccupancyGrid::new(config.size_m, config.feasibility_resolution_m);
        for _ in 0..config.max_attempts {
            let Some((start, goal, obstacles)) = layout(config, &bounds, &mut layout_rng) else {
                continue;
            };
            grid.clear();
            grid.mark_walls(config.robot_radius_m + config.feasibility_margin_m);
            for obstacle in &obstacles {
                grid.stamp(
                    obstacle,
                    config.robot_radius_m + config.feasibility_margin_m,
                );
            }
            if !planner.reachable(&grid, &Point::from(start.translation.vector), &goal) {
                continue;
            }
            let Some(dynamic) = dynamic_obstacles(
                config,
                &bounds,
                &start,
                &goal,
                &obstacles,
                &mut layout_rng,
                &mut motion_rng,
            ) else {
                continue;
            };
            let mut obstacles = obstacles;
            obstacles.extend(dynamic);
            return Ok(Self {
                config: config.clone(),
                bounds,
                start,
                goal,
                obstacles,
                motion_rng,
                time_s: 0.0,
                yields: 0,
            });
        }
        Err(WorldError::NoFeasibleLayout {
            attempts: config.max_attempts,
        })
    }

    /// Builds a world from explicit parts (tests, hand-made scenarios). Obstacles given with a
    /// [`RandomWalk`] move; the motion stream is `Stream::ObstacleMotion` of `seed`.
    pub fn from_parts(
        config: WorldConfig,
        start: Pose,
        goal: Point,
        obstacles: Vec<(Obstacle, Option<RandomWalk>)>,
        seed: u64,
    ) -> Self {
        let obstacles = obstacles
            .into_iter()
            .map(|(mut obstacle, walk)| {
                obstacle.walk = walk;
                obstacle
            })
            .collect();
        Self {
            bounds: Bounds {
                size_m: config.size_m,
            },
            config,
            start,
            goal,
            obstacles,
            motion_rng: stream(seed, Stream::ObstacleMotion),
            time_s: 0.0,
            yields: 0,
        }
    }

    /// The configuration the world was generated from.
    pub fn config(&self) -> &WorldConfig {
        &self.config
    }

    /// The walls.
    pub fn bounds(&self) -> Bounds {
        self.bounds
    }

    /// The robot's start pose in the world frame.
    pub fn start(&self) -> Pose {
        self.start
    }

    /// The goal position in the world frame.
    pub fn goal(&self) -> Point {
        self.goal
    }

    /// All obstacles, static ones first.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    /// Simulated time since generation, seconds.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// How many moves dynamic obstacles have declined so far to yield to the robot.
    pub fn yields(&self) -> u64 {
        self.yields
    }

    /// Advances the dynamic obstacles by `dt_s` seconds (in sub-steps of at most 50 ms), with the robot's
    /// centre at `robot` (`None`: no robot in the world).
    ///
    /// Each obstacle moves along its heading at its speed while heading and body turn at its turn rate;
    /// speed and turn rate are redrawn at the end of every segment. A move that would leave the map, touch
    /// a static obstacle or enter the keep-out around the start or the goal
    /// ([`WorldConfig::dynamic_clearance_m`]) is not taken: the obstacle stays and picks a new random
    /// heading, so it is never inside a wall, a static obstacle or a keep-out. With [`WorldConfig::dynamic_yield_to_robot`], a move towards the
    /// robot that would come within its yield distance is not taken either, and the obstacle turns around
    /// (deterministically, so a yield never shifts the other obstacles' random numbers: until an obstacle
    /// yields, obstacle motion is the same whatever the robot does). Dynamic obstacles ignore each other.
    pub fn step(&mut self, dt_s: f64, robot: Option<Point>) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let substeps = (dt_s / 0.05).ceil().max(1.0);
        let h = dt_s / substeps;
        let keep_out = robot
            .filter(|_| self.config.dynamic_yield_to_robot)
            .map(|centre| Disc {
                x: centre.x,
                y: centre.y,
                r: self.config.robot_radius_m + self.config.dynamic_yield_distance_m,
            });
        for _ in 0..substeps as usize {
            for index in 0..self.obstacles.len() {
                if self.obstacles[index].walk.is_some() {
                    self.step_obstacle(index, h, keep_out);
                }
            }
            self.time_s += h;
        }
    }

    fn step_obstacle(&mut self, index: usize, dt_s: f64, keep_out: Option<Disc>) {
        let config = &self.config;
        let rng = &mut self.motion_rng;
        let obstacle = &mut self.obstacles[index];
        let mut walk = obstacle.walk.expect("only dynamic obstacles are stepped");
        walk.segment_left_s -= dt_s;
        if walk.segment_left_s <= 0.0 {
            redraw(&mut walk, config, rng);
        }
        let heading = walk.heading_rad + walk.turn_rate_rps * dt_s;
        let t = obstacle.pose.translation.vector;
        let step_m = walk.speed_mps * dt_s;
        let next = pose(
            t.x + step_m * heading.cos(),
            t.y + step_m * heading.sin(),
            obstacle.pose.rotation.angle() + walk.turn_rate_rps * dt_s,
        );
        let previous = obstacle.pose;
        // Distance to the robot before the move, only where the move could matter (bounding discs).
        let robot_distance = |o: &Obstacle, keep_out: &Disc| {
            let centre = Point::new(keep_out.x, keep_out.y);
            if o.bound().distance_to(&centre) > keep_out.r {
                f64::INFINITY
            } else {
                o.distance_to_point(&centre)
            }
        };
        let before_m = keep_out.map(|k| robot_distance(obstacle, &k));
        obstacle.set_pose(next);
        let moved = &self.obstacles[index];
        let keep_out_m = config.robot_radius_m + config.dynamic_clearance_m;
        let start = Point::from(self.start.translation.vector);
        let blocked = !self.bounds.contains_obstacle(moved)
            || moved.is_within(&start, keep_out_m)
            || moved.is_within(&self.goal, keep_out_m)
            || self
                .obstacles
                .iter()
                .filter(|o| o.walk.is_none())
                .any(|o| o.intersects(moved));
        let yields = !blocked
            && keep_out.zip(before_m).is_some_and(|(k, before_m)| {
                let after_m = robot_distance(&self.obstacles[index], &k);
                after_m < k.r && after_m < before_m
            });
        let obstacle = &mut self.obstacles[index];
        if blocked {
            // Blocked moves are rare; re-placing the old pose is cheaper than keeping a copy every step.
            obstacle.set_pose(previous);
            walk.heading_rad = rng_heading(&mut self.motion_rng);
        } else if yields {
            obstacle.set_pose(previous);
            walk.heading_rad = normalize_yaw(heading + PI);
            self.yields += 1;
        } else {
            walk.heading_rad = normalize_yaw(heading);
        }
        obstacle.walk = Some(walk);
    }

    /// Whether the footprint at `base` touches a wall or any obstacle.
    pub fn footprint_collides(&self, footprint: &Footprint, base: &Pose) -> bool {
        self.first_hit(footprint, base).is_some()
    }

    /// What the footprint at `base` touches first (walls, then obstacles in order), with the contact
    /// normal; `None` when it is clear.
    pub fn touch(&self, footprint: &Footprint, base: &Pose) -> Option<Touch> {
        let touch = match self.first_hit(footprint, base)? {
            Hit::Wall(p) => {
                let (size, radius_m) = (self.bounds.size_m, footprint.wall_reach(base).1);
                let normal = if p.x < radius_m {
                    Vector::new(-1.0, 0.0)
                } else if p.x > size - radius_m {
                    Vector::new(1.0, 0.0)
                } else if p.y < radius_m {
                    Vector::new(0.0, -1.0)
                } else {
                    Vector::new(0.0, 1.0)
                };
                Touch {
                    obstacle: None,
                    normal,
                }
            }
            Hit::Part { obstacle, part } => {
                let (fp_pose, fp_shape) = footprint.parry(base);
                let placed = &self.obstacles[obstacle];
                // Deep overlaps can leave parry without a normal; the centre line stands in for it then.
                let normal = query::contact(
                    &fp_pose,
                    fp_shape.as_ref(),
                    &placed.parry_pose(part),
                    placed.shape.parry_parts()[part].1.as_ref(),
                    0.0,
                )
                .ok()
                .flatten()
                .map(|c| Vector::new(f64::from(c.normal1.x), f64::from(c.normal1.y)))
                .filter(|n| n.norm() > 0.5)
                .unwrap_or_else(|| {
                    let d = placed.pose().translation.vector - base.translation.vector;
                    d.try_normalize(1e-9).unwrap_or(Vector::new(1.0, 0.0))
                });
                Touch {
                    obstacle: Some(obstacle),
                    normal,
                }
            }
        };
        Some(touch)
    }

    /// The first wall point or obstacle part the footprint at `base` touches (no normal: the planners and
    /// the VLA emulator ask only whether, many times per tick).
    fn first_hit(&self, footprint: &Footprint, base: &Pose) -> Option<Hit> {
        let (points, radius_m) = footprint.wall_reach(base);
        if let Some(p) = points.iter().find(|p| !self.bounds.contains(p, radius_m)) {
            return Some(Hit::Wall(*p));
        }
        let bound = footprint.bound(base);
        let (fp_pose, fp_shape) = footprint.parry(base);
        self.obstacles
            .iter()
            .enumerate()
            .filter(|(_, obstacle)| obstacle.bound().overlaps(&bound))
            .find_map(|(index, obstacle)| {
                (0..obstacle.placed.len())
                    .find(|&i| {
                        obstacle.placed[i].bound().overlaps(&bound)
                            && parry_intersects(
                                &fp_pose,
                                fp_shape,
                                &obstacle.parry_pose(i),
                                &obstacle.shape.parry_parts()[i].1,
                            )
                    })
                    .map(|part| Hit::Part {
                        obstacle: index,
                        part,
                    })
            })
    }

    /// Distance from the footprint at `base` to the nearest wall or obstacle, metres; zero when touching.
    pub fn clearance_m(&self, footprint: &Footprint, base: &Pose) -> f64 {
        let (points, radius_m) = footprint.wall_reach(base);
        let mut best = points
            .iter()
            .map(|p| self.bounds.wall_distance(p) - radius_m)
            .fold(f64::MAX, f64::min)
            .max(0.0);
        let bound = footprint.bound(base);
        let center = Point::new(bound.x, bound.y);
        let (fp_pose, fp_shape) = footprint.parry(base);
        for obstacle in &self.obstacles {
            if obstacle.bound().distance_to(&center) - bound.r >= best {
                continue;
            }
            for (i, part) in obstacle.placed.iter().enumerate() {
                if part.bound().distance_to(&center) - bound.r >= best {
                    continue;
                }
                let (_, shape) = &obstacle.shape.parry_parts()[i];
                let d = query::distance(
                    &fp_pose,
                    fp_shape.as_ref(),
                    &obstacle.parry_pose(i),
                    shape.as_ref(),
                )
                .map(|d| f64::from(d.distance))
                .expect("parry2d supports distances between balls, cuboids and convex polygons");
                best = best.min(d);
            }
        }
        best
    }
}

/// Where a footprint first meets the world ([`World::first_hit`]).
enum Hit {
    /// A footprint point past a wall.
    Wall(Point),
    /// Part `part` of obstacle `obstacle`.
    Part { obstacle: usize, part: usize },
}

/// A footprint's contact with the world ([`World::touch`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Touch {
    /// Index into [`World::obstacles`]; `None` for a wall.
    pub obstacle: Option<usize>,
    /// Unit contact normal from the robot into what it touches, world frame.
    pub normal: Vector,
}

/// The dynamic obstacles of one attempt, or `None` when one of them finds no valid starting pose: fully
/// inside the map, clear of every static obstacle and of the start and goal keep-outs.
fn dynamic_obstacles(
    config: &WorldConfig,
    bounds: &Bounds,
    start: &Pose,
    goal: &Point,
    statics: &[Obstacle],
    layout_rng: &mut ChaCha8Rng,
    motion_rng: &mut ChaCha8Rng,
) -> Option<Vec<Obstacle>> {
    let start = Point::from(start.translation.vector);
    let keep_out_m = config.robot_radius_m + config.dynamic_clearance_m;
    let mut dynamic = Vec::with_capacity(config.dynamic_obstacles);
    for _ in 0..config.dynamic_obstacles {
        let shape = Arc::new(random_shape(config, layout_rng));
        let reach = shape.bounding_radius_m().min(0.5 * config.size_m);
        let mut obstacle = (0..100).find_map(|_| {
            let x = uniform(layout_rng, reach, config.size_m - reach);
            let y = uniform(layout_rng, reach, config.size_m - reach);
            let candidate = Obstacle::new(
                Arc::clone(&shape),
                pose(x, y, layout_rng.random_range(0.0..TAU)),
            );
            let ok = bounds.contains_obstacle(&candidate)
                && !candidate.is_within(&start, keep_out_m)
                && !candidate.is_within(goal, keep_out_m)
                && !statics.iter().any(|o| o.intersects(&candidate));
            ok.then_some(candidate)
        })?;
        let mut walk = RandomWalk {
            heading_rad: rng_heading(motion_rng),
            speed_mps: 0.0,
            turn_rate_rps: 0.0,
            segment_left_s: 0.0,
        };
        redraw(&mut walk, config, motion_rng);
        obstacle.walk = Some(walk);
        dynamic.push(obstacle);
    }
    Some(dynamic)
}

/// Start, goal and static obstacles of one attempt, or `None` when its rules could not be met.
fn layout(
    config: &WorldConfig,
    bounds: &Bounds,
    rng: &mut ChaCha8Rng,
) -> Option<(Pose, Point, Vec<Obstacle>)> {
    let margin = config.robot_radius_m + config.wall_clearance_m;
    let sample = |rng: &mut ChaCha8Rng| {
        Point::new(
            uniform(rng, margin, config.size_m - margin),
            uniform(rng, margin, config.size_m - margin),
        )
    };
    let start = sample(rng);
    let goal = (0..100)
        .map(|_| sample(rng))
        .find(|g| (g - start).norm() >= config.min_start_goal_distance_m)?;
    let bearing = (goal.y - start.y).atan2(goal.x - start.x);
    let spread = config.start_heading_spread_rad;
    let yaw = normalize_yaw(
        bearing
            + if spread > 0.0 {
                rng.random_range(-spread..=spread)
            } else {
                0.0
            },
    );
    let keep_out_m = config.robot_radius_m + config.static_clearance_m;
    let mut obstacles = Vec::with_capacity(config.static_obstacles + config.dynamic_obstacles);
    for _ in 0..config.static_obstacles {
        let shape = Arc::new(random_shape(config, rng));
        let obstacle = (0..50).find_map(|_| {
            let p = pose(
                uniform(rng, 0.0, bounds.size_m),
                uniform(rng, 0.0, bounds.size_m),
                rng.random_range(0.0..TAU),
            );
            let candidate = Obstacle::new(Arc::clone(&shape), p);
            (!candidate.is_within(&start, keep_out_m) && !candidate.is_within(&goal, keep_out_m))
                .then_some(candidate)
        })?;
        obstacles.push(obstacle);
    }
    Some((pose(start.x, start.y, yaw), goal, obstacles))
}

fn random_shape(config: &WorldConfig, rng: &mut impl Rng) -> Shape {
    let w = config.shape_weights;
    let pick = rng.random_range(0.0..1.0) * (w.cylinder + w.convex_polygon + w.irregular);
    let kind = if pick < w.cylinder {
        ShapeKind::Cylinder
    } else if pick < w.cylinder + w.convex_polygon {
        ShapeKind::ConvexPolygon
    } else {
        ShapeKind::Irregular
    };
    let [lo, hi] = config.equivalent_radius_m;
    Shape::random(kind, uniform(rng, lo, hi), rng)
}

fn redraw(walk: &mut RandomWalk, config: &WorldConfig, rng: &mut impl Rng) {
    let [v_lo, v_hi] = config.dynamic_speed_mps;
    let [w_lo, w_hi] = config.dynamic_turn_rate_rps;
    let [s_lo, s_hi] = config.dynamic_segment_s;
    walk.speed_mps = uniform(rng, v_lo, v_hi);
    let turn = uniform(rng, w_lo, w_hi);
    walk.turn_rate_rps = if rng.random_bool(0.5) { turn } else { -turn };
    walk.segment_left_s = uniform(rng, s_lo, s_hi).max(1e-3);
}

fn rng_heading(rng: &mut impl Rng) -> f64 {
    rng.random_range(-PI..PI)
}

/// `U(lo, hi)`, or `lo` for an empty range.
fn uniform(rng: &mut impl Rng, lo: f64, hi: f64) -> f64 {
    if hi > lo {
        rng.random_range(lo..hi)
    } else {
        lo
    }
}
