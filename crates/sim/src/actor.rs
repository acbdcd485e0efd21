//! The default [`Transport`]: one named OS thread per robot, driven in lockstep over
//! channels.
//!
//! A robot thread owns its [`RobotLoop`] and two channel ends: it receives
//! `(tick, RobotInput)` and answers `(tick, RobotOutput)`; the runner's `tick` only pairs
//! an answer with its question, and the loop sets `RobotInput::tick` from its own
//! counter of the ticks it was given (no shared clock). Nothing else crosses: the
//! thread closure captures only the controller and the channels, and `RobotInput` is a
//! `formation-core` type (scan, radio inbox, odometry) that cannot name the simulator's
//! ground truth. Dropping the input sender stops the thread; [`Team::shutdown`] joins
//! every thread and reports any that panicked, by id.

use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, bounded};
use formation_core::robot::{Controller, RobotInput, RobotOutput};

pub use crate::transport::RobotFailure;
use crate::transport::{RobotLoop, Transport, answer_to, collect_answers};

struct Member {
    input: Option<Sender<(u64, RobotInput)>>,
    output: Receiver<(u64, RobotOutput)>,
    handle: Option<JoinHandle<()>>,
    failed: Option<RobotFailure>,
}

/// The robot threads of one run.
pub struct Team {
    members: Vec<Member>,
}

impl Team {
    /// Spawn one thread `robot-{id}` per controller (id = index).
    pub fn spawn(controllers: Vec<Box<dyn Controller>>) -> std::io::Result<Team> {
        // The thread that drives the lockstep hands the core over as often as they do.
        request_short_slices();
        let mut members = Vec::with_capacity(controllers.len());
        for (id, controller) in controllers.into_iter().enumerate() {
            let (in_tx, in_rx) = bounded::<(u64, RobotInput)>(1);
            let (out_tx, out_rx) = bounded::<(u64, RobotOutput)>(1);
            let handle = std::thread::Builder::new()
                .name(format!("robot-{id}"))
                .spawn(move || {
                    request_short_slices();
                    let mut robot = RobotLoop::new(controller);
                    while let Ok((tick, input)) = in_rx.recv() {
                        let output = robot.answer(input);
                        if out_tx.send((tick, output)).is_err() {
                            break;
                        }
                    }
                })?;
            members.push(Member {
                input: Some(in_tx),
                output: out_rx,
                handle: Some(handle),
                failed: None,
            });
        }
        Ok(Team { members })
    }
}

impl Transport for Team {
    /// Send every live robot its input for `tick` (in id order). Returns the robots found
    /// dead while sending. Work done between [`Team::send`] and [`Team::collect`] overlaps
    /// with the robots' own.
    fn send(&mut self, tick: u64, inputs: Vec<RobotInput>) -> Vec<(usize, RobotFailure)> {
        let mut newly_failed = Vec::new();
        for (id, (m, input)) in self.members.iter_mut().zip(inputs).enumerate() {
            if m.failed.is_some() {
                continue;
            }
            if let Some(tx) = &m.input {
                if tx.send((tick, input)).is_err() {
                    m.failed = Some(RobotFailure::Died);
                    newly_failed.push((id, RobotFailure::Died));
                }
            }
        }
        newly_failed
    }

    /// Collect every live robot's answer to `tick` (in id order). A robot that dies or
    /// does not answer within `timeout` is marked failed, reported once, and gets no more
    /// inputs.
    fn collect(
        &mut self,
        tick: u64,
        timeout: Duration,
    ) -> (Vec<Option<RobotOutput>>, Vec<(usize, RobotFailure)>) {
        collect_answers(
            &mut self.members,
            |m| &mut m.failed,
            |_, m| {
                let answer = answer_to(tick, || {
                    m.output.recv_timeout(timeout).map_err(|e| match e {
                        RecvTimeoutError::Timeout => RobotFailure::TimedOut,
                        RecvTimeoutError::Disconnected => RobotFailure::Died,
                    })
                });
                if answer.is_err() {
                    // Stop feeding it; a hung thread is left to finish on its own.
                    m.input = None;
                }
                answer
            },
        )
    }

