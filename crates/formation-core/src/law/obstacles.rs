//! Static obstacles (boxes, walls, cylinders: whatever perception took for neither a tank
//! nor the target) in the safety layers.
//!
//! The returns of an obstacle lie on its surface, so the distances here are from the
//! robot's centre to the surface, not centre to centre as between hulls. Two layers, as
//! for hulls: the velocity slides along each obstacle near it ([`avoid`]: the closing
//! part is removed and given back turned to the right, so a robot heading straight at a
//! wall goes around it rather than stopping), and the braking barrier on the executed
//! command keeps `obstacle_distance` to every return (see [`super::braking_barrier`]).

use nalgebra::Vector2;

use super::{NeighbourView, collision_filter};

/// Returns of one obstacle are taken to be consecutive returns closer than this, m.
pub const SAME_OBSTACLE_GAP: f64 = 1.0;

/// How much farther than `obstacle_distance` the sliding starts, m.
pub const SLIDE_MARGIN: f64 = 3.0;

/// The nearest return of each obstacle: runs of consecutive returns (in scan order) less
/// than [`SAME_OBSTACLE_GAP`] apart, each reduced to its point nearest to me.
pub fn nearest_per_obstacle(returns_in_body: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
    let mut out: Vec<Vector2<f64>> = Vec::new();
    let mut previous: Option<Vector2<f64>> = None;
    for &p in returns_in_body {
        let same = previous.is_some_and(|q| (p - q).norm() < SAME_OBSTACLE_GAP);
        match out.last_mut() {
            Some(nearest) if same => {
                if p.norm() < nearest.norm() {
                    *nearest = p;
                }
            }
            _ => out.push(p),
        }
        previous = Some(p);
    }
    out
}

/// `v` with the part that closes on each obstacle near me removed (all of it within
/// `obstacle_distance`, none beyond `obstacle_distance` + [`SLIDE_MARGIN`]) and given
/// back turned to the right.
pub fn avoid(v: Vector2<f64>, nearest: &[Vector2<f64>], obstacle_distance: f64) -> Vector2<f64> {
    let points: Vec<NeighbourView> = nearest
        .iter()
        .map(|&p| NeighbourView {
            id: 0,
            position_in_body: p,
        })
        .collect();
    collision_filter(
        v,
        &points,
        obstacle_distance,
        obstacle_distance + SLIDE_MARGIN,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wall_is_one_obstacle_and_two_posts_are_two() {
        let wall: Vec<Vector2<f64>> = (0..20)
            .map(|k| Vector2::new(5.0, -2.0 + 0.2 * k as f64))
            .collect();
        let nearest = nearest_per_obstacle(&wall);
        assert_eq!(nearest.len(), 1);
        assert!((nearest[0] - Vector2::new(5.0, 0.0)).norm() < 1e-9);
        let posts = [Vector2::new(3.0, 1.0), Vector2::new(3.0, -1.0)];
        assert_eq!(nearest_per_obstacle(&posts).len(), 2);
    }

    #[test]
    fn heading_straight_at_a_wall_a_robot_slides_along_it_and_never_closes_within_reach() {
        let wall = [Vector2::new(2.0, 0.0)];
        let v = avoid(Vector2::new(1.0, 0.0), &wall, 1.8);
        // Nothing left toward the wall, the rest turned to the right.
        assert!(v.x <= 1e-12 && v.y < -0.5, "{v:?}");
        // Far from it, nothing changes.
        let v = avoid(Vector2::new(1.0, 0.0), &[Vector2::new(10.0, 0.0)], 1.8);
        assert_eq!(v, Vector2::new(1.0, 0.0));
    }
}
