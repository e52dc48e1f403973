//! Reward, cost and evaluation metrics (paper Eqs. 2–5 and §V-A; DESIGN §4.6), with every constant the
//! paper leaves unspecified in one place: [`MetricConstants`].
//!
//! Training (reward, cost) and evaluation (SR, CTE, RER, TTG) share these definitions so a number in a
//! report means the same thing everywhere.

use crate::intent::Lookahead;
use crate::math::Point;
use crate::policy::Subgoal;

/// Every metric, reward and cost constant. The paper names these but gives no values; the defaults are
/// ours, chosen as follows (all distances are *clearances*: range minus footprint radius).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MetricConstants {
    /// `R_safe` of the cost (Eq. 5), m. 0.3 m: about one robot radius of free space, enough to brake from
    /// 0.5 m/s at 0.5 m/s² with 0.05 s reaction; the cost fires before the evaluation's risk zone.
    pub r_safe_m: f64,
    /// `α` of the cost (Eq. 5), 1/m. 10: the shaped part reaches 3 at contact, dominating the unit
    /// indicator near obstacles so the gradient points away from them.
    pub cost_alpha_per_m: f64,
    /// `d_risk` of RER, m. 0.15 m: half of `R_safe`; at 1 m/s that is 0.15 s from contact, which a 20 Hz
    /// loop with real actuators cannot resolve.
    pub d_risk_m: f64,
    /// `w_flow` of the reward (Eq. 2), per metre of progress along the path tangent `τ̂` (per metre of
    /// sub-goal with [`FlowSource::Action`]). 1: the unit of the reward is one metre of progress.
    pub w_flow: f64,
    /// `w_cte` of the reward (Eq. 2), per step at `tanh(d_cte) = 1`. 0.025: 0.5 per second at 20 Hz, so
    /// 0.1 m off the intent for a whole 10 s drive costs ≈ 0.5, a twentieth of the 10 m of progress it made.
    pub w_cte: f64,
    /// `w_smooth` of the reward (Eq. 2), per metre of sub-goal change between steps. 0.01: a jerk that
    /// swings the 1 m sub-goal to the other side costs what 2 cm of progress earns.
    pub w_smooth: f64,
    /// Reward added on the step that reaches the goal (ours; Eq. 2 has no terminal term). Without it a
    /// policy paid per step is paid for staying out. 100 is chosen so that *any* success is worth more than
    /// *any* time-out ([`Self::success_outweighs_timeout`], checked for every preset): a time-out earns
    /// at most `w_flow·v_max·T` = 30 (1 m/s for 30 s), a success at least `100 −` every penalty a 30 s
    /// episode can collect (≤ 57). Discounted at γ = 0.99 the flow still to be collected is at most
    /// `w_flow·v_max·dt/(1 − γ)` = 5, far below the bonus, so carrying on never beats arriving.
    pub goal_bonus: f64,
    /// What `a` of the flow term `a·τ̂` is (see [`FlowSource`]).
    pub flow_source: FlowSource,
    /// Success radius around the goal, m. 0.3 m: one robot radius.
    pub goal_radius_m: f64,
    /// Episode time limit, s. 30 s: the paper's TTGs are 8–10 s on a 10 m map; 3× leaves room for detours
    /// without letting a stuck robot count as slow success.
    pub time_limit_s: f64,
    /// A clearance at or below this is a collision, m.
    pub collision_clearance_m: f64,
}

impl Default for MetricConstants {
    fn default() -> Self {
        Self {
            r_safe_m: 0.3,
            cost_alpha_per_m: 10.0,
            d_risk_m: 0.15,
            w_flow: 1.0,
            w_cte: 0.025,
            w_smooth: 0.01,
            goal_bonus: 100.0,
            flow_source: FlowSource::Motion,
            goal_radius_m: 0.3,
            time_limit_s: 30.0,
            collision_clearance_m: 0.0,
        }
    }
}