    /// Destroy robot `id`: close its input channel and join its thread, which ends at
    /// once (it waits on that channel between ticks). Returns whether the thread ended
    /// (false for a robot already failed or destroyed, or a thread that had panicked).
    fn destroy(&mut self, id: usize) -> bool {
        let Some(m) = self.members.get_mut(id) else {
            return false;
        };
        if m.failed.is_some() {
            return false;
        }
        m.failed = Some(RobotFailure::Destroyed);
        m.input = None;
        m.handle.take().is_some_and(|h| h.join().is_ok())
    }

    /// Close every channel and join every thread. Returns `(id, "panicked: <message>")` for each
    /// robot whose thread panicked. A thread that timed out and is still running is not
    /// waited for.
    fn shutdown(mut self: Box<Self>) -> Vec<(usize, String)> {
        let mut panics = Vec::new();
        for m in &mut self.members {
            m.input = None;
        }
        for (id, m) in self.members.iter_mut().enumerate() {
            let Some(handle) = m.handle.take() else {
                continue;
            };
            if m.failed == Some(RobotFailure::TimedOut) && !handle.is_finished() {
                continue;
            }
            if let Err(payload) = handle.join() {
                let msg = payload
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| payload.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "unknown panic".to_owned());
                panics.push((id, format!("panicked: {msg}")));
            }
        }
        panics
    }
}

/// Ask the kernel to schedule the calling thread in short slices (0.1 ms), so that when
/// it wakes on a core that another program keeps busy it runs at once instead of after
/// that program's slice.
///
/// Why: a lockstep tick is a chain of wake-ups (the loop wakes each robot, each robot
/// wakes the loop), so a run sharing its core with a busy program waited out a slice of
/// it at every link: beside a busy loop on its core, a 4-robot 4000-tick run took 6.9 s
/// with the default slice and 1.07 s with this one (README, *The `formation` command*).
/// Linux's EEVDF scheduler takes a slice request for ordinary threads from 6.12 on and
/// lets a thread with a shorter slice pre-empt on wake-up; the request needs no privilege
/// and changes no priority (the thread's share of the core is as before). Returns whether the kernel
/// took the request (false on other systems and older kernels, where it is a no-op).
///
/// The one `unsafe` of the workspace (whose lint otherwise denies it): no maintained crate
/// wraps sched_setattr(2), so this calls it through `libc`.
#[allow(unsafe_code)]
pub fn request_short_slices() -> bool {
    #[cfg(target_os = "linux")]
    {
        /// `struct sched_attr` of sched_setattr(2).
        #[repr(C)]
        struct SchedAttr {
            size: u32,
            policy: u32,
            flags: u64,
            nice: i32,
            priority: u32,
            runtime: u64,
            deadline: u64,
            period: u64,
            util_min: u32,
            util_max: u32,
        }
        const SLICE_NS: u64 = 100_000;
        // SAFETY: getpriority reads this thread's nice value; nothing is borrowed.
        let nice = unsafe { libc::getpriority(libc::PRIO_PROCESS, 0) };
        let attr = SchedAttr {
            size: std::mem::size_of::<SchedAttr>() as u32,
            policy: libc::SCHED_OTHER as u32,
            flags: 0,
            nice,
            priority: 0,
            runtime: SLICE_NS,
            deadline: 0,
            period: 0,
            util_min: 0,
            util_max: 0,
        };
        // SAFETY: sched_setattr(0, attr, 0) reads `attr` (its size given in the struct)
        // and changes only the calling thread's scheduling.
        let rc =
            unsafe { libc::syscall(libc::SYS_sched_setattr, 0, &attr as *const SchedAttr, 0u32) };
        rc == 0
    }
    #[cfg(not(target_os = "linux"))]
    {
        false
    }
}

/// Pin the calling thread to core `slot` (modulo the cores available) so that the robot
/// threads a run spawns from it, which inherit the affinity, share that core with it.
///
/// Why: a lockstep tick wakes every robot thread and waits for each answer. Across cores
/// each wake-up is an inter-processor interrupt, which on a virtual machine costs tens
/// of microseconds; on one core it is a context switch. On the 2-core VM this project is
/// developed on, a 4-robot 4000-tick run took 1.13 s spread over both cores and 0.48 s
/// on one. Sweeps pin each worker to its own core. Returns whether pinning succeeded
/// (it is a no-op where the OS does not support it).
pub fn pin_current_thread(slot: usize) -> bool {
    match core_affinity::get_core_ids() {
        Some(ids) if !ids.is_empty() => core_affinity::set_for_current(ids[slot % ids.len()]),
        _ => false,
    }
}
