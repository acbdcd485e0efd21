//! A target the team knows of, and the order to advance on it.
//!
//! **What each robot knows.** A robot that sees the target with its own lidar knows where
//! it is in its body frame. Peers that do not see it learn it from the radio: every report
//! carries the sender's estimate in the *formation's* frame (relative to the formation's
//! centre, along its axes, [`TargetReport`]), which every robot can read back into its own
//! body frame through its own fit of the formation ([`FormationPose`]), so no pairwise
//! relative heading, compass or shared clock is needed. Estimates carry an age in ticks
//! (0: seen this tick; a relayed one is one tick older per hop and per tick it waited), and
//! a robot keeps the youngest; between updates it carries its estimate along by its own
//! odometry (the target is assumed still over that time) and forgets it after
//! [`TARGET_MEMORY_TICKS`].
//!
//! **Its motion.** A robot that sees the target filters its own sightings (an alpha-beta
//! tracker in its body frame, its own motion removed by odometry) for the target's
//! velocity over the ground; once settled (2 s of sightings) it uses the mean of that
//! velocity and those radioed by the peers that see the target themselves, and radios
//! the mean along the formation's axes with the position; robots that do not see the
//! target take the youngest one heard.
//!
//! **Advancing on it** ([`approach`]): the formation turns toward the target at a rate
//! proportional to the target's bearing off its forward axis and advances at a speed
//! proportional to how far its centre is from the stand-off distance, slowed while it is
//! not facing the target; a target moving faster than [`STILL_BELOW`] is fed forward (the
//! rate its motion swings the bearing and opens the range); the result is an order to
//! move ([`Motion`]), executed with the same ramps as any other. Every robot computes it from its own estimates, which agree to
//! the lidar's noise, so all ask for nearly the same motion.

use nalgebra::Vector2;

use crate::{
    association::{EgoMotion, PeerReport},
    law::motion::{FormationPose, Motion},
};

/// A target estimate as radioed: where the sender puts the target in the formation's
/// frame (m, from the formation's centre, along the shape's axes) and how old that is.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TargetReport {
    /// Target position in the formation frame, m.
    pub in_formation: [f64; 2],
    /// Ticks since a robot last saw it (0: the sender sees it now).
    pub age_ticks: u32,
    /// The target's velocity over the ground along the formation's axes, m/s, when the
    /// sender has one (see [`TargetEstimate::velocity_in_body`]).
    #[cfg_attr(feature = "serde", serde(default))]
    pub velocity_in_formation: Option<[f64; 2]>,
}

/// Ticks an estimate is kept without news (180 s at 20 Hz). Long: in a field of
/// obstacles the target can stay hidden from every robot for a minute, and a team that
/// forgot it would stop where it stood, out of sight of it for good (with a memory of
/// 10 s, 9 of 100 `assault` runs ended so, in good shape and 130 m short).
pub const TARGET_MEMORY_TICKS: u32 = 3600;

/// One robot's estimate of the target.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TargetEstimate {
    /// Target in my body frame and the estimate's age, ticks.
    known: Option<(Vector2<f64>, u32)>,
    /// My own sightings, filtered for the target's velocity.
    tracker: Option<Tracker>,
    /// The target's velocity over the ground in my body frame, m/s, and its age, ticks:
    /// once my tracker has settled, the mean of its velocity and the peers' who see the
    /// target ([`mean_with_peers`]), else the youngest a peer radioed.
    velocity: Option<(Vector2<f64>, u32)>,
}

/// An alpha-beta filter of my own sightings of the target, in my body frame: between
/// sightings the target keeps its velocity and my odometry carries the frame.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Tracker {
    position: Vector2<f64>,
    /// Over the ground, in my body frame, m/s.
    velocity: Vector2<f64>,
    /// Sightings since the filter started.
    sightings: u32,
    /// Ticks since the last sighting.
    missed: u32,
}

/// Position gain of the target tracker; the velocity gain is the critically damped
/// alpha² / (2 − alpha): the velocity settles over about 2 s at 20 Hz, and the lidar's
/// centimetres of noise on the target's centre make about a centimetre per second of it.
const TRACKER_ALPHA: f64 = 0.1;

