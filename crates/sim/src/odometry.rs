//! Each robot's wheel odometry: the true change of its pose over a tick, measured with
//! the errors a real odometer has (see `[odometry]` in `scenarios/README.md`).
//!
//! Each robot has its own constant errors, drawn once when its odometer is made: a
//! distance error `scale = scale_error + N(0, scale_error_sigma)` (a drawn one kept within
//! ±0.49) and
//! a gyro bias `bias = yaw_drift + N(0, yaw_drift_sigma)`. Each tick the measured distance
//! is the true one times `1 + scale + N(0, distance_sigma)`, the measured turn is the true
//! one times `1 + N(0, rotation_sigma)` plus `bias · dt`; the direction of the translation
//! in the body frame is kept. Draws come from the robot's own odometry stream (two when
//! it is made, two per tick), so a run replays bit for bit. The default errors are a
//! tracked vehicle's (`OdometrySpec::default`); with every parameter zero the odometry is
//! the exact ground-truth change and nothing is drawn.

use formation_core::association::EgoMotion;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::scenario::OdometrySpec;

/// One robot's odometer.
pub struct Odometer {
    spec: OdometrySpec,
    /// This robot's constant distance error, fraction.
    scale: f64,
    /// This robot's gyro bias, rad/s.
    bias: f64,
    rng: ChaCha8Rng,
}

impl Odometer {
    /// An odometer with its own random stream and its own constant errors drawn from it.
    pub fn new(spec: &OdometrySpec, mut rng: ChaCha8Rng) -> Self {
        let (mut scale, mut bias) = (spec.scale_error, spec.yaw_drift);
        if !spec.is_exact() {
            let n_scale: f64 = StandardNormal.sample(&mut rng);
            let n_bias: f64 = StandardNormal.sample(&mut rng);
            if spec.scale_error_sigma > 0.0 {
                scale = (scale + spec.scale_error_sigma * n_scale).clamp(-0.49, 0.49);
            }
            bias += spec.yaw_drift_sigma * n_bias;
        }
        Self {
            spec: spec.clone(),
            scale,
            bias,
            rng,
        }
    }

    /// This robot's constant errors: (distance error as a fraction, gyro bias in rad/s).
    pub fn constant_errors(&self) -> (f64, f64) {
        (self.scale, self.bias)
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
            translation: truth.translation * (1.0 + self.scale + s.distance_sigma * n_distance),
            rotation: truth.rotation * (1.0 + s.rotation_sigma * n_rotation) + self.bias * dt,
        }
    }
}
