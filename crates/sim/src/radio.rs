//! The radio: every robot broadcasts its report to the peers within `range` (all of them
//! when no range is set; the distance is ground truth, the physics of the link); each
//! copy to each peer is lost with probability `loss` and otherwise delivered
//! `delay_ticks` later. Draws come from the run's radio stream in (tick, sender,
//! receiver) order, so delivery replays exactly. With a range, receivers are found
//! through a grid of cells one range wide, so a broadcast costs O(peers near the
//! sender), not O(team).

use std::collections::HashMap;
use std::sync::Arc;

use formation_core::nalgebra::Vector2;

use formation_core::association::PeerReport;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::scenario::RadioSpec;

/// Messages in flight.
pub struct Radio {
    spec: RadioSpec,
    rng: ChaCha8Rng,
    /// (deliver_at_tick, receiver, report), in send order.
    in_flight: Vec<(u64, usize, Arc<PeerReport>)>,
    sent: u64,
    lost: u64,
    /// Robots by grid cell (cells `range` wide) for this tick's positions.
    cells: HashMap<(i64, i64), Vec<usize>>,
    positions: Vec<Vector2<f64>>,
    receivers: Vec<usize>,
    /// In a blackout: every copy is lost, with no draw.
    jammed: bool,
}

impl Radio {
    /// A radio with its own random stream.
    pub fn new(spec: &RadioSpec, rng: ChaCha8Rng) -> Self {
        Self {
            spec: spec.clone(),
            rng,
            in_flight: Vec::new(),
            sent: 0,
            lost: 0,
            cells: HashMap::new(),
            positions: Vec::new(),
            receivers: Vec::new(),
            jammed: false,
        }
    }

    /// Whether this tick's reports are sent in a blackout (`radio.blackout`): then every
    /// copy is lost, counted as sent and lost, and nothing is drawn (the loss stream
    /// resumes where it stopped).
    pub fn jam(&mut self, jammed: bool) {
        self.jammed = jammed;
    }

    /// Where the robots are when this tick's reports are sent (ground truth).
    pub fn place(&mut self, positions: &[Vector2<f64>]) {
        self.positions.clear();
        self.positions.extend_from_slice(positions);
        let Some(range) = self.spec.range else { return };
        for members in self.cells.values_mut() {
            members.clear();
        }
        for (i, p) in positions.iter().enumerate() {
            self.cells.entry(cell(*p, range)).or_default().push(i);
        }
    }

    /// Broadcast `report` from `from` at `tick` to every other robot in range (see
    /// [`Radio::place`]; without a range, to every other robot).
    pub fn broadcast(&mut self, tick: u64, from: usize, report: &PeerReport) {
        let mut receivers = std::mem::take(&mut self.receivers);
        receivers.clear();
        match (self.spec.range, self.positions.get(from)) {
            (Some(range), Some(&at)) => {
                let (cx, cy) = cell(at, range);
                for dx in -1..=1 {
                    for dy in -1..=1 {
                        let Some(members) = self.cells.get(&(cx + dx, cy + dy)) else {
                            continue;
                        };
                        receivers.extend(
                            members.iter().copied().filter(|&to| {
                                to != from && (self.positions[to] - at).norm() <= range
                            }),
                        );
                    }
                }
                receivers.sort_unstable();
            }
            _ => receivers.extend((0..self.positions.len()).filter(|&to| to != from)),
        }
        let report = Arc::new(report.clone());
        for &to in &receivers {
            self.sent += 1;
            if self.jammed || self.rng.random::<f64>() < self.spec.loss {
                self.lost += 1;
                continue;
            }
            self.in_flight
                .push((tick + self.spec.delay_ticks, to, Arc::clone(&report)));
        }
        self.receivers = receivers;
    }

    /// Every message due for `to` at `tick` (removed from flight), in send order.
    pub fn deliver(&mut self, tick: u64, robots: usize) -> Vec<Vec<Arc<PeerReport>>> {
        let mut inboxes = vec![Vec::new(); robots];
        let mut keep = Vec::with_capacity(self.in_flight.len());
        for (due, to, report) in self.in_flight.drain(..) {
            if due <= tick && to < robots {
                inboxes[to].push(report);
            } else {
                keep.push((due, to, report));
            }
        }
        self.in_flight = keep;
        inboxes
    }

    /// Messages sent and lost so far (one per receiver).
    pub fn counts(&self) -> (u64, u64) {
        (self.sent, self.lost)
    }
}

/// The jammer of `[radio.bursts]`: clear or jammed, switching each tick with
/// probability dt / (mean time in the state), drawn from its own stream (so the loss
/// stream is the same with or without bursts). It starts clear.
pub struct Bursts {
    rng: ChaCha8Rng,
    jammed: bool,
    /// P(clear → jammed) and P(jammed → clear) per tick.
    p_start: f64,
    p_end: f64,
}

impl Bursts {
    /// The process of `spec` at `dt` s per tick.
    pub fn new(spec: &crate::scenario::BurstSpec, dt: f64, rng: ChaCha8Rng) -> Self {
        Bursts {
            rng,
            jammed: false,
            p_start: (dt / spec.mean_clear_s).min(1.0),
            p_end: (dt / spec.mean_burst_s).min(1.0),
        }
    }

    /// One tick: whether its reports are jammed.
    pub fn tick(&mut self) -> bool {
        let p = if self.jammed {
            self.p_end
        } else {
            self.p_start
        };
        if self.rng.random::<f64>() < p {
            self.jammed = !self.jammed;
        }
        self.jammed
    }
}

/// The grid cell of a point, cells `size` wide.
fn cell(p: Vector2<f64>, size: f64) -> (i64, i64) {
    ((p.x / size).floor() as i64, (p.y / size).floor() as i64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::BurstSpec;
    use rand::SeedableRng;

    /// The jammer is on for mean_burst / (mean_clear + mean_burst) of the time, in bursts
    /// of mean_burst on average (a million ticks of 50 ms, 20 s clear, 4 s jammed).
    #[test]
    fn bursts_have_the_stated_mean_length_and_share() {
        let spec = BurstSpec {
            mean_clear_s: 20.0,
            mean_burst_s: 4.0,
        };
        let dt = 0.05;
        let mut b = Bursts::new(&spec, dt, ChaCha8Rng::seed_from_u64(7));
        let (mut jammed_ticks, mut bursts, mut was) = (0u64, 0u64, false);
        let ticks = 1_000_000u64;
        for _ in 0..ticks {
            let now = b.tick();
            jammed_ticks += u64::from(now);
            bursts += u64::from(now && !was);
            was = now;
        }
        let share = jammed_ticks as f64 / ticks as f64;
        let mean_burst_s = jammed_ticks as f64 * dt / bursts as f64;
        assert!((share - 4.0 / 24.0).abs() < 0.01, "jammed {share}");
        assert!(
            (mean_burst_s - 4.0).abs() < 0.2,
            "mean burst {mean_burst_s} s"
        );
        assert!(bursts > 1500, "{bursts} bursts");
    }
}
