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
//! [`TURN_ACCEL`]): all robots receive an order on the same tick and ramp alike. A team
//! that sets off from rest first spends [`ALIGN_S`] turning every hull onto the direction
//! of travel (counted on each robot's own ticks from the order, so all start together):
//! a tracked hull standing side-on cannot move along the formation's axis until it has
//! turned, and the others would leave it behind.

use nalgebra::Vector2;

use crate::association::EgoMotion;

/// The formation's pose as one robot estimates it, in its body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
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

    /// Where the pose puts a vertex (relative to the shape's centre, m), body frame.
    pub fn vertex_in_body(&self, vertex: Vector2<f64>) -> Vector2<f64> {
        self.centre_in_body + rotate(self.rotation, vertex)
    }

    /// The formation's forward axis (its shape's +y) in the body frame, unit length.
    pub fn forward_in_body(&self) -> Vector2<f64> {
        rotate(self.rotation, Vector2::new(0.0, 1.0))
    }

    /// Where this pose stands a tick of `dt` s later, the formation having moved with
    /// `motion` and the robot by `ego` (its odometry over that tick), in the new body
    /// frame: dead reckoning of the formation by one robot that has lost sight of it.
    pub fn predicted(&self, ego: EgoMotion, motion: Motion, dt: f64) -> FormationPose {
        let centre = self.centre_in_body + motion.advance * dt * self.forward_in_body();
        let (c, s) = self.rotation;
        let angle = s.atan2(c) + motion.turn_rate * dt - ego.rotation;
        FormationPose {
            rotation: (angle.cos(), angle.sin()),
            centre_in_body: ego.apply(centre),
        }
    }
}

/// Speed change of the formation's advance per second, m/s² (a tenth of the braking the
/// barrier assumes: 10 s from rest to 1 m/s).
pub const ADVANCE_ACCEL: f64 = 0.1;

/// Change of the formation's turn rate per second, rad/s².
pub const TURN_ACCEL: f64 = 0.01;

/// How long a team setting off from rest turns its hulls onto the direction of travel
/// before it advances, s (a half turn at the default 1 rad/s yaw limit takes 3.1 s).
pub const ALIGN_S: f64 = 5.0;

/// A rigid motion of the formation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Motion {
    /// Forward speed of the formation, m/s (negative: it backs).
    pub advance: f64,
    /// Turn rate of the formation about its centre, rad/s (counter-clockwise positive).
    pub turn_rate: f64,
}

impl Motion {
    /// Whether nothing moves.
    pub fn is_still(&self) -> bool {
        self.advance == 0.0 && self.turn_rate == 0.0
    }

    /// My body-frame velocity as a point of the formation moving with `self`: the
    /// advance along its forward axis plus ω × (0 − centre) (I stand at my origin).
    /// Linear in `self`, so it also turns rates of change into an acceleration.
    pub fn velocity_in_body(&self, pose: &FormationPose) -> Vector2<f64> {
        let c = pose.centre_in_body;
        self.advance * pose.forward_in_body() + self.turn_rate * Vector2::new(c.y, -c.x)
    }
}

/// The motion a robot executes: the ordered one, reached at the ramp limits, after the
/// hulls have turned onto the direction of travel when the team sets off from rest.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotionControl {
    /// What it executes this tick.
    pub now: Motion,
    /// How fast `now` changes, per second (the ramp's rates over the last tick).
    pub change: Motion,
    /// Ticks of turning onto the direction of travel still to go.
    aligning: u32,
    /// Whether the current motion has had its turn onto the direction of travel.
    aligned: bool,
    /// The motion last commanded.
    commanded: Motion,
}

