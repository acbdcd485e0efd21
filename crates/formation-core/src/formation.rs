//! Commanded formations: a reference shape, a scale S and a sensing/control graph.
//!
//! A robot holds only the reference distances `D*_ij = S · |u_i − u_j|` of its formation
//! (its "memory of what the formation looks like"); the shape is stored as unit-scale
//! vertices `u_i` so that every distance matrix the crate hands out is realizable in the
//! plane by construction.

use nalgebra::{DMatrix, SymmetricEigen, Vector2};

use crate::FormationError;

/// Index of a robot within its formation, `0..n`.
pub type RobotId = usize;

/// Relative tolerance of the planarity test: a distance matrix is accepted when its best
/// planar embedding (classical multidimensional scaling) reproduces every entry to within
/// `PLANAR_TOLERANCE` × the largest distance.
pub const PLANAR_TOLERANCE: f64 = 1e-3;

/// A commanded formation. Invariants: at least 3 robots, finite distinct vertices, every
/// edge joins two distinct existing robots, no robot is isolated, `scale > 0`.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Formation {
    name: String,
    /// Shape at scale 1, centred on its centroid (unitless).
    unit_vertices: Vec<Vector2<f64>>,
    /// S, metres per unit.
    scale: f64,
    /// Undirected edges `(i, j)` with `i < j`, sorted.
    edges: Vec<(RobotId, RobotId)>,
}

impl Formation {
    /// A formation from unit-scale vertex coordinates, on the complete graph.
    pub fn from_vertices(
        name: impl Into<String>,
        unit_vertices: &[Vector2<f64>],
        scale: f64,
    ) -> Result<Self, FormationError> {
        let n = unit_vertices.len();
        if n < 3 {
            return Err(FormationError::TooFewRobots(n));
        }
        check_scale(scale)?;
        for (index, v) in unit_vertices.iter().enumerate() {
            if !v.x.is_finite() || !v.y.is_finite() {
                return Err(FormationError::NonFiniteVertex {
                    index,
                    x: v.x,
                    y: v.y,
                });
            }
        }
        let diameter = max_pairwise_distance(unit_vertices);
        for i in 0..n {
            for j in i + 1..n {
                let distance = (unit_vertices[i] - unit_vertices[j]).norm();
                if distance <= 1e-9 * diameter.max(1e-300) {
                    return Err(FormationError::CoincidentVertices { i, j, distance });
                }
            }
        }
        let centroid = unit_vertices.iter().sum::<Vector2<f64>>() / n as f64;
        Ok(Self {
            name: name.into(),
            unit_vertices: unit_vertices.iter().map(|v| v - centroid).collect(),
            scale,
            edges: complete_graph(n),
        })
    }

    /// A formation from a unit-scale distance matrix (row `i`, column `j` = distance
    /// between robots `i` and `j` before scaling), on the complete graph.
    ///
    /// The matrix must be square, symmetric, with a zero diagonal and finite non-negative
    /// entries, and realizable in the plane (checked by classical multidimensional scaling,
    /// see [`PLANAR_TOLERANCE`]).
    pub fn from_distances(
        name: impl Into<String>,
        unit_distances: &[Vec<f64>],
        scale: f64,
    ) -> Result<Self, FormationError> {
        let n = unit_distances.len();
        if n < 3 {
            return Err(FormationError::TooFewRobots(n));
        }
        for (row, r) in unit_distances.iter().enumerate() {
            if r.len() != n {
                return Err(FormationError::NotSquare {
                    row,
                    len: r.len(),
                    expected: n,
                });
            }
        }
        for i in 0..n {
            for j in 0..n {
                let value = unit_distances[i][j];
                if !value.is_finite() || value < 0.0 {
                    return Err(FormationError::BadDistance { i, j, value });
                }
            }
        }
        for i in 0..n {
            let value = unit_distances[i][i];
            if value != 0.0 {
                return Err(FormationError::NonZeroDiagonal { i, value });
            }
            for j in i + 1..n {
                let (a, b) = (unit_distances[i][j], unit_distances[j][i]);
                if (a - b).abs() > 1e-9 * a.abs().max(b.abs()).max(1.0) {
                    return Err(FormationError::NotSymmetric { i, j, a, b });
                }
            }
        }
        let vertices = planar_embedding(unit_distances)?;
        Self::from_vertices(name, &vertices, scale)
    }

