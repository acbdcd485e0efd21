//! The rapier2d world: one dynamic rigid body with a cuboid hull per tank, zero gravity.
//!
//! The drive is a velocity servo: each tick the commanded forward speed (and lateral speed,
//! for a holonomic robot) is approached at most `max_accel · dt`, the yaw rate is clamped,
//! and the body's velocity is set before rapier steps. Contacts between hulls are real
//! rapier contacts; the world counts every new touching pair and never hides one.
//! Obstacles and the target ([`things`]) are bodies of their own; a hull touching one is
//! a contact too.

use formation_core::law::DriveCommand;
use formation_core::nalgebra::Vector2;
use rapier2d::prelude::*;

use crate::scenario::{DriveKind, DriveSpec, HullSpec};

pub mod things;

/// A tank's ground-truth pose (sim only), world frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose2D {
    /// Position, m.
    pub x: f64,
    /// Position, m.
    pub y: f64,
    /// Heading of the hull's x axis, rad.
    pub heading: f64,
}

impl Pose2D {
    /// Position as a vector.
    pub fn position(&self) -> Vector2<f64> {
        Vector2::new(self.x, self.y)
    }
}

/// Per-tank actuator state.
#[derive(Debug, Clone, Copy, Default)]
struct DriveState {
    forward: f64,
    lateral: f64,
    yaw_rate: f64,
    turret: f64,
}

/// The physical world.
pub struct World {
    physics: PhysicsWorld,
    bodies: Vec<RigidBodyHandle>,
    colliders: Vec<ColliderHandle>,
    drive: Vec<DriveState>,
    spec: DriveSpec,
    hull: HullSpec,
    /// Pairs `(i, j)`, `i < j`, touching after the last step, in increasing order.
    touching: Vec<(usize, usize)>,
    contacts: u64,
    dt: f64,
    /// Tanks destroyed: fixed bodies that no command moves.
    wrecked: Vec<bool>,
    /// Static obstacles and the target (empty without any: nothing else changes).
    things: things::Things,
}

impl World {
    /// A world with one tank per pose.
    pub fn new(poses: &[Pose2D], hull: &HullSpec, drive: &DriveSpec, dt: f64) -> Self {
        let mut physics = PhysicsWorld {
            gravity: Vector::ZERO,
            ..PhysicsWorld::default()
        };
        physics.integration_parameters.dt = dt as f32;
        let mut bodies = Vec::with_capacity(poses.len());
        let mut colliders = Vec::with_capacity(poses.len());
        for p in poses {
            let body = RigidBodyBuilder::dynamic()
                .translation(Vector::new(p.x as f32, p.y as f32))
                .rotation(p.heading as f32)
                .can_sleep(false);
            let collider =
                ColliderBuilder::cuboid((hull.length / 2.0) as f32, (hull.width / 2.0) as f32)
                    .density(1000.0)
                    .friction(0.5)
                    // The tank's id, so a contact pair names its tanks without a search.
                    .user_data(bodies.len() as u128);
            let (b, c) = physics.insert(body, collider);
            bodies.push(b);
            colliders.push(c);
        }
        let n = poses.len();
        Self {
            physics,
            bodies,
            colliders,
            drive: vec![DriveState::default(); n],
            spec: drive.clone(),
            hull: hull.clone(),
            touching: Vec::new(),
            contacts: 0,
            dt,
            wrecked: vec![false; n],
            things: things::Things::default(),
        }
    }

    /// Number of tanks.
    pub fn len(&self) -> usize {
        self.bodies.len()
    }

    /// Whether there are no tanks.
    pub fn is_empty(&self) -> bool {
        self.bodies.is_empty()
    }

    /// Ground-truth pose of tank `i`.
    pub fn pose(&self, i: usize) -> Pose2D {
        let b = &self.physics.bodies[self.bodies[i]];
        let t = b.translation();
        Pose2D {
            x: t.x as f64,
            y: t.y as f64,
            heading: b.rotation().angle() as f64,
        }
    }

    /// All poses.
    pub fn poses(&self) -> Vec<Pose2D> {
        (0..self.len()).map(|i| self.pose(i)).collect()
    }

    /// Turret angle of tank `i` relative to its hull, rad.
    pub fn turret(&self, i: usize) -> f64 {
        self.drive[i].turret
    }

    /// Actual body-frame speeds of tank `i` (forward, lateral, yaw rate).
    pub fn body_velocity(&self, i: usize) -> (f64, f64, f64) {
        let d = self.drive[i];
        (d.forward, d.lateral, d.yaw_rate)
    }