impl MotionControl {
    /// One tick of `period_s` toward the `commanded` motion.
    pub fn update(&mut self, commanded: Motion, period_s: f64) {
        if commanded.is_still() && self.now.is_still() {
            self.aligned = false;
            self.aligning = 0;
        } else if !self.aligned && self.now.is_still() {
            self.aligned = true;
            self.aligning = (ALIGN_S / period_s).ceil() as u32;
        }
        self.commanded = commanded;
        let step = |now: f64, goal: f64, rate: f64| {
            let limit = rate * period_s;
            if (goal - now).abs() <= limit {
                goal
            } else {
                now + limit.copysign(goal - now)
            }
        };
        let before = self.now;
        if self.aligning > 0 {
            self.aligning -= 1;
        } else {
            self.now.advance = step(self.now.advance, commanded.advance, ADVANCE_ACCEL);
            self.now.turn_rate = step(self.now.turn_rate, commanded.turn_rate, TURN_ACCEL);
        }
        self.change = Motion {
            advance: (self.now.advance - before.advance) / period_s,
            turn_rate: (self.now.turn_rate - before.turn_rate) / period_s,
        };
    }

    /// How fast my direction of travel turns in the world, rad/s: the formation's turn
    /// plus the turn of my share of the motion while the ramp changes it (as a turn
    /// starts, a robot far from the centre swings from the forward axis toward the
    /// tangent). A tracked hull that is fed this forward does not lag its course; one
    /// that is not lags by rate / heading gain, a lateral error that grows with its
    /// distance from the centre.
    pub fn course_rate(&self, pose: &FormationPose) -> f64 {
        let v = self.now.velocity_in_body(pose);
        let dv = self.change.velocity_in_body(pose);
        let speed2 = v.norm_squared();
        let swing = if speed2 > 1e-6 {
            v.perp(&dv) / speed2
        } else {
            0.0
        };
        self.now.turn_rate + swing
    }

    /// While the hulls turn onto the direction of travel: that direction, in the body
    /// frame (my share of the commanded motion: along the forward axis for an advance,
    /// the tangent for a turn in place).
    pub fn aligning_toward(&self, pose: &FormationPose) -> Option<Vector2<f64>> {
        let course = self.commanded.velocity_in_body(pose);
        (self.aligning > 0 && course.norm() > 1e-9).then_some(course)
    }
}

