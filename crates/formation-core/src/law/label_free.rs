//! Holding the shape when no one can be named (no radio): any robot may take any vertex.
//!
//! Names come from the radio (DESIGN.md fact 5): with the radio jammed from the start a
//! robot sees hulls but cannot tell which tank is which. On a complete graph it still
//! sees the whole team: itself at its origin and every other hull. The copy of the shape
//! best placed on those points, over every way of giving the points distinct vertices
//! (min over injective σ and proper rigid motions (R, t) of Σ‖R q_σ(p) + t − p‖²), is a
//! function of the configuration alone, not of who computes it nor of the frame it is
//! computed in. So every robot that sees the whole team finds the same copy and the same
//! vertex for every tank, with no message, and drives to where that copy puts its own
//! point, as the `aligned` law does with names ([`super::aligned`]). The team then flows
//! down the squared distance to the set of placed copies of the shape, relabellings
//! included, which vanishes only on the shape.
//!
//! Copies related by a symmetry of the shape (the square's quarter turns) put every tank
//! at the same goal, so those ties do not matter. A near tie between different
//! assignments is settled by hysteresis: among the fits within [`TIE_MARGIN_REL`]² · S²
//! of the best, a robot keeps the one whose goal is nearest to its previous goal (carried
//! along by its own odometry). Robots that see fewer hulls than the team has (one hides
//! another) fit what they see, each point to a distinct vertex.
//!
//! On complete graphs of at most [`MAX_ROBOTS`] robots (the 4-tank built-ins) the fit is
//! exhaustive: n!/(n − m)! assignments for m points and n vertices (24 fits a tick). Larger
//! teams and sparse graphs get a search instead ([`super::label_free_search`]), with the
//! copy placed on the hulls seen rather than on me: it can miss the best copy, and a robot
//! that sees part of the team fits the shape to that part. A role tied to a vertex
//! (`offensive1`'s leader at vertex 0) goes to whoever the fit puts there.

use nalgebra::Vector2;

use super::aligned::Placement;
use super::label_free_search::{Placed, SEARCH_EVERY_TICKS, Search};
use crate::{Formation, RobotId, association::EgoMotion};

/// Largest complete graph the exhaustive fit serves (720 assignments at 6).
pub const MAX_ROBOTS: usize = 6;

/// Fits whose residual (summed over the m points fitted) is within (this · S)² of the
/// best count as tied, and the robot keeps the goal nearest to its last one: an RMS
/// difference of 0.1 S / √m per point (0.05 S for a team of four).
pub const TIE_MARGIN_REL: f64 = 0.1;

/// Whether the label-free fit of `formation` tries every assignment ([`best_fit`]);
/// otherwise it searches ([`super::label_free_search`]).
pub fn exhaustive(formation: &Formation) -> bool {
    formation.is_complete() && (3..=MAX_ROBOTS).contains(&formation.len())
}

/// The best placed copy of the shape, as one robot computes it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabelFreeFit {
    /// Where the copy puts me, body frame, m.
    pub goal_in_body: Vector2<f64>,
    /// The vertex the copy gives me.
    pub my_vertex: RobotId,
    /// Rotation from the shape's frame to the body frame, (cos, sin).
    pub rotation: (f64, f64),
}

/// A robot's memory of its last label-free goal, for the hysteresis.
#[derive(Debug, Clone, Default)]
pub struct LabelFree {
    last_goal_in_body: Option<Vector2<f64>>,
    /// The copy the search held last tick (searched fits only).
    held: Option<Placed>,
    /// Ticks until the search next tries every start.
    ticks_to_search: u32,
}

impl LabelFree {
    /// This tick's fit of `formation` to me (at the origin) and the hulls seen at
    /// `seen_in_body`, the last goal moved by `ego` into this body frame; None with fewer
    /// than two hulls seen (on a searched formation one hull gives the goal that closes on
    /// it, none gives None).
    pub fn update(
        &mut self,
        formation: &Formation,
        seen_in_body: &[Vector2<f64>],
        ego: EgoMotion,
        sight: f64,
    ) -> Option<LabelFreeFit> {
        let previous = self.last_goal_in_body.map(|g| ego.apply(g));
        let fit = if exhaustive(formation) {
            best_fit(formation, seen_in_body, previous)
        } else {
            self.search(formation, seen_in_body, ego, previous, sight)
        };
        self.last_goal_in_body = fit.map(|f| f.goal_in_body);
        fit
    }

