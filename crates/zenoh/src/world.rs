//! The world's side: a [`Transport`] whose robots are processes reached over Zenoh.
//!
//! The world opens a Zenoh peer listening on one endpoint, answers each robot's hello
//! (a query for its `RobotConfig`), and then runs the same lockstep as the threads:
//! each tick it publishes every robot's `StepInput` (and its scan as a ROS 2
//! `LaserScan`) and waits for every `StepOutput`. A robot may also be driven by any ROS
//! 2 node through its `cmd_vel` alone (an *external* robot that never says hello): it is
//! then answered by the latest `Twist` that arrives after its scan, and it says nothing
//! on the radio.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError, unbounded};
use formation_core::association::PeerReport;
use formation_core::robot::{RobotConfig, RobotInput, RobotOutput};
use formation_sim::transport::{RobotFailure, Transport, answer_to, collect_answers};
use zenoh::Wait;
use zenoh::pubsub::Publisher;
use zenoh::sample::SampleKind;

use crate::cdr::{decode, encode};
use crate::ros::{Twist, attachment, gid, laser_scan};
use crate::wire::{Mode, RobotKeys, StepInput, StepOutput, WORLD_ALIVE, session_config};

/// Why the world could not start its robots.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// Zenoh refused (a bad or busy endpoint, say).
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// A robot process could not be started.
    #[error("cannot start robot {robot} as `{program}`: {error}")]
    Spawn {
        /// Robot id.
        robot: usize,
        /// The program.
        program: String,
        /// Why.
        error: std::io::Error,
    },
    /// A robot never said hello.
    #[error("robot {robot} did not connect within {seconds} s{hint}")]
    NoHello {
        /// Robot id.
        robot: usize,
        /// How long the world waited.
        seconds: u64,
        /// More on why, if known.
        hint: String,
    },
}

/// How the world gets its robots.
#[derive(Debug, Clone)]
pub struct WorldOptions {
    /// The endpoint to listen on, e.g. `tcp/127.0.0.1:7447`.
    pub listen: String,
    /// Robots the world starts itself, as `program robot --id I --connect ENDPOINT`
    /// processes; every other robot is external (it connects on its own).
    pub spawn: Vec<usize>,
    /// The `formation` program to start robots with.
    pub program: std::path::PathBuf,
    /// How long to wait for every robot to connect.
    pub connect_timeout: Duration,
    /// The tick period, s (the scans' stamps and `scan_time`).
    pub period_s: f64,
}

/// What a robot's subscriber callbacks tell the lockstep.
enum Heard {
    Step(Box<StepOutput>),
    Gone,
}

/// How a robot answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// A formation brain (it said hello): its `StepOutput` answers.
    Brain,
    /// A ROS 2 node driving through `cmd_vel` only: its latest `Twist` answers.
    Twist,
}

struct Member {
    input: Publisher<'static>,
    scan: Publisher<'static>,
    heard: Receiver<Heard>,
    twists: Receiver<Twist>,
    /// The subscriber on the robot's `cmd_vel`: kept only for a Twist-driven robot (a
    /// brain's Twists then reach no one here, and cost the lockstep nothing).
    twist_subscriber: Option<zenoh::pubsub::Subscriber<()>>,
    kind: Kind,
    child: Option<Child>,
    failed: Option<RobotFailure>,
}

/// Robots over Zenoh: one process each, or external.
pub struct ZenohTeam {
    session: zenoh::Session,
    members: Vec<Member>,
    period_ns: u64,
    period_s: f64,
    // Kept for the run: dropping them would undeclare the world's token and listeners.
    /// Hellos and first Twists, until every robot has connected.
    #[allow(clippy::type_complexity)]
    hellos: Option<(Receiver<usize>, Vec<Receiver<()>>)>,
    _alive: zenoh::liveliness::LivelinessToken,
    _keepalive: Vec<Box<dyn std::any::Any + Send>>,
}

fn zerr(e: impl std::fmt::Display) -> WorldError {
    WorldError::Zenoh(e.to_string())
}

