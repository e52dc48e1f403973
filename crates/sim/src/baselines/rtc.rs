//! RTC-style stitching: the edge adaptation of Real-Time Chunking (Black et al. 2025; DESIGN §7).
//!
//! RTC inpaints inside the VLA's flow sampler, which a black-box cloud model does not allow. What survives at
//! the edge is RTC's *scheduling*: when a chunk arrives, skip the `d` steps that elapsed while it was in
//! flight, and blend the previous chunk's remainder into the new chunk with RTC's soft mask
//!
//! ```text
//! W_i = 1                                   i < d
//! W_i = c_i · (e^{c_i} − 1) / (e − 1)       d ≤ i < H − s,   c_i = (H − s − i) / (H − s − d + 1)
//! W_i = 0                                   i ≥ H − s
//! ```
//!
//! `stitched_i = W_i · previous_{i+s} + (1 − W_i) · new_i`. There is no spatial re-projection: like Naive, a
//! chunk is taken to be in the robot's frame at its *arrival* and followed with odometry from there.
//!
//! **Chunk time base.** A VLA waypoint chunk is a path, not a time series, so a step must be defined: waypoint
//! `i` (0-based) of a chunk is the robot's intended position at `t_a + (i + 1)·Δt`, with
//! `Δt = spacing / v_ref`, `spacing` the chunk's mean waypoint spacing (measured from the packet, 0.25 m for
//! the emulator) and `v_ref` the chassis' top speed, the speed the shared controller cruises at. All three
//! RTC integers come from stamps, never from tick counts: `d = round((t_arrival − t_a)/Δt)`,
//! `s = round((t_a − t_a,prev)/Δt)` (the steps between the two chunks' observations, RTC's execution
//! horizon), `H` = the new chunk's waypoint count. The robot then tracks `stitched[d..]` with the same pure
//! pursuit rule as Naive.

use asyncshield_core::intent::{Intent, IntentConfig};
use asyncshield_core::math::{Point, Pose};
use asyncshield_core::policy::Subgoal;
use asyncshield_core::stamp::Stamp;

use crate::method::{Method, MethodContext, PURE_PURSUIT_LOOKAHEAD_INDEX, TickInput};
use crate::vla::WaypointPacket;

/// RTC's soft mask weight of step `i` for inference delay `d`, execution horizon `s` and prediction horizon
/// `h` (DESIGN §7). An empty overlap (`d > h − s`) leaves only the frozen steps `i < d` at 1.
pub fn mask_weight(i: usize, d: usize, s: usize, h: usize) -> f64 {
    let overlap_end = h.saturating_sub(s);
    if i < d {
        1.0
    } else if i < overlap_end {
        let c = (overlap_end - i) as f64 / (overlap_end - d + 1) as f64;
        c * (c.exp() - 1.0) / (std::f64::consts::E - 1.0)
    } else {
        0.0
    }
}

/// The RTC integers of one arrival, all from stamps (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Schedule {
    /// Steps elapsed in flight, `round((t_arrival − t_a)/Δt)`.
    pub delay_steps: usize,
    /// Steps between the previous chunk's `t_a` and this one's, `round((t_a − t_a,prev)/Δt)`.
    pub execution_steps: usize,
    /// Waypoints in the new chunk.
    pub horizon: usize,
}

impl Schedule {
    /// The schedule of a chunk stamped `anchor`, arriving at `arrival`, after a chunk stamped
    /// `previous_anchor`, with step duration `step_s`.
    pub fn from_stamps(
        anchor: Stamp,
        arrival: Stamp,
        previous_anchor: Stamp,
        step_s: f64,
        horizon: usize,
    ) -> Self {
        let steps = |later: Stamp, earlier: Stamp| {
            ((later - earlier).as_secs_f64() / step_s).round().max(0.0) as usize
        };
        Self {
            delay_steps: steps(arrival, anchor),
            execution_steps: steps(anchor, previous_anchor),
            horizon,
        }
    }
}

/// The chunk being executed: stitched waypoints in the robot frame at its arrival.
#[derive(Debug, Clone)]
struct Chunk {
    anchor: Stamp,
    arrival_pose: Pose,
    points: Vec<Point>,
}

/// RTC-style stitching (see the module docs).
#[derive(Debug, Clone)]
pub struct RtcStitching {
    name: &'static str,
    reference_speed_mps: f64,
    config: IntentConfig,
    chunk: Option<Chunk>,
    intent: Option<Intent>,
    current_pose: Pose,
    scratch: Vec<Point>,
}

