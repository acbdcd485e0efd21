//! From a body-frame velocity to what a tracked vehicle can do.
//!
//! A tank cannot move sideways: it drives along its hull axis and turns. The helper turns
//! toward the commanded direction (or away from it, driving backwards, when that is the
//! shorter turn) and drives at the velocity's projection on the hull axis, so that it
//! turns on the spot when the command is side-on.

use nalgebra::Vector2;

use crate::FormationError;

/// A drive command in the body frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct DriveCommand {
    /// Speed along the hull's x axis, m/s (negative = reversing).
    pub forward: f64,
    /// Speed along the hull's y axis, m/s. Always 0 for a tracked vehicle.
    pub lateral: f64,
    /// Yaw rate, rad/s, counter-clockwise positive.
    pub yaw_rate: f64,
}

impl DriveCommand {
    /// Stand still.
    pub const STOP: DriveCommand = DriveCommand {
        forward: 0.0,
        lateral: 0.0,
        yaw_rate: 0.0,
    };

    /// A holonomic (point-robot) command: the velocity itself, no turning.
    pub fn holonomic(v_in_body: Vector2<f64>) -> Self {
        Self {
            forward: v_in_body.x,
            lateral: v_in_body.y,
            yaw_rate: 0.0,
        }
    }
}

/// Limits of a tracked drive. All SI.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct DriveLimits {
    /// |forward speed| limit, m/s.
    pub max_speed: f64,
    /// |yaw rate| limit, rad/s.
    pub max_yaw_rate: f64,
    /// Yaw rate per radian of heading error, 1/s.
    pub heading_gain: f64,
    /// Below this commanded speed the yaw rate shrinks in proportion, m/s, so that a
    /// noise-level command does not spin the hull back and forth.
    pub turn_speed: f64,
}

impl Default for DriveLimits {
    fn default() -> Self {
        Self {
            max_speed: 2.0,
            max_yaw_rate: 1.0,
            heading_gain: 2.0,
            turn_speed: 0.3,
        }
    }
}

impl DriveLimits {
    /// Check every field, naming the first bad one.
    pub fn validate(&self) -> Result<(), FormationError> {
        super::positive("drive.max_speed", self.max_speed)?;
        super::positive("drive.max_yaw_rate", self.max_yaw_rate)?;
        super::positive("drive.heading_gain", self.heading_gain)?;
        super::non_negative("drive.turn_speed", self.turn_speed)
    }

    /// Yaw rate that turns the hull's forward axis toward `direction_in_body` (any
    /// length), at the heading gain and within the yaw limit, whatever the speed.
    pub fn yaw_toward(&self, direction_in_body: Vector2<f64>) -> f64 {
        let error = direction_in_body.y.atan2(direction_in_body.x);
        (self.heading_gain * error).clamp(-self.max_yaw_rate, self.max_yaw_rate)
    }

    /// Tracked-vehicle command for a desired body-frame velocity (m/s).
    pub fn tracked(&self, v_in_body: Vector2<f64>) -> DriveCommand {
        let speed = v_in_body.norm();
        if speed < 1e-9 {
            return DriveCommand::STOP;
        }
        let bearing = v_in_body.y.atan2(v_in_body.x);
        let turn_scale = if self.turn_speed > 0.0 {
            (speed / self.turn_speed).min(1.0)
        } else {
            1.0
        };
        // Turn toward the nearer of the hull's two axis directions: reversing is cheaper
        // than a half turn.
        let heading_error = if bearing > std::f64::consts::FRAC_PI_2 {
            bearing - std::f64::consts::PI
        } else if bearing < -std::f64::consts::FRAC_PI_2 {
            bearing + std::f64::consts::PI
        } else {
            bearing
        };
        DriveCommand {
            forward: (speed * bearing.cos()).clamp(-self.max_speed, self.max_speed),
            lateral: 0.0,
            yaw_rate: (self.heading_gain * heading_error * turn_scale)
                .clamp(-self.max_yaw_rate, self.max_yaw_rate),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn side_on_command_turns_on_the_spot_and_behind_reverses() {
        let d = DriveLimits::default();
        let side = d.tracked(Vector2::new(0.0, 1.0));
        assert!(side.forward.abs() < 1e-12 && side.yaw_rate > 0.0);
        let behind = d.tracked(Vector2::new(-1.0, 0.1));
        assert!(behind.forward < 0.0);
        // Reversing toward the left-rear means turning the nose right.
        assert!(behind.yaw_rate < 0.0);
        let fast = d.tracked(Vector2::new(100.0, 0.0));
        assert_eq!(fast.forward, d.max_speed);
        assert_eq!(d.tracked(Vector2::zeros()), DriveCommand::STOP);
    }
}
