//! Inflated occupancy grids of the world and an allocation-free A* on them.
//!
//! Two users plan on the same grid: world generation proves the goal reachable on the static map, and the
//! VLA emulator plans its waypoints at `t_a`. A cell is **occupied when its centre lies within `inflation_m`
//! of a wall or an obstacle** (centre test, not whole-cell coverage): add half a cell diagonal to the
//! inflation for a guarantee over the whole cell. Rasterising visits only the cells inside each part's
//! inflated bounding box, and tests only the edges of each row's span (parts are convex), so a static 10 m
//! map at 0.1 m costs tens of microseconds.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use asyncshield_core::math::Point;

use crate::world::{Obstacle, World};

/// How much deeper than the inflation a cell centre must lie to vouch for its row neighbours in
/// [`OccupancyGrid::stamp`], m: a micrometre, far above the rounding of a point–part distance on any map
/// below a thousand kilometres, far below a cell.
const CERTAIN_MARGIN_M: f64 = 1e-6;

/// A square occupancy grid over the map `[0, size_m]²`; cell `(ix, iy)` has its centre at
/// `((ix + ½)·res, (iy + ½)·res)`.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyGrid {
    resolution_m: f64,
    width: usize,
    height: usize,
    occupied: Vec<bool>,
}

impl OccupancyGrid {
    /// An all-free grid covering a map of side `size_m` with cells of `resolution_m`.
    ///
    /// # Panics
    /// When `resolution_m` or `size_m` is not positive and finite.
    pub fn new(size_m: f64, resolution_m: f64) -> Self {
        assert!(
            resolution_m.is_finite() && resolution_m > 0.0 && size_m.is_finite() && size_m > 0.0
        );
        let cells = (size_m / resolution_m).ceil() as usize;
        Self {
            resolution_m,
            width: cells,
            height: cells,
            occupied: vec![false; cells * cells],
        }
    }

    /// The walls and every obstacle at its current pose, inflated by `inflation_m`.
    pub fn rasterise(world: &World, inflation_m: f64, resolution_m: f64) -> Self {
        let mut grid = Self::rasterise_static(world, inflation_m, resolution_m);
        for obstacle in world.obstacles().iter().filter(|o| o.is_dynamic()) {
            grid.stamp(obstacle, inflation_m);
        }
        grid
    }

    /// The walls and the static obstacles, inflated by `inflation_m`.
    pub fn rasterise_static(world: &World, inflation_m: f64, resolution_m: f64) -> Self {
        let mut grid = Self::new(world.bounds().size_m, resolution_m);
        grid.mark_walls(inflation_m);
        for obstacle in world.obstacles().iter().filter(|o| !o.is_dynamic()) {
            grid.stamp(obstacle, inflation_m);
        }
        grid
    }

    /// Marks every cell free.
    pub fn clear(&mut self) {
        self.occupied.fill(false);
    }

    /// Marks the cells whose centre is within `inflation_m` of a wall.
    pub fn mark_walls(&mut self, inflation_m: f64) {
        let size_m = self.width as f64 * self.resolution_m();
        for iy in 0..self.height {
            for ix in 0..self.width {
                let c = self.centre_of(ix, iy);
                if c.x.min(c.y).min(size_m - c.x).min(size_m - c.y) <= inflation_m {
                    self.occupied[iy * self.width + ix] = true;
                }
            }
        }
    }