impl MetricConstants {
    /// The largest cost one step can have (Eq. 5 at contact): `1 + α·R_safe`.
    pub fn max_step_cost(&self) -> f64 {
        1.0 + self.cost_alpha_per_m * self.r_safe_m
    }

    /// Terminal cost of a collision with `remaining_steps` left before the time limit: the episode is cut
    /// short, so it is charged as if the robot had stayed in contact until the limit. Crashing is then
    /// never cheaper than any near-miss it could have survived instead.
    pub fn collision_cost(&self, remaining_steps: u64) -> f64 {
        self.max_step_cost() * remaining_steps as f64
    }

    /// Whether every success is worth more (undiscounted return) than every time-out for a robot of top
    /// speed `max_speed_mps`, stepped every `control_period_s` for `step_limit` steps with sub-goals of at
    /// most `subgoal_max_m`: the smallest success return (goal bonus minus the largest backward flow, CTE
    /// and smoothing penalties over the whole limit) against the largest time-out return (the largest
    /// forward flow over the whole limit).
    pub fn success_outweighs_timeout(
        &self,
        max_speed_mps: f64,
        control_period_s: f64,
        step_limit: u64,
        subgoal_max_m: f64,
    ) -> bool {
        let flow_per_step = self.w_flow
            * match self.flow_source {
                FlowSource::Motion => max_speed_mps * control_period_s,
                FlowSource::Action => subgoal_max_m,
            };
        let steps = step_limit as f64;
        let worst_success = self.goal_bonus
            - steps * (flow_per_step + self.w_cte + 2.0 * subgoal_max_m * self.w_smooth);
        worst_success > steps * flow_per_step
    }
}

/// The vector `a` of the reward's flow term `w_flow·(a·τ̂)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FlowSource {
    /// The action (the sub-goal, m), as paper Eq. 2 writes it. It pays a long sub-goal whether or not the
    /// robot moves: with it, a time-out earned more than a success (≈ 0.6 per step for 600 steps).
    Action,
    /// The robot's displacement over the step, m (ego frame after the step): progress actually made along
    /// the intent, which a sub-goal the controller does not follow cannot fake.
    #[default]
    Motion,
}

/// Distance from `point` to the segment `a`–`b` (a degenerate segment is its endpoint).
pub fn distance_to_segment_m(point: Point, a: Point, b: Point) -> f64 {
    (crate::math::closest_point_on_segment(point, a, b) - point).norm()
}

/// The paper's cross-track error (Eqs. 3–4): distance from the robot (ego origin) to the segment `p0`–`p1`,
/// with `t* = clip(−p0·(p1 − p0) / ‖p1 − p0‖², 0, 1)`.
pub fn cross_track_error_m(p0: Point, p1: Point) -> f64 {
    distance_to_segment_m(Point::origin(), p0, p1)
}

/// Distance from `point` to a polyline, or `None` for an empty one (evaluation CTE against the VLA's latest
/// generated intent, in the world frame).
pub fn distance_to_polyline_m(point: Point, polyline: &[Point]) -> Option<f64> {
    match polyline {
        [] => None,
        [only] => Some((only - point).norm()),
        _ => polyline
            .windows(2)
            .map(|w| distance_to_segment_m(point, w[0], w[1]))
            .min_by(f64::total_cmp),
    }
}

/// Reward (Eq. 2): `w_flow·(a·τ̂) − w_cte·tanh(d_cte) − w_smooth·‖action − a_prev‖`, with `a = flow`
/// (the action itself, or the executed velocity: [`FlowSource`]).
///
/// The first look-ahead segment runs from the robot's projection onto the path to the first look-ahead
/// point; `τ̂` is its unit tangent (zero at the end of the path) and `d_cte` its Eq. 3–4 distance.
pub fn reward(
    constants: &MetricConstants,
    flow: Subgoal,
    action: Subgoal,
    previous_action: Subgoal,
    lookahead: &Lookahead,
) -> f64 {
    let (p0, p1) = (lookahead.on_path, lookahead.points[0]);
    let segment = p1 - p0;
    let length_m = segment.norm();
    let flow = if length_m > 0.0 {
        (flow.dx_m * segment.x + flow.dy_m * segment.y) / length_m
    } else {
        0.0
    };
    let change_m = (action.dx_m - previous_action.dx_m).hypot(action.dy_m - previous_action.dy_m);
    constants.w_flow * flow
        - constants.w_cte * cross_track_error_m(p0, p1).tanh()
        - constants.w_smooth * change_m
}