    /// Hull colliders, for the lidar.
    pub(crate) fn collider_shape_poses(&self) -> impl Iterator<Item = (&dyn Shape, Pose)> + '_ {
        self.colliders.iter().map(|&c| {
            let col = &self.physics.colliders[c];
            (col.shape(), *col.position())
        })
    }

    /// Hull collider `j`, for the lidar (None past the last tank).
    pub(crate) fn collider_shape_pose(&self, j: usize) -> Option<(&dyn Shape, Pose)> {
        let col = &self.physics.colliders[*self.colliders.get(j)?];
        Some((col.shape(), *col.position()))
    }

    /// Turn tank `i` into a wreck where it stands: a fixed rapier body (its hull stays,
    /// the lidar sees it and a tank that drives into it makes a contact), stopped for
    /// good, its turret frozen.
    pub fn wreck(&mut self, i: usize) {
        let Some(&handle) = self.bodies.get(i) else {
            return;
        };
        let body = &mut self.physics.bodies[handle];
        body.set_linvel(Vector::ZERO, false);
        body.set_angvel(0.0, false);
        body.set_body_type(RigidBodyType::Fixed, true);
        self.drive[i] = DriveState {
            turret: self.drive[i].turret,
            ..DriveState::default()
        };
        self.wrecked[i] = true;
    }

    /// Whether tank `i` is a wreck.
    pub fn is_wreck(&self, i: usize) -> bool {
        self.wrecked.get(i).copied().unwrap_or(false)
    }

    /// Apply one tick of commands (with limits) and turret rates, then step rapier.
    /// Wrecks ignore theirs.
    pub fn step(&mut self, commands: &[DriveCommand], turret_rates: &[f64]) {
        let dv = self.spec.max_accel * self.dt;
        for (i, cmd) in commands.iter().enumerate() {
            if self.wrecked[i] {
                continue;
            }
            let s = &mut self.drive[i];
            let approach = |current: f64, target: f64, max_speed: f64| {
                let target = if target.is_finite() {
                    target.clamp(-max_speed, max_speed)
                } else {
                    0.0
                };
                current + (target - current).clamp(-dv, dv)
            };
            s.forward = approach(s.forward, cmd.forward, self.spec.max_speed);
            s.lateral = match self.spec.kind {
                DriveKind::Tracked => 0.0,
                DriveKind::Holonomic => approach(s.lateral, cmd.lateral, self.spec.max_speed),
            };
            s.yaw_rate = match self.spec.kind {
                DriveKind::Tracked if cmd.yaw_rate.is_finite() => cmd
                    .yaw_rate
                    .clamp(-self.spec.max_yaw_rate, self.spec.max_yaw_rate),
                _ => 0.0,
            };
            let rate = turret_rates
                .get(i)
                .copied()
                .filter(|r| r.is_finite())
                .unwrap_or(0.0);
            let rate = rate.clamp(-self.spec.max_turret_rate, self.spec.max_turret_rate);
            s.turret = wrap_angle(s.turret + rate * self.dt);
            let body = &mut self.physics.bodies[self.bodies[i]];
            let heading = body.rotation().angle() as f64;
            let (sin, cos) = heading.sin_cos();
            let v = Vector::new(
                (cos * s.forward - sin * s.lateral) as f32,
                (sin * s.forward + cos * s.lateral) as f32,
            );
            body.set_linvel(v, true);
            body.set_angvel(s.yaw_rate as f32, true);
        }
        self.move_target_for_next_step();
        self.physics.step();
        // One walk of the narrow phase serves hull pairs and hull–thing pairs alike.
        let touching = self.touching_tags();
        self.count_contacts(&touching);
        self.count_thing_contacts(&touching);
    }

    /// Every (hull, collider tag) in active contact now: a tag below the team size is a
    /// hull's id; obstacles and the target carry tags above every tank id.
    fn touching_tags(&self) -> Vec<(usize, u128)> {
        let mut out = Vec::new();
        for (i, &c) in self.colliders.iter().enumerate() {
            for pair in self.physics.narrow_phase.contact_pairs_with(c) {
                if !pair.has_any_active_contact() {
                    continue;
                }
                let other = if pair.collider1 == c {
                    pair.collider2
                } else {
                    pair.collider1
                };
                if let Some(o) = self.physics.colliders.get(other) {
                    out.push((i, o.user_data));
                }
            }
        }
        out
    }

    fn count_contacts(&mut self, touching: &[(usize, u128)]) {
        let n = self.len();
        let now: Vec<(usize, usize)> = touching
            .iter()
            .filter(|(_, tag)| *tag < n as u128)
            .map(|&(i, tag)| (i.min(tag as usize), i.max(tag as usize)))
            .collect();
        let before = std::mem::take(&mut self.touching);
        self.touching = self.count_started(now, &before);
    }

    /// `now` sorted and deduplicated, after counting in `contacts` each pair of it not
    /// in `before` (sorted): the contacts that started this tick.
    fn count_started<T: Ord>(&mut self, mut now: Vec<T>, before: &[T]) -> Vec<T> {
        now.sort_unstable();
        now.dedup();
        self.contacts += now
            .iter()
            .filter(|pair| before.binary_search(pair).is_err())
            .count() as u64;
        now
    }

    /// Contacts started so far: hull with hull, and hull with an obstacle or the target.
    pub fn contacts(&self) -> u64 {
        self.contacts
    }

    /// Pairs `(i, j)` touching now.
    pub fn touching_pairs(&self) -> Vec<(usize, usize)> {
        self.touching.clone()
    }

    /// Smallest gap between any two hulls now, m (0 when touching or overlapping).
    ///
    /// A sweep along x: hulls in order of x, each paired only with those after it whose x
    /// is within the best gap so far plus two bounding radii (and a millimetre, against
    /// rounding); a pair further apart along x cannot be the closest. The gap of each pair
    /// is computed as before, so the minimum is the same as over all pairs.
    pub fn min_clearance(&self) -> f64 {
        let poses: Vec<(&dyn Shape, Pose)> = self.collider_shape_poses().collect();
        let bound = 0.5 * self.hull.length.hypot(self.hull.width);
        let mut by_x: Vec<usize> = (0..poses.len()).collect();
        by_x.sort_by(|&a, &b| {
            poses[a]
                .1
                .translation
                .x
                .total_cmp(&poses[b].1.translation.x)
        });
        let mut best = f64::INFINITY;
        for (rank, &a) in by_x.iter().enumerate() {
            for &b in &by_x[rank + 1..] {
                let along_x = (poses[b].1.translation.x - poses[a].1.translation.x) as f64;
                if along_x - 2.0 * bound >= best + 1e-3 {
                    break;
                }
                // Each pair is measured lower id first, as when every pair was visited.
                let (i, j) = (a.min(b), a.max(b));
                let centre_gap = (poses[i].1.translation - poses[j].1.translation).length() as f64;
                // Bounding circles give a lower bound on the gap; skip pairs that cannot win.
                if centre_gap - 2.0 * bound >= best {
                    continue;
                }
                let d = parry2d::query::distance(&poses[i].1, poses[i].0, &poses[j].1, poses[j].0)
                    .map_or(centre_gap - 2.0 * bound, |d| d.distance as f64);
                best = best.min(d.max(0.0));
            }
        }
        best
    }
}

