//! Splitting one run seed into independent streams, per purpose and per robot, so that a
//! run replays identically whatever the thread timing and whatever else draws numbers.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What a random stream is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Purpose {
    /// Spawn poses.
    Spawn,
    /// Lidar noise and dropout of one robot.
    Lidar(usize),
    /// Radio loss.
    Radio,
    /// Odometry errors of one robot.
    Odometry(usize),
    /// The fault process (which tank is destroyed when).
    Faults,
    /// The seeded obstacle field (`[obstacle_field]`).
    Obstacles,
    /// The jammer's bursts (`[radio.bursts]`).
    RadioBursts,
}

/// The random stream for `purpose` in the run with `seed`.
pub fn stream(seed: u64, purpose: Purpose) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let id = match purpose {
        Purpose::Spawn => 0,
        Purpose::Radio => 1,
        Purpose::Faults => 2,
        Purpose::Obstacles => 3,
        Purpose::RadioBursts => 4,
        Purpose::Lidar(robot) => 1000 + robot as u64,
        Purpose::Odometry(robot) => 1_000_000 + robot as u64,
    };
    rng.set_stream(id);
    rng
}
