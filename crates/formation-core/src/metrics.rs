//! Formation metrics from positions in any common frame (the sim uses world ground
//! truth; a robot could use its own estimates).

use nalgebra::Vector2;

use crate::Formation;

/// Distance-error figures of a configuration against a formation, over its edges.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct DistanceErrors {
    /// Lyapunov function V = ½ Σ_edges (d − d*)², m².
    pub lyapunov: f64,
    /// max |d − d*| over edges, m.
    pub max_error: f64,
    /// RMS of (d − d*) over edges, m.
    pub rms_error: f64,
    /// `max_error / S`.
    pub max_error_rel: f64,
    /// `rms_error / S`.
    pub rms_error_rel: f64,
}

/// Distance errors of `positions` (robot i at index i) against `formation`.
pub fn distance_errors(formation: &Formation, positions: &[Vector2<f64>]) -> DistanceErrors {
    let (mut sum_sq, mut max_error) = (0.0, 0.0_f64);
    let edges = formation.edges();
    for &(i, j) in edges {
        let e = (positions[i] - positions[j]).norm() - formation.target_distance(i, j);
        sum_sq += e * e;
        max_error = max_error.max(e.abs());
    }
    let rms_error = (sum_sq / edges.len().max(1) as f64).sqrt();
    let s = formation.scale();
    DistanceErrors {
        lyapunov: 0.5 * sum_sq,
        max_error,
        rms_error,
        max_error_rel: max_error / s,
        rms_error_rel: rms_error / s,
    }
}

/// Largest n for which [`label_free_distance_errors`] tries every labelling (720 at 6).
pub const LABEL_FREE_EXHAUSTIVE_MAX: usize = 6;

/// Largest n for which [`label_free_distance_errors`] is offered: above
/// [`LABEL_FREE_EXHAUSTIVE_MAX`] it searches, 24 starts of up to 20 optimal assignments
/// (O(n³) each), every tick of a run judged label-free.
pub const LABEL_FREE_ERRORS_MAX: usize = 32;

/// [`distance_errors`] under the labelling of `positions` (any robot at any vertex) with
/// the smallest max error, for judging teams that cannot name each other. Up to
/// [`LABEL_FREE_EXHAUSTIVE_MAX`] robots it tries every labelling; above, the better of
/// robot i at vertex i and the labelling of the best least-squares copy of the shape
/// that [`shape_error`]'s search finds (reflections allowed: distances do not see them),
/// an upper bound of the smallest max error; above [`LABEL_FREE_ERRORS_MAX`] robots it
/// keeps robot i at vertex i.
pub fn label_free_distance_errors(
    formation: &Formation,
    positions: &[Vector2<f64>],
) -> DistanceErrors {
    let n = formation.len().min(positions.len());
    if n > LABEL_FREE_ERRORS_MAX {
        return distance_errors(formation, positions);
    }
    if n > LABEL_FREE_EXHAUSTIVE_MAX {
        let own = distance_errors(formation, positions);
        let target = formation.target_positions();
        let (_, perm) = iterative_labelling(&centred(&positions[..n]), &centred(&target[..n]));
        let mut relabelled = positions[..n].to_vec();
        for (k, &v) in perm.iter().enumerate() {
            relabelled[v] = positions[k];
        }
        let searched = distance_errors(formation, &relabelled);
        return if searched.max_error < own.max_error {
            searched
        } else {
            own
        };
    }
    let mut perm: Vec<usize> = (0..n).collect();
    let mut best: Option<DistanceErrors> = None;
    let mut relabelled = positions[..n].to_vec();
    permutations(&mut perm, 0, &mut |p| {
        // Robot k takes vertex p[k].
        for (k, &v) in p.iter().enumerate() {
            relabelled[v] = positions[k];
        }
        let e = distance_errors(formation, &relabelled);
        if best.is_none_or(|b| e.max_error < b.max_error) {
            best = Some(e);
        }
    });
    best.unwrap_or_else(|| distance_errors(formation, positions))
}

/// Lyapunov function V = ½ Σ_edges (d − d*)², m².
pub fn lyapunov(formation: &Formation, positions: &[Vector2<f64>]) -> f64 {
    distance_errors(formation, positions).lyapunov
}

/// Largest n for which [`shape_error`] tries every labelling (n! Procrustes fits).
pub const EXHAUSTIVE_LABELLING_MAX: usize = 8;