    /// Marks the cells whose centre is within `inflation_m` of `obstacle` at its current pose.
    ///
    /// Every part is convex, so its inflated region crosses a row of cell centres in one interval. Each row
    /// is tested from the left up to the first centre *certainly* inside (within `inflation_m` less
    /// `CERTAIN_MARGIN_M`, a micrometre) and from the right likewise; the centres between two such centres
    /// are inside by convexity with that margin to spare, far above any rounding of the test, so they are
    /// marked without testing. Every cell gets exactly the answer of its own test.
    pub fn stamp(&mut self, obstacle: &Obstacle, inflation_m: f64) {
        let certain_m = inflation_m - CERTAIN_MARGIN_M;
        for part in obstacle.placed() {
            let b = part.bound();
            let reach = b.r + inflation_m;
            let (Some((x0, x1)), Some((y0, y1))) = (
                self.cell_span(b.x - reach, b.x + reach, self.width),
                self.cell_span(b.y - reach, b.y + reach, self.height),
            ) else {
                continue;
            };
            for iy in y0..=y1 {
                let row = iy * self.width;
                // Tests one free cell and marks it if inside; true when it is certainly inside.
                let mut visit = |ix: usize| {
                    if self.occupied[row + ix] {
                        return false;
                    }
                    let centre = self.centre_of(ix, iy);
                    let inside = part.is_within(&centre, inflation_m);
                    self.occupied[row + ix] = inside;
                    inside && part.is_within(&centre, certain_m)
                };
                let Some(first) = (x0..=x1).find(|&ix| visit(ix)) else {
                    continue;
                };
                let Some(last) = (first + 1..=x1).rev().find(|&ix| visit(ix)) else {
                    continue;
                };
                self.occupied[row + first + 1..row + last].fill(true);
            }
        }
    }

    /// Cell size in metres.
    pub fn resolution_m(&self) -> f64 {
        self.resolution_m
    }

    /// Number of cells along x.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Number of cells along y.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Whether cell `(ix, iy)` is free; cells outside the grid count as occupied.
    pub fn is_free(&self, ix: usize, iy: usize) -> bool {
        ix < self.width && iy < self.height && !self.occupied[iy * self.width + ix]
    }

    /// Whether the cell containing `p` is free (outside the grid: no).
    pub fn is_free_at(&self, p: &Point) -> bool {
        self.cell_of(p).is_some_and(|(ix, iy)| self.is_free(ix, iy))
    }

    /// The centre of cell `(ix, iy)` in metres.
    pub fn centre_of(&self, ix: usize, iy: usize) -> Point {
        let res = self.resolution_m();
        Point::new((ix as f64 + 0.5) * res, (iy as f64 + 0.5) * res)
    }

    /// The cell containing `p`, or `None` outside the grid or for a non-finite point.
    pub fn cell_of(&self, p: &Point) -> Option<(usize, usize)> {
        let res = self.resolution_m();
        let (fx, fy) = (p.x / res, p.y / res);
        if !(fx >= 0.0 && fy >= 0.0 && fx < self.width as f64 && fy < self.height as f64) {
            return None;
        }
        Some((fx as usize, fy as usize))
    }

    /// Whether every cell the segment `a → b` passes through is free (sampled at a quarter cell).
    pub fn line_free(&self, a: &Point, b: &Point) -> bool {
        let length = (b - a).norm();
        let samples = (length / (0.25 * self.resolution_m())).ceil().max(1.0) as usize;
        (0..=samples).all(|i| self.is_free_at(&(a + (b - a) * (i as f64 / samples as f64))))
    }

    /// The cells overlapping `[lo, hi]` along an axis of `n` cells, clamped to the grid; `None` when the
    /// interval misses the grid.
    fn cell_span(&self, lo: f64, hi: f64, n: usize) -> Option<(usize, usize)> {
        let (first, last) = (
            (lo / self.resolution_m).floor(),
            (hi / self.resolution_m).floor(),
        );
        let max = n as f64 - 1.0;
        if !(first.is_finite() && last.is_finite()) || last < 0.0 || first > max {
            return None;
        }
        Some((first.max(0.0) as usize, last.min(max) as usize))
    }
}

/// The 8-connected neighbourhood `(dx, dy)` of a cell: the orthogonal steps first, then the diagonals.
pub(crate) const EIGHT_NEIGHBOURS: [(isize, isize); 8] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (1, -1),
    (-1, 1),
    (-1, -1),
];

/// Why A* found no path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum PlanError {
    /// The start or goal lies outside the grid (or is not finite).
    #[error("start or goal is outside the map")]
    OutsideMap,
    /// No free cell within the snap radius of the start or of the goal.
    #[error("start or goal is enclosed by obstacles")]
    Enclosed,
    /// The free space around the start does not reach the goal.
    #[error("no path from start to goal")]
    NoPath,
}

/// How far (in cells) an occupied start or goal is moved to the nearest free cell before planning.
const SNAP_RADIUS_CELLS: usize = 5;

