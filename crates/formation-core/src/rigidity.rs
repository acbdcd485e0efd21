//! Rigidity analysis of a formation's framework (graph + target positions).
//!
//! Facts used (DESIGN.md fact 9, 6): a planar framework of n points is infinitesimally
//! rigid iff its rigidity matrix has rank 2n − 3; the local convergence rate of the
//! gradient laws is set by the *rigidity eigenvalue* (the smallest non-trivial eigenvalue
//! of RᵀR with unit-vector rows), not by the Laplacian's λ2.

use nalgebra::{DMatrix, SymmetricEigen, Vector2};

use crate::{Formation, RobotId};

/// Relative tolerance of the rank test: a singular value counts when it exceeds
/// `RANK_TOLERANCE` × the largest singular value of the unit-row rigidity matrix.
pub const RANK_TOLERANCE: f64 = 1e-9;

/// Whether the framework is determined up to congruence by its edge lengths.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum GlobalRigidity {
    /// Globally rigid (complete graph on points spanning the plane).
    Yes,
    /// Not decidable by the tests implemented here (any non-complete graph).
    Unknown,
}

/// Rigidity figures of a formation.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct RigidityReport {
    /// Robots n.
    pub robots: usize,
    /// Edges m.
    pub edges: usize,
    /// Rank of the rigidity matrix (tolerance [`RANK_TOLERANCE`]).
    pub rank: usize,
    /// 2n − 3, the rank of an infinitesimally rigid planar framework.
    pub required_rank: usize,
    /// `rank == required_rank`.
    pub infinitesimally_rigid: bool,
    /// Smallest non-trivial eigenvalue of RᵀR with unit-vector rows (0 when not rigid).
    pub rigidity_eigenvalue: f64,
    /// Algebraic connectivity of the (unweighted) graph Laplacian.
    pub laplacian_lambda2: f64,
    /// Global rigidity where decidable.
    pub global: GlobalRigidity,
}

/// Rigidity matrix with unit-vector rows: row e = (i, j) has `(p_i − p_j)/|p_i − p_j|` in
/// the columns of i and its negation in those of j. Shape m × 2n.
pub fn rigidity_matrix(positions: &[Vector2<f64>], edges: &[(RobotId, RobotId)]) -> DMatrix<f64> {
    let n = positions.len();
    let mut r = DMatrix::zeros(edges.len(), 2 * n);
    for (row, &(i, j)) in edges.iter().enumerate() {
        let d = positions[i] - positions[j];
        let norm = d.norm();
        // Coincident points give a zero row rather than NaN: that edge constrains nothing.
        let u = if norm > 0.0 {
            d / norm
        } else {
            Vector2::zeros()
        };
        r[(row, 2 * i)] = u.x;
        r[(row, 2 * i + 1)] = u.y;
        r[(row, 2 * j)] = -u.x;
        r[(row, 2 * j + 1)] = -u.y;
    }
    r
}

/// Analyse a framework given by positions and edges.
pub fn analyse(positions: &[Vector2<f64>], edges: &[(RobotId, RobotId)]) -> RigidityReport {
    let n = positions.len();
    let required_rank = (2 * n).saturating_sub(3);
    let r = rigidity_matrix(positions, edges);
    let singular = r.clone().svd(false, false).singular_values;
    let max_sv = singular.iter().fold(0.0_f64, |m, &s| m.max(s));
    let rank = singular
        .iter()
        .filter(|&&s| s > RANK_TOLERANCE * max_sv.max(1e-300))
        .count();
    let infinitesimally_rigid = rank == required_rank && n >= 2;

    let rtr = r.transpose() * &r;
    let mut eig: Vec<f64> = SymmetricEigen::new(rtr)
        .eigenvalues
        .iter()
        .copied()
        .collect();
    eig.sort_by(f64::total_cmp);
    let rigidity_eigenvalue = if infinitesimally_rigid {
        eig.get(3).copied().unwrap_or(0.0)
    } else {
        0.0
    };

    let mut lap = DMatrix::<f64>::zeros(n, n);
    for &(i, j) in edges {
        lap[(i, i)] += 1.0;
        lap[(j, j)] += 1.0;
        lap[(i, j)] -= 1.0;
        lap[(j, i)] -= 1.0;
    }
    let mut lap_eig: Vec<f64> = SymmetricEigen::new(lap)
        .eigenvalues
        .iter()
        .copied()
        .collect();
    lap_eig.sort_by(f64::total_cmp);
    let laplacian_lambda2 = lap_eig.get(1).copied().unwrap_or(0.0).max(0.0);

    let complete = edges.len() == n * (n - 1) / 2;
    // K_n is globally rigid whenever its points span the plane, which for a complete
    // graph is exactly infinitesimal rigidity. Other graphs need a stress-matrix test
    // (Connelly; Gortler–Healy–Thurston) that is not implemented: say so.
    let global = if complete && infinitesimally_rigid {
        GlobalRigidity::Yes
    } else {
        GlobalRigidity::Unknown
    };

    RigidityReport {
        robots: n,
        edges: edges.len(),
        rank,
        required_rank,
        infinitesimally_rigid,
        rigidity_eigenvalue,
        laplacian_lambda2,
        global,
    }
}

impl Formation {
    /// Rigidity report of this formation at its target positions.
    pub fn rigidity(&self) -> RigidityReport {
        analyse(&self.target_positions(), self.edges())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unit_square_rigidity_eigenvalue_is_two() {
        let r = Formation::defensive(1.0).unwrap().rigidity();
        assert!(r.infinitesimally_rigid);
        assert!(
            (r.rigidity_eigenvalue - 2.0).abs() < 1e-9,
            "{}",
            r.rigidity_eigenvalue
        );
        assert!((r.laplacian_lambda2 - 4.0).abs() < 1e-9);
        assert_eq!(r.global, GlobalRigidity::Yes);
    }

    #[test]
    fn line_of_four_tanks_is_not_infinitesimally_rigid() {
        let line: Vec<_> = (0..4).map(|k| Vector2::new(k as f64, 0.0)).collect();
        let f = Formation::from_vertices("line", &line, 5.0).unwrap();
        let r = f.rigidity();
        assert!(!r.infinitesimally_rigid);
        assert!(r.rank < r.required_rank);
        assert_eq!(r.global, GlobalRigidity::Unknown);
    }
}