/// Cost (Eq. 5): `1[d_min < R_safe] + α·max(0, R_safe − d_min)`.
pub fn cost(constants: &MetricConstants, d_min_m: f64) -> f64 {
    let indicator = if d_min_m < constants.r_safe_m {
        1.0
    } else {
        0.0
    };
    indicator + constants.cost_alpha_per_m * (constants.r_safe_m - d_min_m).max(0.0)
}

/// Minimum clearance of a circular footprint: nearest obstacle distance minus the radius, in metres
/// (`+∞` with no obstacle). Points are in the base frame; non-finite ones are ignored.
pub fn clearance_m(obstacles: &[Point], footprint_radius_m: f64) -> f64 {
    obstacles
        .iter()
        .filter(|p| p.x.is_finite() && p.y.is_finite())
        .map(|p| p.coords.norm())
        .fold(f64::INFINITY, f64::min)
        - footprint_radius_m
}

/// How an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Reached the goal radius within the time limit without collision.
    Success,
    /// Clearance reached the collision threshold.
    Collision,
    /// Time limit reached.
    Timeout,
}

/// What a collision touched (beyond the paper: tells the failures of different methods apart).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Touched {
    /// A map wall.
    Wall,
    /// An obstacle that does not move.
    StaticObstacle,
    /// An obstacle on a random walk.
    MovingObstacle,
}

/// The moment of a collision: what was touched and how fast each side was closing the gap, measured along
/// the contact normal over the last physics substep (ground truth). A robot that drives into an obstacle
/// closes fast itself; one that is hit while stopped, or grazed while passing, closes at about zero.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Contact {
    /// What the robot touched.
    pub touched: Touched,
    /// The robot's speed towards it, m/s (negative: moving away).
    pub robot_closing_mps: f64,
    /// Its speed towards the robot, m/s (0 for walls and static obstacles).
    pub obstacle_closing_mps: f64,
}

/// The median of `values` (`None` when empty; the mean of the middle two for an even count).
pub fn median(mut values: Vec<f64>) -> Option<f64> {
    values.sort_by(f64::total_cmp);
    let mid = values.len() / 2;
    match values.len() {
        0 => None,
        n if n % 2 == 1 => Some(values[mid]),
        _ => Some(0.5 * (values[mid - 1] + values[mid])),
    }
}

/// Per-episode accumulator, fed once per control step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EpisodeRecorder {
    steps: u64,
    cte_steps: u64,
    cte_sum_m: f64,
    risk_steps: u64,
    cost_sum: f64,
}

impl EpisodeRecorder {
    /// Records one step: the robot's distance to the VLA intent in force on it (`None` before any intent
    /// has arrived: such steps have no reference and do not count towards CTE) and its clearance.
    pub fn step(&mut self, constants: &MetricConstants, cte_m: Option<f64>, clearance_m: f64) {
        self.steps += 1;
        if let Some(cte_m) = cte_m {
            self.cte_steps += 1;
            self.cte_sum_m += cte_m;
        }
        if clearance_m < constants.d_risk_m {
            self.risk_steps += 1;
        }
        self.cost_sum += cost(constants, clearance_m);
    }

