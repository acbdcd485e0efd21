//! Ray-cast lidar with parry, against the *other* hulls only.
//!
//! Broad phase: each other hull's bounding circle covers an angular sector as seen from
//! the sensor; only beams inside some sector are cast (with parry's exact ray–cuboid
//! test, against just the hulls whose sector holds the beam). Beams outside every sector
//! cannot hit and return "no return" without a cast. The robot's own hull is never in
//! the candidate list. Noise (Gaussian σ), bias and dropout are drawn from the robot's own
//! seeded stream in beam order, for every beam that hits, so a run replays bit for bit.

use formation_core::perception::LidarScan;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rapier2d::prelude::*;

use crate::scenario::LidarSpec;
use crate::world::{Pose2D, World};

/// One robot's lidar.
pub struct Lidar {
    spec: LidarSpec,
    rng: ChaCha8Rng,
    noise: Normal<f64>,
}

/// Counters of the work a scan did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ScanStats {
    /// Beams in the scan.
    pub beams: u64,
    /// Ray casts actually performed (beams × candidate hulls inside sectors).
    pub rays_cast: u64,
}

impl Lidar {
    /// A lidar with its own random stream.
    pub fn new(spec: &LidarSpec, rng: ChaCha8Rng) -> Self {
        let noise = Normal::new(0.0, spec.noise_sigma.max(0.0))
            .unwrap_or_else(|_| Normal::new(0.0, 0.0).expect("σ = 0 is valid"));
        Self {
            spec: spec.clone(),
            rng,
            noise,
        }
    }

    /// Angle increment, rad.
    pub fn increment(&self) -> f64 {
        let full = (self.spec.fov - std::f64::consts::TAU).abs() < 1e-9;
        if full || self.spec.beams < 2 {
            self.spec.fov / self.spec.beams as f64
        } else {
            self.spec.fov / (self.spec.beams - 1) as f64
        }
    }

    /// The scan of a destroyed tank's lidar: every beam without a return, nothing cast.
    pub fn silent(&self) -> LidarScan {
        LidarScan {
            angle_min: -self.spec.fov / 2.0,
            angle_increment: self.increment(),
            range_max: self.spec.range_max,
            ranges: vec![f64::INFINITY; self.spec.beams],
        }
    }

    /// Scan from robot `me` at `pose` in `world`.
    pub fn scan(&mut self, world: &World, me: usize, pose: &Pose2D) -> (LidarScan, ScanStats) {
        let (sin, cos) = pose.heading.sin_cos();
        let origin = (
            pose.x + cos * self.spec.mount_x - sin * self.spec.mount_y,
            pose.y + sin * self.spec.mount_x + cos * self.spec.mount_y,
        );
        let angle_min = -self.spec.fov / 2.0;
        let increment = self.increment();
        let beams = self.spec.beams;
        // Sectors [lo, hi] in sensor angles (relative to angle_min, unwrapped) per hull.
        let mut candidates: Vec<(f64, f64, &dyn Shape, Pose)> = Vec::new();
        for (j, (shape, hull_pose)) in world.collider_shape_poses().enumerate() {
            if j == me {
                continue;
            }
            let dx = hull_pose.translation.x as f64 - origin.0;
            let dy = hull_pose.translation.y as f64 - origin.1;
            let dist = dx.hypot(dy);
            let radius = shape.compute_local_bounding_sphere().radius() as f64;
            if dist - radius > self.spec.range_max {
                continue;
            }
            let half = if dist <= radius {
                std::f64::consts::PI
            } else {
                (radius / dist).asin()
            };
            let bearing = dy.atan2(dx) - pose.heading;
            candidates.push((bearing - half, bearing + half, shape, hull_pose));
        }
        let mut ranges = vec![f64::INFINITY; beams];
        let mut stats = ScanStats {
            beams: beams as u64,
            rays_cast: 0,
        };
        let origin_v = Vector::new(origin.0 as f32, origin.1 as f32);
        let full_circle = (self.spec.fov - std::f64::consts::TAU).abs() < 1e-9;
        // Cast each candidate's sector: beam indices k with lo ≤ angle_min + k·inc ≤ hi
        // (modulo 2π on a full circle), keeping the nearest hit per beam. A partial field
        // of view covers part of (−π, π]: the sector's bearing (atan2 − heading, anywhere
        // in (−3π, 3π)) is brought into that turn first, and a sector that crosses ±π is
        // tried a turn either side too, so a hull in view is never culled.
        let turns: &[f64] = if full_circle {
            &[0.0]
        } else {
            &[-std::f64::consts::TAU, 0.0, std::f64::consts::TAU]
        };
        let sectors = candidates.iter().flat_map(|&(lo, hi, shape, hull_pose)| {
            let centre = 0.5 * (lo + hi);
            let shift = if full_circle {
                0.0
            } else {
                crate::world::wrap_angle(centre) - centre
            };
            turns
                .iter()
                .map(move |turn| (lo + shift + turn, hi + shift + turn, shape, hull_pose))
        });
        for (lo, hi, shape, hull_pose) in sectors {
            let first = ((lo - angle_min) / increment).ceil() as i64;
            let last = ((hi - angle_min) / increment).floor() as i64;
            if !full_circle && (last < 0 || first >= beams as i64) {
                continue;
            }
            for k in first..=last {
                let k = if full_circle {
                    k.rem_euclid(beams as i64) as usize
                } else if k < 0 || k >= beams as i64 {
                    continue;
                } else {
                    k as usize
                };
                let world_angle = pose.heading + angle_min + k as f64 * increment;
                let ray = Ray::new(
                    origin_v,
                    Vector::new(world_angle.cos() as f32, world_angle.sin() as f32),
                );
                stats.rays_cast += 1;
                if let Some(t) = shape.cast_ray(&hull_pose, &ray, self.spec.range_max as f32, true)
                {
                    ranges[k] = ranges[k].min(t as f64);
                }
            }
        }
        // Noise and dropout, in beam order, only for beams that hit: the same seed gives
        // the same geometry, so the stream stays in step on replay, and misses cost nothing.
        for range in ranges.iter_mut().filter(|r| r.is_finite()) {
            let dropped = self.rng.random::<f64>() < self.spec.dropout;
            let r = *range + self.noise.sample(&mut self.rng) + self.spec.bias;
            *range = if !dropped && r > 0.0 && r <= self.spec.range_max {
                r
            } else {
                f64::INFINITY
            };
        }
        let scan = LidarScan {
            angle_min,
            angle_increment: increment,
            range_max: self.spec.range_max,
            ranges,
        };
        (scan, stats)
    }
}
