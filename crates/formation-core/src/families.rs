//! Formation families for teams of any size, each on a sparse rigid graph whose edges join
//! robots that stand near each other (DESIGN.md fact 11), so that a range-limited lidar
//! and radio can serve every edge.
//!
//! | family | shape at spacing S | graph |
//! |---|---|---|
//! | [`Formation::ring`] | regular n-gon of side S | each robot to its first and second neighbours (2n edges) |
//! | [`Formation::annulus`] | a ring in two staggered ranks: the inner a regular polygon of side S, the outer at S from its two inner neighbours | a closed triangle strip (2n edges from n = 5) |
//! | [`Formation::grid`] | phalanx: ⌈√n⌉ columns, rows at S, the last row partial | lattice edges plus one diagonal per cell |
//! | [`Formation::wedge`] | filled arrowhead: row r of a triangular lattice holds r + 1 robots, apex (robot 0) in front | the lattice triangles |
//! | [`Formation::line`] | line abreast in two staggered ranks | a triangle strip (2n − 3 edges, minimally rigid) |
//!
//! A large ring is a single file locally: from each robot its second neighbour lies
//! π/n off its first neighbour's bearing, at twice the range, so from about 18 robots at
//! 8 m it hides behind the first (in the 64-ring at 8 m it shows 0.13° beyond the
//! first's hull, under the lidar's 1° beam spacing) and a robot sees its first
//! neighbours only. `annulus` keeps every edge in view at any n from about 18, as the
//! two-rank `line` does.
//!
//! A single-file line is never rigid (its rigidity matrix has rank n − 1 < 2n − 3), which
//! is why `line` uses two ranks. Every family is infinitesimally rigid for every n ≥ 3
//! (tested for n up to 300).

use nalgebra::Vector2;

use crate::{Formation, FormationError, RobotId};

/// √3 / 2: the row spacing of a triangular lattice of unit side.
const ROW: f64 = 0.866_025_403_784_438_6;