/// Sightings before the tracker's velocity is used (the filter's settling time, 2 s).
const TRACKER_SETTLE: u32 = 40;

/// Ticks without a sighting after which the tracker is dropped (2 s at 20 Hz).
const TRACKER_COAST: u32 = 40;

/// A sighting this far from the tracker's prediction restarts it, m: a jump no target
/// makes in one tick, so another object was taken for it, or it was lost and found.
const TRACKER_RESET: f64 = 2.0;

/// Below this speed, m/s, the target counts as still and the approach has no feedforward
/// (well above the tracker's noise, so that a still target is approached exactly as
/// without a tracker).
pub const STILL_BELOW: f64 = 0.05;

impl Tracker {
    /// One tick of `dt` s: predict by the target's velocity and my `ego` motion, then
    /// correct by `seen` (my body frame), if any.
    fn step(mut self, ego: EgoMotion, seen: Option<Vector2<f64>>, dt: f64) -> Option<Self> {
        self.position = ego.apply(self.position + self.velocity * dt);
        self.velocity = ego.turn(self.velocity);
        let Some(seen) = seen else {
            self.missed += 1;
            return (self.missed <= TRACKER_COAST).then_some(self);
        };
        let residual = seen - self.position;
        if residual.norm() > TRACKER_RESET {
            return Some(Self::start(seen));
        }
        let beta = TRACKER_ALPHA * TRACKER_ALPHA / (2.0 - TRACKER_ALPHA);
        self.position += TRACKER_ALPHA * residual;
        self.velocity += (beta / dt) * residual;
        self.sightings += 1;
        self.missed = 0;
        Some(self)
    }

    fn start(seen: Vector2<f64>) -> Self {
        Self {
            position: seen,
            velocity: Vector2::zeros(),
            sightings: 1,
            missed: 0,
        }
    }
}

impl TargetEstimate {
    /// One tick of `dt` s: carry the estimate along by my odometry, then take the
    /// youngest of it, my own sighting (`seen_in_body`) and the peers' reports (read
    /// through my fit `pose`; without a fit they cannot be read). The velocity: once my
    /// tracker has settled, the mean of its velocity and those of the peers that see the
    /// target, else the youngest radioed. `reports` must be the ones heard this tick,
    /// taken as sent last tick (the default radio delay of one tick): each is taken as
    /// one tick older than it says, and its position read through this tick's pose.
    pub fn update(
        &mut self,
        ego: EgoMotion,
        seen_in_body: Option<Vector2<f64>>,
        reports: &[&PeerReport],
        pose: Option<&FormationPose>,
        dt: f64,
    ) {
        self.update_velocity(ego, seen_in_body, reports, pose, dt);
        let carried = aged(self.known, |p| ego.apply(p));
        self.known = match (seen_in_body, pose) {
            (Some(p), _) => Some((p, 0)),
            (None, Some(pose)) => youngest(carried, reports, |t| {
                let q = finite(t.in_formation)?;
                Some(pose.to_body(q))
            }),
            (None, None) => carried,
        };
    }

    fn update_velocity(
        &mut self,
        ego: EgoMotion,
        seen_in_body: Option<Vector2<f64>>,
        reports: &[&PeerReport],
        pose: Option<&FormationPose>,
        dt: f64,
    ) {
        self.tracker = match self.tracker {
            Some(t) => t.step(ego, seen_in_body, dt),
            None => seen_in_body.map(Tracker::start),
        };
        let carried = aged(self.velocity, |v| ego.turn(v));
        let settled = self.tracker.filter(|t| t.sightings >= TRACKER_SETTLE);
        self.velocity = match (settled, pose) {
            (Some(t), Some(pose)) => Some((mean_with_peers(t.velocity, reports, pose), 0)),
            (Some(t), None) => Some((t.velocity, 0)),
            (None, Some(pose)) => youngest(carried, reports, |t| {
                let v = finite(t.velocity_in_formation?)?;
                Some(pose.vector_to_body(v))
            }),
            (None, None) => carried,
        };
    }

