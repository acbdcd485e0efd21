//! Moving the formation as one body: advance along its own forward axis and turn about
//! its centre, with no clock, compass or GPS.
//!
//! Every robot already knows the formation's pose in its own body frame: the rotation of
//! the shape it fits to what it sees (complete graphs, [`super::aligned`]) or of the
//! common frame its team agreed on (sparse graphs, [`super::frame`]), and where that fit
//! puts the shape's centre. An order to move gives every robot the same body velocity of
//! the formation, a forward speed `advance` along the shape's +y axis (the front of every
//! built-in shape: the wedge's apex, the grid's first row) and a turn rate ω about its
//! centre; each robot adds its own share of that rigid motion, `advance · R ŷ + ω × (p_i
//! − c)`, to the law's correction toward its slot. Robots whose fits agree therefore move
//! alike, and the law only corrects what the motion does not carry.
//!
//! The commanded speed and turn rate are reached gradually ([`ADVANCE_ACCEL`],
//! [`TURN_ACCEL`]): all robots receive an order on the same tick and ramp alike, and a
//! tracked hull has time to swing onto its new course before the team is moving fast.

use nalgebra::Vector2;

/// The formation's pose as one robot estimates it, in its body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FormationPose {
    /// Rotation from the formation's frame (the shape's unit coordinates) to the body
    /// frame, as (cos, sin).
    pub rotation: (f64, f64),
    /// The shape's centre (the centroid of its vertices), m.
    pub centre_in_body: Vector2<f64>,
}

impl FormationPose {
    /// The pose implied by my slot: the shape rotated by `rotation` with my vertex at
    /// `slot_in_body` (`my_vertex` is my vertex relative to the shape's centre, m).
    pub fn from_slot(
        rotation: (f64, f64),
        slot_in_body: Vector2<f64>,
        my_vertex: Vector2<f64>,
    ) -> Self {
        Self {
            rotation,
            centre_in_body: slot_in_body - rotate(rotation, my_vertex),
        }
    }

    /// The formation's forward axis (its shape's +y) in the body frame, unit length.
    pub fn forward_in_body(&self) -> Vector2<f64> {
        rotate(self.rotation, Vector2::new(0.0, 1.0))
    }
}

/// Speed change of the formation's advance per second, m/s² (a tenth of the braking the
/// barrier assumes: 10 s from rest to 1 m/s).
pub const ADVANCE_ACCEL: f64 = 0.1;

/// Change of the formation's turn rate per second, rad/s².
pub const TURN_ACCEL: f64 = 0.01;

/// The rigid motion a robot is executing: the order's, reached at the ramp limits.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Motion {
    /// Forward speed of the formation, m/s (negative: it backs).
    pub advance: f64,
    /// Turn rate of the formation about its centre, rad/s (counter-clockwise positive).
    pub turn_rate: f64,
}

impl Motion {
    /// One tick of `period_s` toward the commanded motion.
    pub fn ramp_toward(&mut self, commanded: Motion, period_s: f64) {
        let step = |now: f64, goal: f64, rate: f64| {
            let limit = rate * period_s;
            if (goal - now).abs() <= limit {
                goal
            } else {
                now + limit.copysign(goal - now)
            }
        };
        self.advance = step(self.advance, commanded.advance, ADVANCE_ACCEL);
        self.turn_rate = step(self.turn_rate, commanded.turn_rate, TURN_ACCEL);
    }

    /// Whether nothing moves.
    pub fn is_still(&self) -> bool {
        self.advance == 0.0 && self.turn_rate == 0.0
    }

    /// My body-frame velocity as a point of the formation moving with `self`: the
    /// advance along its forward axis plus ω × (0 − centre) (I stand at my origin).
    pub fn velocity_in_body(&self, pose: &FormationPose) -> Vector2<f64> {
        let c = pose.centre_in_body;
        self.advance * pose.forward_in_body() + self.turn_rate * Vector2::new(c.y, -c.x)
    }
}

fn rotate((c, s): (f64, f64), q: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(c * q.x - s * q.y, s * q.x + c * q.y)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_robot_ahead_of_the_centre_moves_forward_and_sideways_in_a_turn() {
        // The formation turned by 90°: its forward axis is my −x. I stand 5 m along its
        // forward axis from the centre, so the centre is 5 m along my +x.
        let a = std::f64::consts::FRAC_PI_2;
        let pose = FormationPose::from_slot(
            (a.cos(), a.sin()),
            Vector2::zeros(),
            Vector2::new(0.0, 5.0),
        );
        assert!((pose.centre_in_body - Vector2::new(5.0, 0.0)).norm() < 1e-12);
        let m = Motion {
            advance: 1.0,
            turn_rate: 0.1,
        };
        let v = m.velocity_in_body(&pose);
        // Advance: 1 m/s along −x. Turning counter-clockwise about a centre at +x, I
        // move along −y at ω r = 0.5 m/s.
        assert!((v - Vector2::new(-1.0, -0.5)).norm() < 1e-12, "{v:?}");
    }

    #[test]
    fn the_ramp_reaches_the_order_at_its_rate_and_stops_there() {
        let mut m = Motion::default();
        let goal = Motion {
            advance: 1.0,
            turn_rate: -0.05,
        };
        for _ in 0..100 {
            m.ramp_toward(goal, 0.05);
        }
        // 5 s at 0.1 m/s² and 0.01 rad/s²: half the speed, the whole turn rate.
        assert!((m.advance - 0.5).abs() < 1e-9 && (m.turn_rate + 0.05).abs() < 1e-12);
        for _ in 0..200 {
            m.ramp_toward(goal, 0.05);
        }
        assert_eq!(m, goal);
    }
}
