//! Static obstacles and the target in the rapier world.
//!
//! Each obstacle is a fixed body with a cuboid (box, wall) or ball (cylinder) collider;
//! the target is a kinematic body with a ball collider, moved to its stated position
//! before every step when it has a velocity. Their colliders carry `THING | id` as user
//! data, so a contact with a hull names the obstacle (or the target) without a search,
//! and tank ids (below `THING`) are never mistaken for them. A world without obstacles or
//! target holds no extra body and steps exactly as before.

use formation_core::nalgebra::Vector2;
use rapier2d::prelude::*;

use super::World;
use crate::obstacles::{Footprint, ObstacleSpec, TargetSpec};

/// User-data bit of an obstacle's or the target's collider (tank colliders hold their id).
const THING: u128 = 1 << 64;

/// What a hull touched besides another hull.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Thing {
    /// Obstacle `k` (the scenario's `[[obstacles]]` in order, then the field's).
    Obstacle(usize),
    /// The target.
    Target,
}

impl Thing {
    fn tag(self) -> u128 {
        THING
            | match self {
                Thing::Obstacle(k) => k as u128,
                Thing::Target => u64::MAX as u128,
            }
    }

    fn from_tag(tag: u128) -> Option<Self> {
        if tag & THING == 0 {
            return None;
        }
        let id = (tag & (u64::MAX as u128)) as u64;
        Some(if id == u64::MAX {
            Thing::Target
        } else {
            Thing::Obstacle(id as usize)
        })
    }
}

impl std::fmt::Display for Thing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Thing::Obstacle(k) => write!(f, "obstacle {k}"),
            Thing::Target => write!(f, "the target"),
        }
    }
}

/// The obstacles and target of a world.
#[derive(Default)]
pub(super) struct Things {
    obstacles: Vec<(ColliderHandle, ObstacleSpec)>,
    target: Option<(RigidBodyHandle, ColliderHandle, TargetSpec)>,
    /// Steps taken, for the target's position.
    steps: u64,
    /// Pairs (tank, thing) touching after the last step, in increasing order.
    touching: Vec<(usize, Thing)>,
}

fn collider_of(fp: &Footprint) -> (ColliderBuilder, Vector2<f64>, f64) {
    match *fp {
        Footprint::Rectangle { centre, half, yaw } => (
            ColliderBuilder::cuboid(half[0] as f32, half[1] as f32),
            centre,
            yaw,
        ),
        Footprint::Circle { centre, radius } => (ColliderBuilder::ball(radius as f32), centre, 0.0),
    }
}

impl World {
    /// Add static obstacles (fixed bodies the hulls can hit and the lidar sees).
    pub fn add_obstacles(&mut self, obstacles: &[ObstacleSpec]) {
        for o in obstacles {
            let k = self.things.obstacles.len();
            let (collider, centre, yaw) = collider_of(&o.footprint());
            let body = RigidBodyBuilder::fixed()
                .translation(Vector::new(centre.x as f32, centre.y as f32))
                .rotation(yaw as f32);
            let (_, c) = self.physics.insert(
                body,
                collider.friction(0.5).user_data(Thing::Obstacle(k).tag()),
            );
            self.things.obstacles.push((c, o.clone()));
        }
    }

    /// Place the target (a kinematic ball, moved along its path before every step).
    pub fn add_target(&mut self, target: &TargetSpec) {
        let p = target.position_at(0.0);
        let body = RigidBodyBuilder::kinematic_position_based()
            .translation(Vector::new(p.x as f32, p.y as f32))
            .can_sleep(false);
        let collider = ColliderBuilder::ball(target.radius as f32)
            .friction(0.5)
            .user_data(Thing::Target.tag());
        let (b, c) = self.physics.insert(body, collider);
        self.things.target = Some((b, c, target.clone()));
    }

