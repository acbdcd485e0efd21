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
    fn heading_straight_at_a_wall_a_robot_turns_right_along_it_and_stops_closing_at_the_distance() {
        let v = Vector2::new(1.0, 0.0);
        // At the obstacle distance, nothing toward the wall is left; it goes right instead.
        let at = avoid(v, &[Vector2::new(1.8, 0.0)], 1.8);
        assert!(at.x.abs() < 1e-12 && (at.y + 1.0).abs() < 1e-12, "{at:?}");
        // Half way through the slide margin, half of it.
        let half = avoid(v, &[Vector2::new(1.8 + 0.5 * SLIDE_MARGIN, 0.0)], 1.8);
        assert!((half - Vector2::new(0.5, -0.5)).norm() < 1e-12, "{half:?}");
        // Beyond the margin, nothing changes.
        let far = avoid(v, &[Vector2::new(10.0, 0.0)], 1.8);
        assert_eq!(far, v);
    }
}
