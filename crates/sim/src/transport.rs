//! The seam between the runner and its robots: how inputs reach them and answers come back.
//!
//! The runner drives every robot in lockstep through a [`Transport`]: each tick it
//! [`send`](Transport::send)s every live robot its `RobotInput`, does its own work, and
//! [`collect`](Transport::collect)s every answer within a timeout. What carries the
//! messages is the transport's business: [`crate::actor::Team`] runs one thread per robot
//! on channels (the default); `formation-zenoh` runs one process per robot over Zenoh.
//! The robot's own loop is the same for both ([`RobotLoop`]): it numbers the ticks it is
//! given on its own counter (no shared clock) and answers each with its controller's step.

use std::time::Duration;

use formation_core::robot::{Controller, RobotInput, RobotOutput};

/// Why a robot did not answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RobotFailure {
    /// Its thread or process ended (it panicked, or was killed); the message is filled in
    /// at shutdown where the transport knows it.
    Died,
    /// It did not answer within the timeout.
    TimedOut,
    /// It was destroyed (stopped on purpose).
    Destroyed,
}

/// Robots driven in lockstep. Robot ids are indices `0..n`; every method reports a robot's
/// failure once, and a failed robot gets no more inputs.
pub trait Transport {
    /// Send every live robot its input for `tick` (in id order). Returns the robots found
    /// dead while sending. Work done between `send` and [`Transport::collect`] overlaps
    /// with the robots' own.
    fn send(&mut self, tick: u64, inputs: Vec<RobotInput>) -> Vec<(usize, RobotFailure)>;

    /// Every live robot's answer to `tick` (in id order; None for a failed robot). A robot
    /// that dies or does not answer within `timeout` is marked failed and reported.
    fn collect(
        &mut self,
        tick: u64,
        timeout: Duration,
    ) -> (Vec<Option<RobotOutput>>, Vec<(usize, RobotFailure)>);

    /// Destroy robot `id`: stop it for good. Returns whether it ended (false for a robot
    /// already failed or destroyed).
    fn destroy(&mut self, id: usize) -> bool;

    /// Whether robot `id`'s answers carry no radio report (a robot driven from outside
    /// that only sends drive commands): the runner then broadcasts nothing for it.
    fn is_silent(&self, _id: usize) -> bool {
        false
    }

    /// What a [`RobotFailure::Died`] means here, for the run's report.
    fn died_reason(&self) -> &'static str {
        "robot thread ended (panicked)"
    }

    /// Stop every robot. Returns `(id, message)` for each robot that ended abnormally
    /// (a panic, a process killed), as far as the transport can tell.
    fn shutdown(self: Box<Self>) -> Vec<(usize, String)>;
}

/// What every transport's [`Transport::collect`] shares: for each member not yet failed
/// (`failed` reads its mark), in id order, `answer` gives its answer or why it has none; a
/// member with none is marked failed and reported once. Failed members answer None.
pub fn collect_answers<M>(
    members: &mut [M],
    failed: fn(&mut M) -> &mut Option<RobotFailure>,
    mut answer: impl FnMut(usize, &mut M) -> Result<RobotOutput, RobotFailure>,
) -> (Vec<Option<RobotOutput>>, Vec<(usize, RobotFailure)>) {
    let mut newly_failed = Vec::new();
    let mut outputs = Vec::with_capacity(members.len());
    for (id, m) in members.iter_mut().enumerate() {
        if failed(m).is_some() {
            outputs.push(None);
            continue;
        }
        match answer(id, m) {
            Ok(out) => outputs.push(Some(out)),
            Err(why) => {
                *failed(m) = Some(why.clone());
                newly_failed.push((id, why));
                outputs.push(None);
            }
        }
    }
    (outputs, newly_failed)
}

/// The answer to `tick` among `(tick, answer)` pairs that `next` receives: a late answer
/// to an earlier tick is dropped.
pub fn answer_to(
    tick: u64,
    mut next: impl FnMut() -> Result<(u64, RobotOutput), RobotFailure>,
) -> Result<RobotOutput, RobotFailure> {
    loop {
        let (t, out) = next()?;
        if t == tick {
            return Ok(out);
        }
    }
}

/// A robot's side of the lockstep, whatever carries it: its controller and its own tick
/// counter.
pub struct RobotLoop {
    controller: Box<dyn Controller>,
    own_tick: u64,
}

impl RobotLoop {
    /// A robot that has been given no tick yet.
    pub fn new(controller: Box<dyn Controller>) -> Self {
        RobotLoop {
            controller,
            own_tick: 0,
        }
    }

    /// Answer one input. The robot's tick is its own count of the inputs it was given;
    /// whatever tick the sender put in `input` is overwritten.
    pub fn answer(&mut self, mut input: RobotInput) -> RobotOutput {
        input.tick = self.own_tick;
        self.own_tick += 1;
        self.controller.step(input)
    }
}