    /// Forget the last goal (names are back, or nothing is seen).
    pub fn forget(&mut self) {
        *self = Self::default();
    }

    /// The searched fit: the copy held last tick refined, and on a full-search tick every
    /// start too; among fits within the tie margin of the best, the goal nearest the last;
    /// held back from losing sight of the team (see [`keep_in_view`]). A robot that sees
    /// one hull only closes on it, to the formation's scale.
    fn search(
        &mut self,
        formation: &Formation,
        seen_in_body: &[Vector2<f64>],
        ego: EgoMotion,
        previous: Option<Vector2<f64>>,
        sight: f64,
    ) -> Option<LabelFreeFit> {
        let points = me_and_nearest(formation.len(), seen_in_body);
        if points.len() < 3 {
            self.held = None;
            let hull = points.get(1)?;
            let d = hull.norm();
            return Some(LabelFreeFit {
                goal_in_body: hull * (1.0 - formation.scale() / d).max(0.0),
                my_vertex: 0,
                rotation: (1.0, 0.0),
            });
        }
        let vertices = formation.target_positions();
        let search = Search::new(&vertices, &points);
        let held = self.held.map(|c| c.carried(ego));
        let mut starts: Vec<Placed> = held.into_iter().collect();
        if self.ticks_to_search == 0 || held.is_none() {
            starts.extend(search.starts(formation));
            self.ticks_to_search = SEARCH_EVERY_TICKS - 1;
        } else {
            self.ticks_to_search -= 1;
        }
        let keep = sight * (1.0 - KEEP_IN_VIEW_MARGIN_REL);
        let empty_cost = (EMPTY_VERTEX_COST_REL * formation.scale()).powi(2);
        let found: Vec<_> = starts
            .into_iter()
            .map(|s| {
                let f = search.refine(s);
                let score = f.residual + empty_cost * search.empty_in_view(&f, keep) as f64;
                (score, f)
            })
            .collect();
        let best = found.iter().map(|f| f.0).fold(f64::INFINITY, f64::min);
        let margin = (TIE_MARGIN_REL * formation.scale()).powi(2);
        let tied = found
            .iter()
            .filter(|f| f.0 <= best + margin)
            .map(|(_, f)| f);
        let pick = match previous {
            Some(p) => tied.min_by(|a, b| {
                (a.fit.goal_in_body - p)
                    .norm_squared()
                    .total_cmp(&(b.fit.goal_in_body - p).norm_squared())
            }),
            None => tied.min_by(|a, b| a.residual.total_cmp(&b.residual)),
        }?;
        self.held = Some(pick.copy);
        let goal_in_body = keep_in_view(pick, &points, &vertices, sight);
        Some(LabelFreeFit {
            goal_in_body,
            ..pick.fit
        })
    }
}

/// What a vertex of a searched copy that should be in plain view but is taken by no hull
/// costs its score, as a distance in S (squared, like the residual): a robot prefers the
/// copies that put what it sees on vertices near its own, else a team spread over every
/// other vertex of the ring is a piece of one copy, and holds.
pub const EMPTY_VERTEX_COST_REL: f64 = 1.0;

/// Part of the lidar's range beyond which a hull is at the edge of sight.
pub const KEEP_IN_VIEW_MARGIN_REL: f64 = 0.2;

/// The fit's goal, less any part of it that takes me away from a hull at the edge of
/// sight (beyond (1 − [`KEEP_IN_VIEW_MARGIN_REL`]) of `sight`) that the copy puts
/// nearer than that to me. Without names nothing draws parts of the team that have lost
/// sight of each other together again, and each part would settle on its own piece of
/// the shape; both ends of such a pair hold back, so the lidar's graph stays connected
/// (hulls hidden behind others aside).
fn keep_in_view(
    found: &super::label_free_search::Found,
    points: &[Vector2<f64>],
    vertices: &[Vector2<f64>],
    sight: f64,
) -> Vector2<f64> {
    let keep = sight * (1.0 - KEEP_IN_VIEW_MARGIN_REL);
    let mine = vertices[found.sigma[0]];
    let mut goal = found.fit.goal_in_body;
    for (p, &v) in points.iter().zip(&found.sigma).skip(1) {
        let d = p.norm();
        if d <= keep || (vertices[v] - mine).norm() >= keep {
            continue;
        }
        let toward = p / d;
        let closing = goal.dot(&toward);
        if closing < 0.0 {
            goal -= closing * toward;
        }
    }
    goal
}