impl ZenohTeam {
    /// Open the world's session on `options.listen` and start the robots it spawns, for
    /// the robots of `configs` (one per robot, ids 0..n). The world listens once this
    /// returns; [`ZenohTeam::wait_for_robots`] then waits for every robot to connect.
    pub fn open(
        configs: Vec<RobotConfig>,
        options: &WorldOptions,
    ) -> Result<ZenohTeam, WorldError> {
        let n = configs.len();
        let config =
            session_config(Mode::Peer, Some(&options.listen), None).map_err(WorldError::Zenoh)?;
        let session = zenoh::open(config).wait().map_err(zerr)?;
        let mut keepalive: Vec<Box<dyn std::any::Any + Send>> = Vec::new();

        // Hellos: robot i asks for its configuration once it listens to its input.
        let (hello_tx, hello_rx) = unbounded::<usize>();
        let encoded: Vec<Vec<u8>> = configs.iter().map(encode).collect();
        for (id, bytes) in encoded.into_iter().enumerate() {
            let keys = RobotKeys::of(id);
            let hello_tx = hello_tx.clone();
            // One brain per robot: a second process claiming the id is refused (its
            // answers would race the first one's).
            let claimed = std::sync::atomic::AtomicBool::new(false);
            let queryable = session
                .declare_queryable(keys.config.clone())
                .callback(move |query| {
                    if claimed.swap(true, std::sync::atomic::Ordering::SeqCst) {
                        let why = format!("robot {id} is already connected");
                        let _ = query.reply_err(why).wait();
                        return;
                    }
                    let _ = query.reply(query.key_expr().clone(), bytes.clone()).wait();
                    let _ = hello_tx.send(id);
                })
                .wait()
                .map_err(zerr)?;
            keepalive.push(Box::new(queryable));
        }

        let mut members = Vec::with_capacity(n);
        let mut first_twist: Vec<Receiver<()>> = Vec::with_capacity(n);
        for id in 0..n {
            let keys = RobotKeys::of(id);
            let (heard_tx, heard_rx) = unbounded::<Heard>();
            let tx = heard_tx.clone();
            let outputs = session
                .declare_subscriber(keys.output.clone())
                .callback(move |sample| {
                    if let Ok(step) = decode::<StepOutput>(&sample.payload().to_bytes()) {
                        let _ = tx.send(Heard::Step(Box::new(step)));
                    }
                })
                .wait()
                .map_err(zerr)?;
            keepalive.push(Box::new(outputs));
            let tx = heard_tx;
            let gone = session
                .liveliness()
                .declare_subscriber(keys.alive.clone())
                .callback(move |sample| {
                    if sample.kind() == SampleKind::Delete {
                        let _ = tx.send(Heard::Gone);
                    }
                })
                .wait()
                .map_err(zerr)?;
            keepalive.push(Box::new(gone));
            let (twist_tx, twist_rx) = unbounded::<Twist>();
            let (seen_tx, seen_rx) = crossbeam_channel::bounded::<()>(1);
            let twists = session
                .declare_subscriber(keys.cmd_vel.clone())
                .callback(move |sample| {
                    if let Ok(t) = decode::<Twist>(&sample.payload().to_bytes()) {
                        let _ = twist_tx.send(t);
                        let _ = seen_tx.try_send(());
                    }
                })
                .wait()
                .map_err(zerr)?;
            first_twist.push(seen_rx);
            let publisher = |key: String| {
                session
                    .declare_publisher(key)
                    .express(true)
                    .wait()
                    .map_err(zerr)
            };
            members.push(Member {
                input: publisher(keys.input)?,
                scan: publisher(keys.scan)?,
                heard: heard_rx,
                twists: twist_rx,
                twist_subscriber: Some(twists),
                kind: Kind::Brain,
                child: None,
                failed: None,
            });
        }
        let alive = session
            .liveliness()
            .declare_token(WORLD_ALIVE)
            .wait()
            .map_err(zerr)?;

        let mut team = ZenohTeam {
            session,
            members,
            period_ns: (options.period_s * 1e9).round() as u64,
            period_s: options.period_s,
            hellos: None,
            _alive: alive,
            _keepalive: keepalive,
        };
        for &id in &options.spawn {
            let mut command = Command::new(&options.program);
            command
                .args([
                    "robot",
                    "--id",
                    &id.to_string(),
                    "--connect",
                    &options.listen,
                ])
                .stdin(Stdio::null())
                .stdout(Stdio::null());
            // A process group of its own: Ctrl-C at the terminal reaches the world alone,
            // which then stops its robots in order (else every robot would die with it
            // and the run would end with all of them failed).
            #[cfg(unix)]
            std::os::unix::process::CommandExt::process_group(&mut command, 0);
            let child = command.spawn().map_err(|error| WorldError::Spawn {
                robot: id,
                program: options.program.display().to_string(),
                error,
            })?;
            if let Some(m) = team.members.get_mut(id) {
                m.child = Some(child);
            }
        }
        team.hellos = Some((hello_rx, first_twist));
        Ok(team)
    }