    /// The target's velocity over the ground in my body frame, m/s, if I know it: from
    /// my own sightings once they have settled a tracker, else as a peer radioed it.
    pub fn velocity_in_body(&self) -> Option<Vector2<f64>> {
        self.velocity.map(|(v, _)| v)
    }

    /// The target in my body frame, if I know of it.
    pub fn in_body(&self) -> Option<Vector2<f64>> {
        self.known.map(|(p, _)| p)
    }

    /// What I radio: my estimate in the formation frame (None without a fit or an
    /// estimate).
    pub fn report(&self, pose: Option<&FormationPose>) -> Option<TargetReport> {
        let (p, age) = self.known?;
        let pose = pose?;
        let q = pose.to_formation(p);
        Some(TargetReport {
            in_formation: [q.x, q.y],
            age_ticks: age,
            velocity_in_formation: self.velocity.map(|(v, _)| {
                let v = pose.vector_to_formation(v);
                [v.x, v.y]
            }),
        })
    }
}

/// The mean of my own tracker's velocity (my body frame) and the velocities radioed by
/// the peers that see the target themselves (read through my fit `pose`).
///
/// Each robot's tracker measures the target from its own moving frame, carried by its
/// own odometry: a gyro bias `b` makes a still target at range `r` drift across that frame
/// at `r · b` (0.2 m/s at 100 m for 0.002 rad/s), and each robot's bias is its own. The
/// approach feeds that velocity forward into the formation's turn, so robots with
/// different biases would turn the formation at different rates and bend it. Averaging
/// over the robots that see the target (what they radio is their own average, so this is
/// a consensus) brings their velocities, and the turns they command, together.
fn mean_with_peers(
    mine: Vector2<f64>,
    reports: &[&PeerReport],
    pose: &FormationPose,
) -> Vector2<f64> {
    let (sum, n) = reports
        .iter()
        .filter_map(|r| r.target)
        .filter(|t| t.age_ticks == 0)
        .filter_map(|t| finite(t.velocity_in_formation?))
        .fold((mine, 1.0), |(sum, n), v| {
            (sum + pose.vector_to_body(v), n + 1.0)
        });
    sum / n
}

/// An estimate carried one tick on (`carry`) and one tick older; forgotten after
/// [`TARGET_MEMORY_TICKS`].
fn aged(
    estimate: Option<(Vector2<f64>, u32)>,
    carry: impl Fn(Vector2<f64>) -> Vector2<f64>,
) -> Option<(Vector2<f64>, u32)> {
    estimate
        .map(|(x, age)| (carry(x), age.saturating_add(1)))
        .filter(|(_, age)| *age <= TARGET_MEMORY_TICKS)
}

/// The youngest of `mine` and what the peers radioed (each read into my body frame by
/// `read`, None when it says nothing readable; a radioed estimate is one tick older on
/// arrival). The first of equally young ones wins.
fn youngest(
    mine: Option<(Vector2<f64>, u32)>,
    reports: &[&PeerReport],
    read: impl Fn(&TargetReport) -> Option<Vector2<f64>>,
) -> Option<(Vector2<f64>, u32)> {
    reports
        .iter()
        .filter_map(|r| r.target)
        .fold(mine, |best, t| {
            let age = t.age_ticks.saturating_add(1);
            if best.is_some_and(|(_, b)| age >= b) {
                return best;
            }
            read(&t).map_or(best, |x| Some((x, age)))
        })
}

/// Two finite coordinates as a vector.
fn finite(xy: [f64; 2]) -> Option<Vector2<f64>> {
    xy.iter()
        .all(|x| x.is_finite())
        .then(|| Vector2::new(xy[0], xy[1]))
}

/// The order to advance on the target.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ApproachOrder {
    /// Distance from the target at which the formation's centre stops, m.
    pub stand_off: f64,
    /// Largest advance speed, m/s.
    pub speed: f64,
}

/// Radius of the circle the formation drives while no robot knows where the target is,
/// m (see [`search`]).
pub const SEARCH_RADIUS: f64 = 20.0;

