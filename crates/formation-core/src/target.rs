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
//! **Advancing on it** ([`approach`]): the formation turns toward the target at a rate
//! proportional to the target's bearing off its forward axis and advances at a speed
//! proportional to how far its centre is from the stand-off distance, slowed while it is
//! not facing the target; the result is an order to move ([`Motion`]), executed with the
//! same ramps as any other. Every robot computes it from its own estimates, which agree to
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
}

/// Ticks an estimate is kept without news (10 s at 20 Hz).
pub const TARGET_MEMORY_TICKS: u32 = 200;

/// One robot's estimate of the target.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TargetEstimate {
    /// Target in my body frame and the estimate's age, ticks.
    known: Option<(Vector2<f64>, u32)>,
}

impl TargetEstimate {
    /// One tick: carry the estimate along by my odometry, then take the youngest of it,
    /// my own sighting (`seen_in_body`) and the peers' reports (read through my fit
    /// `pose`; without a fit they cannot be read).
    pub fn update(
        &mut self,
        ego: EgoMotion,
        seen_in_body: Option<Vector2<f64>>,
        reports: &[&PeerReport],
        pose: Option<&FormationPose>,
    ) {
        self.known = self
            .known
            .map(|(p, age)| (ego.apply(p), age.saturating_add(1)))
            .filter(|(_, age)| *age <= TARGET_MEMORY_TICKS);
        if let Some(p) = seen_in_body {
            self.known = Some((p, 0));
            return;
        }
        let Some(pose) = pose else {
            return;
        };
        for report in reports {
            let Some(t) = report.target else {
                continue;
            };
            let age = t.age_ticks.saturating_add(1);
            let finite = t.in_formation.iter().all(|x| x.is_finite());
            if finite && self.known.is_none_or(|(_, mine)| age < mine) {
                let q = Vector2::new(t.in_formation[0], t.in_formation[1]);
                self.known = Some((pose.to_body(q), age));
            }
        }
    }

    /// The target in my body frame, if I know of it.
    pub fn in_body(&self) -> Option<Vector2<f64>> {
        self.known.map(|(p, _)| p)
    }

    /// What I radio: my estimate in the formation frame (None without a fit or an
    /// estimate).
    pub fn report(&self, pose: Option<&FormationPose>) -> Option<TargetReport> {
        let (p, age) = self.known?;
        let q = pose?.to_formation(p);
        Some(TargetReport {
            in_formation: [q.x, q.y],
            age_ticks: age,
        })
    }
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
pub fn approach(
    order: &ApproachOrder,
    pose: &FormationPose,
    target_in_body: Vector2<f64>,
    radius: f64,
) -> Motion {
    let t = pose.to_formation(target_in_body);
    // Bearing off the forward axis (+y), counter-clockwise positive.
    let bearing = (-t.x).atan2(t.y);
    let max_turn = MAX_TURN_RATE.min(0.8 / radius.max(1e-9));
    let turn_rate = (TURN_GAIN * bearing).clamp(-max_turn, max_turn);
    let facing = bearing.cos().max(0.0);
    let advance =
        (ADVANCE_GAIN * (t.norm() - order.stand_off)).clamp(-order.speed, order.speed) * facing;
    Motion { advance, turn_rate }
}

impl FormationPose {
    /// A point of the formation frame (m from its centre) in my body frame.
    pub fn to_body(&self, q: Vector2<f64>) -> Vector2<f64> {
        let (c, s) = self.rotation;
        self.centre_in_body + Vector2::new(c * q.x - s * q.y, s * q.x + c * q.y)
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
        );
        let report = PeerReport {
            target: seer.report(Some(&pose_i)),
            ..PeerReport::default()
        };
        let mut other = TargetEstimate::default();
        other.update(EgoMotion::default(), None, &[&report], Some(&pose_j));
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
            }),
            ..PeerReport::default()
        };
        let young = PeerReport {
            target: Some(TargetReport {
                in_formation: [0.0, 20.0],
                age_ticks: 3,
            }),
            ..PeerReport::default()
        };
        e.update(EgoMotion::default(), None, &[&old, &young], Some(&p));
        assert_eq!(e.in_body(), Some(Vector2::new(0.0, 20.0)));
        for _ in 0..=TARGET_MEMORY_TICKS {
            e.update(EgoMotion::default(), None, &[], Some(&p));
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
        let m = approach(&order, &p, Vector2::new(0.0, 100.0), 6.0);
        assert!((m.advance - 1.0).abs() < 1e-12 && m.turn_rate.abs() < 1e-12);
        // To the left (the shape's +x is its right): turn counter-clockwise, and do not
        // advance while side-on.
        let m = approach(&order, &p, Vector2::new(-100.0, 0.0), 6.0);
        assert!(m.turn_rate > 0.0 && m.advance.abs() < 1e-9, "{m:?}");
        // At the stand-off, facing it: nothing to do.
        let m = approach(&order, &p, Vector2::new(0.0, 20.0), 6.0);
        assert!(m.advance.abs() < 1e-12 && m.turn_rate.abs() < 1e-12);
        // A wide formation turns slower: 0.8 m/s at its outer vertex.
        let m = approach(&order, &p, Vector2::new(100.0, 0.0), 16.0);
        assert!((m.turn_rate + 0.05).abs() < 1e-12, "{m:?}");
    }
}