impl RtcStitching {
    /// A stitcher; the reference speed is set from the chassis on [`Method::reset`].
    pub fn new(name: &'static str) -> Self {
        Self {
            name,
            reference_speed_mps: 1.0,
            config: IntentConfig::default(),
            chunk: None,
            intent: None,
            current_pose: Pose::identity(),
            scratch: Vec::new(),
        }
    }

    /// Stitches `packet`, arrived at `now` with the robot at `pose`, onto the executed chunk. Packets older
    /// than the executed chunk, empty or non-finite ones are ignored (the chunk stays).
    fn stitch(&mut self, now: Stamp, pose: &Pose, packet: &WaypointPacket) {
        let new = &packet.waypoints;
        let finite = new.iter().all(|p| p.x.is_finite() && p.y.is_finite());
        if new.is_empty()
            || !finite
            || self
                .chunk
                .as_ref()
                .is_some_and(|c| packet.anchor < c.anchor)
        {
            return;
        }
        let length_m: f64 = new
            .iter()
            .scan(Point::origin(), |last, p| {
                let step_m = (p - *last).norm();
                *last = *p;
                Some(step_m)
            })
            .sum();
        let spacing_m = length_m / new.len() as f64;
        if spacing_m.is_nan() || spacing_m <= 0.0 {
            return;
        }
        let step_s = spacing_m / self.reference_speed_mps;
        let previous_anchor = self.chunk.as_ref().map_or(packet.anchor, |c| c.anchor);
        let schedule =
            Schedule::from_stamps(packet.anchor, now, previous_anchor, step_s, new.len());
        self.scratch.clear();
        if let Some(previous) = &self.chunk {
            let to_current = pose.inverse() * previous.arrival_pose;
            self.scratch
                .extend(previous.points.iter().map(|p| to_current * p));
        }
        let points: Vec<Point> = new
            .iter()
            .enumerate()
            .map(
                |(i, fresh)| match self.scratch.get(i + schedule.execution_steps) {
                    Some(old) => {
                        let w = mask_weight(
                            i,
                            schedule.delay_steps,
                            schedule.execution_steps,
                            schedule.horizon,
                        );
                        Point::from(old.coords * w + fresh.coords * (1.0 - w))
                    }
                    None => *fresh,
                },
            )
            .collect();
        let start = schedule.delay_steps.min(points.len() - 1);
        // The points are finite and bounded in number, so this cannot be refused.
        self.intent = Intent::new(now, *pose, &points[start..], &self.config).ok();
        self.chunk = Some(Chunk {
            anchor: packet.anchor,
            arrival_pose: *pose,
            points,
        });
    }
}

impl Method for RtcStitching {
    fn name(&self) -> &str {
        self.name
    }

    fn reset(&mut self, context: &MethodContext) {
        self.reference_speed_mps = super::max_speed_mps(&context.chassis).max(1e-3);
        self.chunk = None;
        self.intent = None;
        self.current_pose = Pose::identity();
    }

    fn tick(&mut self, input: &TickInput<'_>) -> Option<Subgoal> {
        self.current_pose = input.odometry.pose;
        for packet in input.arrivals {
            self.stitch(input.now, &input.odometry.pose, packet);
        }
        let lookahead = self
            .intent
            .as_mut()?
            .lookahead(&self.current_pose, self.config.spacing_m);
        let target = lookahead.points[PURE_PURSUIT_LOOKAHEAD_INDEX];
        Some(Subgoal {
            dx_m: target.x,
            dy_m: target.y,
        })
    }