/// Wrap an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let w = (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if w <= -std::f64::consts::PI {
        w + std::f64::consts::TAU
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sweep along x finds the gap the search over every pair finds, on crowded and
    /// sparse random worlds.
    #[test]
    fn min_clearance_sweep_equals_every_pair() {
        let mut state = 99u64;
        let mut uniform = |lo: f64, hi: f64| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            lo + (hi - lo) * ((state >> 11) as f64 / (1u64 << 53) as f64)
        };
        for (n, side) in [(2, 5.0), (5, 8.0), (40, 30.0), (120, 400.0)] {
            let poses: Vec<Pose2D> = (0..n)
                .map(|_| Pose2D {
                    x: uniform(0.0, side),
                    y: uniform(0.0, side),
                    heading: uniform(-3.0, 3.0),
                })
                .collect();
            let w = World::new(&poses, &HullSpec::default(), &DriveSpec::default(), 0.05);
            let shapes: Vec<(&dyn Shape, Pose)> = w.collider_shape_poses().collect();
            let mut every = f64::INFINITY;
            for i in 0..n {
                for j in i + 1..n {
                    let d = parry2d::query::distance(
                        &shapes[i].1,
                        shapes[i].0,
                        &shapes[j].1,
                        shapes[j].0,
                    )
                    .map_or(f64::INFINITY, |d| d.distance as f64);
                    every = every.min(d.max(0.0));
                }
            }
            assert_eq!(w.min_clearance().to_bits(), every.to_bits(), "{n} hulls");
        }
    }
}