    /// Replace the sensing/control graph by an explicit undirected edge list.
    pub fn with_edges(mut self, edges: &[(RobotId, RobotId)]) -> Result<Self, FormationError> {
        let n = self.len();
        let mut sorted = Vec::with_capacity(edges.len());
        for (index, &(i, j)) in edges.iter().enumerate() {
            if i >= n || j >= n || i == j {
                return Err(FormationError::BadEdge { index, i, j, n });
            }
            sorted.push((i.min(j), i.max(j)));
        }
        sorted.sort_unstable();
        if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
            return Err(FormationError::DuplicateEdge {
                i: w[0].0,
                j: w[0].1,
            });
        }
        for robot in 0..n {
            if !sorted.iter().any(|&(i, j)| i == robot || j == robot) {
                return Err(FormationError::IsolatedRobot(robot));
            }
        }
        self.edges = sorted;
        Ok(self)
    }

    /// The same shape and graph at another scale.
    pub fn with_scale(mut self, scale: f64) -> Result<Self, FormationError> {
        check_scale(scale)?;
        self.scale = scale;
        Ok(self)
    }

    /// `defensive`: a square of side `scale`.
    pub fn defensive(scale: f64) -> Result<Self, FormationError> {
        Self::regular_polygon(4, scale).map(|f| f.named("defensive"))
    }

    /// `offensive`: an isosceles trapezium, base 2, top 1, height 1 (times `scale`).
    pub fn offensive(scale: f64) -> Result<Self, FormationError> {
        let v = [
            Vector2::new(-1.0, 0.0),
            Vector2::new(1.0, 0.0),
            Vector2::new(0.5, 1.0),
            Vector2::new(-0.5, 1.0),
        ];
        Self::from_vertices("offensive", &v, scale)
    }

    /// `offensive1`: a wedge (kite). Robot 0 leads, 1 and 2 flank, 3 trails.
    pub fn offensive1(scale: f64) -> Result<Self, FormationError> {
        let v = [
            Vector2::new(0.0, 1.2),
            Vector2::new(-1.0, 0.0),
            Vector2::new(1.0, 0.0),
            Vector2::new(0.0, -0.6),
        ];
        Self::from_vertices("offensive1", &v, scale)
    }

    /// `patrol`: the `defensive` square; the motion is each robot's share of the turn (see
    /// [`crate::law::motion`] and `RobotConfig::patrol_rate`).
    pub fn patrol(scale: f64) -> Result<Self, FormationError> {
        Self::defensive(scale).map(|f| f.named("patrol"))
    }

    /// A regular n-gon of side `scale`.
    pub fn regular_polygon(n: usize, scale: f64) -> Result<Self, FormationError> {
        if n < 3 {
            return Err(FormationError::TooFewRobots(n));
        }
        // Circumradius of a unit-side n-gon.
        let radius = 0.5 / (std::f64::consts::PI / n as f64).sin();
        let v: Vec<_> = (0..n)
            .map(|k| {
                let a = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
                Vector2::new(radius * a.cos(), radius * a.sin())
            })
            .collect();
        Self::from_vertices(format!("{n}-gon"), &v, scale)
    }

    /// A built-in by name (`defensive`, `offensive`, `offensive1`, `patrol`), or `None`.
    pub fn builtin(name: &str, scale: f64) -> Option<Result<Self, FormationError>> {
        match name {
            "defensive" => Some(Self::defensive(scale)),
            "offensive" => Some(Self::offensive(scale)),
            "offensive1" => Some(Self::offensive1(scale)),
            "patrol" => Some(Self::patrol(scale)),
            _ => None,
        }
    }

    /// Names accepted by [`Formation::builtin`].
    pub const BUILTIN_NAMES: [&'static str; 4] = ["defensive", "offensive", "offensive1", "patrol"];

    pub(crate) fn named(mut self, name: &str) -> Self {
        self.name = name.to_owned();
        self
    }

    /// The formation's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Number of robots.
    pub fn len(&self) -> usize {
        self.unit_vertices.len()
    }

    /// Always false: a formation has at least three robots.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Scale S, metres per unit.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// Undirected edges `(i, j)`, `i < j`, sorted.
    pub fn edges(&self) -> &[(RobotId, RobotId)] {
        &self.edges
    }

    /// Whether `i` and `j` are joined in the sensing graph.
    pub fn is_edge(&self, i: RobotId, j: RobotId) -> bool {
        self.edges.binary_search(&(i.min(j), i.max(j))).is_ok()
    }

    /// Whether the graph is complete.
    pub fn is_complete(&self) -> bool {
        let n = self.len();
        self.edges.len() == n * (n - 1) / 2
    }

    /// Neighbours of `i` in the sensing graph, ascending.
    pub fn neighbours(&self, i: RobotId) -> impl Iterator<Item = RobotId> + '_ {
        self.edges.iter().filter_map(move |&(a, b)| {
            if a == i {
                Some(b)
            } else if b == i {
                Some(a)
            } else {
                None
            }
        })
    }

    /// Target distance `D*_ij = S · |u_i − u_j|` in metres (defined for every pair, edge
    /// or not).
    pub fn target_distance(&self, i: RobotId, j: RobotId) -> f64 {
        self.scale * (self.unit_vertices[i] - self.unit_vertices[j]).norm()
    }

    /// Robot `i`'s target position in the formation frame (metres), or None past the
    /// end; the same value as `target_positions()[i]`, without building the whole list.
    pub fn target_position(&self, i: RobotId) -> Option<Vector2<f64>> {
        self.unit_vertices.get(i).map(|u| u * self.scale)
    }

    /// Distance from the centre to the outermost vertex, m.
    pub fn radius(&self) -> f64 {
        self.unit_vertices
            .iter()
            .map(|u| u.norm() * self.scale)
            .fold(0.0, f64::max)
    }

    /// Target positions in a formation frame (metres, centroid at the origin).
    pub fn target_positions(&self) -> Vec<Vector2<f64>> {
        self.unit_vertices.iter().map(|u| u * self.scale).collect()
    }

    /// Edges whose ends cannot see each other where the shape stands: a third robot's
    /// target lies within `radius` m of the straight line between them (a hull centred
    /// there covers it; give half a hull's diagonal). A robot that cannot see an edge's
    /// far end serves it only through others (for a large `ring`, its second neighbours).
    pub fn edges_out_of_view(&self, radius: f64) -> Vec<(RobotId, RobotId)> {
        let p = self.target_positions();
        let blocked = |i: RobotId, j: RobotId| {
            let (a, ab) = (p[i], p[j] - p[i]);
            // Vertices are distinct (`from_vertices` refuses coincident ones); the floor
            // only keeps a degenerate edge from dividing by zero.
            let length_squared = ab.norm_squared().max(f64::MIN_POSITIVE);
            (0..p.len()).filter(|&k| k != i && k != j).any(|k| {
                let t = ((p[k] - a).dot(&ab) / length_squared).clamp(0.0, 1.0);
                (a + t * ab - p[k]).norm() < radius
            })
        };
        self.edges
            .iter()
            .copied()
            .filter(|&(i, j)| blocked(i, j))
            .collect()
    }

    /// The full target distance matrix in metres.
    pub fn target_distances(&self) -> Vec<Vec<f64>> {
        let n = self.len();
        (0..n)
            .map(|i| (0..n).map(|j| self.target_distance(i, j)).collect())
            .collect()
    }
}