    /// Wait until every robot has connected (see [`ZenohTeam::open`]); then stop
    /// listening to the `cmd_vel` of robots that have a brain.
    pub fn wait_for_robots(&mut self, options: &WorldOptions) -> Result<(), WorldError> {
        let Some((hello_rx, first_twist)) = self.hellos.take() else {
            return Ok(());
        };
        self.wait_for_hellos(&hello_rx, &first_twist, options)?;
        for m in &mut self.members {
            if m.kind == Kind::Brain
                && let Some(subscriber) = m.twist_subscriber.take()
            {
                let _ = subscriber.undeclare().wait();
            }
        }
        Ok(())
    }

    /// [`ZenohTeam::open`] then [`ZenohTeam::wait_for_robots`].
    pub fn start(
        configs: Vec<RobotConfig>,
        options: &WorldOptions,
    ) -> Result<ZenohTeam, WorldError> {
        let mut team = ZenohTeam::open(configs, options)?;
        team.wait_for_robots(options)?;
        Ok(team)
    }

    /// Wait until every robot has said hello (or, for an external one, published a
    /// `Twist`).
    fn wait_for_hellos(
        &mut self,
        hellos: &Receiver<usize>,
        first_twist: &[Receiver<()>],
        options: &WorldOptions,
    ) -> Result<(), WorldError> {
        let deadline = Instant::now() + options.connect_timeout;
        let mut ready = vec![false; self.members.len()];
        while let Some(waiting) = ready.iter().position(|r| !r) {
            while let Ok(id) = hellos.try_recv() {
                if let Some(r) = ready.get_mut(id) {
                    *r = true;
                }
            }
            for (id, seen) in first_twist.iter().enumerate() {
                if !ready[id] && !options.spawn.contains(&id) && seen.try_recv().is_ok() {
                    ready[id] = true;
                    self.members[id].kind = Kind::Twist;
                }
            }
            if ready[waiting] {
                continue;
            }
            if let Some(child) = self.members[waiting].child.as_mut()
                && let Ok(Some(status)) = child.try_wait()
            {
                return Err(WorldError::NoHello {
                    robot: waiting,
                    seconds: options.connect_timeout.as_secs(),
                    hint: format!(": its process exited ({status})"),
                });
            }
            if Instant::now() > deadline {
                return Err(WorldError::NoHello {
                    robot: waiting,
                    seconds: options.connect_timeout.as_secs(),
                    hint: String::new(),
                });
            }
            match hellos.recv_timeout(Duration::from_millis(20)) {
                Ok(id) => {
                    if let Some(r) = ready.get_mut(id) {
                        *r = true;
                    }
                }
                Err(_) => continue,
            }
        }
        Ok(())
    }

    /// Whether robot `id` answers by `Twist` only (an external ROS 2 node).
    pub fn driven_by_twist(&self, id: usize) -> bool {
        self.members.get(id).is_some_and(|m| m.kind == Kind::Twist)
    }

    /// Tell robot `id` to stop.
    fn tell_stop(&self, id: usize) {
        let _ = self
            .session
            .put(RobotKeys::of(id).stop, Vec::<u8>::new())
            .wait();
    }

    /// Wait until robot `id`'s process has ended, or kill it at `deadline`. Returns why,
    /// if it ended abnormally.
    fn reap(&mut self, id: usize, deadline: Instant) -> Option<String> {
        let child = self.members.get_mut(id)?.child.as_mut()?;
        loop {
            match child.try_wait() {
                Ok(Some(status)) if status.success() => return None,
                Ok(Some(status)) => return Some(format!("robot process ended: {status}")),
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(5))
                }
                _ => {
                    let _ = child.kill();
                    let _ = child.wait();
                    return Some("robot process did not stop and was killed".into());
                }
            }
        }
    }
}

