//! Ground-truth judgement of orders to move (`advance`, `patrol_rate` in `[[schedule]]`):
//! did the team keep its shape while it moved, and did it go where it was told?
//!
//! From the first order that moves the team to the end of the run, every tick's largest
//! relative distance error is counted in a fixed histogram (memory does not grow with
//! the run), the path of the live tanks' centroid is summed, and so is the team's turn:
//! per tick, the rotation that best aligns the previous positions to the current ones
//! (2-D Kabsch about their centroids), so turns of any size add up.
//!
//! Under an order to advance on the target, the judgement is whether the team got there:
//! its centre within [`TARGET_REACH_M`] of the stand-off distance from the target's true
//! centre and its front (the shape's +y, placed on the live tanks by a Kabsch fit) within
//! [`TARGET_FACING_DEG`] of facing it, held for [`TARGET_HOLD_S`].

use formation_core::nalgebra::Vector2;
use formation_core::{
    Formation,
    law::motion::{Motion, MotionControl},
    robot::Order,
    target::ApproachOrder,
};
use serde::Serialize;

/// Histogram bin width of the relative distance error.
const BIN: f64 = 1e-4;
/// Bins; errors beyond `BINS × BIN` (50 % of S) share the last one.
const BINS: usize = 5000;

/// Largest shortfall of the path against the commanded one for an order carried out.
pub const PATH_TOLERANCE_REL: f64 = 0.1;
/// Largest difference between the team's turn and the commanded one, degrees.
pub const TURN_TOLERANCE_DEG: f64 = 10.0;
/// Largest distance of the team's centre from its stand-off distance, m.
pub const TARGET_REACH_M: f64 = 2.0;
/// Largest angle between the team's front and the target, degrees.
pub const TARGET_FACING_DEG: f64 = 5.0;
/// How long both must hold, s.
pub const TARGET_HOLD_S: f64 = 5.0;

/// How the team moved under its orders to move.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MotionSummary {
    /// Simulated time of the first order that moves the team, s.
    pub from_s: f64,
    /// 99th percentile, over the ticks from `from_s` on, of the tick's largest
    /// |d − d*| / S (the formation judged as for convergence).
    pub max_error_rel_p99: f64,
    /// The largest of them.
    pub max_error_rel_max: f64,
    /// Length of the path of the live tanks' centroid from `from_s` on, m.
    pub path_m: f64,
    /// The path the orders ask for: ∫ |advance| dt, m, with the advance as each robot
    /// executes it (`formation_core::law::motion::MotionControl`: the turn onto the
    /// direction of travel, then the ramp).
    pub commanded_path_m: f64,
    /// The team's net turn from `from_s` on, degrees (counter-clockwise positive).
    pub turned_deg: f64,
    /// The turn the orders ask for: ∫ patrol_rate dt, degrees, ramped likewise.
    pub commanded_turn_deg: f64,
    /// Whether the last order to move was an advance on the target.
    pub on_target: bool,
    /// Under an order to advance on the target: when the team reached it (the first
    /// tick of the held window), s; None if it never did.
    pub target_reached_s: Option<f64>,
    /// At the last tick: the team centre's distance from the target, m (None: no target).
    pub target_distance_m: Option<f64>,
    /// At the last tick: the angle between the team's front and the target, degrees.
    pub target_off_front_deg: Option<f64>,
    /// Under an order to advance on the target: it was reached. Otherwise: shape kept
    /// (`max_error_rel_p99` below the convergence threshold), path at least
    /// (1 − [`PATH_TOLERANCE_REL`]) of the commanded one, turn within
    /// [`TURN_TOLERANCE_DEG`] of it.
    pub carried_out: bool,
}

/// Watches the team from its first order to move on.
#[derive(Debug, Clone)]
pub struct MotionWatch {
    from_tick: Option<u64>,
    commanded: Motion,
    executed: MotionControl,
    histogram: Vec<u32>,
    ticks: u64,
    worst: f64,
    previous: Vec<Vector2<f64>>,
    path_m: f64,
    turned_rad: f64,
    commanded_path_m: f64,
    commanded_turn_rad: f64,
    approach: Option<ApproachOrder>,
    reach_window_start: Option<u64>,
    reached_tick: Option<u64>,
    last_target: Option<(f64, f64)>,
    now_tick: u64,
}

