//! A robot's side: one robot's brain as its own process, a client of the world.
//!
//! It connects to the world's endpoint, listens to its `StepInput`s, says hello by asking
//! the world for its `RobotConfig`, and then answers every input with the same
//! [`RobotLoop`] a robot thread runs, publishing its `StepOutput` and its drive command
//! as a ROS 2 `Twist`. It ends when the world says stop or disappears.

use std::time::{Duration, Instant};

use crossbeam_channel::{select, unbounded};
use formation_core::robot::{Robot, RobotConfig};
use formation_sim::transport::RobotLoop;
use zenoh::Wait;
use zenoh::sample::SampleKind;

use crate::cdr::{decode, encode};
use crate::ros::{Twist, attachment, gid};
use crate::wire::{Mode, RobotKeys, StepInput, StepOutput, WORLD_ALIVE, session_config};

/// Why a robot process could not run.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    /// The world could not be reached.
    #[error("cannot reach the world at {endpoint} within {seconds} s: {why}")]
    Unreachable {
        /// Where it was looked for.
        endpoint: String,
        /// For how long.
        seconds: u64,
        /// What Zenoh said.
        why: String,
    },
    /// The world does not answer for this robot id.
    #[error("the world at {endpoint} has no robot {id} (no answer within {seconds} s)")]
    NoConfig {
        /// Where.
        endpoint: String,
        /// The id asked for.
        id: usize,
        /// For how long.
        seconds: u64,
    },
    /// Another process already is this robot.
    #[error("the world at {endpoint} refused robot {id}: {why}")]
    Refused {
        /// Where.
        endpoint: String,
        /// The id asked for.
        id: usize,
        /// The world's reason.
        why: String,
    },
    /// The world's configuration for this robot is not one.
    #[error("robot {id}: the world's configuration is invalid: {why}")]
    BadConfig {
        /// The id.
        id: usize,
        /// Why.
        why: String,
    },
    /// Zenoh failed after connecting.
    #[error("zenoh: {0}")]
    Zenoh(String),
}

/// How a robot process ended well.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobotEnd {
    /// The world told it to stop (the run ended, or it was destroyed).
    Stopped,
    /// The world's session went away.
    WorldGone,
}

fn zerr(e: impl std::fmt::Display) -> RobotError {
    RobotError::Zenoh(e.to_string())
}

/// Run robot `id` against the world at `endpoint` until the world stops it. `own_config`
/// replaces the world's configuration when given (a robot that brings its own).
/// `timeout` bounds both reaching the world and its answer to the hello.
pub fn serve(
    id: usize,
    endpoint: &str,
    own_config: Option<RobotConfig>,
    timeout: Duration,
) -> Result<RobotEnd, RobotError> {
    let seconds = timeout.as_secs();
    let unreachable = |why: String| RobotError::Unreachable {
        endpoint: endpoint.to_owned(),
        seconds,
        why,
    };
    let config = session_config(
        Mode::Client {
            timeout_ms: timeout.as_millis() as u64,
        },
        None,
        Some(endpoint),
    )
    .map_err(&unreachable)?;
    let session = zenoh::open(config)
        .wait()
        .map_err(|e| unreachable(e.to_string()))?;
    let keys = RobotKeys::of(id);

    // What the robot hears: its inputs, and the world's word to stop (or its going).
    let (input_tx, inputs) = unbounded::<StepInput>();
    let _input_sub = session
        .declare_subscriber(keys.input.clone())
        .callback(move |sample| {
            if let Ok(step) = decode::<StepInput>(&sample.payload().to_bytes()) {
                let _ = input_tx.send(step);
            }
        })
        .wait()
        .map_err(zerr)?;
    let (end_tx, ends) = unbounded::<RobotEnd>();
    let tx = end_tx.clone();
    let _stop_sub = session
        .declare_subscriber(keys.stop.clone())
        .callback(move |_| {
            let _ = tx.send(RobotEnd::Stopped);
        })
        .wait()
        .map_err(zerr)?;
    let _world_sub = session
        .liveliness()
        .declare_subscriber(WORLD_ALIVE)
        .callback(move |sample| {
            if sample.kind() == SampleKind::Delete {
                let _ = end_tx.send(RobotEnd::WorldGone);
            }
        })
        .wait()
        .map_err(zerr)?;
    let output = session
        .declare_publisher(keys.output.clone())
        .express(true)
        .wait()
        .map_err(zerr)?;
    let cmd_vel = session
        .declare_publisher(keys.cmd_vel.clone())
        .express(true)
        .wait()
        .map_err(zerr)?;
    let _alive = session
        .liveliness()
        .declare_token(keys.alive.clone())
        .wait()
        .map_err(zerr)?;

    let world_config = match hello(&session, &keys, timeout) {
        Some(Ok(config)) => config,
        Some(Err(why)) => {
            return Err(RobotError::Refused {
                endpoint: endpoint.to_owned(),
                id,
                why,
            });
        }
        None => {
            return Err(RobotError::NoConfig {
                endpoint: endpoint.to_owned(),
                id,
                seconds,
            });
        }
    };
    let config = own_config.unwrap_or(world_config);
    let period_s = config.period_s;
    let robot = Robot::new(config).map_err(|e| RobotError::BadConfig {
        id,
        why: e.to_string(),
    })?;
    let mut brain = RobotLoop::new(Box::new(robot));
    let mut sequence = 0i64;
    let end = loop {
        select! {
            recv(inputs) -> step => {
                let Ok(step) = step else { break RobotEnd::WorldGone };
                let out = brain.answer(step.input);
                let twist = encode(&Twist::from(out.command));
                let answer = encode(&StepOutput { world_tick: step.world_tick, output: out });
                // The source timestamp is the robot's own: its tick count times its period.
                sequence += 1;
                let stamp = (sequence - 1) as f64 * period_s * 1e9;
                cmd_vel.put(twist).attachment(attachment(sequence, stamp as i64, gid(b'c', id))).wait().map_err(zerr)?;
                output.put(answer).wait().map_err(zerr)?;
            }
            recv(ends) -> why => break why.unwrap_or(RobotEnd::WorldGone),
            // A world killed outright sends no word: notice that its link is gone.
            default(WORLD_CHECK) => if !connected(&session) {
                break RobotEnd::WorldGone;
            },
        }
    };
    let _ = session.close().wait();
    Ok(end)
}

/// How long a robot waits for an input before it checks that the world is still there.
const WORLD_CHECK: Duration = Duration::from_millis(250);

/// Whether the session still has a link to another node (the world).
fn connected(session: &zenoh::Session) -> bool {
    let info = session.info();
    info.peers_zid().wait().next().is_some() || info.routers_zid().wait().next().is_some()
}

/// Ask the world for this robot's configuration until it answers or `timeout` passes:
/// the configuration, or the world's reason for refusing (None: no answer).
fn hello(
    session: &zenoh::Session,
    keys: &RobotKeys,
    timeout: Duration,
) -> Option<Result<RobotConfig, String>> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        let replies = session
            .get(keys.config.clone())
            .timeout(Duration::from_millis(500))
            .wait()
            .ok()?;
        // The query ends after its timeout, which ends the replies.
        while let Ok(Some(reply)) = replies.recv_timeout(Duration::from_millis(600)) {
            match reply.result() {
                Ok(sample) => {
                    if let Ok(config) = decode::<RobotConfig>(&sample.payload().to_bytes()) {
                        return Some(Ok(config));
                    }
                }
                Err(refusal) => {
                    let why = refusal.payload().try_to_string().map(|s| s.into_owned());
                    return Some(Err(why.unwrap_or_else(|_| "refused".into())));
                }
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    None
}