    fn executed_intent(&self, out: &mut Vec<Point>) {
        out.clear();
        if let Some(intent) = &self.intent {
            out.extend(intent.reprojected(&self.current_pose));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::method::Odometry;
    use asyncshield_core::controller::{Chassis, Twist, UnicycleLimits};
    use asyncshield_core::math::pose;
    use asyncshield_core::scan::LaserScan;

    #[test]
    fn mask_weights_match_rtc_formula() {
        // H = 10, s = 3, d = 2; reference values computed independently (Python, math.exp).
        let expected = [
            1.0,
            1.0,
            0.630_948_053_915_162_2,
            0.367_706_090_800_639_4,
            0.188_770_334_399_072_8,
            0.076_745_738_782_730_17,
            0.017_591_255_972_668_34,
            0.0,
            0.0,
            0.0,
        ];
        for (i, w) in expected.iter().enumerate() {
            assert!(
                (mask_weight(i, 2, 3, 10) - w).abs() < 1e-12,
                "i = {i}: {} vs {w}",
                mask_weight(i, 2, 3, 10)
            );
        }
        // The weights never increase along the chunk.
        let weights: Vec<f64> = (0..10).map(|i| mask_weight(i, 4, 1, 10)).collect();
        assert!(weights.windows(2).all(|w| w[0] >= w[1]), "{weights:?}");
        // No overlap: only the frozen prefix.
        assert_eq!(
            (0..6).map(|i| mask_weight(i, 3, 8, 10)).collect::<Vec<_>>(),
            [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]
        );
    }

    fn context() -> MethodContext {
        MethodContext {
            chassis: Chassis::Unicycle(UnicycleLimits {
                max_speed_mps: 1.0,
                ..UnicycleLimits::default()
            }),
            control_period_s: 0.05,
            robot_radius_m: 0.3,
            vla_period_s: 1.0 / 3.0,
        }
    }

    fn tick(rtc: &mut RtcStitching, now_ms: i64, arrivals: &[WaypointPacket]) -> Option<Subgoal> {
        let ranges = [f32::INFINITY; 4];
        let scan = LaserScan {
            angle_min_rad: 0.0,
            angle_max_rad: 3.0,
            angle_increment_rad: 1.0,
            range_min_m: 0.1,
            range_max_m: 5.0,
            ranges: &ranges,
            mount: Pose::identity(),
        };
        let odometry = Odometry {
            stamp: Stamp(now_ms * 1_000_000),
            pose: pose(0.0, 0.0, 0.0),
            twist: Twist::default(),
        };
        rtc.tick(&TickInput {
            now: odometry.stamp,
            odometry: &odometry,
            scan: &scan,
            arrivals,
        })
    }

    fn straight(anchor_ms: i64, y_m: f64) -> WaypointPacket {
        WaypointPacket {
            id: 0,
            anchor: Stamp(anchor_ms * 1_000_000),
            waypoints: (1..=10).map(|i| Point::new(0.25 * i as f64, y_m)).collect(),
        }
    }

    #[test]
    fn delay_skip_comes_from_stamps_not_ticks() {
        // Δt = 0.25 m / 1 m/s = 0.25 s. Both packets arrive on the very first tick after their capture tick
        // count would suggest nothing elapsed; only the stamps differ.
        for (anchor_ms, arrival_ms, skipped) in [(1000, 1000, 0), (1000, 1500, 2), (1000, 1760, 3)]
        {
            let mut rtc = RtcStitching::new("rtc");
            rtc.reset(&context());
            tick(&mut rtc, arrival_ms, &[straight(anchor_ms, 0.0)]).unwrap();
            let mut path = Vec::new();
            rtc.executed_intent(&mut path);
            // The robot origin, then the chunk from waypoint `skipped` on.
            assert_eq!(
                path.len(),
                1 + 10 - skipped,
                "arrival {arrival_ms}: {path:?}"
            );
            assert!(
                (path[1].x - 0.25 * (skipped + 1) as f64).abs() < 1e-12,
                "{path:?}"
            );
        }
        let schedule = Schedule::from_stamps(
            Stamp(1000 * 1_000_000),
            Stamp(1500 * 1_000_000),
            Stamp(500 * 1_000_000),
            0.25,
            10,
        );
        assert_eq!(
            schedule,
            Schedule {
                delay_steps: 2,
                execution_steps: 2,
                horizon: 10
            }
        );
    }

    #[test]
    fn new_chunk_is_blended_with_the_previous_remainder() {
        let mut rtc = RtcStitching::new("rtc");
        rtc.reset(&context());
        tick(&mut rtc, 0, &[straight(0, 0.0)]);
        // Second chunk 1 m to the left, t_a 0.5 s later (s = 2), arriving 0.5 s after capture (d = 2).
        tick(&mut rtc, 1000, &[straight(500, 1.0)]);
        let chunk = rtc.chunk.as_ref().unwrap();
        for (i, p) in chunk.points.iter().enumerate() {
            let w = mask_weight(i, 2, 2, 10);
            // Previous waypoint i + 2 is at x = 0.25·(i + 3), y = 0 (the robot has not moved).
            let expected_x = if i + 2 < 10 {
                w * 0.25 * (i + 3) as f64 + (1.0 - w) * 0.25 * (i + 1) as f64
            } else {
                0.25 * (i + 1) as f64
            };
            let expected_y = if i + 2 < 10 { 1.0 - w } else { 1.0 };
            assert!(
                (p.x - expected_x).abs() < 1e-12 && (p.y - expected_y).abs() < 1e-12,
                "{i}: {p:?}"
            );
        }
        // An older packet arriving late does not replace the executed chunk.
        tick(&mut rtc, 1100, &[straight(100, -5.0)]);
        assert_eq!(rtc.chunk.as_ref().unwrap().anchor, Stamp(500 * 1_000_000));
    }
}
