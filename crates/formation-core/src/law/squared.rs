//! The squared-distance gradient law (Krick, Broucke & Francis; Mesbahi & Egerstedt).
//!
//! `v_i = (k/S²) Σ_j (d_ij² − D*_ij²)(p_j − p_i)`, saturated at `max_speed`, passed
//! through [`collision_filter`](super::collision_filter) (no closing on a neighbour nearer than the repulsion
//! distance, fully stopped at `safe_distance`), plus the seed law's bounded repulsion. It is the negative gradient of
//! ¼ Σ (d² − d*²)² scaled by k/S²; dividing by S² makes the gain unitless in the shape
//! (the gradient grows like d³, DESIGN.md fact 2) and the saturation keeps large
//! initial errors from overshooting.

use nalgebra::Vector2;

use super::{LawParams, NeighbourView, guarded};
use crate::{Formation, RobotId};

/// Body-frame velocity of the squared law, m/s.
pub fn velocity(
    formation: &Formation,
    me: RobotId,
    neighbours: &[NeighbourView],
    params: &LawParams,
) -> Vector2<f64> {
    let s2 = formation.scale() * formation.scale();
    let k = params.k_squared / s2;
    let gradient: Vector2<f64> = neighbours
        .iter()
        .filter(|n| n.id != me && n.id < formation.len() && formation.is_edge(me, n.id))
        .map(|n| {
            let target = formation.target_distance(me, n.id);
            k * (n.position_in_body.norm_squared() - target * target) * n.position_in_body
        })
        .sum();
    guarded(gradient, neighbours, params, params.k_squared)
}