/// Me (the origin) first, then the nearest finite hulls seen, at most one per other
/// vertex of an `n`-robot team (a hull farther than the team's size allows is left out).
fn me_and_nearest(n: usize, seen_in_body: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
    let mut points: Vec<Vector2<f64>> = Vec::with_capacity(n);
    points.push(Vector2::zeros());
    let mut others: Vec<Vector2<f64>> = seen_in_body
        .iter()
        .copied()
        .filter(|p| p.x.is_finite() && p.y.is_finite())
        .collect();
    others.sort_by(|a, b| a.norm_squared().total_cmp(&b.norm_squared()));
    points.extend(others.into_iter().take(n.saturating_sub(1)));
    points
}

/// The exhaustive label-free fit (see the module docs): `previous` is the goal to stay
/// near among tied fits; None for a formation it does not serve ([`exhaustive`]).
pub fn best_fit(
    formation: &Formation,
    seen_in_body: &[Vector2<f64>],
    previous: Option<Vector2<f64>>,
) -> Option<LabelFreeFit> {
    if !exhaustive(formation) {
        return None;
    }
    let n = formation.len();
    let points = me_and_nearest(n, seen_in_body);
    if points.len() < 3 {
        return None;
    }
    let vertices = formation.target_positions();
    let mut fits = Vec::new();
    let mut chosen = Vec::with_capacity(points.len());
    let mut used = vec![false; n];
    assignments(
        points.len(),
        &mut used,
        &mut chosen,
        &mut |sigma: &[usize]| fits.push(fit_assignment(&points, &vertices, sigma)),
    );
    let best = fits
        .iter()
        .map(|(residual, _)| *residual)
        .fold(f64::INFINITY, f64::min);
    let margin = (TIE_MARGIN_REL * formation.scale()).powi(2);
    let tied = fits
        .iter()
        .filter(|(residual, _)| *residual <= best + margin);
    let pick = match previous {
        Some(p) => tied.min_by(|a, b| {
            (a.1.goal_in_body - p)
                .norm_squared()
                .total_cmp(&(b.1.goal_in_body - p).norm_squared())
        }),
        None => tied.min_by(|a, b| a.0.total_cmp(&b.0)),
    };
    pick.map(|(_, fit)| *fit)
}

/// Visit every injective map of `m` points into the vertices, as the list of vertices
/// given to points 0, 1, ….
fn assignments(
    m: usize,
    used: &mut [bool],
    chosen: &mut Vec<usize>,
    visit: &mut impl FnMut(&[usize]),
) {
    if chosen.len() == m {
        visit(chosen);
        return;
    }
    for v in 0..used.len() {
        if !used[v] {
            used[v] = true;
            chosen.push(v);
            assignments(m, used, chosen, visit);
            chosen.pop();
            used[v] = false;
        }
    }
}