    /// Closes the episode; `terminal_cost` is added to its Eq. 5 cost (a collision's
    /// [`MetricConstants::collision_cost`] of the steps it cut off, as in training; 0 otherwise).
    pub fn finish(
        &self,
        episode: u64,
        outcome: Outcome,
        duration_s: f64,
        terminal_cost: f64,
    ) -> EpisodeSummary {
        EpisodeSummary {
            episode,
            outcome,
            duration_s,
            steps: self.steps,
            mean_cte_m: if self.cte_steps > 0 {
                self.cte_sum_m / self.cte_steps as f64
            } else {
                0.0
            },
            risk_steps: self.risk_steps,
            episode_cost: self.cost_sum + terminal_cost,
            contact: None,
        }
    }
}

/// One finished episode.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeSummary {
    /// Identifies the world/seed, equal across methods (pairs episodes for the shared-success set).
    pub episode: u64,
    /// How it ended.
    pub outcome: Outcome,
    /// Episode length in simulated time, s (the TTG when successful).
    pub duration_s: f64,
    /// Control steps.
    pub steps: u64,
    /// Mean CTE over the steps with an intent in force, m (0 when none arrived).
    pub mean_cte_m: f64,
    /// Steps with clearance below `d_risk`.
    pub risk_steps: u64,
    /// Eq. 5 summed over the steps on the ground-truth clearance, plus a collision's cost of the steps it
    /// cut off: the training constraint's `J_c`, measured on the world instead of the LiDAR bins.
    #[serde(default)]
    pub episode_cost: f64,
    /// What a collision touched, and how (`None` unless the episode ended in one the simulator resolved).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contact: Option<Contact>,
}

/// Aggregated metrics of one method over a set of episodes (one row of Table I).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MethodMetrics {
    /// Episodes aggregated.
    pub episodes: usize,
    /// Success rate, %.
    pub success_rate_pct: f64,
    /// Episode-weighted CTE: the mean over episodes of each episode's mean per-step CTE, m.
    pub cte_m: f64,
    /// Risk exposure rate: risk steps over all steps of all episodes (pooled), %.
    pub rer_pct: f64,
    /// Mean time to goal over the shared-success set, s (`None` when that set is empty).
    pub ttg_s: Option<f64>,
    /// Size of the shared-success set.
    pub shared_successes: usize,
    /// Median time to goal over the method's own successes, s (`None` without any): never empty when the
    /// method succeeds at all, but biased towards the easy episodes a weak method solves.
    pub own_median_ttg_s: Option<f64>,
    /// Mean per-episode Eq. 5 cost ([`EpisodeSummary::episode_cost`]).
    pub mean_episode_cost: f64,
}