/// The motion under an order to advance on a target that no robot knows of: a circle
/// of [`SEARCH_RADIUS`] to the left at half the order's speed, until one sees the
/// target and radios it. Every robot that knows nothing asks for the same motion. Why
/// move at all: in a field of obstacles the target can be hidden from every robot where
/// the team formed (by ground truth, in 9 of 100 `assault` runs the team never saw it
/// and stood still for good); a few tens of metres aside, the line of sight opens.
pub fn search(order: &ApproachOrder) -> Motion {
    let advance = 0.5 * order.speed;
    Motion {
        advance,
        turn_rate: advance / SEARCH_RADIUS,
    }
}

/// Turn rate per radian of the target's bearing off the formation's forward axis, 1/s.
pub const TURN_GAIN: f64 = 0.1;
/// Advance speed per metre from the stand-off distance, 1/s.
pub const ADVANCE_GAIN: f64 = 0.1;
/// Largest turn rate toward the target, rad/s (also at most 0.8 m/s at the formation's
/// outermost vertex, so that no tank is asked to go faster than its neighbours can follow).
pub const MAX_TURN_RATE: f64 = 0.1;

/// The motion that brings the formation's centre to `order.stand_off` from the target,
/// facing it: for a formation whose outermost vertex is `radius` m from its centre, with
/// the target at `target_in_body` and the formation at `pose` in my body frame.
///
/// A target moving at `target_velocity_in_body` (over the ground, m/s; ignored below
/// [`STILL_BELOW`]) is fed forward: the turn adds the rate at which the target's own
/// motion swings its bearing, and the advance the rate at which it opens the range, so
/// that the formation keeps pace with it instead of trailing by speed / gain.
///
/// With obstacles in the way ([`crate::detour`]), `heading` is the bearing to take off
/// the formation's forward axis instead of the target's.
pub fn approach(
    order: &ApproachOrder,
    pose: &FormationPose,
    target_in_body: Vector2<f64>,
    target_velocity_in_body: Option<Vector2<f64>>,
    radius: f64,
    heading: Option<f64>,
) -> Motion {
    let t = pose.to_formation(target_in_body);
    // Bearing off the forward axis (+y), counter-clockwise positive.
    let bearing = heading.unwrap_or_else(|| target_bearing(t));
    let max_turn = MAX_TURN_RATE.min(0.8 / radius.max(1e-9));
    let facing = bearing.cos().max(0.0);
    let moving = target_velocity_in_body
        .map(|v| pose.vector_to_formation(v))
        .filter(|v| v.norm() >= STILL_BELOW);
    let (turn, advance) = match moving {
        None => (
            TURN_GAIN * bearing,
            ADVANCE_GAIN * (t.norm() - order.stand_off),
        ),
        Some(v) => {
            let range2 = t.norm_squared().max(1e-9);
            // d(bearing)/dt from the target's motion: (t × v) / |t|²; d|t|/dt: v · t̂.
            let bearing_rate = t.perp(&v) / range2;
            let range_rate = v.dot(&t) / range2.sqrt();
            (
                TURN_GAIN * bearing + bearing_rate,
                ADVANCE_GAIN * (t.norm() - order.stand_off) + range_rate,
            )
        }
    };
    let turn_rate = turn.clamp(-max_turn, max_turn);
    let advance = advance.clamp(-order.speed, order.speed) * facing;
    Motion { advance, turn_rate }
}

/// The target's bearing off the formation's forward axis (+y), counter-clockwise
/// positive, rad, for the target at `t` in the formation's frame.
pub fn target_bearing(t: Vector2<f64>) -> f64 {
    (-t.x).atan2(t.y)
}

impl FormationPose {
    /// A point of the formation frame (m from its centre) in my body frame.
    pub fn to_body(&self, q: Vector2<f64>) -> Vector2<f64> {
        let (c, s) = self.rotation;
        self.centre_in_body + Vector2::new(c * q.x - s * q.y, s * q.x + c * q.y)
    }

