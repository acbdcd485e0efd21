//! The label-free fit for teams the exhaustive fit of [`super::label_free`] does not serve
//! (more than six robots, or a sparse graph): a search instead of every assignment.
//!
//! The problem differs in one way: the copy is placed on the hulls I see, not on me, and
//! I go where it puts the vertex I am given: over injective σ (points → vertices, me
//! point 0) and proper rigid motions (R, t), min Σ_{k ≥ 1} ‖R q_σ(k) + t − p_k‖². It is
//! solved by alternating the two halves (ICP): for a placement, give each point, me
//! included, a vertex (the closest point–vertex pairs first, each point and vertex once);
//! for the assignment, the least-squares placement (`aligned::Placement`) on the
//! others; until the assignment repeats, at most [`ITERATIONS`] times; then placed once
//! more without the others whose misfit is far above the median ([`TRIM_FACTOR`]). That
//! finds a local minimum, so it is started from many placements: every
//! directed edge (v, u) of the shape's graph laid with v on me and u toward the nearest
//! hull I see (2·|E| starts, 64 for the 16-ring), and the copy I held last tick, carried
//! into this body frame by my odometry. The full search runs every
//! [`SEARCH_EVERY_TICKS`] ticks; between, only the carried copy is refined, which is what
//! keeps the cost per tick near that of one fit.
//!
//! A robot that sees part of the team fits the whole shape to what it sees: the vertices
//! no point takes are left empty, so neighbours whose views overlap place copies that
//! agree where they overlap, and a configuration where every robot's view (itself
//! included) is a piece of one copy of the shape is a fixed point of every robot's fit.
//! Not every fixed point is the shape (a ring bent into a larger loop, a wedge whose
//! lone last-row tank stands at the wrong corner, measured in the README).

use nalgebra::Vector2;

use super::aligned::Placement;
use super::label_free::LabelFreeFit;
use crate::Formation;
use crate::association::EgoMotion;

/// Ticks between full searches (1 s at 20 Hz); between them the copy held is refined.
pub const SEARCH_EVERY_TICKS: u32 = 20;

/// A point this near the line of sight to a vertex (m, about a hull's half length)
/// hides it.
pub const OCCLUDED_WITHIN_M: f64 = 1.5;

/// A point whose misfit exceeds this many times the median is left out of the final
/// placement ([`Search::refine`]).
pub const TRIM_FACTOR: f64 = 3.0;

/// Misfits up to this are never left out, m.
pub const TRIM_FLOOR_M: f64 = 0.2;

/// Most assignment–placement rounds from one start.
pub const ITERATIONS: usize = 6;

/// A placed copy of the shape: the vertex q lies at `rotation · q + translation` in the
/// body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placed {
    /// (cos, sin) of the rotation from the shape's frame to the body frame.
    pub rotation: (f64, f64),
    /// m, body frame.
    pub translation: Vector2<f64>,
}

impl Placed {
    fn put(&self, q: Vector2<f64>) -> Vector2<f64> {
        super::motion::rotate(self.rotation, q) + self.translation
    }

    fn of(placement: &Placement) -> Self {
        // `Placement::apply(q) = R (q − q̄) + p̄`, so t = apply(0).
        Self {
            rotation: placement.rotation,
            translation: placement.apply(Vector2::zeros()),
        }
    }

    /// The same copy, in the body frame after `ego`.
    pub fn carried(&self, ego: EgoMotion) -> Self {
        let (c, s) = self.rotation;
        let (ec, es) = ((-ego.rotation).cos(), (-ego.rotation).sin());
        Self {
            rotation: (ec * c - es * s, es * c + ec * s),
            translation: ego.apply(self.translation),
        }
    }
}

/// One robot's search: the shape's vertices and the points it sees (me first).
pub struct Search<'a> {
    vertices: &'a [Vector2<f64>],
    points: &'a [Vector2<f64>],
}