/// How long robot processes get to stop once told to.
const STOP_GRACE: Duration = Duration::from_secs(2);

impl Transport for ZenohTeam {
    fn send(&mut self, tick: u64, inputs: Vec<RobotInput>) -> Vec<(usize, RobotFailure)> {
        let mut newly_failed = Vec::new();
        let time_ns = tick * self.period_ns;
        for (id, (m, input)) in self.members.iter_mut().zip(inputs).enumerate() {
            if m.failed.is_some() {
                continue;
            }
            // A Twist-driven robot is answered by what it publishes after this scan.
            while m.twists.try_recv().is_ok() {}
            let scan = encode(&laser_scan(id, &input.scan, time_ns, self.period_s));
            let step = encode(&StepInput {
                world_tick: tick,
                input,
            });
            // rmw_zenoh numbers a publisher's samples from 1.
            let sequence = tick as i64 + 1;
            let attached = attachment(sequence, time_ns as i64, gid(b's', id));
            let sent = m
                .scan
                .put(scan)
                .attachment(attached)
                .wait()
                .and_then(|()| match m.kind {
                    Kind::Brain => m.input.put(step).wait(),
                    Kind::Twist => Ok(()),
                });
            if sent.is_err() {
                m.failed = Some(RobotFailure::Died);
                newly_failed.push((id, RobotFailure::Died));
            }
        }
        newly_failed
    }

    fn collect(
        &mut self,
        tick: u64,
        timeout: Duration,
    ) -> (Vec<Option<RobotOutput>>, Vec<(usize, RobotFailure)>) {
        collect_answers(
            &mut self.members,
            |m| &mut m.failed,
            |id, m| match m.kind {
                Kind::Brain => answer_to(tick, || match m.heard.recv_timeout(timeout) {
                    Ok(Heard::Step(s)) => Ok((s.world_tick, s.output)),
                    Ok(Heard::Gone) | Err(RecvTimeoutError::Disconnected) => {
                        Err(RobotFailure::Died)
                    }
                    Err(RecvTimeoutError::Timeout) => Err(RobotFailure::TimedOut),
                }),
                Kind::Twist => {
                    let first = m
                        .twists
                        .recv_timeout(timeout)
                        .map_err(|_| RobotFailure::TimedOut)?;
                    let latest = m.twists.try_iter().last().unwrap_or(first);
                    Ok(RobotOutput {
                        command: latest.into(),
                        broadcast: PeerReport {
                            from: id,
                            ..PeerReport::default()
                        },
                        ..RobotOutput::default()
                    })
                }
            },
        )
    }

    fn is_silent(&self, id: usize) -> bool {
        self.driven_by_twist(id)
    }

    fn died_reason(&self) -> &'static str {
        "robot process ended (its Zenoh session closed)"
    }

    fn destroy(&mut self, id: usize) -> bool {
        match self.members.get_mut(id) {
            Some(m) if m.failed.is_none() => m.failed = Some(RobotFailure::Destroyed),
            _ => return false,
        }
        self.tell_stop(id);
        // Like a thread's join: the tick waits (at most the grace) until it has ended.
        self.reap(id, Instant::now() + STOP_GRACE).is_none()
    }

    fn shutdown(mut self: Box<Self>) -> Vec<(usize, String)> {
        for id in 0..self.members.len() {
            self.tell_stop(id);
        }
        let deadline = Instant::now() + STOP_GRACE;
        (0..self.members.len())
            .filter_map(|id| self.reap(id, deadline).map(|why| (id, why)))
            .collect()
    }
}

impl Drop for ZenohTeam {
    /// A world that ends early (an error, a panic) takes its robot processes with it.
    fn drop(&mut self) {
        for m in &mut self.members {
            if let Some(child) = m.child.as_mut()
                && matches!(child.try_wait(), Ok(None))
            {
                let _ = child.kill();
                let _ = child.wait();
            }
        }
    }
}

/// A free TCP endpoint on the loopback interface, e.g. `tcp/127.0.0.1:40123`.
pub fn free_loopback_endpoint() -> std::io::Result<String> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(format!("tcp/{}", listener.local_addr()?))
}