impl Formation {
    /// Names of the families, each taking a robot count (see [`Formation::family`]).
    pub const FAMILY_NAMES: [&'static str; 6] =
        ["polygon", "ring", "annulus", "grid", "wedge", "line"];

    /// Family `name` with `n` robots at spacing `scale`, or `None` for an unknown name.
    /// `polygon` is the regular n-gon on the complete graph (kept for small teams).
    pub fn family(name: &str, n: usize, scale: f64) -> Option<Result<Self, FormationError>> {
        match name {
            "polygon" => Some(Self::regular_polygon(n, scale)),
            "ring" => Some(Self::ring(n, scale)),
            "annulus" => Some(Self::annulus(n, scale)),
            "grid" => Some(Self::grid(n, scale)),
            "wedge" => Some(Self::wedge(n, scale)),
            "line" => Some(Self::line(n, scale)),
            _ => None,
        }
    }

    /// A regular n-gon of side `scale`, each robot joined to its first and second
    /// neighbours around the ring (a closed strip of triangles: rigid).
    pub fn ring(n: usize, scale: f64) -> Result<Self, FormationError> {
        let polygon = Self::regular_polygon(n, scale)?;
        let edges: Vec<(RobotId, RobotId)> = (0..n)
            .flat_map(|i| [(i, (i + 1) % n), (i, (i + 2) % n)])
            .map(|(a, b)| (a.min(b), a.max(b)))
            .collect();
        polygon.sparse(format!("{n}-ring"), edges)
    }

    /// A ring of `n` robots in two staggered ranks: robot 2k is the k-th of the inner
    /// rank, a regular polygon of side `scale` (one robot more than the outer rank when
    /// `n` is odd), and robot 2k + 1 stands outside the middle of the inner side from 2k
    /// to 2k + 2, `scale` from both. Edges: the closed triangle strip (i, i + 1), (i, i + 2)
    /// around the ring. The outer rank's sides, 2 sin(π/m + π/6) `scale` for an inner rank
    /// of m, are longer than `scale` (twice it for n of 5 or 6), so nearest neighbours
    /// stand `scale` apart. With `n` odd one side of the inner rank, from its last robot
    /// to robot 0, has no robot outside it, and the two edges across it, (n − 2, 0) and
    /// (n − 1, 1), pass |sin(π/6 − π/m)| `scale` from the robot at its end (1.93–2 `scale`
    /// long; at n = 11 they pass through it). With a tank's hull (half diagonal 1.39 m) at
    /// 8 m no third hull covers the line of sight of an edge for n = 7 and every even n
    /// from 8, nor for any n from about 18; it does for n = 5, 6 and odd n from 9 to 17.
    pub fn annulus(n: usize, scale: f64) -> Result<Self, FormationError> {
        too_few(n)?;
        let inner = n.div_ceil(2);
        let half_step = std::f64::consts::PI / inner as f64;
        // Inner polygon of unit side; an outer robot at unit distance from both ends of
        // the inner side it stands over: the apex of an equilateral triangle on it.
        let r_inner = 0.5 / half_step.sin();
        let r_outer = r_inner * half_step.cos() + ROW;
        let vertices: Vec<Vector2<f64>> = (0..n)
            .map(|i| {
                let (radius, angle) = if i % 2 == 0 {
                    (r_inner, 2.0 * half_step * (i / 2) as f64)
                } else {
                    (r_outer, 2.0 * half_step * (i / 2) as f64 + half_step)
                };
                Vector2::new(radius * angle.cos(), radius * angle.sin())
            })
            .collect();
        let edges = (0..n)
            .flat_map(|i| [(i, (i + 1) % n), (i, (i + 2) % n)])
            .collect();
        Self::from_unit_lattice(format!("{n}-annulus"), &vertices, scale, edges)
    }

    /// A phalanx of `n` robots: ⌈√n⌉ columns at spacing `scale`, rows `scale` apart,
    /// robot 0 at the front left, the last row partial. Edges: each robot to its right
    /// and rear neighbours and to the one diagonally behind on the right (or, with none
    /// there, on the left).
    pub fn grid(n: usize, scale: f64) -> Result<Self, FormationError> {
        too_few(n)?;
        let cols = (n as f64).sqrt().ceil() as usize;
        let at = |r: usize, c: usize| (r * cols + c < n).then_some(r * cols + c);
        let vertices: Vec<Vector2<f64>> = (0..n)
            .map(|k| Vector2::new((k % cols) as f64, -((k / cols) as f64)))
            .collect();
        let mut edges = Vec::new();
        for k in 0..n {
            let (r, c) = (k / cols, k % cols);
            if c + 1 < cols {
                edges.extend(at(r, c + 1).map(|j| (k, j)));
            }
            edges.extend(at(r + 1, c).map(|j| (k, j)));
            if c + 1 < cols {
                // The diagonal triangulates the cell.
                edges.extend(at(r + 1, c + 1).map(|j| (k, j)));
            }
            // The first robot past the end of a partial row below braces to that row's
            // last robot, so that a top row with nothing under it is not left a line.
            if c > 0 && at(r + 1, c).is_none() {
                edges.extend(at(r + 1, c - 1).map(|j| (k, j)));
            }
        }
        Self::from_unit_lattice(format!("{n}-grid"), &vertices, scale, edges)
    }

    /// A filled arrowhead of `n` robots on a triangular lattice of side `scale`: robot 0
    /// at the apex in front (+y), row r holding r + 1 robots behind it, the last row
    /// partial (filled from the left).
    pub fn wedge(n: usize, scale: f64) -> Result<Self, FormationError> {
        too_few(n)?;
        let mut rc = Vec::with_capacity(n);
        let mut r = 0;
        while rc.len() < n {
            for k in 0..=r {
                if rc.len() < n {
                    rc.push((r, k));
                }
            }
            r += 1;
        }
        let index = |r: usize, k: usize| rc.iter().position(|&x| x == (r, k));
        let vertices: Vec<Vector2<f64>> = rc
            .iter()
            .map(|&(r, k)| Vector2::new(k as f64 - 0.5 * r as f64, -ROW * r as f64))
            .collect();
        let mut edges = Vec::new();
        for (i, &(r, k)) in rc.iter().enumerate() {
            edges.extend(index(r, k + 1).map(|j| (i, j)));
            edges.extend(index(r + 1, k).map(|j| (i, j)));
            edges.extend(index(r + 1, k + 1).map(|j| (i, j)));
        }
        // A lone robot in a partial last row has one lattice edge; brace it to the second
        // robot of the row in front (distance √3 S).
        if let Some(&(r, 0)) = rc.last()
            && r > 0
            && index(r, 1).is_none()
        {
            edges.extend(index(r - 1, 1).map(|j| (j, n - 1)));
        }
        Self::from_unit_lattice(format!("{n}-wedge"), &vertices, scale, edges)
    }

    /// A line abreast of `n` robots in two staggered ranks, `scale` apart along the line
    /// and between ranks' neighbours: robot i at (i S / 2, 0) for even i and at
    /// (i S / 2, −(√3/2) S) for odd i. Edges: a triangle strip (i, i + 1), (i, i + 2).
    pub fn line(n: usize, scale: f64) -> Result<Self, FormationError> {
        too_few(n)?;
        let vertices: Vec<Vector2<f64>> = (0..n)
            .map(|i| Vector2::new(0.5 * i as f64, if i % 2 == 0 { 0.0 } else { -ROW }))
            .collect();
        let edges = (0..n)
            .flat_map(|i| [(i, i + 1), (i, i + 2)])
            .filter(|&(_, j)| j < n)
            .collect();
        Self::from_unit_lattice(format!("{n}-line"), &vertices, scale, edges)
    }

    fn from_unit_lattice(
        name: String,
        vertices: &[Vector2<f64>],
        scale: f64,
        edges: Vec<(RobotId, RobotId)>,
    ) -> Result<Self, FormationError> {
        Self::from_vertices(name.clone(), vertices, scale)?.sparse(name, edges)
    }

    /// This shape on `edges` (deduplicated) instead of its graph.
    fn sparse(
        self,
        name: String,
        mut edges: Vec<(RobotId, RobotId)>,
    ) -> Result<Self, FormationError> {
        for e in &mut edges {
            *e = (e.0.min(e.1), e.0.max(e.1));
        }
        edges.sort_unstable();
        edges.dedup();
        Ok(self.with_edges(&edges)?.named(&name))
    }
}

fn too_few(n: usize) -> Result<(), FormationError> {
    if n < 3 {
        Err(FormationError::TooFewRobots(n))
    } else {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_family_is_infinitesimally_rigid_with_edges_no_longer_than_twice_the_spacing() {
        for n in (3..=64).chain([99, 100, 101, 255, 256, 300]) {
            for name in ["ring", "annulus", "grid", "wedge", "line"] {
                let f = Formation::family(name, n, 8.0).unwrap().unwrap();
                assert_eq!(f.len(), n);
                let r = f.rigidity();
                assert!(
                    r.infinitesimally_rigid,
                    "{name} n={n}: rank {} < {}",
                    r.rank, r.required_rank
                );
                let longest = f
                    .edges()
                    .iter()
                    .map(|&(i, j)| f.target_distance(i, j))
                    .fold(0.0, f64::max);
                assert!(
                    longest <= 2.0 * 8.0 + 1e-9,
                    "{name} n={n}: edge {longest} m"
                );
                // Sparse: O(n) edges, never the complete graph beyond a handful.
                assert!(
                    f.edges().len() <= 3 * n,
                    "{name} n={n}: {} edges",
                    f.edges().len()
                );
            }
        }
    }

    #[test]
    fn nearest_neighbours_stand_one_spacing_apart() {
        for name in ["ring", "annulus", "grid", "wedge", "line"] {
            let f = Formation::family(name, 40, 8.0).unwrap().unwrap();
            let p = f.target_positions();
            for i in 0..p.len() {
                let nearest = (0..p.len())
                    .filter(|&j| j != i)
                    .map(|j| (p[i] - p[j]).norm())
                    .fold(f64::INFINITY, f64::min);
                assert!(
                    (nearest - 8.0).abs() < 1e-9,
                    "{name}: robot {i} nearest {nearest}"
                );
            }
        }
    }

    #[test]
    fn every_edge_of_an_annulus_is_in_view_but_a_large_rings_second_neighbours_are_not() {
        // A tank's half diagonal (2.4 m × 1.4 m): a hull centred nearer the line of
        // sight than this can cover it.
        let hull = 0.5 * 2.4_f64.hypot(1.4);
        // As its doc says: n = 7, 8, every even n and every n from 18 in view; n = 5, 6
        // and odd n from 9 to 17 not (the outer sides of a triangle pass over its
        // corners; an odd annulus's two edges across its empty side pass by the robot
        // at that side's end).
        for n in (7..=64)
            .filter(|n| n % 2 == 0 || *n == 7 || *n >= 18)
            .chain([101, 256, 300])
        {
            let f = Formation::annulus(n, 8.0).unwrap();
            assert_eq!(f.edges_out_of_view(hull), vec![], "annulus n={n}");
        }
        for n in [5, 6, 9, 11, 13, 15, 17] {
            let f = Formation::annulus(n, 8.0).unwrap();
            assert!(!f.edges_out_of_view(hull).is_empty(), "annulus n={n}");
        }
        assert_eq!(
            Formation::ring(16, 8.0).unwrap().edges_out_of_view(hull),
            vec![]
        );
        let ring64 = Formation::ring(64, 8.0).unwrap();
        let hidden = ring64.edges_out_of_view(hull);
        // Every second-neighbour edge, no first-neighbour one.
        assert_eq!(hidden.len(), 64);
        assert!(hidden.iter().all(|&(i, j)| j - i == 2 || i + 62 == j));
    }
}