impl Default for MotionWatch {
    fn default() -> Self {
        Self {
            from_tick: None,
            commanded: Motion::default(),
            executed: MotionControl::default(),
            histogram: Vec::new(),
            ticks: 0,
            worst: 0.0,
            previous: Vec::new(),
            path_m: 0.0,
            turned_rad: 0.0,
            commanded_path_m: 0.0,
            commanded_turn_rad: 0.0,
            approach: None,
            reach_window_start: None,
            reached_tick: None,
            last_target: None,
            now_tick: 0,
        }
    }
}

impl MotionWatch {
    /// An order sent at `tick`.
    pub fn order(&mut self, tick: u64, order: &Order) {
        self.commanded = Motion {
            advance: order.advance,
            turn_rate: order.patrol_rate,
        };
        self.approach = order.approach;
        let moves = order.advance != 0.0 || order.patrol_rate != 0.0 || order.approach.is_some();
        if self.from_tick.is_none() && moves {
            self.from_tick = Some(tick);
            self.histogram = vec![0; BINS];
        }
    }

    /// One tick `tick`: the live tanks' positions (in a fixed order while none is
    /// destroyed) and the tick's largest relative distance error.
    pub fn tick(&mut self, tick: u64, live: &[Vector2<f64>], max_error_rel: f64, dt: f64) {
        self.now_tick = tick;
        if self.from_tick.is_none() {
            return;
        }
        let bin = if max_error_rel.is_finite() {
            ((max_error_rel / BIN) as usize).min(BINS - 1)
        } else {
            BINS - 1
        };
        self.histogram[bin] += 1;
        self.ticks += 1;
        self.worst = self.worst.max(max_error_rel);
        // A destruction changes who is live: start the path and turn afresh from here.
        if self.previous.len() == live.len() && !live.is_empty() {
            let (a, b) = (centroid(&self.previous), centroid(live));
            self.path_m += (b - a).norm();
            let (mut dot, mut cross) = (0.0f64, 0.0f64);
            for (p, q) in self.previous.iter().zip(live) {
                let (p, q) = (p - a, q - b);
                dot += p.dot(&q);
                cross += p.perp(&q);
            }
            self.turned_rad += cross.atan2(dot);
        }
        self.previous.clear();
        self.previous.extend_from_slice(live);
        // The robots update their motion at the start of the tick they receive the order.
        self.executed.update(self.commanded, dt);
        self.commanded_path_m += self.executed.now.advance.abs() * dt;
        self.commanded_turn_rad += self.executed.now.turn_rate * dt;
    }

    /// The same tick seen against the target: its true centre, and the live tanks' ids
    /// and positions under `formation` (their vertices give the team's front).
    pub fn target(
        &mut self,
        target: Vector2<f64>,
        formation: &Formation,
        live: &[(usize, Vector2<f64>)],
        dt: f64,
    ) {
        let Some(front) = front_of(formation, live) else {
            return;
        };
        let centre = live.iter().map(|(_, p)| p).sum::<Vector2<f64>>() / live.len() as f64;
        let to_target = target - centre;
        let distance = to_target.norm();
        let off = front
            .perp(&to_target)
            .atan2(front.dot(&to_target))
            .abs()
            .to_degrees();
        self.last_target = Some((distance, off));
        let Some(order) = self.approach.filter(|_| self.from_tick.is_some()) else {
            return;
        };
        let there =
            (distance - order.stand_off).abs() <= TARGET_REACH_M && off <= TARGET_FACING_DEG;
        if !there {
            self.reach_window_start = None;
            return;
        }
        let start = *self.reach_window_start.get_or_insert(self.now_tick);
        let held = (self.now_tick + 1 - start) as f64 * dt >= TARGET_HOLD_S - 1e-9;
        if held && self.reached_tick.is_none() {
            self.reached_tick = Some(start);
        }
    }