/// A refined start: its residual (m², over the points), the copy, the fit it gives me.
#[derive(Debug, Clone)]
pub struct Found {
    /// m², summed over the other points (not me), before the trimmed placement.
    pub residual: f64,
    /// The copy it settled on.
    pub copy: Placed,
    /// What that copy gives me.
    pub fit: LabelFreeFit,
    /// Each point's vertex.
    pub sigma: Vec<usize>,
}

impl<'a> Search<'a> {
    /// A search of `vertices` on `points` (me, at the origin, first).
    pub fn new(vertices: &'a [Vector2<f64>], points: &'a [Vector2<f64>]) -> Self {
        Self { vertices, points }
    }

    /// Every start of the full search: each directed edge of `formation`'s graph laid
    /// from me toward the nearest other point.
    pub fn starts(&self, formation: &Formation) -> Vec<Placed> {
        let Some(nearest) = self.points.get(1) else {
            return Vec::new();
        };
        let toward = nearest.y.atan2(nearest.x);
        formation
            .edges()
            .iter()
            .flat_map(|&(i, j)| [(i, j), (j, i)])
            .map(|(v, u)| {
                let along = self.vertices[u] - self.vertices[v];
                let angle = toward - along.y.atan2(along.x);
                let rotation = (angle.cos(), angle.sin());
                Placed {
                    rotation,
                    translation: -super::motion::rotate(rotation, self.vertices[v]),
                }
            })
            .collect()
    }

    /// Refine `start` by alternating assignment and placement.
    pub fn refine(&self, start: Placed) -> Found {
        let mut copy = start;
        let mut last: Option<Vec<usize>> = None;
        let mut placement = None;
        for _ in 0..ITERATIONS {
            let sigma = self.assign(&copy);
            if last.as_ref() == Some(&sigma) {
                break;
            }
            // Placed on the others only: I go where they put my vertex. With me in the
            // fit, a robot outside the team beside a hole in it settles for a copy
            // shifted onto itself that leaves the others misfitted, and none moves (16-tank
            // wedge: 3 of 16 seeds formed that way, 10 of 16 this way).
            let pairs: Vec<(Vector2<f64>, Vector2<f64>)> = sigma
                .iter()
                .zip(self.points)
                .skip(1)
                .map(|(&v, p)| (self.vertices[v], *p))
                .collect();
            let placed = Placement::of(&pairs);
            copy = Placed::of(&placed);
            placement = Some((placed.residual, sigma[0]));
            last = Some(sigma);
        }
        let (residual, my_vertex) = placement.unwrap_or((f64::INFINITY, 0));
        let sigma = last.unwrap_or_else(|| (0..self.points.len()).collect());
        let copy = self.trimmed(copy, &sigma);
        Found {
            sigma,
            residual,
            copy,
            fit: LabelFreeFit {
                goal_in_body: copy.put(self.vertices[my_vertex]),
                my_vertex,
                rotation: copy.rotation,
            },
        }
    }

    /// `copy` placed again on the others whose misfit is within [`TRIM_FACTOR`] times
    /// the median misfit (or [`TRIM_FLOOR_M`]): a hull seen in part (behind another) has
    /// its centre estimated up to a metre off, and held in the fit it moves my goal by
    /// more than the 2% of S a formed team is judged by (16-tank annulus).
    fn trimmed(&self, copy: Placed, sigma: &[usize]) -> Placed {
        let misfit: Vec<f64> = sigma
            .iter()
            .zip(self.points)
            .skip(1)
            .map(|(&v, p)| (copy.put(self.vertices[v]) - p).norm())
            .collect();
        let mut sorted = misfit.clone();
        sorted.sort_unstable_by(f64::total_cmp);
        let Some(&median) = sorted.get(sorted.len() / 2) else {
            return copy;
        };
        let bound = (TRIM_FACTOR * median).max(TRIM_FLOOR_M);
        let kept: Vec<(Vector2<f64>, Vector2<f64>)> = sigma
            .iter()
            .zip(self.points)
            .skip(1)
            .zip(&misfit)
            .filter(|(_, e)| **e <= bound)
            .map(|((&v, p), _)| (self.vertices[v], *p))
            .collect();
        if kept.len() < 2 || kept.len() == misfit.len() {
            return copy;
        }
        Placed::of(&Placement::of(&kept))
    }