/// Residual (m²) of the best proper rigid placement of the vertices `sigma[k]` on
/// `points[k]`, and where it puts point 0 (me).
fn fit_assignment(
    points: &[Vector2<f64>],
    vertices: &[Vector2<f64>],
    sigma: &[usize],
) -> (f64, LabelFreeFit) {
    let pairs: Vec<(Vector2<f64>, Vector2<f64>)> = sigma
        .iter()
        .zip(points)
        .map(|(&v, p)| (vertices[v], *p))
        .collect();
    let placed = Placement::of(&pairs);
    (
        placed.residual,
        LabelFreeFit {
            goal_in_body: placed.apply(vertices[sigma[0]]),
            my_vertex: sigma[0],
            rotation: placed.rotation,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The square's corners as the robot at `me` sees them (axis-aligned body frame).
    fn seen_from(corners: &[Vector2<f64>], me: usize) -> Vec<Vector2<f64>> {
        corners
            .iter()
            .enumerate()
            .filter(|(k, _)| *k != me)
            .map(|(_, c)| c - corners[me])
            .collect()
    }

    #[test]
    fn a_robot_on_the_shape_already_is_at_its_goal_whoever_it_is() {
        let square = Formation::defensive(8.0).unwrap();
        let corners = [
            Vector2::new(10.0, 10.0),
            Vector2::new(18.0, 10.0),
            Vector2::new(18.0, 18.0),
            Vector2::new(10.0, 18.0),
        ];
        for me in 0..4 {
            let fit = best_fit(&square, &seen_from(&corners, me), None).unwrap();
            assert!(fit.goal_in_body.norm() < 1e-9, "{me}: {fit:?}");
        }
    }

    #[test]
    fn every_robot_finds_the_same_goal_for_every_tank() {
        // A lopsided start, each robot with its own heading: the goals each robot
        // computes for itself in its own body frame, put back in the world, form the
        // shape with each tank at a distinct vertex, so the fits agree.
        let wedge = Formation::offensive1(8.0).unwrap();
        let start = [
            Vector2::new(0.0, 0.0),
            Vector2::new(9.0, 2.0),
            Vector2::new(4.0, 11.0),
            Vector2::new(-3.0, 7.0),
        ];
        let headings = [0.3_f64, -2.0, 1.4, 2.9];
        let turn = |me: usize| (headings[me].cos(), headings[me].sin());
        let fits: Vec<LabelFreeFit> = (0..4)
            .map(|me| {
                let (c, s) = turn(me);
                // World offsets turned into my body frame (by −heading).
                let seen: Vec<Vector2<f64>> = seen_from(&start, me)
                    .iter()
                    .map(|w| Vector2::new(c * w.x + s * w.y, -s * w.x + c * w.y))
                    .collect();
                best_fit(&wedge, &seen, None).unwrap()
            })
            .collect();
        let goals: Vec<Vector2<f64>> = (0..4)
            .map(|me| start[me] + crate::law::motion::rotate(turn(me), fits[me].goal_in_body))
            .collect();
        let vertices: Vec<usize> = fits.iter().map(|f| f.my_vertex).collect();
        let mut distinct = vertices.clone();
        distinct.sort_unstable();
        distinct.dedup();
        assert_eq!(
            distinct.len(),
            4,
            "two robots took one vertex: {vertices:?}"
        );
        for i in 0..4 {
            for j in 0..4 {
                let d = (goals[i] - goals[j]).norm();
                let want = wedge.target_distance(vertices[i], vertices[j]);
                assert!((d - want).abs() < 1e-9, "{i},{j}: {d} vs {want}");
            }
        }
    }

    #[test]
    fn a_tied_fit_keeps_the_last_goal() {
        // Three robots on a line, equally far from two placements of a square's
        // corners; with a previous goal the robot stays with it.
        let square = Formation::defensive(8.0).unwrap();
        let seen = [Vector2::new(8.0, 0.0), Vector2::new(16.0, 0.0)];
        let free = best_fit(&square, &seen, None).unwrap();
        let mirrored = Vector2::new(free.goal_in_body.x, -free.goal_in_body.y);
        assert!(
            (free.goal_in_body - mirrored).norm() > 1.0,
            "no tie: {free:?}"
        );
        let kept = best_fit(&square, &seen, Some(mirrored)).unwrap();
        assert!(
            (kept.goal_in_body - mirrored).norm() < 1e-6,
            "{kept:?} vs {mirrored}"
        );
    }

    #[test]
    fn large_or_sparse_formations_are_searched_not_enumerated() {
        assert!(!exhaustive(&Formation::regular_polygon(8, 8.0).unwrap()));
        let cycle = Formation::defensive(8.0)
            .unwrap()
            .with_edges(&[(0, 1), (1, 2), (2, 3), (3, 0)])
            .unwrap();
        assert!(!exhaustive(&cycle));
        assert!(exhaustive(&Formation::defensive(8.0).unwrap()));
        assert!(
            best_fit(
                &cycle,
                &[Vector2::new(8.0, 0.0), Vector2::new(8.0, 8.0)],
                None
            )
            .is_none()
        );
    }

    #[test]
    fn a_large_team_robot_that_sees_one_hull_closes_on_it() {
        let grid = Formation::grid(16, 8.0).unwrap();
        let fit = LabelFree::default()
            .update(
                &grid,
                &[Vector2::new(20.0, 0.0)],
                EgoMotion::default(),
                40.0,
            )
            .unwrap();
        assert!(
            (fit.goal_in_body - Vector2::new(12.0, 0.0)).norm() < 1e-9,
            "{fit:?}"
        );
    }

    #[test]
    fn a_hull_at_the_edge_of_sight_holds_back_only_a_goal_away_from_it() {
        // Me at vertex 0 of a 16-ring, a hull 35 m ahead (beyond 0.8 · 40 m).
        let ring = Formation::ring(16, 8.0).unwrap();
        let q = ring.target_positions();
        let points = [Vector2::zeros(), Vector2::new(35.0, 0.0)];
        let found =
            |sigma: Vec<usize>, goal: Vector2<f64>| super::super::label_free_search::Found {
                residual: 0.0,
                copy: Placed {
                    rotation: (1.0, 0.0),
                    translation: Vector2::zeros(),
                },
                fit: LabelFreeFit {
                    goal_in_body: goal,
                    my_vertex: sigma[0],
                    rotation: (1.0, 0.0),
                },
                sigma,
            };
        let away = Vector2::new(-5.0, 3.0);
        // The copy puts it at my neighbour (8 m): the part away from it goes.
        let held = keep_in_view(&found(vec![0, 1], away), &points, &q, 40.0);
        assert!((held - Vector2::new(0.0, 3.0)).norm() < 1e-9, "{held}");
        // Toward it, nothing is held back.
        let toward = Vector2::new(5.0, 3.0);
        assert_eq!(
            keep_in_view(&found(vec![0, 1], toward), &points, &q, 40.0),
            toward
        );
        // The copy puts it across the ring (41 m): it is meant to be that far.
        assert_eq!(
            keep_in_view(&found(vec![0, 8], away), &points, &q, 40.0),
            away
        );
    }

    #[test]
    fn non_finite_hulls_are_no_points() {
        let square = Formation::defensive(8.0).unwrap();
        let seen = [
            Vector2::new(8.0, 0.0),
            Vector2::new(f64::NAN, 1.0),
            Vector2::new(8.0, 8.0),
            Vector2::new(0.0, 8.0),
        ];
        let fit = best_fit(&square, &seen, None).unwrap();
        assert!(fit.goal_in_body.norm() < 1e-9, "{fit:?}");
    }

    #[test]
    fn the_last_goal_is_carried_by_odometry() {
        // Three on a line (two tied placements, mirror images across it). The robot
        // turns half round on the spot (the configuration is the same) remembering the
        // placement that a robot with no memory would not take: it keeps that one,
        // carried into its new body frame.
        let square = Formation::defensive(8.0).unwrap();
        let seen = [Vector2::new(8.0, 0.0), Vector2::new(16.0, 0.0)];
        let ego = EgoMotion {
            translation: Vector2::zeros(),
            rotation: std::f64::consts::PI,
        };
        let moved: Vec<Vector2<f64>> = seen.iter().map(|p| ego.apply(*p)).collect();
        let fresh = best_fit(&square, &moved, None).unwrap();
        // The other placement, in the new body frame (the line is its x axis) and in the
        // old one (turned back by the half turn).
        let other = Vector2::new(fresh.goal_in_body.x, -fresh.goal_in_body.y);
        assert!(
            (other - fresh.goal_in_body).norm() > 1.0,
            "no tie: {fresh:?}"
        );
        let mut memory = LabelFree {
            last_goal_in_body: Some(-other),
            ..LabelFree::default()
        };
        let kept = memory.update(&square, &moved, ego, f64::INFINITY).unwrap();
        assert!(
            (kept.goal_in_body - other).norm() < 1e-6,
            "{kept:?} vs {other}"
        );
    }
}