    /// The judgement, with the run's convergence threshold; None when no order moved the
    /// team.
    pub fn summary(&self, dt: f64, threshold_rel: f64) -> Option<MotionSummary> {
        let from = self.from_tick?;
        let p99 = self.percentile(0.99);
        let turned_deg = self.turned_rad.to_degrees();
        let commanded_turn_deg = self.commanded_turn_rad.to_degrees();
        Some(MotionSummary {
            from_s: from as f64 * dt,
            max_error_rel_p99: p99,
            max_error_rel_max: self.worst,
            path_m: self.path_m,
            commanded_path_m: self.commanded_path_m,
            turned_deg,
            commanded_turn_deg,
            on_target: self.approach.is_some(),
            target_reached_s: self.reached_tick.map(|t| t as f64 * dt),
            target_distance_m: self.last_target.map(|(d, _)| d),
            target_off_front_deg: self.last_target.map(|(_, a)| a),
            carried_out: if self.approach.is_some() {
                self.reached_tick.is_some()
            } else {
                p99 < threshold_rel
                    && self.path_m >= (1.0 - PATH_TOLERANCE_REL) * self.commanded_path_m
                    && (turned_deg - commanded_turn_deg).abs() <= TURN_TOLERANCE_DEG
            },
        })
    }

    /// The upper edge of the bin holding the `p` quantile of the ticks' errors.
    fn percentile(&self, p: f64) -> f64 {
        if self.ticks == 0 {
            return 0.0;
        }
        let rank = (p * self.ticks as f64).ceil().max(1.0) as u64;
        let mut seen = 0u64;
        for (k, &count) in self.histogram.iter().enumerate() {
            seen += u64::from(count);
            if seen >= rank {
                return if k + 1 == BINS {
                    self.worst
                } else {
                    (k + 1) as f64 * BIN
                };
            }
        }
        self.worst
    }
}

/// The team's front in the world: the shape's +y rotated by the best fit (2-D Kabsch) of
/// the live tanks' vertices onto their positions; None for fewer than two tanks.
fn front_of(formation: &Formation, live: &[(usize, Vector2<f64>)]) -> Option<Vector2<f64>> {
    let pairs: Vec<(Vector2<f64>, Vector2<f64>)> = live
        .iter()
        .filter_map(|&(id, p)| formation.target_position(id).map(|q| (q, p)))
        .collect();
    if pairs.len() < 2 {
        return None;
    }
    let n = pairs.len() as f64;
    let qm = pairs.iter().map(|(q, _)| q).sum::<Vector2<f64>>() / n;
    let pm = pairs.iter().map(|(_, p)| p).sum::<Vector2<f64>>() / n;
    let (mut dot, mut cross) = (0.0f64, 0.0f64);
    for (q, p) in &pairs {
        dot += (q - qm).dot(&(p - pm));
        cross += (q - qm).perp(&(p - pm));
    }
    let angle = cross.atan2(dot);
    Some(Vector2::new(-angle.sin(), angle.cos()))
}

