//! Where the robots start: explicit poses, or a seeded box whose sensing graph is
//! connected.

use rand::Rng;

use super::RunError;
use crate::{
    scenario::{Scenario, SpawnSpec},
    seeds::{Purpose, stream},
    world::Pose2D,
};

/// Initial poses of a scenario (from its spawn spec and the spawn stream of its seed),
/// and how many times a box spawn was drawn again because its sensing graph was not
/// connected.
///
/// A box spawn is redrawn (from the same stream, so it replays) until every robot is
/// linked to every other through robots within `lidar.range_max` of each other
/// (occlusion ignored): no decentralized law can join two groups that cannot see each
/// other. Explicit poses are used as given.
pub fn spawn_poses(scenario: &Scenario) -> Result<(Vec<Pose2D>, u32), RunError> {
    let n = scenario.formation.len();
    match &scenario.spawn {
        SpawnSpec::Poses(p) => Ok((
            p.iter()
                .map(|q| Pose2D {
                    x: q[0],
                    y: q[1],
                    heading: q[2],
                })
                .collect(),
            0,
        )),
        SpawnSpec::Box {
            min,
            max,
            clearance,
        } => {
            let mut rng = stream(scenario.seed, Purpose::Spawn);
            let diag = scenario.hull.length.hypot(scenario.hull.width);
            for resamples in 0..=MAX_SPAWN_RESAMPLES {
                let poses = sample_box(&mut rng, n, *min, *max, diag + clearance)?;
                if sensing_graph_connected(&poses, scenario.lidar.range_max) {
                    return Ok((poses, resamples));
                }
            }
            Err(RunError::Disconnected {
                draws: MAX_SPAWN_RESAMPLES + 1,
                range: scenario.lidar.range_max,
            })
        }
    }
}

/// Most redraws of a box spawn whose sensing graph is not connected.
pub const MAX_SPAWN_RESAMPLES: u32 = 1000;

/// `n` poses uniform in the box with random headings, centres at least `spacing` apart
/// (rejection sampling, robot by robot).
fn sample_box(
    rng: &mut rand_chacha::ChaCha8Rng,
    n: usize,
    min: [f64; 2],
    max: [f64; 2],
    spacing: f64,
) -> Result<Vec<Pose2D>, RunError> {
    const ATTEMPTS: u32 = 100_000;
    let mut poses: Vec<Pose2D> = Vec::with_capacity(n);
    for robot in 0..n {
        let placed = (0..ATTEMPTS).find_map(|_| {
            let p = Pose2D {
                x: rng.random_range(min[0]..max[0]),
                y: rng.random_range(min[1]..max[1]),
                heading: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            };
            poses
                .iter()
                .all(|q| (q.position() - p.position()).norm() >= spacing)
                .then_some(p)
        });
        match placed {
            Some(p) => poses.push(p),
            None => {
                return Err(RunError::Spawn {
                    robot,
                    attempts: ATTEMPTS,
                });
            }
        }
    }
    Ok(poses)
}

/// Whether every robot reaches every other through hops of at most `range` m.
pub fn sensing_graph_connected(poses: &[Pose2D], range: f64) -> bool {
    let mut reached = vec![false; poses.len()];
    let mut frontier = vec![0];
    if let Some(first) = reached.first_mut() {
        *first = true;
    }
    while let Some(i) = frontier.pop() {
        for j in 0..poses.len() {
            if !reached[j] && (poses[i].position() - poses[j].position()).norm() <= range {
                reached[j] = true;
                frontier.push(j);
            }
        }
    }
    reached.iter().all(|r| *r)
}