/// `q` turned by the rotation (cos, sin).
pub(crate) fn rotate((c, s): (f64, f64), q: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(c * q.x - s * q.y, s * q.x + c * q.y)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_predicted_pose_follows_the_formations_motion_in_the_robots_moving_frame() {
        // The formation 10 m ahead, facing the body's +x (forward axis +y turned by -90°).
        let pose = FormationPose {
            rotation: (0.0, -1.0),
            centre_in_body: Vector2::new(10.0, 0.0),
        };
        // It advances 1 m/s for 1 s while the robot stands still: 11 m ahead.
        let still = EgoMotion::default();
        let advancing = Motion {
            advance: 1.0,
            turn_rate: 0.0,
        };
        let p = pose.predicted(still, advancing, 1.0);
        assert!((p.centre_in_body - Vector2::new(11.0, 0.0)).norm() < 1e-12);
        // The robot drives 1 m forward and turns 90° left: the centre, 10 m ahead in
        // the old frame, stands 10 m to its right, and the forward axis is the new -y.
        let ego = EgoMotion {
            translation: Vector2::new(1.0, 0.0),
            rotation: std::f64::consts::FRAC_PI_2,
        };
        let p = pose.predicted(ego, advancing, 1.0);
        assert!(
            (p.centre_in_body - Vector2::new(0.0, -10.0)).norm() < 1e-12,
            "{p:?}"
        );
        assert!((p.forward_in_body() - Vector2::new(0.0, -1.0)).norm() < 1e-12);
        // A turn of the formation turns its axes.
        let turning = Motion {
            advance: 0.0,
            turn_rate: std::f64::consts::FRAC_PI_2,
        };
        let p = pose.predicted(still, turning, 1.0);
        assert!(
            (p.forward_in_body() - Vector2::new(0.0, 1.0)).norm() < 1e-12,
            "{p:?}"
        );
    }

    #[test]
    fn a_robot_ahead_of_the_centre_moves_forward_and_sideways_in_a_turn() {
        // The formation turned by 90°: its forward axis is my −x. I stand 5 m along its
        // forward axis from the centre, so the centre is 5 m along my +x.
        let a = std::f64::consts::FRAC_PI_2;
        let pose =
            FormationPose::from_slot((a.cos(), a.sin()), Vector2::zeros(), Vector2::new(0.0, 5.0));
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
    fn setting_off_it_aligns_then_ramps_at_its_rate_and_stops_at_the_order() {
        let mut m = MotionControl::default();
        let goal = Motion {
            advance: 1.0,
            turn_rate: -0.05,
        };
        let pose = FormationPose {
            rotation: (1.0, 0.0),
            centre_in_body: Vector2::zeros(),
        };
        let ticks = |s: f64| (s / 0.05f64).round() as usize;
        for _ in 0..ticks(ALIGN_S) {
            m.update(goal, 0.05);
            assert_eq!(m.now, Motion::default());
        }
        assert_eq!(m.now.turn_rate, 0.0);
        assert!(m.aligning_toward(&pose).is_none());
        for _ in 0..ticks(5.0) {
            m.update(goal, 0.05);
        }
        // 5 s at 0.1 m/s² and 0.01 rad/s²: half the speed, the whole turn rate.
        assert!((m.now.advance - 0.5).abs() < 1e-9, "{m:?}");
        assert!((m.now.turn_rate + 0.05).abs() < 1e-12);
        for _ in 0..ticks(10.0) {
            m.update(goal, 0.05);
        }
        assert_eq!(m.now, goal);
        // Already moving: a new speed is ramped to at once, with no second alignment.
        m.update(
            Motion {
                advance: 0.5,
                turn_rate: 0.0,
            },
            0.05,
        );
        assert!(m.now.advance < 1.0 && m.aligning_toward(&pose).is_none());
    }

    #[test]
    fn as_a_turn_starts_a_robot_ahead_of_the_centre_swings_toward_the_tangent() {
        // The centre is 10 m to my right (I am on the left flank), advancing at 1 m/s.
        let pose = FormationPose {
            rotation: (0.0, -1.0),
            centre_in_body: Vector2::new(0.0, -10.0),
        };
        // Forward axis: +y rotated by −90° is +x, my own forward.
        assert!((pose.forward_in_body() - Vector2::new(1.0, 0.0)).norm() < 1e-12);
        let mut m = MotionControl {
            now: Motion {
                advance: 1.0,
                turn_rate: 0.0,
            },
            ..Default::default()
        };
        m.update(
            Motion {
                advance: 1.0,
                turn_rate: 0.05,
            },
            0.05,
        );
        // ω ramps at 0.01 rad/s². On the inner flank of a left turn I only slow down:
        // my velocity keeps its direction.
        assert!(
            m.course_rate(&pose).abs() < 1e-3,
            "{}",
            m.course_rate(&pose)
        );
        // Now the centre is behind me: a left turn swings me to the left.
        let behind = FormationPose {
            rotation: (0.0, -1.0),
            centre_in_body: Vector2::new(-10.0, 0.0),
        };
        let rate = m.course_rate(&behind);
        // v = (1, ω r) with ω = 0.0005, r = 10; dv/dt = (0, 0.01 · 10): swing ≈ 0.1 rad/s.
        assert!(
            (rate - (0.0005 + 0.1 / (1.0 + 0.005f64.powi(2)))).abs() < 1e-9,
            "{rate}"
        );
    }

    #[test]
    fn while_aligning_a_team_to_back_faces_its_back_and_one_to_turn_the_tangent() {
        let mut m = MotionControl::default();
        m.update(
            Motion {
                advance: -1.0,
                turn_rate: 0.0,
            },
            0.05,
        );
        let pose = FormationPose {
            rotation: (1.0, 0.0),
            centre_in_body: Vector2::new(-5.0, 0.0),
        };
        assert_eq!(m.aligning_toward(&pose), Some(Vector2::new(0.0, -1.0)));
        // Turning in place about a centre 5 m behind me: my course is to my left.
        let mut m = MotionControl::default();
        m.update(
            Motion {
                advance: 0.0,
                turn_rate: 0.1,
            },
            0.05,
        );
        let course = m.aligning_toward(&pose).unwrap();
        assert!(course.x.abs() < 1e-12 && course.y > 0.0, "{course:?}");
        assert_eq!(m.now, Motion::default());
    }
}