/// A* on an [`OccupancyGrid`]: 8-connected, no corner cutting (a diagonal step needs both orthogonal
/// neighbours free), octile heuristic, ties broken by cell index so results are deterministic. Its buffers
/// persist between calls, so planning allocates nothing once warm.
#[derive(Debug, Clone, Default)]
pub struct AStar {
    epoch: u32,
    seen: Vec<u32>,
    closed: Vec<u32>,
    cost: Vec<f32>,
    parent: Vec<u32>,
    open: BinaryHeap<Reverse<(u32, u32)>>,
    cells: Vec<u32>,
}

impl AStar {
    /// Plans from `start` to `goal`, writing the path into `path` (cleared first).
    ///
    /// The path starts at `start` exactly, then runs through cell centres; it ends at `goal` when the goal's
    /// cell is free, else at the centre of the nearest free cell. An occupied start cell (the robot inside
    /// the inflation band) is left through the nearest free cell within five cells.
    ///
    /// # Errors
    /// [`PlanError`] when start or goal is outside the map, enclosed, or not connected.
    pub fn plan(
        &mut self,
        grid: &OccupancyGrid,
        start: &Point,
        goal: &Point,
        path: &mut Vec<Point>,
    ) -> Result<(), PlanError> {
        path.clear();
        let goal_cell = self.search(grid, start, goal)?;
        path.push(*start);
        let mut cell = goal_cell;
        self.cells.clear();
        while self.parent[cell as usize] != cell {
            self.cells.push(cell);
            cell = self.parent[cell as usize];
        }
        self.cells.push(cell);
        let width = grid.width();
        path.extend(
            self.cells
                .iter()
                .rev()
                .map(|&c| grid.centre_of(c as usize % width, c as usize / width)),
        );
        if grid
            .cell_of(goal)
            .is_some_and(|(ix, iy)| grid.is_free(ix, iy))
        {
            *path.last_mut().expect("the path holds at least the start") = *goal;
        }
        Ok(())
    }

    /// Whether A* connects `start` to `goal` (same rules as [`AStar::plan`]).
    pub fn reachable(&mut self, grid: &OccupancyGrid, start: &Point, goal: &Point) -> bool {
        self.search(grid, start, goal).is_ok()
    }

    /// Runs the search and returns the goal cell; parents are left in `self.parent`.
    fn search(
        &mut self,
        grid: &OccupancyGrid,
        start: &Point,
        goal: &Point,
    ) -> Result<u32, PlanError> {
        let (start_cell, goal_cell) = match (grid.cell_of(start), grid.cell_of(goal)) {
            (Some(s), Some(g)) => (s, g),
            _ => return Err(PlanError::OutsideMap),
        };
        let width = grid.width();
        let n = width * grid.height();
        if self.seen.len() != n {
            self.seen = vec![0; n];
            self.closed = vec![0; n];
            self.cost = vec![0.0; n];
            self.parent = vec![0; n];
            self.epoch = 0;
        }
        let start_cell = self.snap(grid, start_cell).ok_or(PlanError::Enclosed)?;
        let goal_cell = self.snap(grid, goal_cell).ok_or(PlanError::Enclosed)?;
        let (gx, gy) = goal_cell;
        let goal_index = (gy * width + gx) as u32;
        let epoch = self.next_epoch();
        let heuristic = |ix: usize, iy: usize| {
            let (dx, dy) = (ix.abs_diff(gx) as f32, iy.abs_diff(gy) as f32);
            dx.max(dy) + (std::f32::consts::SQRT_2 - 1.0) * dx.min(dy)
        };
        let start_index = start_cell.1 * width + start_cell.0;
        self.open.clear();
        self.seen[start_index] = epoch;
        self.cost[start_index] = 0.0;
        self.parent[start_index] = start_index as u32;
        self.open.push(Reverse((
            heuristic(start_cell.0, start_cell.1).to_bits(),
            start_index as u32,
        )));
        while let Some(Reverse((_, index))) = self.open.pop() {
            let index = index as usize;
            if self.closed[index] == epoch {
                continue;
            }
            self.closed[index] = epoch;
            if index as u32 == goal_index {
                return Ok(goal_index);
            }
            let (ix, iy) = (index % width, index / width);
            for (dx, dy) in EIGHT_NEIGHBOURS {
                let (nx, ny) = (ix.wrapping_add_signed(dx), iy.wrapping_add_signed(dy));
                if !grid.is_free(nx, ny) {
                    continue;
                }
                let diagonal = dx != 0 && dy != 0;
                if diagonal && !(grid.is_free(nx, iy) && grid.is_free(ix, ny)) {
                    continue;
                }
                let next = ny * width + nx;
                if self.closed[next] == epoch {
                    continue;
                }
                let cost = self.cost[index]
                    + if diagonal {
                        std::f32::consts::SQRT_2
                    } else {
                        1.0
                    };
                if self.seen[next] != epoch || cost < self.cost[next] {
                    self.seen[next] = epoch;
                    self.cost[next] = cost;
                    self.parent[next] = index as u32;
                    self.open
                        .push(Reverse(((cost + heuristic(nx, ny)).to_bits(), next as u32)));
                }
            }
        }
        Err(PlanError::NoPath)
    }

