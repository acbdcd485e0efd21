//! `/scene` entities of what is not a tank: the obstacles (grey-blue cubes for boxes and
//! walls, cylinders for cylinders) and the target (a red cylinder), in the world frame.
//! A world with neither adds no entity, so its log is the same as before they existed.

use formation_core::nalgebra::Vector2;
use foxglove::schemas::{CubePrimitive, CylinderPrimitive, SceneEntity, Vector3};

use super::{pose, rgba, timestamp};
use crate::obstacles::Footprint;

/// Obstacle height drawn, m.
const OBSTACLE_HEIGHT: f64 = 2.0;
/// Target height drawn, m.
const TARGET_HEIGHT: f64 = 2.5;

/// The obstacles' entity (None without obstacles).
pub(super) fn obstacles(t: u64, footprints: &[Footprint]) -> Option<SceneEntity> {
    if footprints.is_empty() {
        return None;
    }
    let colour = rgba(0.45, 0.55, 0.7, 1.0);
    let mut cubes = Vec::new();
    let mut cylinders = Vec::new();
    for f in footprints {
        match *f {
            Footprint::Rectangle { centre, half, yaw } => cubes.push(CubePrimitive {
                pose: pose(centre.x, centre.y, OBSTACLE_HEIGHT / 2.0, yaw),
                size: Some(Vector3 {
                    x: 2.0 * half[0],
                    y: 2.0 * half[1],
                    z: OBSTACLE_HEIGHT,
                }),
                color: colour,
            }),
            Footprint::Circle { centre, radius } => cylinders.push(CylinderPrimitive {
                pose: pose(centre.x, centre.y, OBSTACLE_HEIGHT / 2.0, 0.0),
                size: Some(Vector3 {
                    x: 2.0 * radius,
                    y: 2.0 * radius,
                    z: OBSTACLE_HEIGHT,
                }),
                bottom_scale: 1.0,
                top_scale: 1.0,
                color: colour,
            }),
        }
    }
    Some(SceneEntity {
        timestamp: timestamp(t),
        frame_id: "world".to_owned(),
        id: "world/obstacles".to_owned(),
        cubes,
        cylinders,
        ..Default::default()
    })
}

/// The target's entity at `centre` (None without a target).
pub(super) fn target(t: u64, centre: Option<Vector2<f64>>, radius: f64) -> Option<SceneEntity> {
    let c = centre?;
    Some(SceneEntity {
        timestamp: timestamp(t),
        frame_id: "world".to_owned(),
        id: "world/target".to_owned(),
        cylinders: vec![CylinderPrimitive {
            pose: pose(c.x, c.y, TARGET_HEIGHT / 2.0, 0.0),
            size: Some(Vector3 {
                x: 2.0 * radius,
                y: 2.0 * radius,
                z: TARGET_HEIGHT,
            }),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: rgba(0.9, 0.15, 0.15, 1.0),
        }],
        ..Default::default()
    })
}