/// Shape error, metres: the RMS distance between `positions` and the formation's target
/// shape after the best relabelling, rotation, translation and reflection (no scaling).
/// Zero for any relabelled/rotated/reflected copy of the target, so a run can tell
/// "wrong shape" (large) from "right shape, other labels" (zero while the distance
/// errors are large).
///
/// Exact for n ≤ [`EXHAUSTIVE_LABELLING_MAX`]; above that the labelling is found by
/// alternating optimal assignment and Procrustes from several starts, which gives an
/// upper bound.
pub fn shape_error(formation: &Formation, positions: &[Vector2<f64>]) -> f64 {
    let target = formation.target_positions();
    let n = target.len().min(positions.len());
    let a = centred(&positions[..n]);
    let b = centred(&target[..n]);
    let best_sq = if n <= EXHAUSTIVE_LABELLING_MAX {
        let mut perm: Vec<usize> = (0..n).collect();
        let mut best = f64::INFINITY;
        permutations(&mut perm, 0, &mut |p| {
            best = best.min(procrustes_residual(&a, &b, p))
        });
        best
    } else {
        // The labelling the robots hold is one candidate too: the search's starts, 30°
        // apart, can all settle on worse labellings of a large grid (a converged 64-grid,
        // 0.45 % of S off with its own labels, scored 48 % of S without this).
        let own: Vec<usize> = (0..n).collect();
        iterative_labelling(&a, &b)
            .0
            .min(procrustes_residual(&a, &b, &own))
    };
    (best_sq.max(0.0) / n as f64).sqrt()
}

/// Least squares residual Σ |R a_k (+reflection) − b_{perm[k]}|² over proper and improper
/// rotations, for centred point sets (closed form in 2-D).
fn procrustes_residual(a: &[Vector2<f64>], b: &[Vector2<f64>], perm: &[usize]) -> f64 {
    let (mut dot, mut cross, mut dot_r, mut cross_r, mut norms) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (k, p) in a.iter().enumerate() {
        let q = b[perm[k]];
        let r = Vector2::new(p.x, -p.y);
        dot += p.dot(&q);
        cross += p.x * q.y - p.y * q.x;
        dot_r += r.dot(&q);
        cross_r += r.x * q.y - r.y * q.x;
        norms += p.norm_squared() + q.norm_squared();
    }
    let best = (dot * dot + cross * cross)
        .sqrt()
        .max((dot_r * dot_r + cross_r * cross_r).sqrt());
    norms - 2.0 * best
}

fn permutations(perm: &mut [usize], k: usize, visit: &mut impl FnMut(&[usize])) {
    if k == perm.len() {
        visit(perm);
        return;
    }
    for i in k..perm.len() {
        perm.swap(k, i);
        permutations(perm, k + 1, visit);
        perm.swap(k, i);
    }
}

/// The points less their centroid.
fn centred(v: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
    let c = v.iter().sum::<Vector2<f64>>() / v.len() as f64;
    v.iter().map(|p| p - c).collect()
}

