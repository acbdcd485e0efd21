//! The radio: every robot broadcasts its report; each copy to each peer is lost with
//! probability `loss` and otherwise delivered `delay_ticks` later. Draws come from the
//! run's radio stream in (tick, sender, receiver) order, so delivery replays exactly.

use formation_core::association::PeerReport;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::scenario::RadioSpec;

/// Messages in flight.
pub struct Radio {
    spec: RadioSpec,
    rng: ChaCha8Rng,
    /// (deliver_at_tick, receiver, report), in send order.
    in_flight: Vec<(u64, usize, PeerReport)>,
    sent: u64,
    lost: u64,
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
        }
    }

    /// Broadcast `report` from `from` at `tick` to every other robot of `robots`.
    pub fn broadcast(&mut self, tick: u64, from: usize, robots: usize, report: &PeerReport) {
        for to in (0..robots).filter(|&to| to != from) {
            self.sent += 1;
            if self.rng.random::<f64>() < self.spec.loss {
                self.lost += 1;
                continue;
            }
            self.in_flight
                .push((tick + self.spec.delay_ticks, to, report.clone()));
        }
    }

    /// Every message due for `to` at `tick` (removed from flight), in send order.
    pub fn deliver(&mut self, tick: u64, robots: usize) -> Vec<Vec<PeerReport>> {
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
