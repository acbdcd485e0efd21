//! Turret orientation from relative measurements only (no compass, no shared clock).
//!
//! - **Defensive**: each turret faces away from the formation centre the robot estimates
//!   in its own frame (the centroid of itself and the neighbours it has named).
//! - **Offensive**: turrets agree on one direction by consensus *on the circle*: robot i
//!   turns at `k Σ_j sin(ψ_j − ψ_i)`, where ψ is a turret's world heading. Robot i never
//!   knows ψ_i, but it knows ψ_j − ψ_i: the relative heading of the hulls follows from
//!   the bearings both ends measured, θ_j − θ_i = β_ij − β_ji + π (DESIGN.md fact 5),
//!   and each robot radios its own turret-to-hull angle τ. So
//!   ψ_j − ψ_i = (β_ij − β_ji + π) + τ_j − τ_i. Coupling through the sine, never through
//!   averaged angles, is what makes {170°, −170°} agree on 180° (fact 7).
//!
//! Every angle in radians; "in body" means relative to the robot's own hull axis.

use nalgebra::Vector2;

use crate::FormationError;

/// What turrets do.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum TurretMode {
    /// Turrets are not driven.
    #[default]
    Hold,
    /// Face away from the locally estimated formation centre.
    Defensive,
    /// Agree on one direction by consensus.
    Offensive,
}

/// Turret control settings.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct TurretParams {
    /// Mode.
    pub mode: TurretMode,
    /// Proportional / consensus gain, 1/s.
    pub gain: f64,
    /// Slew limit, rad/s.
    pub max_rate: f64,
}

impl Default for TurretParams {
    fn default() -> Self {
        Self {
            mode: TurretMode::Hold,
            gain: 1.0,
            max_rate: 1.0,
        }
    }
}

impl TurretParams {
    /// Check every field, naming the first bad one.
    pub fn validate(&self) -> Result<(), FormationError> {
        crate::law::positive("turret.gain", self.gain)?;
        crate::law::positive("turret.max_rate", self.max_rate)
    }
}

/// Wrap an angle to (−π, π].
pub fn wrap(a: f64) -> f64 {
    let w = (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if w <= -std::f64::consts::PI {
        w + std::f64::consts::TAU
    } else {
        w
    }
}

/// θ_j − θ_i from the bearing of j measured by i (`bearing_ij`, in i's body frame) and the
/// bearing of i measured by j (`bearing_ji`, in j's body frame).
pub fn relative_heading(bearing_ij: f64, bearing_ji: f64) -> f64 {
    wrap(bearing_ij - bearing_ji + std::f64::consts::PI)
}

/// Turret angle (in body) facing away from the centroid of the robot (at the origin) and
/// `neighbours_in_body`; `None` when there is no neighbour or the robot is at the centre.
pub fn defensive_target(neighbours_in_body: &[Vector2<f64>]) -> Option<f64> {
    if neighbours_in_body.is_empty() {
        return None;
    }
    let centre =
        neighbours_in_body.iter().sum::<Vector2<f64>>() / (neighbours_in_body.len() + 1) as f64;
    (centre.norm() > 1e-9).then(|| (-centre.y).atan2(-centre.x))
}

/// Consensus rate of robot i's turret: `gain · Σ_j sin(ψ_j − ψ_i)`, given for each
/// neighbour `(θ_j − θ_i, τ_j)` and the robot's own `τ_i`.
pub fn consensus_rate(own_turret_in_body: f64, neighbours: &[(f64, f64)], gain: f64) -> f64 {
    gain * neighbours
        .iter()
        .map(|&(dtheta, tau_j)| (dtheta + tau_j - own_turret_in_body).sin())
        .sum::<f64>()
}

/// Rate that turns the turret from `current` to `target` (both in body), limited.
pub fn track(target: f64, current: f64, gain: f64, max_rate: f64) -> f64 {
    (gain * wrap(target - current)).clamp(-max_rate, max_rate)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// Two turrets at 170° and −170° (world), hulls aligned: the consensus turns them
    /// towards each other across ±180°, i.e. they agree on 180°, not 0°.
    #[test]
    fn headings_170_and_minus_170_agree_on_180() {
        let (mut a, mut b) = (170f64.to_radians(), (-170f64).to_radians());
        let dt = 0.05;
        for _ in 0..2000 {
            let ra = consensus_rate(a, &[(0.0, b)], 1.0);
            let rb = consensus_rate(b, &[(0.0, a)], 1.0);
            a = wrap(a + dt * ra);
            b = wrap(b + dt * rb);
        }
        assert!(
            wrap(a - PI).abs() < 1e-3 && wrap(b - PI).abs() < 1e-3,
            "{a} {b}"
        );
    }

    #[test]
    fn relative_heading_from_bearings() {
        // i at origin heading 0, j at (10, 0) heading 90°: i sees j at bearing 0; j sees i
        // at world direction 180°, i.e. at bearing 180° − 90° = 90° in its frame.
        assert!((relative_heading(0.0, PI / 2.0) - PI / 2.0).abs() < 1e-12);
    }

    #[test]
    fn defensive_target_faces_away_from_the_centre() {
        // Neighbours ahead and to the left: the centre is ahead-left, face behind-right.
        let t = defensive_target(&[
            Vector2::new(8.0, 0.0),
            Vector2::new(0.0, 8.0),
            Vector2::new(8.0, 8.0),
        ])
        .unwrap();
        assert!((t - (-3.0 * PI / 4.0)).abs() < 1e-12);
        assert_eq!(defensive_target(&[]), None);
    }
}
