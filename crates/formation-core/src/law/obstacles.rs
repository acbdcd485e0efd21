//! Static obstacles (boxes, walls, cylinders: whatever perception took for neither a tank
//! nor the target) in the safety layers.
//!
//! The returns of an obstacle lie on its surface, so the distances here are from the
//! robot's centre to the surface, not centre to centre as between hulls. Two layers, as
//! for hulls: the velocity slides along each obstacle near it ([`avoid`]: the closing
//! part is removed and given back along the obstacle's surface, on the side the rest of
//! the velocity already goes, so a robot heading at a wall goes around it rather than
//! stopping), and the braking barrier on the executed command keeps `obstacle_distance`
//! to every return (see [`super::braking_barrier`]).

use nalgebra::Vector2;

/// Returns of one obstacle are taken to be consecutive returns closer than this, m.
pub const SAME_OBSTACLE_GAP: f64 = 1.0;

/// How much farther than `obstacle_distance` the sliding has removed all of the
/// closing part, m. Sliding along a wall at exactly the braking barrier's distance, a
/// robot sees returns just ahead of it a little inside that distance (lidar noise) and
/// the barrier stops it there for good (measured: `assault` seed 4, a tank along a box).
pub const SLIDE_CLEARANCE: f64 = 0.5;

/// How much farther than `obstacle_distance` + [`SLIDE_CLEARANCE`] the sliding starts, m.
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

/// Which way a robot slides along the obstacles in its way, kept from tick to tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Slide {
    /// To the right of the direction to the obstacle: the obstacle on the robot's left,
    /// passed counter-clockwise seen from above.
    Right,
    /// To the left of it: the obstacle on its right, passed clockwise.
    Left,
}

/// `v` with the part that closes on each obstacle near me removed (all of it within
/// `obstacle_distance` + [`SLIDE_CLEARANCE`], none beyond that + [`SLIDE_MARGIN`]) and given
/// back along the obstacle's surface, on the side `slide` holds.
///
/// The side is chosen when the robot first closes on an obstacle: the way the rest of `v`
/// goes along it, to the right when `v` heads straight at it. It is kept while `v` closes
/// on some obstacle, and the part of `v` along the surface against it is dropped, so that
/// what is given back is never cancelled; it changes only when that part exceeds the
/// closing part (the robot's goal now lies more along the surface the other way than
/// into it). With no obstacle closed on, `slide` is cleared.
///
/// Why not always to the right, as between hulls (where both robots of a pair turn right
/// and pass): a static obstacle does not turn. A robot whose velocity met a surface at 45°
/// from the left had its sliding part (to the left) cancelled exactly by the closing part
/// given back to the right, and stood at the obstacle for good while its formation went
/// on (the `assault` runs that lost a tank). And why keep the side: a robot that meets a
/// second obstacle close by the first (a pocket between two) goes on around the pair the
/// way it started instead of turning back into the pocket.
pub fn avoid(
    v: Vector2<f64>,
    nearest: &[Vector2<f64>],
    obstacle_distance: f64,
    slide: &mut Option<Slide>,
) -> Vector2<f64> {
    let start = obstacle_distance + SLIDE_CLEARANCE + SLIDE_MARGIN;
    let mut out = v;
    let mut closed_on = false;
    for p in nearest {
        let d = p.norm();
        if d <= 0.0 || d >= start {
            continue;
        }
        let u = p / d;
        let closing = out.dot(&u);
        if closing <= 0.0 {
            continue;
        }
        closed_on = true;
        let right = Vector2::new(u.y, -u.x);
        // The rest of `out` along the surface, positive to the right.
        let sliding = (out - closing * u).dot(&right);
        let side = match *slide {
            None if sliding >= 0.0 => Slide::Right,
            None => Slide::Left,
            Some(Slide::Right) if -sliding > closing => Slide::Left,
            Some(Slide::Left) if sliding > closing => Slide::Right,
            Some(side) => side,
        };
        *slide = Some(side);
        let (along, against) = match side {
            Slide::Right => (right, (-sliding).max(0.0)),
            Slide::Left => (-right, sliding.max(0.0)),
        };
        let weight = ((start - d) / SLIDE_MARGIN).clamp(0.0, 1.0);
        out += weight * (closing * (along - u) + against * along);
    }
    if !closed_on {
        *slide = None;
    }
    out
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
        // At the obstacle distance and the clearance, nothing toward the wall is left; it
        // goes right instead.
        let at = avoid(
            v,
            &[Vector2::new(1.8 + SLIDE_CLEARANCE, 0.0)],
            1.8,
            &mut None,
        );
        assert!(at.x.abs() < 1e-12 && (at.y + 1.0).abs() < 1e-12, "{at:?}");
        // Half way through the slide margin, half of it.
        let half = avoid(
            v,
            &[Vector2::new(
                1.8 + SLIDE_CLEARANCE + 0.5 * SLIDE_MARGIN,
                0.0,
            )],
            1.8,
            &mut None,
        );
        assert!((half - Vector2::new(0.5, -0.5)).norm() < 1e-12, "{half:?}");
        // Beyond the margin, nothing changes.
        let far = avoid(v, &[Vector2::new(10.0, 0.0)], 1.8, &mut None);
        assert_eq!(far, v);
    }

    #[test]
    fn meeting_a_wall_at_an_angle_a_robot_slides_along_it_the_way_it_was_going() {
        // The wall 1.8 m ahead (its nearest return dead ahead), the velocity 45° to the
        // left of it: the closing part joins the sliding part, along the wall to the left.
        // (Turned to the right, it would cancel the sliding part: v = 0.)
        let v = Vector2::new(1.0, 1.0);
        let out = avoid(
            v,
            &[Vector2::new(1.8 + SLIDE_CLEARANCE, 0.0)],
            1.8,
            &mut None,
        );
        assert!(out.x.abs() < 1e-12, "{out:?}");
        assert!((out.y - 2.0).abs() < 1e-12, "{out:?}");
        // The same from the right slides to the right.
        let out = avoid(
            Vector2::new(1.0, -1.0),
            &[Vector2::new(1.8, 0.0)],
            1.8,
            &mut None,
        );
        assert!(
            out.x.abs() < 1e-12 && (out.y + 2.0).abs() < 1e-12,
            "{out:?}"
        );
    }

    #[test]
    fn a_robot_keeps_sliding_the_way_it_started_until_its_goal_lies_the_other_way() {
        let wall = [Vector2::new(1.8, 0.0)];
        let mut slide = None;
        // Started to the left (45° from the left) ...
        avoid(Vector2::new(1.0, 1.0), &wall, 1.8, &mut slide);
        assert_eq!(slide, Some(Slide::Left));
        // ... it keeps going left when the goal turns a little to the right of the wall's
        // normal: the part against the side is dropped, not set against the rest.
        let out = avoid(Vector2::new(1.0, -0.5), &wall, 1.8, &mut slide);
        assert_eq!(slide, Some(Slide::Left));
        assert!(
            out.x.abs() < 1e-12 && (out.y - 1.0).abs() < 1e-12,
            "{out:?}"
        );
        // A goal more along the wall to the right than into it turns it right.
        let out = avoid(Vector2::new(1.0, -2.0), &wall, 1.8, &mut slide);
        assert_eq!(slide, Some(Slide::Right));
        assert!(
            out.x.abs() < 1e-12 && (out.y + 3.0).abs() < 1e-12,
            "{out:?}"
        );
        // Nothing closed on: the side is forgotten.
        avoid(Vector2::new(-1.0, 0.0), &wall, 1.8, &mut slide);
        assert_eq!(slide, None);
    }
}
