//! Battle damage during a run: wrecks, the survivors' reduced formation, and what each
//! robot believes about who survives.

use formation_core::{
    nalgebra::Vector2,
    robot::RobotOutput,
    survivors::{self, Reduced},
};
use rand::Rng;

use super::{DestroyedTank, Event, Observer};
use crate::{
    scenario::Scenario,
    seeds::{Purpose, stream},
    world::World,
};

/// The positions of a reduced formation's members, in its vertex order.
pub(super) fn members_at(r: &Reduced, positions: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
    r.members
        .iter()
        .map(|&k| positions.get(k).copied().unwrap_or_default())
        .collect()
}

/// Battle damage during a run: which tanks are alive, the destructions due (scheduled
/// and the seeded fault process), the reduced formation of the true survivors, and what
/// each robot believes about who survives.
pub(super) struct Damage {
    pub(super) alive: Vec<bool>,
    next_order: usize,
    rng: rand_chacha::ChaCha8Rng,
    by_faults: usize,
    pub(super) destroyed: Vec<DestroyedTank>,
    pub(super) last_destroyed_tick: Option<u64>,
    pub(super) reduced: Option<Reduced>,
    reduced_changed: bool,
    /// Each robot's latest survivor set, as it reported it (None: never changed).
    views: Vec<Option<Vec<usize>>>,
    shape: survivors::ReducedShape,
}

impl Damage {
    pub(super) fn new(scenario: &Scenario, n: usize) -> Self {
        Self {
            alive: vec![true; n],
            next_order: 0,
            rng: stream(scenario.seed, Purpose::Faults),
            by_faults: 0,
            destroyed: Vec::new(),
            last_destroyed_tick: None,
            reduced: None,
            reduced_changed: false,
            views: vec![None; n],
            shape: scenario.survivors.reduced,
        }
    }

    /// Robots to destroy at `tick`: scheduled ones due, then one the fault process
    /// draws (only when its rate is set: a run without faults draws nothing).
    pub(super) fn due(&mut self, scenario: &Scenario, tick: u64) -> Vec<(usize, String)> {
        let t_s = tick as f64 * scenario.dt;
        let mut out = Vec::new();
        while let Some(d) = scenario
            .destroy
            .get(self.next_order)
            .filter(|d| d.at_s <= t_s + 1e-9)
        {
            for &r in &d.robots {
                out.push((r, format!("destroyed by order at {} s", d.at_s)));
            }
            self.next_order += 1;
        }
        let f = &scenario.faults;
        let in_window = t_s + 1e-9 >= f.from_s && f.until_s.is_none_or(|until| t_s + 1e-9 < until);
        if f.destroy_per_minute > 0.0 && in_window && self.by_faults < f.max_destroyed {
            let p = f.destroy_per_minute * scenario.dt / 60.0;
            if self.rng.random::<f64>() < p {
                let alive: Vec<usize> = (0..self.alive.len())
                    .filter(|&i| self.alive[i] && !out.iter().any(|(r, _)| *r == i))
                    .collect();
                if !alive.is_empty() {
                    let victim = alive[self.rng.random_range(0..alive.len())];
                    self.by_faults += 1;
                    out.push((victim, "destroyed by the fault process".to_owned()));
                }
            }
        }
        out
    }

    /// Make `robot` a wreck (once) and re-derive the survivors' formation.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn wreck(
        &mut self,
        world: &mut World,
        formation: &formation_core::Formation,
        robot: usize,
        at_s: f64,
        cause: String,
        thread_ended: bool,
        tick: u64,
        observer: &mut dyn Observer,
    ) {
        if !self.alive.get(robot).copied().unwrap_or(false) {
            return;
        }
        self.alive[robot] = false;
        world.wreck(robot);
        observer.on_event(&Event::Destroyed {
            tick,
            robot,
            cause: cause.clone(),
            thread_ended,
        });
        self.destroyed.push(DestroyedTank {
            robot,
            at_s,
            cause,
            thread_ended,
        });
        self.last_destroyed_tick = Some(tick);
        self.reduce(formation);
    }

    /// The reduced formation of the true survivors under `formation`.
    pub(super) fn reduce(&mut self, formation: &formation_core::Formation) {
        if self.destroyed.is_empty() {
            return;
        }
        self.reduced = survivors::reduce(formation, &self.survivors(), self.shape);
        self.reduced_changed = true;
    }

    /// Whether the judged formation changed since the last call.
    pub(super) fn reduced_changed(&mut self) -> bool {
        std::mem::replace(&mut self.reduced_changed, false)
    }

    /// Record (and log) each robot's new survivor set.
    pub(super) fn hear_views(
        &mut self,
        tick: u64,
        outputs: &[Option<RobotOutput>],
        observer: &mut dyn Observer,
    ) {
        for (robot, out) in outputs.iter().enumerate() {
            if let Some(set) = out.as_ref().and_then(|o| o.survivors.clone()) {
                observer.on_event(&Event::SurvivorsChanged {
                    tick,
                    robot,
                    survivors: set.clone(),
                });
                self.views[robot] = Some(set);
            }
        }
    }

    /// The two survivors, once destructions have left exactly two: they have no shape
    /// to hold, only their distance of the commanded shape (each runs the law on the one
    /// edge it has left), and the run is judged on that edge.
    pub(super) fn surviving_pair(&self) -> Option<(usize, usize)> {
        if self.destroyed.is_empty() {
            return None;
        }
        match self.survivors()[..] {
            [a, b] => Some((a, b)),
            _ => None,
        }
    }

    pub(super) fn survivors(&self) -> Vec<usize> {
        (0..self.alive.len()).filter(|&i| self.alive[i]).collect()
    }

    /// Whether every survivor's own set is the true one (None: nothing destroyed, or
    /// no survivor watch).
    pub(super) fn agree(&self, scenario: &Scenario) -> Option<bool> {
        if self.destroyed.is_empty() || scenario.survivor_params().is_none() {
            return None;
        }
        let truth = self.survivors();
        Some(
            truth
                .iter()
                .all(|&i| self.views[i].as_ref() == Some(&truth)),
        )
    }
}