    /// The obstacles, in id order.
    pub fn obstacles(&self) -> impl Iterator<Item = &ObstacleSpec> + '_ {
        self.things.obstacles.iter().map(|(_, o)| o)
    }

    /// The target's spec, if there is one.
    pub fn target(&self) -> Option<&TargetSpec> {
        self.things.target.as_ref().map(|(_, _, t)| t)
    }

    /// Ground-truth centre of the target now, world frame, m (sim only).
    pub fn target_position(&self) -> Option<Vector2<f64>> {
        let (b, _, _) = self.things.target.as_ref()?;
        let t = self.physics.bodies[*b].translation();
        Some(Vector2::new(t.x as f64, t.y as f64))
    }

    /// Whether the world holds obstacles or a target.
    pub fn has_things(&self) -> bool {
        !self.things.obstacles.is_empty() || self.things.target.is_some()
    }

    /// Obstacle and target colliders, for the lidar.
    pub(crate) fn thing_shape_poses(&self) -> impl Iterator<Item = (&dyn Shape, Pose)> + '_ {
        self.things
            .obstacles
            .iter()
            .map(|(c, _)| *c)
            .chain(self.things.target.as_ref().map(|(_, c, _)| *c))
            .map(|c| {
                let col = &self.physics.colliders[c];
                (col.shape(), *col.position())
            })
    }

    pub(super) fn move_target_for_next_step(&mut self) {
        self.things.steps += 1;
        let Some((b, _, t)) = &self.things.target else {
            return;
        };
        if !t.moves() {
            return;
        }
        let p = t.position_at(self.things.steps as f64 * self.dt);
        self.physics.bodies[*b].set_next_kinematic_translation(Vector::new(p.x as f32, p.y as f32));
    }

    /// `touching`: every (hull, collider tag) in active contact now.
    pub(super) fn count_thing_contacts(&mut self, touching: &[(usize, u128)]) {
        if !self.has_things() {
            return;
        }
        let now: Vec<(usize, Thing)> = touching
            .iter()
            .filter_map(|&(i, tag)| Thing::from_tag(tag).map(|thing| (i, thing)))
            .collect();
        let before = std::mem::take(&mut self.things.touching);
        self.things.touching = self.count_started(now, &before);
    }

    /// Pairs (tank, obstacle or target) touching now.
    pub fn touching_things(&self) -> Vec<(usize, Thing)> {
        self.things.touching.clone()
    }

    /// Smallest gap between any hull and any obstacle or the target now, m (0 when
    /// touching); None in a world without them.
    pub fn min_obstacle_clearance(&self) -> Option<f64> {
        if !self.has_things() {
            return None;
        }
        let hull_bound = 0.5 * self.hull.length.hypot(self.hull.width);
        let hulls: Vec<(&dyn Shape, Pose)> = self.collider_shape_poses().collect();
        let mut best = f64::INFINITY;
        for (shape, pose) in self.thing_shape_poses() {
            let bound = shape.compute_local_bounding_sphere().radius() as f64 + hull_bound;
            for (hull, hull_pose) in &hulls {
                let centre_gap = (pose.translation - hull_pose.translation).length() as f64;
                // Bounding circles give a lower bound on the gap; skip pairs that cannot win.
                if centre_gap - bound >= best {
                    continue;
                }
                let d = parry2d::query::distance(hull_pose, *hull, &pose, shape)
                    .map_or(centre_gap - bound, |d| d.distance as f64);
                best = best.min(d.max(0.0));
            }
        }
        Some(best)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{DriveSpec, HullSpec};
    use crate::world::Pose2D;
    use formation_core::law::DriveCommand;

    /// A tank driven into a wall makes a contact when it reaches it, named as the wall,
    /// and its clearance to the wall falls to 0.
    #[test]
    fn a_tank_driven_into_a_wall_makes_a_contact() {
        let poses = [Pose2D {
            x: 0.0,
            y: 0.0,
            heading: 0.0,
        }];
        let mut w = World::new(&poses, &HullSpec::default(), &DriveSpec::default(), 0.05);
        w.add_obstacles(&[ObstacleSpec::Wall {
            from: [5.0, -5.0],
            to: [5.0, 5.0],
            thickness: 0.5,
        }]);
        let gap0 = w.min_obstacle_clearance().expect("a wall");
        assert!((gap0 - (4.75 - 1.2)).abs() < 1e-3, "{gap0}");
        let go = DriveCommand {
            forward: 1.0,
            ..DriveCommand::STOP
        };
        let mut steps = 0;
        while w.contacts() == 0 && steps < 400 {
            w.step(&[go], &[0.0]);
            steps += 1;
        }
        // About (4.75 − 1.2) m at up to 1 m/s, after the acceleration.
        assert!(steps < 100, "{steps} steps");
        assert_eq!(w.contacts(), 1);
        assert_eq!(w.touching_things(), vec![(0, Thing::Obstacle(0))]);
        assert!(w.min_obstacle_clearance().expect("a wall") < 0.05);
    }

    /// A moving target is where its path says after each step.
    #[test]
    fn a_moving_target_follows_its_path() {
        let mut w = World::new(&[], &HullSpec::default(), &DriveSpec::default(), 0.05);
        w.add_target(&TargetSpec {
            position: [10.0, 0.0],
            radius: 1.0,
            velocity: [1.0, -0.5],
        });
        for _ in 0..100 {
            w.step(&[], &[]);
        }
        let p = w.target_position().expect("a target");
        assert!((p - Vector2::new(15.0, -2.5)).norm() < 1e-3, "{p:?}");
    }
}
