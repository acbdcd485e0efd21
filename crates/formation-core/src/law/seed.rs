//! The source report's law, exactly, kept as the baseline.
//!
//! `v_i = k_v Σ_j (d_ij − S·D*_ij)(p_j − p_i)/d_ij + 0.5·k_v·Σ_{d_ij<δ} (δ − d_ij)(p_i − p_j)/d_ij`
//! plus, when patrolling, `r·ω·(cos ωt, sin ωt)` in the *world* frame ([`patrol_term`]).
//! The distance term is the negative gradient of V = ½ Σ (d − d*)², so V never increases
//! along it, but the flow has stable wrong shapes (DESIGN.md fact 1).

use nalgebra::{Rotation2, Vector2};

use super::{LawParams, NeighbourView, repulsion};
use crate::{Formation, RobotId};

/// Body-frame velocity of the seed law (distance term + repulsion), m/s.
pub fn velocity(
    formation: &Formation,
    me: RobotId,
    neighbours: &[NeighbourView],
    params: &LawParams,
) -> Vector2<f64> {
    distance_term(formation, me, neighbours, params.k_v)
        + repulsion(
            neighbours,
            params.repulsion_distance,
            params.repulsion_gain * params.k_v,
        )
}

/// `k_v Σ_j (d_ij − D*_ij)(p_j − p_i)/d_ij` over graph neighbours, body frame.
pub fn distance_term(
    formation: &Formation,
    me: RobotId,
    neighbours: &[NeighbourView],
    k_v: f64,
) -> Vector2<f64> {
    neighbours
        .iter()
        .filter(|n| n.id != me && n.id < formation.len() && formation.is_edge(me, n.id))
        .filter_map(|n| {
            let d = n.position_in_body.norm();
            (d > 0.0)
                .then(|| k_v * (d - formation.target_distance(me, n.id)) * n.position_in_body / d)
        })
        .sum()
}

/// The source's patrol term `r·ω·(cos ωt, sin ωt)` (world frame), rotated into the body
/// frame of a robot whose world heading is `heading_world` (rad). It needs a shared clock
/// (`time_s`) *and* a compass (`heading_world`): exactly what a GPS-free team lacks.
pub fn patrol_term(time_s: f64, heading_world: f64, radius: f64, omega: f64) -> Vector2<f64> {
    let in_world = radius * omega * Vector2::new((omega * time_s).cos(), (omega * time_s).sin());
    Rotation2::new(-heading_world) * in_world
}
