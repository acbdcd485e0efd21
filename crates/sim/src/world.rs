//! The rapier2d world: one dynamic rigid body with a cuboid hull per tank, zero gravity.
//!
//! The drive is a velocity servo: each tick the commanded forward speed (and lateral speed,
//! for a holonomic robot) is approached at most `max_accel · dt`, the yaw rate is clamped,
//! and the body's velocity is set before rapier steps. Contacts between hulls are real
//! rapier contacts; the world counts every new touching pair and never hides one.

use formation_core::law::DriveCommand;
use formation_core::nalgebra::Vector2;
use rapier2d::prelude::*;

use crate::scenario::{DriveKind, DriveSpec, HullSpec};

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
    touching: Vec<bool>,
    contacts: u64,
    dt: f64,
    /// Tanks destroyed: fixed bodies that no command moves.
    wrecked: Vec<bool>,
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
                    .friction(0.5);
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
            touching: vec![false; n * n],
            contacts: 0,
            dt,
            wrecked: vec![false; n],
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
        self.physics.step();
        self.count_contacts();
    }

    fn count_contacts(&mut self) {
        let n = self.len();
        let mut now = vec![false; n * n];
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
                if let Some(j) = self.colliders.iter().position(|&h| h == other) {
                    now[i.min(j) * n + i.max(j)] = true;
                }
            }
        }
        for k in 0..n * n {
            if now[k] && !self.touching[k] {
                self.contacts += 1;
            }
        }
        self.touching = now;
    }

    /// Hull-to-hull contacts started so far.
    pub fn contacts(&self) -> u64 {
        self.contacts
    }

    /// Pairs `(i, j)` touching now.
    pub fn touching_pairs(&self) -> Vec<(usize, usize)> {
        let n = self.len();
        (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .filter(|&(i, j)| self.touching[i * n + j])
            .collect()
    }

    /// Smallest gap between any two hulls now, m (0 when touching or overlapping).
    pub fn min_clearance(&self) -> f64 {
        let poses: Vec<(&dyn Shape, Pose)> = self.collider_shape_poses().collect();
        let bound = 0.5 * self.hull.length.hypot(self.hull.width);
        let mut best = f64::INFINITY;
        for i in 0..poses.len() {
            for j in i + 1..poses.len() {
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