    /// How many vertices of `found`'s copy stand within `keep` of me, in plain view (no
    /// point I see stands within [`OCCLUDED_WITHIN_M`] of the line to it, nearer), and
    /// are taken by no point: where the copy says a tank should be seen and none is.
    pub fn empty_in_view(&self, found: &Found, keep: f64) -> usize {
        let mut taken = vec![false; self.vertices.len()];
        for &v in &found.sigma {
            taken[v] = true;
        }
        let hidden = |w: Vector2<f64>| {
            let d = w.norm();
            self.points[1..].iter().any(|p| {
                let along = p.dot(&w) / d;
                along > 0.0
                    && along < d - OCCLUDED_WITHIN_M
                    && (p - w * (along / d)).norm() < OCCLUDED_WITHIN_M
            })
        };
        self.vertices
            .iter()
            .zip(&taken)
            .filter(|(_, t)| !**t)
            .map(|(q, _)| found.copy.put(*q))
            .filter(|w| w.norm() < keep && !hidden(*w))
            .count()
    }

    /// Each point's vertex under `copy`: the closest point–vertex pairs first, each
    /// point and each vertex taken once (ties by index, so every robot computes the
    /// same). Needs no more points than vertices.
    fn assign(&self, copy: &Placed) -> Vec<usize> {
        let placed: Vec<Vector2<f64>> = self.vertices.iter().map(|q| copy.put(*q)).collect();
        let mut pairs: Vec<(f64, usize, usize)> =
            Vec::with_capacity(self.points.len() * placed.len());
        for (k, p) in self.points.iter().enumerate() {
            for (v, q) in placed.iter().enumerate() {
                pairs.push(((p - q).norm_squared(), k, v));
            }
        }
        pairs.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        let mut sigma = vec![usize::MAX; self.points.len()];
        let mut taken = vec![false; placed.len()];
        let mut left = self.points.len();
        for (_, k, v) in pairs {
            if sigma[k] == usize::MAX && !taken[v] {
                sigma[k] = v;
                taken[v] = true;
                left -= 1;
                if left == 0 {
                    break;
                }
            }
        }
        sigma
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::law::label_free::LabelFree;

    /// What robot `me` at `at[me]` with heading `heading` sees: the others in its body
    /// frame.
    fn seen(at: &[Vector2<f64>], me: usize, heading: f64) -> Vec<Vector2<f64>> {
        let (c, s) = (heading.cos(), heading.sin());
        at.iter()
            .enumerate()
            .filter(|(k, _)| *k != me)
            .map(|(_, w)| {
                let d = w - at[me];
                Vector2::new(c * d.x + s * d.y, -s * d.x + c * d.y)
            })
            .collect()
    }

    fn grid16() -> Formation {
        Formation::grid(16, 8.0).unwrap()
    }

    #[test]
    fn a_team_on_the_shape_is_at_its_goals_whoever_is_where() {
        for f in [grid16(), Formation::ring(16, 8.0).unwrap()] {
            // The shape turned, moved and relabelled (robot k at vertex 5k mod 16).
            let q = f.target_positions();
            let (c, s) = (0.7_f64.cos(), 0.7_f64.sin());
            let at: Vec<Vector2<f64>> = (0..16)
                .map(|k| {
                    let v = q[(5 * k) % 16];
                    Vector2::new(c * v.x - s * v.y + 30.0, s * v.x + c * v.y - 4.0)
                })
                .collect();
            for me in 0..16 {
                let fit = LabelFree::default()
                    .update(
                        &f,
                        &seen(&at, me, 0.3 * me as f64),
                        EgoMotion::default(),
                        40.0,
                    )
                    .unwrap();
                assert!(fit.goal_in_body.norm() < 1e-6, "{me}: {fit:?}");
            }
        }
    }
}
