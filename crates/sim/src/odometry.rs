//! Each robot's wheel odometry: the true change of its pose over a tick, measured with
//! the errors a real odometer has (see `[odometry]` in `scenarios/README.md`).
//!
//! The measured distance is the true one times `1 + scale_error + N(0, distance_sigma)`,
//! the measured turn is the true one times `1 + N(0, rotation_sigma)` plus
//! `yaw_drift · dt`; the direction of the translation in the body frame is kept. Draws
//! come from the robot's own odometry stream, two per tick, so a run replays bit for bit.
//! With every parameter zero (the default) the odometry is the exact ground-truth change
//! and nothing is drawn.

use formation_core::association::EgoMotion;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::scenario::OdometrySpec;

/// One robot's odometer.
pub struct Odometer {
    spec: OdometrySpec,
    rng: ChaCha8Rng,
}

impl Odometer {
    /// An odometer with its own random stream.
    pub fn new(spec: &OdometrySpec, rng: ChaCha8Rng) -> Self {
        Self {
            spec: spec.clone(),
            rng,
        }
    }

    /// What the odometer reports for a true motion `truth` over a tick of `dt` s.
    pub fn measure(&mut self, truth: EgoMotion, dt: f64) -> EgoMotion {
        if self.spec.is_exact() {
            return truth;
        }
        let s = &self.spec;
        let n_distance: f64 = StandardNormal.sample(&mut self.rng);
        let n_rotation: f64 = StandardNormal.sample(&mut self.rng);
        EgoMotion {
            translation: truth.translation * (1.0 + s.scale_error + s.distance_sigma * n_distance),
            rotation: truth.rotation * (1.0 + s.rotation_sigma * n_rotation) + s.yaw_drift * dt,
        }
    }
}