fn centroid(points: &[Vector2<f64>]) -> Vector2<f64> {
    points.iter().sum::<Vector2<f64>>() / points.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use formation_core::{Formation, orientation::TurretMode};

    fn order(advance: f64, patrol_rate: f64) -> Order {
        Order {
            formation: Formation::defensive(8.0).unwrap(),
            patrol_rate,
            advance,
            approach: None,
            turret: TurretMode::Hold,
        }
    }

    #[test]
    fn a_square_that_moves_as_its_robots_are_told_carries_out_its_orders() {
        let dt = 0.05;
        let square = [(-4.0, -4.0), (4.0, -4.0), (4.0, 4.0), (-4.0, 4.0)];
        let mut watch = MotionWatch::default();
        let mut told = MotionControl::default();
        let (mut ordered, mut centre, mut heading) = (order(1.0, 0.0), Vector2::zeros(), 0.0f64);
        watch.order(0, &ordered);
        // 100 s ahead, then a turn at π/200 rad/s to the end (90° once ramped).
        for tick in 0..4100u64 {
            if tick == 2000 {
                ordered = order(1.0, std::f64::consts::PI / 200.0);
                watch.order(tick, &ordered);
            }
            let (s, c) = heading.sin_cos();
            let live: Vec<Vector2<f64>> = square
                .iter()
                .map(|&(x, y)| centre + Vector2::new(c * x - s * y, s * x + c * y))
                .collect();
            watch.tick(tick, &live, 0.00105, dt);
            told.update(
                Motion {
                    advance: ordered.advance,
                    turn_rate: ordered.patrol_rate,
                },
                dt,
            );
            centre += Vector2::new(c, s) * told.now.advance * dt;
            heading += told.now.turn_rate * dt;
        }
        let m = watch.summary(dt, 0.02).unwrap();
        assert!(m.carried_out, "{m:?}");
        assert!((m.turned_deg - m.commanded_turn_deg).abs() < 0.1, "{m:?}");
        assert!((m.path_m - m.commanded_path_m).abs() < 0.1, "{m:?}");
        assert!((m.max_error_rel_p99 - 0.0011).abs() < 1e-9, "{m:?}");
    }

    #[test]
    fn a_team_that_stands_still_has_not_advanced() {
        let mut watch = MotionWatch::default();
        watch.order(0, &order(1.0, 0.0));
        let still = [Vector2::new(0.0, 0.0), Vector2::new(8.0, 0.0)];
        for tick in 0..400 {
            watch.tick(tick, &still, 0.0, 0.05);
        }
        // 5 s turning onto the course, 10 s of ramp (5 m), 5 s at 1 m/s.
        let m = watch.summary(0.05, 0.02).unwrap();
        assert!(!m.carried_out && m.path_m == 0.0, "{m:?}");
        assert!((m.commanded_path_m - 10.0).abs() < 0.1, "{m:?}");
    }

    #[test]
    fn a_team_at_the_stand_off_facing_the_target_for_5_s_has_reached_it() {
        let square = Formation::defensive(8.0).unwrap();
        let on_target = |off_deg: f64| {
            let mut watch = MotionWatch::default();
            watch.order(
                0,
                &Order {
                    approach: Some(ApproachOrder {
                        stand_off: 20.0,
                        speed: 1.0,
                    }),
                    ..order(0.0, 0.0)
                },
            );
            // The square's front (+y) turned by `off_deg` from the target at (0, 20.5).
            let a = off_deg.to_radians();
            let live: Vec<(usize, Vector2<f64>)> = square
                .target_positions()
                .iter()
                .enumerate()
                .map(|(i, q)| {
                    (
                        i,
                        Vector2::new(a.cos() * q.x - a.sin() * q.y, a.sin() * q.x + a.cos() * q.y),
                    )
                })
                .collect();
            let points: Vec<Vector2<f64>> = live.iter().map(|(_, p)| *p).collect();
            for tick in 0..120 {
                watch.tick(tick, &points, 0.0, 0.05);
                watch.target(Vector2::new(0.0, 20.5), &square, &live, 0.05);
            }
            watch.summary(0.05, 0.02).unwrap()
        };
        let m = on_target(3.0);
        assert!(m.carried_out && m.target_reached_s == Some(0.0), "{m:?}");
        assert!((m.target_distance_m.unwrap() - 20.5).abs() < 1e-9, "{m:?}");
        assert!(
            (m.target_off_front_deg.unwrap() - 3.0).abs() < 1e-6,
            "{m:?}"
        );
        let m = on_target(8.0);
        assert!(!m.carried_out && m.target_reached_s.is_none(), "{m:?}");
    }

    #[test]
    fn no_order_to_move_no_judgement() {
        let mut watch = MotionWatch::default();
        watch.order(0, &order(0.0, 0.0));
        watch.tick(1, &[Vector2::zeros()], 0.5, 0.05);
        assert_eq!(watch.summary(0.05, 0.02), None);
    }
}
