//! The aligned-slot law: each robot fits the commanded shape to what it sees and drives
//! to its own vertex of that fit.
//!
//! A robot that sees its labelled neighbours knows the team's configuration in its own
//! body frame (itself at the origin). It finds the rotation and translation that best
//! align the formation's vertices to those positions (2-D Procrustes: centroids, then
//! θ = atan2(Σ q′×p′, Σ q′·p′)), and its goal is where that fit puts its own vertex:
//! `v_i = k (R q_i + t − p_i)`, saturated at `max_speed`, then the same collision filter
//! and repulsion as the `squared` law.
//!
//! Why it converges where the gradient laws stall: with every robot seeing the same
//! configuration, the team's velocity is `−½∇f` for f(p) = min over R, t of
//! Σ ‖R q_j + t − p_j‖², the squared distance from the configuration to the set of all
//! placed copies of the shape. The gradient of a squared distance to a set vanishes only
//! on the set, so the flow has no wrong-shape equilibrium (only a measure-zero set where
//! the best rotation is not unique). The gradient laws' potentials (DESIGN.md fact 1) do
//! have wrong-shape minima. Mirror images are not targets: the fit is a proper rotation,
//! so every robot aims at the same copy. Each robot computes its fit from its own
//! measurements only, so it needs no clock, compass or shared frame: noise makes the
//! robots' fits differ by the noise, not by a drift.
//!
//! A robot that sees fewer than two labelled neighbours has no shape to fit; it then
//! follows the `squared` law on the edges it has.

use nalgebra::Vector2;

use super::{LawParams, NeighbourView, guarded};
use crate::{Formation, RobotId};

/// Body-frame velocity of the aligned-slot law, m/s.
pub fn velocity(
    formation: &Formation,
    me: RobotId,
    neighbours: &[NeighbourView],
    params: &LawParams,
) -> Vector2<f64> {
    velocity_toward(
        slot(formation, me, neighbours),
        formation,
        me,
        neighbours,
        params,
    )
}

/// [`velocity`] for a caller that has already computed `slot(formation, me, neighbours)`
/// (the robot also uses it to judge whether it is stuck far from its slot).
pub fn velocity_toward(
    slot: Option<Vector2<f64>>,
    formation: &Formation,
    me: RobotId,
    neighbours: &[NeighbourView],
    params: &LawParams,
) -> Vector2<f64> {
    match slot {
        Some(goal) => guarded(
            params.k_aligned * goal,
            neighbours,
            params,
            params.k_aligned,
        ),
        None => super::squared::velocity(formation, me, neighbours, params),
    }
}

/// Robot `me`'s vertex of the formation best aligned to what it sees of its graph
/// neighbours, in its body frame; None with fewer than two distinct labelled ones.
pub fn slot(
    formation: &Formation,
    me: RobotId,
    neighbours: &[NeighbourView],
) -> Option<Vector2<f64>> {
    fit(formation, me, neighbours).map(|(slot, _)| slot)
}

/// [`slot`] and the fit's rotation from the shape's frame to the body frame, (cos, sin).
pub fn fit(
    formation: &Formation,
    me: RobotId,
    neighbours: &[NeighbourView],
) -> Option<(Vector2<f64>, (f64, f64))> {
    let targets = formation.target_positions();
    let mut seen = vec![false; targets.len()];
    // (vertex of the shape, where it is seen), me first at my own origin.
    let mut pairs: Vec<(Vector2<f64>, Vector2<f64>)> = Vec::with_capacity(neighbours.len() + 1);
    pairs.push((*targets.get(me)?, Vector2::zeros()));
    seen[me] = true;
    for n in neighbours {
        if n.id < targets.len() && !seen[n.id] && formation.is_edge(me, n.id) {
            seen[n.id] = true;
            pairs.push((targets[n.id], n.position_in_body));
        }
    }
    if pairs.len() < 3 {
        return None;
    }
    let placed = Placement::of(&pairs);
    Some((placed.apply(targets[me]), placed.rotation))
}

/// The best proper rigid placement of shape vertices q_k on seen points p_k (2-D
/// Procrustes: centroids, then θ = atan2(Σ q′×p′, Σ q′·p′)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Placement {
    /// Rotation from the shape's frame to the points' frame, (cos, sin).
    pub rotation: (f64, f64),
    q_mean: Vector2<f64>,
    p_mean: Vector2<f64>,
    /// Σ ‖R (q_k − q̄) + p̄ − p_k‖², m².
    pub residual: f64,
}

impl Placement {
    /// The placement of the pairs `(q_k, p_k)` (at least one).
    pub fn of(pairs: &[(Vector2<f64>, Vector2<f64>)]) -> Self {
        let count = pairs.len() as f64;
        let q_mean = pairs.iter().map(|(q, _)| q).sum::<Vector2<f64>>() / count;
        let p_mean = pairs.iter().map(|(_, p)| p).sum::<Vector2<f64>>() / count;
        let (mut dot, mut cross, mut norms) = (0.0, 0.0, 0.0);
        for (q, p) in pairs {
            let (q, p) = (q - q_mean, p - p_mean);
            dot += q.dot(&p);
            cross += q.perp(&p);
            norms += p.norm_squared() + q.norm_squared();
        }
        let norm = dot.hypot(cross);
        // A configuration collapsed to a point has no best rotation; any will do.
        let rotation = if norm > 1e-12 {
            (dot / norm, cross / norm)
        } else {
            (1.0, 0.0)
        };
        Self {
            rotation,
            q_mean,
            p_mean,
            residual: (norms - 2.0 * norm).max(0.0),
        }
    }

    /// Where the placement puts the shape's point `q`.
    pub fn apply(&self, q: Vector2<f64>) -> Vector2<f64> {
        super::motion::rotate(self.rotation, q - self.q_mean) + self.p_mean
    }
}
