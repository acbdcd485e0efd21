//! Ray-cast lidar with parry, against the *other* hulls, the obstacles and the target.
//!
//! Broad phase: a [`HullGrid`] of cells as wide as the lidar's reach, built once per tick,
//! hands each scan only the hulls in the 3 × 3 cells around its sensor (work per robot
//! grows with the hulls near it, not with the team); each of those within range covers
//! an angular sector, its bounding circle, as seen from the sensor; only beams inside some
//! sector are cast (with parry's exact ray–cuboid
//! test, against just the hulls whose sector holds the beam). Beams outside every sector
//! cannot hit and return "no return" without a cast. The robot's own hull is never in
//! the candidate list. Obstacles and the target are not in the grid: each is a candidate
//! of every scan, culled by the same sector test (a world has few). Noise (Gaussian σ), bias and dropout are drawn from the robot's own
//! seeded stream in beam order, for every beam that hits, so a run replays bit for bit.

use std::collections::HashMap;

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

/// Hull centres by square grid cell, for the lidars' broad phase.
///
/// Cells are a little wider than `reach`, so every hull centre within `reach` of a point
/// lies in the 3 × 3 cells around that point's cell.
pub struct HullGrid {
    cell: f64,
    cells: HashMap<(i64, i64), Vec<usize>>,
}

impl HullGrid {
    /// The grid of `world`'s hulls for lidars that see hulls whose centre is within
    /// `reach` of the sensor (range plus a hull's bounding radius), m.
    pub fn new(world: &World, reach: f64) -> Self {
        // The margin keeps rounding in the cell index from losing a hull at the edge.
        let cell = (reach * (1.0 + 1e-9) + 1e-6).max(1e-3);
        let mut cells: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
        for (j, (_, pose)) in world.collider_shape_poses().enumerate() {
            let key = cell_of(pose.translation.x as f64, pose.translation.y as f64, cell);
            cells.entry(key).or_default().push(j);
        }
        Self { cell, cells }
    }

    /// The hulls in the 3 × 3 cells around `(x, y)`, in id order, into `out`.
    fn near(&self, x: f64, y: f64, out: &mut Vec<usize>) {
        out.clear();
        let (cx, cy) = cell_of(x, y, self.cell);
        for dx in -1..=1 {
            for dy in -1..=1 {
                if let Some(members) = self
                    .cells
                    .get(&(cx.saturating_add(dx), cy.saturating_add(dy)))
                {
                    out.extend_from_slice(members);
                }
            }
        }
        out.sort_unstable();
    }
}

fn cell_of(x: f64, y: f64, cell: f64) -> (i64, i64) {
    ((x / cell).floor() as i64, (y / cell).floor() as i64)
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

    /// How far from the sensor a hull centre can be and still be seen: the range plus
    /// the largest hull's bounding radius, m (what [`HullGrid::new`] needs).
    pub fn reach(&self, world: &World) -> f64 {
        let radius = world
            .collider_shape_poses()
            .map(|(shape, _)| shape.compute_local_bounding_sphere().radius() as f64)
            .fold(0.0, f64::max);
        self.spec.range_max + radius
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

    /// Scan from robot `me` at `pose` in `world`, every other hull a candidate.
    pub fn scan(&mut self, world: &World, me: usize, pose: &Pose2D) -> (LidarScan, ScanStats) {
        let all: Vec<usize> = (0..world.len()).collect();
        self.scan_among(world, &all, me, pose)
    }

    /// [`Lidar::scan`] with the hulls near the sensor taken from `grid` (built for this
    /// world with at least this lidar's [`Lidar::reach`]): the same scan, for work that
    /// grows with the hulls near the sensor.
    pub fn scan_in(
        &mut self,
        world: &World,
        grid: &HullGrid,
        me: usize,
        pose: &Pose2D,
    ) -> (LidarScan, ScanStats) {
        let (x, y) = self.origin(pose);
        let mut near = Vec::new();
        grid.near(x, y, &mut near);
        self.scan_among(world, &near, me, pose)
    }

    /// The sensor's origin in the world for a hull at `pose`, m.
    fn origin(&self, pose: &Pose2D) -> (f64, f64) {
        let (sin, cos) = pose.heading.sin_cos();
        (
            pose.x + cos * self.spec.mount_x - sin * self.spec.mount_y,
            pose.y + sin * self.spec.mount_x + cos * self.spec.mount_y,
        )
    }

    /// The sector `[lo, hi]` of sensor angles (unwrapped, about the bearing relative to
    /// `heading`) that `shape`'s bounding circle covers as seen from `origin`, or None
    /// when it is out of range.
    fn sector(
        &self,
        origin: (f64, f64),
        heading: f64,
        shape: &dyn Shape,
        at: &Pose,
    ) -> Option<(f64, f64)> {
        let dx = at.translation.x as f64 - origin.0;
        let dy = at.translation.y as f64 - origin.1;
        let dist = dx.hypot(dy);
        let radius = shape.compute_local_bounding_sphere().radius() as f64;
        if dist - radius > self.spec.range_max {
            return None;
        }
        let half = if dist <= radius {
            std::f64::consts::PI
        } else {
            (radius / dist).asin()
        };
        let bearing = dy.atan2(dx) - heading;
        Some((bearing - half, bearing + half))
    }

    /// Scan with `hulls` (ids in increasing order), and every obstacle and the target,
    /// as the only candidates.
    fn scan_among(
        &mut self,
        world: &World,
        hulls: &[usize],
        me: usize,
        pose: &Pose2D,
    ) -> (LidarScan, ScanStats) {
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
        for &j in hulls {
            if j == me {
                continue;
            }
            let Some((shape, hull_pose)) = world.collider_shape_pose(j) else {
                continue;
            };
            if let Some((lo, hi)) = self.sector(origin, pose.heading, shape, &hull_pose) {
                candidates.push((lo, hi, shape, hull_pose));
            }
        }
        // Obstacles and the target: few, so each is tested (none in most scenarios).
        for (shape, thing_pose) in world.thing_shape_poses() {
            if let Some((lo, hi)) = self.sector(origin, pose.heading, shape, &thing_pose) {
                candidates.push((lo, hi, shape, thing_pose));
            }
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