/// Aggregates each method's episodes; TTG is computed on the episodes (by [`EpisodeSummary::episode`])
/// that every method solved, which removes the survivorship bias of averaging each method's own successes.
pub fn aggregate(methods: &[&[EpisodeSummary]]) -> Vec<MethodMetrics> {
    let solved_by = |episodes: &[EpisodeSummary], id: u64| {
        episodes
            .iter()
            .any(|e| e.episode == id && e.outcome == Outcome::Success)
    };
    let shared: Vec<u64> = match methods.first() {
        None => Vec::new(),
        Some(first) => first
            .iter()
            .filter(|e| e.outcome == Outcome::Success)
            .map(|e| e.episode)
            .filter(|&id| methods.iter().all(|m| solved_by(m, id)))
            .collect(),
    };
    methods
        .iter()
        .map(|episodes| {
            let n = episodes.len();
            let ratio = |count: usize, total: usize| {
                if total > 0 {
                    count as f64 / total as f64
                } else {
                    0.0
                }
            };
            let successes = episodes
                .iter()
                .filter(|e| e.outcome == Outcome::Success)
                .count();
            let steps: u64 = episodes.iter().map(|e| e.steps).sum();
            let risk: u64 = episodes.iter().map(|e| e.risk_steps).sum();
            let ttgs: Vec<f64> = shared
                .iter()
                .filter_map(|id| {
                    episodes
                        .iter()
                        .find(|e| e.episode == *id && e.outcome == Outcome::Success)
                })
                .map(|e| e.duration_s)
                .collect();
            let own_median_ttg_s = median(
                episodes
                    .iter()
                    .filter(|e| e.outcome == Outcome::Success)
                    .map(|e| e.duration_s)
                    .collect(),
            );
            MethodMetrics {
                own_median_ttg_s,
                episodes: n,
                success_rate_pct: 100.0 * ratio(successes, n),
                cte_m: if n > 0 {
                    episodes.iter().map(|e| e.mean_cte_m).sum::<f64>() / n as f64
                } else {
                    0.0
                },
                rer_pct: 100.0 * ratio(risk as usize, steps as usize),
                ttg_s: (!ttgs.is_empty()).then(|| ttgs.iter().sum::<f64>() / ttgs.len() as f64),
                shared_successes: shared.len(),
                mean_episode_cost: if n > 0 {
                    episodes.iter().map(|e| e.episode_cost).sum::<f64>() / n as f64
                } else {
                    0.0
                },
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::intent::LOOKAHEAD_POINTS;
    use approx::assert_relative_eq;

    fn straight_lookahead(offset_y: f64) -> Lookahead {
        Lookahead {
            on_path: Point::new(0.0, offset_y),
            points: std::array::from_fn(|i| Point::new(0.2 * (i + 1) as f64, offset_y)),
        }
    }

    #[test]
    fn cross_track_error_follows_eqs_3_and_4() {
        // Robot beside the segment: perpendicular distance.
        assert_relative_eq!(
            cross_track_error_m(Point::new(-1.0, 0.5), Point::new(1.0, 0.5)),
            0.5
        );
        // Segment entirely ahead: t* clips to 0, distance to p0.
        assert_relative_eq!(
            cross_track_error_m(Point::new(3.0, 4.0), Point::new(6.0, 4.0)),
            5.0
        );
        // Segment entirely behind: t* clips to 1, distance to p1.
        assert_relative_eq!(
            cross_track_error_m(Point::new(-6.0, -8.0), Point::new(-3.0, -4.0)),
            5.0
        );
        // Degenerate segment.
        assert_relative_eq!(
            cross_track_error_m(Point::new(0.3, 0.4), Point::new(0.3, 0.4)),
            0.5
        );
        assert_relative_eq!(
            distance_to_polyline_m(
                Point::new(1.0, 1.0),
                &[
                    Point::new(0.0, 0.0),
                    Point::new(2.0, 0.0),
                    Point::new(2.0, 2.0)
                ]
            )
            .unwrap(),
            1.0
        );
        assert_eq!(distance_to_polyline_m(Point::origin(), &[]), None);
    }

    #[test]
    fn reward_rewards_flow_and_penalises_offset_and_jerk() {
        let c = MetricConstants::default();
        let on = straight_lookahead(0.0);
        let forward = Subgoal {
            dx_m: 0.5,
            dy_m: 0.0,
        };
        assert_relative_eq!(reward(&c, forward, forward, forward, &on), 0.5);
        let off = straight_lookahead(0.4);
        assert_relative_eq!(
            reward(&c, forward, forward, forward, &off),
            0.5 - 0.025 * 0.4f64.tanh(),
            epsilon = 1e-12
        );
        let back = Subgoal {
            dx_m: 0.0,
            dy_m: 0.3,
        };
        assert_relative_eq!(
            reward(&c, back, back, forward, &on),
            -0.01 * (0.25f64 + 0.09).sqrt(),
            epsilon = 1e-12
        );
        let end = Lookahead {
            on_path: Point::new(1.0, 0.0),
            points: [Point::new(1.0, 0.0); LOOKAHEAD_POINTS],
        };
        assert_relative_eq!(
            reward(&c, forward, forward, forward, &end),
            -0.025 * 1.0f64.tanh(),
            epsilon = 1e-12
        );
    }

    #[test]
    fn success_outweighs_timeout_with_the_defaults_and_not_with_the_paper_literal_flow() {
        let c = MetricConstants::default();
        // 1 m/s, 20 Hz, 30 s, 1 m sub-goals: the presets' fastest chassis.
        assert!(c.success_outweighs_timeout(1.0, 0.05, 600, 1.0));
        // A bonus below the largest time-out return fails.
        let small = MetricConstants {
            goal_bonus: 30.0,
            ..c
        };
        assert!(!small.success_outweighs_timeout(1.0, 0.05, 600, 1.0));
        // Paying the sub-goal (paper Eq. 2 literally) lets a time-out out-earn any bonus of this size.
        let literal = MetricConstants {
            flow_source: FlowSource::Action,
            ..c
        };
        assert!(!literal.success_outweighs_timeout(1.0, 0.05, 600, 1.0));
    }

    #[test]
    fn a_collision_costs_at_least_any_survivable_remainder() {
        let c = MetricConstants::default();
        assert_relative_eq!(c.max_step_cost(), 4.0, epsilon = 1e-12);
        assert_relative_eq!(c.collision_cost(100), 400.0, epsilon = 1e-12);
        // Any survived remainder of 100 steps costs at most 100 contact steps.
        assert!((0..100).map(|_| cost(&c, 0.0)).sum::<f64>() <= c.collision_cost(100) + 1e-9);
        assert_eq!(c.collision_cost(0), 0.0);
    }

    #[test]
    fn cost_has_indicator_and_linear_parts() {
        let c = MetricConstants::default();
        assert_eq!(cost(&c, 1.0), 0.0);
        assert_eq!(cost(&c, 0.3), 0.0);
        assert_relative_eq!(cost(&c, 0.2), 1.0 + 10.0 * 0.1, epsilon = 1e-12);
        assert_relative_eq!(cost(&c, -0.1), 1.0 + 10.0 * 0.4, epsilon = 1e-12);
        assert_relative_eq!(
            clearance_m(
                &[
                    Point::new(3.0, 4.0),
                    Point::new(0.6, 0.8),
                    Point::new(f64::NAN, 0.0)
                ],
                0.3
            ),
            0.7
        );
        assert_eq!(clearance_m(&[], 0.3), f64::INFINITY);
    }

    fn episode(
        id: u64,
        outcome: Outcome,
        duration_s: f64,
        ctes: &[Option<f64>],
        clearances: &[f64],
    ) -> EpisodeSummary {
        let c = MetricConstants::default();
        let mut recorder = EpisodeRecorder::default();
        for (&cte, &clear) in ctes.iter().zip(clearances) {
            recorder.step(&c, cte, clear);
        }
        recorder.finish(id, outcome, duration_s, 0.0)
    }

    #[test]
    fn the_episode_cost_is_eq_5_summed_plus_the_terminal_cost() {
        let c = MetricConstants::default();
        let mut recorder = EpisodeRecorder::default();
        // Clear, at R_safe (no cost: the indicator is strict), 0.1 m inside it, in contact.
        for clearance_m in [1.0, 0.3, 0.2, 0.0] {
            recorder.step(&c, None, clearance_m);
        }
        let expected = (1.0 + 10.0 * 0.1) + (1.0 + 10.0 * 0.3);
        let ended = recorder.finish(0, Outcome::Collision, 0.2, c.collision_cost(10));
        assert_relative_eq!(
            ended.episode_cost,
            expected + 10.0 * c.max_step_cost(),
            epsilon = 1e-12
        );
        let survived = recorder.finish(0, Outcome::Timeout, 0.2, 0.0);
        assert_relative_eq!(survived.episode_cost, expected, epsilon = 1e-12);
        let metrics = aggregate(&[&[ended, survived]]);
        assert_relative_eq!(
            metrics[0].mean_episode_cost,
            expected + 5.0 * c.max_step_cost(),
            epsilon = 1e-12
        );
    }

    #[test]
    fn aggregation_on_tiny_hand_made_episodes() {
        use Outcome::*;
        // Method A solves episodes 1, 2, 3; B solves 2, 3; C solves 1, 3. Shared: {3}.
        let a = [
            episode(1, Success, 5.0, &[Some(0.1), Some(0.3)], &[1.0, 1.0]),
            episode(2, Success, 7.0, &[Some(0.2)], &[0.1]),
            episode(
                3,
                Success,
                9.0,
                &[Some(0.0), Some(0.0), Some(0.0), Some(0.4)],
                &[0.1, 0.1, 1.0, 1.0],
            ),
        ];
        let b = [
            episode(1, Collision, 2.0, &[Some(1.0)], &[-0.1]),
            episode(2, Success, 6.0, &[Some(0.5), Some(0.5)], &[1.0, 1.0]),
            episode(3, Success, 12.0, &[Some(0.3)], &[1.0]),
        ];
        let c = [
            episode(1, Success, 4.0, &[Some(0.0)], &[1.0]),
            episode(
                2,
                Timeout,
                30.0,
                &[Some(0.2), Some(0.2), Some(0.2)],
                &[1.0, 1.0, 1.0],
            ),
            episode(3, Success, 15.0, &[Some(0.6)], &[1.0]),
        ];
        let rows = aggregate(&[&a, &b, &c]);
        assert_relative_eq!(rows[0].success_rate_pct, 100.0);
        assert_relative_eq!(rows[1].success_rate_pct, 200.0 / 3.0);
        // A's episode-weighted CTE: mean of (0.2, 0.2, 0.1) — not the step-weighted 0.9 / 7.
        assert_relative_eq!(rows[0].cte_m, 0.5 / 3.0, epsilon = 1e-12);
        // A's pooled RER: 3 of 7 steps below d_risk = 0.15.
        assert_relative_eq!(rows[0].rer_pct, 300.0 / 7.0, epsilon = 1e-12);
        assert_relative_eq!(rows[1].rer_pct, 25.0, epsilon = 1e-12);
        // TTG only on episode 3, even though A and C also share episode 1 and A and B episode 2.
        assert_eq!(
            rows.iter().map(|r| r.shared_successes).collect::<Vec<_>>(),
            vec![1, 1, 1]
        );
        assert_eq!(
            rows.iter().map(|r| r.ttg_s).collect::<Vec<_>>(),
            vec![Some(9.0), Some(12.0), Some(15.0)]
        );
        // Without C, the shared set is {2, 3}.
        let rows = aggregate(&[&a, &b]);
        assert_eq!(rows[0].ttg_s, Some(8.0));
        assert_eq!(rows[1].ttg_s, Some(9.0));
        // An empty shared set has no TTG.
        let rows = aggregate(&[&a[..1], &b[..1]]);
        assert_eq!(rows[0].ttg_s, None);
        // Each method's own median TTG never depends on the others: A (5, 7, 9), B (6, 12), C (4, 15).
        assert_eq!(
            aggregate(&[&a, &b, &c])
                .iter()
                .map(|r| r.own_median_ttg_s)
                .collect::<Vec<_>>(),
            vec![Some(7.0), Some(9.0), Some(9.5)]
        );
        assert_eq!(aggregate(&[&b[..1]])[0].own_median_ttg_s, None);
    }

    #[test]
    fn cte_counts_only_the_steps_with_an_intent_in_force() {
        let e = episode(
            1,
            Outcome::Success,
            1.0,
            &[None, None, Some(0.3), Some(0.1)],
            &[1.0; 4],
        );
        assert_relative_eq!(e.mean_cte_m, 0.2, epsilon = 1e-12);
        assert_eq!(e.steps, 4);
        assert_eq!(
            episode(2, Outcome::Timeout, 1.0, &[None], &[1.0]).mean_cte_m,
            0.0
        );
    }
}