/// The smallest Procrustes residual the labelling search finds from its starts, and its
/// labelling (point k at vertex perm[k]).
fn iterative_labelling(a: &[Vector2<f64>], b: &[Vector2<f64>]) -> (f64, Vec<usize>) {
    let n = a.len();
    let mut best = (f64::INFINITY, (0..n).collect::<Vec<usize>>());
    for reflect in [false, true] {
        for start in 0..12 {
            let angle = start as f64 * std::f64::consts::PI / 6.0;
            let (s, c) = angle.sin_cos();
            let mut moved: Vec<Vector2<f64>> = a
                .iter()
                .map(|p| {
                    let p = if reflect { Vector2::new(p.x, -p.y) } else { *p };
                    Vector2::new(c * p.x - s * p.y, s * p.x + c * p.y)
                })
                .collect();
            let mut last: Option<Vec<usize>> = None;
            for _ in 0..20 {
                let costs: Vec<f64> = moved
                    .iter()
                    .flat_map(|p| b.iter().map(move |q| (p - q).norm_squared()))
                    .collect();
                let perm: Vec<usize> = crate::assignment::assign(&costs, n, n)
                    .into_iter()
                    .enumerate()
                    .map(|(k, c)| c.unwrap_or(k))
                    .collect();
                // A labelling found twice in a row is a fixed point: the points are already
                // aligned for it, so every later iteration would find it again (and its
                // residual, which depends on the labelling alone, is counted).
                if last.as_ref() == Some(&perm) {
                    break;
                }
                let residual = procrustes_residual(a, b, &perm);
                if residual < best.0 {
                    best = (residual, perm.clone());
                }
                // Re-align with the optimal proper rotation for this labelling.
                let (mut dot, mut cross) = (0.0, 0.0);
                for (k, p) in moved.iter().enumerate() {
                    let q = b[perm[k]];
                    dot += p.dot(&q);
                    cross += p.x * q.y - p.y * q.x;
                }
                let (s, c) = cross.atan2(dot).sin_cos();
                moved = moved
                    .iter()
                    .map(|p| Vector2::new(c * p.x - s * p.y, s * p.x + c * p.y))
                    .collect();
                last = Some(perm);
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_free_errors_of_a_large_team_forgive_labels_but_not_shape() {
        let grid = Formation::grid(16, 8.0).unwrap();
        let q = grid.target_positions();
        // Robot k at vertex 7k mod 16, the whole turned by 1 rad and moved.
        let (c, s) = (1.0_f64.cos(), 1.0_f64.sin());
        let mut at: Vec<Vector2<f64>> = (0..16)
            .map(|k| {
                let v = q[(7 * k) % 16];
                Vector2::new(c * v.x - s * v.y + 50.0, s * v.x + c * v.y)
            })
            .collect();
        assert!(distance_errors(&grid, &at).max_error > 3.0);
        assert!(label_free_distance_errors(&grid, &at).max_error < 1e-9);
        at[3].x += 4.0;
        assert!(label_free_distance_errors(&grid, &at).max_error > 1.0);
    }

    #[test]
    fn label_free_errors_forgive_labels_but_not_shape() {
        let sq = Formation::defensive(8.0).unwrap();
        let p = sq.target_positions();
        // Robots 0 and 1 (neighbours on the square) swapped: the shape is right, the
        // labels are not (a side and a diagonal trade lengths).
        let swapped = vec![p[1], p[0], p[2], p[3]];
        assert!(distance_errors(&sq, &swapped).max_error_rel > 0.3);
        assert!(label_free_distance_errors(&sq, &swapped).max_error < 1e-9);
        // An 8 m × 12 m rectangle is wrong under every labelling (its diagonals are
        // 3.1 m longer than the square's, its long sides 4 m longer than a side).
        let rect: Vec<Vector2<f64>> = p.iter().map(|v| Vector2::new(v.x, 1.5 * v.y)).collect();
        assert!(label_free_distance_errors(&sq, &rect).max_error > 3.0);
    }

    #[test]
    fn wrong_rectangle_has_large_shape_error_right_shape_other_labels_has_none() {
        let sq = Formation::defensive(8.0).unwrap();
        let t = sq.target_positions();
        // Swap labels 1 and 2: distances are wrong, the shape is right.
        let relabelled = vec![t[0], t[2], t[1], t[3]];
        assert!(distance_errors(&sq, &relabelled).max_error > 1.0);
        assert!(shape_error(&sq, &relabelled) < 1e-9);
        // A 8 × 11.3 rectangle: the classic wrong equilibrium.
        let rect = vec![
            Vector2::new(0.0, 0.0),
            Vector2::new(8.0, 0.0),
            Vector2::new(8.0, 11.3),
            Vector2::new(0.0, 11.3),
        ];
        assert!(shape_error(&sq, &rect) > 0.5);
    }

    /// An 8 × 8 grid in its shape, with its own labels, turned by `angle` and shifted.
    fn turned_grid(angle: f64) -> (Formation, Vec<Vector2<f64>>) {
        let f = Formation::grid(64, 8.0).unwrap();
        let (s, c) = angle.sin_cos();
        let p = f
            .target_positions()
            .iter()
            .map(|q| Vector2::new(c * q.x - s * q.y + 30.0, s * q.x + c * q.y - 7.0))
            .collect();
        (f, p)
    }

    #[test]
    fn a_large_grid_in_its_shape_has_no_shape_error_at_any_angle() {
        for k in 0..24 {
            let (f, p) = turned_grid(k as f64 * std::f64::consts::PI / 48.0 + 0.13);
            let e = shape_error(&f, &p);
            assert!(e < 1e-6, "turned {k}: shape error {e}");
        }
    }

    #[test]
    fn iterative_labelling_finds_zero_for_a_shuffled_polygon() {
        let f = Formation::regular_polygon(10, 5.0).unwrap();
        let t = f.target_positions();
        let shuffled: Vec<_> = (0..10)
            .map(|k| t[(k * 3) % 10] + Vector2::new(4.0, -2.0))
            .collect();
        assert!(shape_error(&f, &shuffled) < 1e-6);
    }
}