    /// A vector (not a point) along the formation's axes, seen in my body frame.
    pub fn vector_to_body(&self, v: Vector2<f64>) -> Vector2<f64> {
        let (c, s) = self.rotation;
        Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y)
    }

    /// A vector (not a point) in my body frame, along the formation's axes.
    pub fn vector_to_formation(&self, v: Vector2<f64>) -> Vector2<f64> {
        let (c, s) = self.rotation;
        Vector2::new(c * v.x + s * v.y, -s * v.x + c * v.y)
    }

    /// A point of my body frame in the formation frame.
    pub fn to_formation(&self, p: Vector2<f64>) -> Vector2<f64> {
        let (c, s) = self.rotation;
        let d = p - self.centre_in_body;
        Vector2::new(c * d.x + s * d.y, -s * d.x + c * d.y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation2;

    fn pose(angle: f64, centre: Vector2<f64>) -> FormationPose {
        FormationPose {
            rotation: (angle.cos(), angle.sin()),
            centre_in_body: centre,
        }
    }

    #[test]
    fn a_target_radioed_in_the_formation_frame_lands_where_it_is_for_another_robot() {
        // The world: formation centre at the origin, rotated 0.3 rad; target at (5, 40).
        let (a, target) = (0.3f64, Vector2::new(5.0, 40.0));
        // Robot i at (−4, −4) heading 1.0 rad; robot j at (4, 4) heading −2.0 rad.
        let body =
            |at: Vector2<f64>, heading: f64, p: Vector2<f64>| Rotation2::new(-heading) * (p - at);
        let (pi, hi, pj, hj) = (Vector2::new(-4.0, -4.0), 1.0, Vector2::new(4.0, 4.0), -2.0);
        let pose_i = pose(a - hi, body(pi, hi, Vector2::zeros()));
        let pose_j = pose(a - hj, body(pj, hj, Vector2::zeros()));
        let mut seer = TargetEstimate::default();
        seer.update(
            EgoMotion::default(),
            Some(body(pi, hi, target)),
            &[],
            Some(&pose_i),
            0.05,
        );
        let report = PeerReport {
            target: seer.report(Some(&pose_i)),
            ..PeerReport::default()
        };
        let mut other = TargetEstimate::default();
        other.update(EgoMotion::default(), None, &[&report], Some(&pose_j), 0.05);
        let got = other.in_body().unwrap();
        assert!((got - body(pj, hj, target)).norm() < 1e-9, "{got:?}");
        // Relayed: one tick older than the sighting.
        assert_eq!(other.report(Some(&pose_j)).unwrap().age_ticks, 1);
    }

    #[test]
    fn a_stale_estimate_is_forgotten_and_a_younger_one_wins() {
        let mut e = TargetEstimate::default();
        let p = pose(0.0, Vector2::zeros());
        let old = PeerReport {
            target: Some(TargetReport {
                in_formation: [0.0, 30.0],
                age_ticks: 50,
                velocity_in_formation: None,
            }),
            ..PeerReport::default()
        };
        let young = PeerReport {
            target: Some(TargetReport {
                in_formation: [0.0, 20.0],
                age_ticks: 3,
                velocity_in_formation: None,
            }),
            ..PeerReport::default()
        };
        e.update(EgoMotion::default(), None, &[&old, &young], Some(&p), 0.05);
        assert_eq!(e.in_body(), Some(Vector2::new(0.0, 20.0)));
        for _ in 0..=TARGET_MEMORY_TICKS {
            e.update(EgoMotion::default(), None, &[], Some(&p), 0.05);
        }
        assert_eq!(e.in_body(), None);
    }

    #[test]
    fn the_approach_turns_toward_the_target_and_stops_at_the_stand_off() {
        let order = ApproachOrder {
            stand_off: 20.0,
            speed: 1.0,
        };
        let p = pose(0.0, Vector2::zeros());
        // Dead ahead, far: full speed, no turn.
        let m = approach(&order, &p, Vector2::new(0.0, 100.0), None, 6.0, None);
        assert!((m.advance - 1.0).abs() < 1e-12 && m.turn_rate.abs() < 1e-12);
        // To the left (the shape's +x is its right): turn counter-clockwise, and do not
        // advance while side-on.
        let m = approach(&order, &p, Vector2::new(-100.0, 0.0), None, 6.0, None);
        assert!(m.turn_rate > 0.0 && m.advance.abs() < 1e-9, "{m:?}");
        // At the stand-off, facing it: nothing to do.
        let m = approach(&order, &p, Vector2::new(0.0, 20.0), None, 6.0, None);
        assert!(m.advance.abs() < 1e-12 && m.turn_rate.abs() < 1e-12);
        // A wide formation turns slower: 0.8 m/s at its outer vertex.
        let m = approach(&order, &p, Vector2::new(100.0, 0.0), None, 16.0, None);
        assert!((m.turn_rate + 0.05).abs() < 1e-12, "{m:?}");
    }

    /// A small deterministic noise source (xorshift), ±`amplitude` uniform.
    fn noise(state: &mut u64, amplitude: f64) -> f64 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        amplitude * (2.0 * (*state >> 11) as f64 / (1u64 << 53) as f64 - 1.0)
    }

    /// A robot driving and turning sees a target through 3 cm of noise: its estimate of
    /// the target's velocity over the ground settles on the truth (its own motion
    /// removed by odometry), and a still target stays below the feedforward's threshold.
    #[test]
    fn the_tracker_finds_the_targets_ground_velocity_from_a_moving_robot() {
        let dt = 0.05;
        let ego = EgoMotion {
            translation: Vector2::new(0.04, 0.01),
            rotation: 0.004,
        };
        for truth in [
            Vector2::new(0.0, 0.25),
            Vector2::new(-0.6, 0.3),
            Vector2::zeros(),
        ] {
            let mut rng = 7u64;
            let (mut robot, mut heading) = (Vector2::zeros(), 0.0f64);
            let mut target = Vector2::new(60.0, 20.0);
            let mut e = TargetEstimate::default();
            let mut worst_still = 0.0f64;
            for tick in 0..400 {
                // The robot's motion this tick, in its previous body frame.
                robot += nalgebra::Rotation2::new(heading) * ego.translation;
                heading += ego.rotation;
                target += truth * dt;
                let seen = nalgebra::Rotation2::new(-heading) * (target - robot)
                    + Vector2::new(noise(&mut rng, 0.03), noise(&mut rng, 0.03));
                e.update(ego, Some(seen), &[], None, dt);
                if tick >= 100 {
                    let got = nalgebra::Rotation2::new(heading) * e.velocity_in_body().unwrap();
                    worst_still = worst_still.max((got - truth).norm());
                }
            }
            assert!(
                worst_still < 0.03,
                "truth {truth:?}: off by {worst_still} m/s"
            );
            if truth == Vector2::zeros() {
                assert!(worst_still < STILL_BELOW, "{worst_still}");
            }
        }
    }

    /// Three robots at rest with different gyro biases see a still target 100 m off:
    /// each alone takes it for moving across its frame at about r · b; radioing and
    /// averaging, they agree on its velocity within a third of that spread (the
    /// consensus's fixed point, own sighting weighted as one peer: a quarter for three).
    #[test]
    fn robots_with_different_gyro_biases_agree_on_the_targets_velocity() {
        let dt = 0.05;
        let target = Vector2::new(10.0, 100.0);
        let robots = [
            (Vector2::new(-4.0, 0.0), 0.4, 0.002),
            (Vector2::new(4.0, 0.0), -1.0, -0.002),
            (Vector2::new(0.0, 6.0), 2.0, 0.0005),
        ];
        let body = |k: usize, p: Vector2<f64>| {
            let (at, heading, _) = robots[k];
            Rotation2::new(-heading) * (p - at)
        };
        let poses: Vec<_> = (0..3)
            .map(|k| pose(0.1 - robots[k].1, body(k, Vector2::zeros())))
            .collect();
        let spread = |radio: bool| {
            let mut e = [TargetEstimate::default(); 3];
            let mut rng = 11u64;
            for _ in 0..600 {
                let sent: Vec<PeerReport> = (0..3)
                    .map(|k| PeerReport {
                        target: e[k].report(Some(&poses[k])),
                        ..PeerReport::default()
                    })
                    .collect();
                for k in 0..3 {
                    let ego = EgoMotion {
                        translation: Vector2::zeros(),
                        rotation: robots[k].2 * dt,
                    };
                    let heard: Vec<&PeerReport> = if radio {
                        (0..3).filter(|&j| j != k).map(|j| &sent[j]).collect()
                    } else {
                        Vec::new()
                    };
                    let seen = body(k, target)
                        + Vector2::new(noise(&mut rng, 0.03), noise(&mut rng, 0.03));
                    e[k].update(ego, Some(seen), &heard, Some(&poses[k]), dt);
                }
            }
            // Each robot's velocity over the ground, in the world (its frame is still).
            let v: Vec<_> = (0..3)
                .map(|k| Rotation2::new(robots[k].1) * e[k].velocity_in_body().unwrap())
                .collect();
            (0..3)
                .flat_map(|i| (0..3).map(move |j| (i, j)))
                .map(|(i, j)| (v[i] - v[j]).norm())
                .fold(0.0f64, f64::max)
        };
        let (alone, averaged) = (spread(false), spread(true));
        // Biases 0.004 rad/s apart at 100 m: 0.4 m/s.
        assert!(alone > 0.3, "alone {alone}");
        assert!(averaged < alone / 3.0, "averaged {averaged}, alone {alone}");
    }

    /// A velocity radioed along the formation's axes lands, for a robot that does not
    /// see the target, as the same vector over the ground.
    #[test]
    fn a_radioed_velocity_is_the_same_vector_for_another_robot() {
        let a = 0.3f64;
        let (hi, hj) = (1.0f64, -2.0f64);
        let pose_i = pose(a - hi, Vector2::new(3.0, 1.0));
        let pose_j = pose(a - hj, Vector2::new(-2.0, 5.0));
        let truth = Vector2::new(0.2, -0.1);
        let mut seer = TargetEstimate {
            velocity: Some((nalgebra::Rotation2::new(-hi) * truth, 0)),
            ..TargetEstimate::default()
        };
        seer.known = Some((Vector2::new(0.0, 30.0), 0));
        let report = PeerReport {
            target: seer.report(Some(&pose_i)),
            ..PeerReport::default()
        };
        let mut other = TargetEstimate::default();
        other.update(EgoMotion::default(), None, &[&report], Some(&pose_j), 0.05);
        let got = nalgebra::Rotation2::new(hj) * other.velocity_in_body().unwrap();
        assert!((got - truth).norm() < 1e-12, "{got:?}");
    }

    /// At the stand-off and facing a target that drives across the line of sight, the
    /// approach turns at the rate the target's bearing swings and keeps the range; a
    /// target slower than the threshold changes nothing.
    #[test]
    fn the_approach_feeds_the_targets_motion_forward() {
        let order = ApproachOrder {
            stand_off: 20.0,
            speed: 1.0,
        };
        let p = pose(0.0, Vector2::zeros());
        let ahead = Vector2::new(0.0, 20.0);
        // Drives to the formation's left (−x) at 0.25 m/s: the bearing grows at v / r.
        let m = approach(&order, &p, ahead, Some(Vector2::new(-0.25, 0.0)), 6.0, None);
        assert!((m.turn_rate - 0.25 / 20.0).abs() < 1e-12, "{m:?}");
        assert!(m.advance.abs() < 1e-12, "{m:?}");
        // Drives away: advance at its speed.
        let m = approach(&order, &p, ahead, Some(Vector2::new(0.0, 0.3)), 6.0, None);
        assert!(
            (m.advance - 0.3).abs() < 1e-12 && m.turn_rate.abs() < 1e-12,
            "{m:?}"
        );
        let still = approach(&order, &p, ahead, None, 6.0, None);
        let crawling = approach(&order, &p, ahead, Some(Vector2::new(0.04, 0.0)), 6.0, None);
        assert_eq!(still, crawling);
    }
}