fn check_scale(scale: f64) -> Result<(), FormationError> {
    if scale.is_finite() && scale > 0.0 {
        Ok(())
    } else {
        Err(FormationError::BadScale(scale))
    }
}

fn complete_graph(n: usize) -> Vec<(RobotId, RobotId)> {
    (0..n)
        .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
        .collect()
}

fn max_pairwise_distance(v: &[Vector2<f64>]) -> f64 {
    let mut m: f64 = 0.0;
    for i in 0..v.len() {
        for j in i + 1..v.len() {
            m = m.max((v[i] - v[j]).norm());
        }
    }
    m
}

/// Classical multidimensional scaling: the best planar point set for a distance matrix,
/// or why there is none.
fn planar_embedding(d: &[Vec<f64>]) -> Result<Vec<Vector2<f64>>, FormationError> {
    let n = d.len();
    let d2 = DMatrix::from_fn(n, n, |i, j| d[i][j] * d[i][j]);
    let centering = DMatrix::identity(n, n) - DMatrix::from_element(n, n, 1.0 / n as f64);
    let gram = -0.5 * &centering * d2 * &centering;
    let eig = SymmetricEigen::new(gram);
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let lambda = |k: usize| eig.eigenvalues[order[k]];
    let vertices: Vec<Vector2<f64>> = (0..n)
        .map(|i| {
            let coord = |k: usize| lambda(k).max(0.0).sqrt() * eig.eigenvectors[(i, order[k])];
            Vector2::new(coord(0), coord(1))
        })
        .collect();
    // The embedding is exact iff every eigenvalue past the second is zero; checking the
    // reproduced distances gives a tolerance in metres a user can reason about.
    let diameter = d.iter().flatten().fold(0.0_f64, |m, &x| m.max(x));
    let (mut worst, mut wi, mut wj, mut got) = (0.0, 0, 0, 0.0);
    for i in 0..n {
        for j in i + 1..n {
            let g = (vertices[i] - vertices[j]).norm();
            let e = (g - d[i][j]).abs();
            if e > worst {
                (worst, wi, wj, got) = (e, i, j, g);
            }
        }
    }
    if worst > PLANAR_TOLERANCE * diameter {
        let reason = if lambda(n - 1) < -PLANAR_TOLERANCE * lambda(0).abs() {
            "the distances violate the triangle/Cayley–Menger conditions (no Euclidean embedding)"
        } else {
            "the points need a third dimension"
        };
        return Err(FormationError::NotPlanar {
            reason: reason.to_owned(),
            i: wi,
            j: wj,
            wanted: d[wi][wj],
            got,
        });
    }
    Ok(vertices)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_from_distances_matches_square_from_vertices() {
        let s = 2f64.sqrt();
        let d = vec![
            vec![0.0, 1.0, s, 1.0],
            vec![1.0, 0.0, 1.0, s],
            vec![s, 1.0, 0.0, 1.0],
            vec![1.0, s, 1.0, 0.0],
        ];
        let f = Formation::from_distances("sq", &d, 8.0).unwrap();
        let g = Formation::defensive(8.0).unwrap();
        for i in 0..4 {
            for j in 0..4 {
                assert!((f.target_distance(i, j) - g.target_distance(i, j)).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn rejects_bad_matrices_naming_the_entry() {
        let bad = vec![
            vec![0.0, 1.0, 1.0],
            vec![1.0, 0.0, 1.0],
            vec![1.0, 1.5, 0.0],
        ];
        assert!(matches!(
            Formation::from_distances("x", &bad, 1.0),
            Err(FormationError::NotSymmetric { i: 1, j: 2, .. })
        ));
        let nan = vec![
            vec![0.0, f64::NAN, 1.0],
            vec![1.0, 0.0, 1.0],
            vec![1.0, 1.0, 0.0],
        ];
        assert!(matches!(
            Formation::from_distances("x", &nan, 1.0),
            Err(FormationError::BadDistance { i: 0, j: 1, .. })
        ));
        let neg = vec![
            vec![0.0, -1.0, 1.0],
            vec![-1.0, 0.0, 1.0],
            vec![1.0, 1.0, 0.0],
        ];
        assert!(matches!(
            Formation::from_distances("x", &neg, 1.0),
            Err(FormationError::BadDistance { .. })
        ));
        // Violates the triangle inequality: 1 + 1 < 3.
        let tri = vec![
            vec![0.0, 1.0, 3.0],
            vec![1.0, 0.0, 1.0],
            vec![3.0, 1.0, 0.0],
        ];
        assert!(matches!(
            Formation::from_distances("x", &tri, 1.0),
            Err(FormationError::NotPlanar { .. })
        ));
        // A regular tetrahedron needs three dimensions.
        let tet: Vec<Vec<f64>> = (0..4)
            .map(|i| (0..4).map(|j| if i == j { 0.0 } else { 1.0 }).collect())
            .collect();
        assert!(matches!(
            Formation::from_distances("x", &tet, 1.0),
            Err(FormationError::NotPlanar { .. })
        ));
        assert_eq!(
            Formation::from_distances("x", &[vec![0.0]], 1.0),
            Err(FormationError::TooFewRobots(1))
        );
        assert_eq!(
            Formation::defensive(0.0),
            Err(FormationError::BadScale(0.0))
        );
    }

    #[test]
    fn edge_lists_are_validated() {
        let f = Formation::defensive(1.0).unwrap();
        assert!(matches!(
            f.clone().with_edges(&[(0, 1), (1, 4)]),
            Err(FormationError::BadEdge { index: 1, .. })
        ));
        assert!(matches!(
            f.clone().with_edges(&[(0, 1), (1, 0), (2, 3)]),
            Err(FormationError::DuplicateEdge { i: 0, j: 1 })
        ));
        assert!(matches!(
            f.clone().with_edges(&[(0, 1), (1, 2)]),
            Err(FormationError::IsolatedRobot(3))
        ));
        let cycle = f.with_edges(&[(0, 1), (1, 2), (2, 3), (3, 0)]).unwrap();
        assert!(cycle.is_edge(3, 0) && !cycle.is_edge(0, 2) && !cycle.is_complete());
        assert_eq!(cycle.neighbours(0).collect::<Vec<_>>(), vec![1, 3]);
    }
}