    /// The cell itself when free, else the nearest free cell (by ring, then scan order) within the snap
    /// radius.
    fn snap(&self, grid: &OccupancyGrid, (ix, iy): (usize, usize)) -> Option<(usize, usize)> {
        if grid.is_free(ix, iy) {
            return Some((ix, iy));
        }
        for ring in 1..=SNAP_RADIUS_CELLS as isize {
            let mut best: Option<((usize, usize), isize)> = None;
            for dy in -ring..=ring {
                for dx in -ring..=ring {
                    if dx.abs() != ring && dy.abs() != ring {
                        continue;
                    }
                    let (nx, ny) = (ix.wrapping_add_signed(dx), iy.wrapping_add_signed(dy));
                    let d2 = dx * dx + dy * dy;
                    if grid.is_free(nx, ny) && best.is_none_or(|(_, b)| d2 < b) {
                        best = Some(((nx, ny), d2));
                    }
                }
            }
            if let Some((cell, _)) = best {
                return Some(cell);
            }
        }
        None
    }

    fn next_epoch(&mut self) -> u32 {
        if self.epoch == u32::MAX {
            self.seen.fill(0);
            self.closed.fill(0);
            self.epoch = 0;
        }
        self.epoch += 1;
        self.epoch
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{Shape, WorldConfig};
    use asyncshield_core::math::pose;
    use std::sync::Arc;

    fn world_with(obstacles: Vec<Obstacle>) -> World {
        let obstacles = obstacles.into_iter().map(|o| (o, None)).collect();
        World::from_parts(
            WorldConfig::default(),
            pose(1.0, 5.0, 0.0),
            Point::new(9.0, 5.0),
            obstacles,
            0,
        )
    }

    #[test]
    fn a_wall_across_the_map_blocks_and_a_gap_opens_it() {
        // A 0.4 m thick wall from y = 0 to y = 9: only the 1 m gap at the top remains.
        let wall = Obstacle::new(
            Arc::new(Shape::rectangle(0.4, 9.0).unwrap()),
            pose(5.0, 4.5, 0.0),
        );
        let world = world_with(vec![wall]);
        let grid = OccupancyGrid::rasterise(&world, 0.2, 0.1);
        let mut astar = AStar::default();
        let mut path = Vec::new();
        astar
            .plan(
                &grid,
                &world.start().translation.vector.into(),
                &world.goal(),
                &mut path,
            )
            .unwrap();
        assert!(
            path.iter().any(|p| p.y > 9.0),
            "the path goes through the gap"
        );
        assert_eq!(path.first(), Some(&Point::new(1.0, 5.0)));
        assert_eq!(path.last(), Some(&Point::new(9.0, 5.0)));
        for pair in path.windows(2) {
            assert!(grid.line_free(&pair[0], &pair[1]) || pair[0] == path[0]);
        }
        // Inflating by 0.6 m closes the 1 m gap (0.6 from the wall, 0.6 from the obstacle's top at y = 9).
        let closed = OccupancyGrid::rasterise(&world, 0.6, 0.1);
        assert_eq!(
            astar.plan(
                &closed,
                &Point::new(1.0, 5.0),
                &Point::new(9.0, 5.0),
                &mut path
            ),
            Err(PlanError::NoPath)
        );
    }

    #[test]
    fn occupancy_follows_the_centre_rule() {
        let disc = Obstacle::new(Arc::new(Shape::cylinder(1.0).unwrap()), pose(5.0, 5.0, 0.0));
        let world = world_with(vec![disc]);
        let grid = OccupancyGrid::rasterise(&world, 0.25, 0.1);
        for iy in 0..grid.height() {
            for ix in 0..grid.width() {
                let c = grid.centre_of(ix, iy);
                let near_disc = ((c.x - 5.0).hypot(c.y - 5.0) - 1.0) <= 0.25;
                let near_wall = c.x.min(c.y).min(10.0 - c.x).min(10.0 - c.y) <= 0.25;
                assert_eq!(
                    grid.is_free(ix, iy),
                    !(near_disc || near_wall),
                    "cell ({ix}, {iy})"
                );
            }
        }
        assert!(!grid.is_free(grid.width(), 0), "outside counts as occupied");
        assert_eq!(grid.cell_of(&Point::new(-0.1, 1.0)), None);
    }

    /// Row spans must give every cell the answer of its own test: compared with testing every cell of each
    /// part's box, in generated worlds (every obstacle kind, static and dynamic) at several inflations
    /// (zero included, where no centre is certain) and cell sizes.
    #[test]
    fn stamping_by_row_spans_equals_testing_every_cell() {
        let configs = [WorldConfig::paper_train(), WorldConfig::paper_eval()];
        let (mut cells, mut occupied) = (0usize, 0usize);
        for (seed, config) in (0..12u64).zip(configs.iter().cycle()) {
            let world = World::generate(config, seed).unwrap();
            for (inflation_m, resolution_m) in
                [(0.0, 0.1), (0.3, 0.1), (0.5, 0.1), (0.5, 0.2), (0.35, 0.05)]
            {
                let grid = OccupancyGrid::rasterise(&world, inflation_m, resolution_m);
                let mut reference = OccupancyGrid::new(world.bounds().size_m, resolution_m);
                reference.mark_walls(inflation_m);
                for part in world.obstacles().iter().flat_map(|o| o.placed()) {
                    for iy in 0..reference.height() {
                        for ix in 0..reference.width() {
                            if part.is_within(&reference.centre_of(ix, iy), inflation_m) {
                                let width = reference.width();
                                reference.occupied[iy * width + ix] = true;
                            }
                        }
                    }
                }
                assert_eq!(
                    grid, reference,
                    "seed {seed}, inflation {inflation_m}, cell {resolution_m}"
                );
                cells += grid.occupied.len();
                occupied += grid.occupied.iter().filter(|&&o| o).count();
            }
        }
        // The worlds are cluttered, not empty or full.
        assert!(
            occupied > cells / 10 && occupied < cells * 9 / 10,
            "{occupied} of {cells}"
        );
    }

    #[test]
    fn an_occupied_start_snaps_out_and_errors_are_typed() {
        let disc = Obstacle::new(Arc::new(Shape::cylinder(1.0).unwrap()), pose(2.0, 5.0, 0.0));
        let world = world_with(vec![disc]);
        let grid = OccupancyGrid::rasterise(&world, 0.3, 0.1);
        let mut astar = AStar::default();
        let mut path = Vec::new();
        // 1.2 m from the centre: inside the inflation band, but free space is two cells away.
        astar
            .plan(
                &grid,
                &Point::new(3.2, 5.0),
                &Point::new(8.0, 5.0),
                &mut path,
            )
            .unwrap();
        assert!(path.len() > 2);
        assert_eq!(
            astar.plan(
                &grid,
                &Point::new(2.0, 5.0),
                &Point::new(8.0, 5.0),
                &mut path
            ),
            Err(PlanError::Enclosed)
        );
        assert_eq!(
            astar.plan(
                &grid,
                &Point::new(-1.0, 5.0),
                &Point::new(8.0, 5.0),
                &mut path
            ),
            Err(PlanError::OutsideMap)
        );
    }
}
