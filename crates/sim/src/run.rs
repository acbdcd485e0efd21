//! The runner: spawn, lockstep ticks, metrics, observer callbacks, summary.
//!
//! One tick: every robot is scanned in its current pose; radio messages due are
//! delivered; every robot thread gets its scan, inbox and odometry and answers; its
//! report goes on the radio; the commands are applied and rapier steps. Observers see
//! each tick's ground truth, scans, outputs and metrics.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use formation_core::{
    FormationError,
    association::EgoMotion,
    law::{DriveCommand, Law},
    metrics::{self, DistanceErrors},
    nalgebra::{Rotation2, Vector2},
    orientation::TurretMode,
    perception::LidarScan,
    robot::{Controller, DriveMode, Robot, RobotConfig, RobotInput, RobotOutput},
    survivors::{self, Reduced},
};
use rand::Rng;
use serde::Serialize;
use thiserror::Error;

use crate::{
    actor::Team,
    lidar::{HullGrid, Lidar},
    odometry::Odometer,
    radio::Radio,
    scenario::{DriveKind, Scenario, SpawnSpec},
    seeds::{Purpose, stream},
    transport::{RobotFailure, Transport},
    world::{Pose2D, World},
};

/// Largest team for which the label-free shape error is computed every tick (it is
/// exact and cheap up to here; above, only the final shape error is computed).
pub const PER_TICK_SHAPE_ERROR_MAX_ROBOTS: usize = 6;

/// Everything observers see about one tick (ground truth included: observers are the
/// sim's side, never a robot's).
#[derive(Debug)]
pub struct TickRecord<'a> {
    /// Tick index.
    pub tick: u64,
    /// Simulated time, ns.
    pub time_ns: u64,
    /// Ground-truth poses when the scans were taken.
    pub poses: &'a [Pose2D],
    /// Turret angles relative to hulls, rad.
    pub turrets: &'a [f64],
    /// Each robot's scan.
    pub scans: &'a [LidarScan],
    /// The formation commanded now (changes when a scheduled order is sent).
    pub formation: &'a formation_core::Formation,
    /// Each robot's output (None: failed robot).
    pub outputs: &'a [Option<RobotOutput>],
    /// Distance errors of the poses.
    pub errors: DistanceErrors,
    /// Label-free shape error, m (None when not computed this tick).
    pub shape_error: Option<f64>,
    /// Contacts so far.
    pub contacts: u64,
    /// Smallest hull gap now, m.
    pub clearance: f64,
    /// Worst turret error now, rad (None when turrets are held).
    pub turret_error: Option<f64>,
    /// The reduced formation the survivors should hold, from the true survivor set (None:
    /// no one destroyed, or fewer than three left); `errors` are of it then.
    pub reduced: Option<&'a Reduced>,
    /// Smallest gap between a hull and an obstacle or the target now, m (None: the world
    /// has neither).
    pub obstacle_clearance: Option<f64>,
    /// Ground-truth centre of the target when the scans were taken, world frame, m.
    pub target: Option<Vector2<f64>>,
}

/// Something notable that happened.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// The convergence criterion has held since `since_tick`.
    Converged {
        /// Tick the criterion was declared met.
        tick: u64,
        /// First tick of the window.
        since_tick: u64,
    },
    /// Two hulls started touching.
    Contact {
        /// Tick.
        tick: u64,
        /// First robot.
        a: usize,
        /// Second robot.
        b: usize,
    },
    /// A scheduled order was sent to every robot.
    OrderSent {
        /// Tick.
        tick: u64,
        /// The order.
        order: formation_core::robot::Order,
    },
    /// A tank was destroyed (by order, by the fault process, or because its robot
    /// failed): its hull is a wreck from now on.
    Destroyed {
        /// Tick.
        tick: u64,
        /// Robot id.
        robot: usize,
        /// Why.
        cause: String,
        /// Whether its robot thread was stopped and joined.
        thread_ended: bool,
    },
    /// A robot's own view of who survives changed.
    SurvivorsChanged {
        /// Tick.
        tick: u64,
        /// Robot id.
        robot: usize,
        /// The robots it holds alive, ascending.
        survivors: Vec<usize>,
    },
    /// A hull started touching an obstacle or the target.
    ThingContact {
        /// Tick.
        tick: u64,
        /// Robot.
        robot: usize,
        /// What it touched ("obstacle 3", "the target").
        with: String,
    },
    /// A robot stopped answering.
    RobotFailed {
        /// Tick.
        tick: u64,
        /// Robot id.
        robot: usize,
        /// Why.
        reason: String,
    },
}

/// Receives every tick of a run. The MCAP logger is one; tests can be another.
pub trait Observer {
    /// Called once per tick, after the robots answered and before the world steps.
    fn on_tick(&mut self, _record: &TickRecord<'_>) {}
    /// Called for each event, in order.
    fn on_event(&mut self, _event: &Event) {}
}

/// Two observers in one (e.g. a logger and a progress bar).
impl<A: Observer, B: Observer> Observer for (A, B) {
    fn on_tick(&mut self, record: &TickRecord<'_>) {
        self.0.on_tick(record);
        self.1.on_tick(record);
    }
    fn on_event(&mut self, event: &Event) {
        self.0.on_event(event);
        self.1.on_event(event);
    }
}

impl<T: Observer + ?Sized> Observer for &mut T {
    fn on_tick(&mut self, record: &TickRecord<'_>) {
        (**self).on_tick(record);
    }
    fn on_event(&mut self, event: &Event) {
        (**self).on_event(event);
    }
}

/// An observer that ignores everything.
pub struct NoObserver;
impl Observer for NoObserver {}

/// `None` observes nothing: an observer that only some runs need.
impl<T: Observer> Observer for Option<T> {
    fn on_tick(&mut self, record: &TickRecord<'_>) {
        if let Some(o) = self {
            o.on_tick(record);
        }
    }
    fn on_event(&mut self, event: &Event) {
        if let Some(o) = self {
            o.on_event(event);
        }
    }
}

/// Wall-clock figures (the only part of a summary that differs between replays).
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct Timing {
    /// Wall time of the whole run, s.
    pub wall_s: f64,
    /// Mean time from sending every robot its input to having every answer, µs (the
    /// runner computes the tick's metrics meanwhile).
    pub actor_round_trip_us: f64,
    /// Time spent casting lidar rays, s.
    pub lidar_s: f64,
    /// Time in the simulator's side of the radio (delivery, placement, broadcast), s.
    pub radio_s: f64,
    /// Time waiting for the robots: sending inputs and collecting answers, the robots'
    /// own work included, the metrics computed meanwhile excluded, s.
    pub exchange_s: f64,
    /// Time computing ground-truth metrics (distance and shape errors, clearance, turret
    /// error), s.
    pub metrics_s: f64,
    /// Time in the observers (for the MCAP logger: encoding each tick's messages and
    /// queueing them), s.
    pub observer_s: f64,
    /// Time applying commands and stepping rapier (contacts and odometry included), s.
    pub physics_s: f64,
}

/// The outcome of a run. Distances in metres; `_rel` = divided by the formation scale.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunSummary {
    /// Robots.
    pub robots: usize,
    /// Ticks run.
    pub steps: u64,
    /// Control period, s.
    pub dt: f64,
    /// Run seed.
    pub seed: u64,
    /// Law name.
    pub law: String,
    /// Formation name.
    pub formation: String,
    /// Formation scale S, m.
    pub scale: f64,
    /// Max distance error / S stayed below `convergence_threshold_rel` for `convergence_hold_s`.
    pub converged: bool,
    /// First tick of the held window.
    pub converged_step: Option<u64>,
    /// Threshold used, relative to S.
    pub convergence_threshold_rel: f64,
    /// Hold window used, s.
    pub convergence_hold_s: f64,
    /// Not converged, and the label-free shape error is above the wrong-shape threshold.
    pub wrong_shape: bool,
    /// Final max |d − d*|, m.
    pub final_max_error: f64,
    /// Final max |d − d*| / S.
    pub final_max_error_rel: f64,
    /// Final RMS distance error, m.
    pub final_rms_error: f64,
    /// Final RMS distance error / S.
    pub final_rms_error_rel: f64,
    /// Final label-free shape error, m.
    pub shape_error: f64,
    /// Final shape error / S.
    pub shape_error_rel: f64,
    /// V at the first tick, m².
    pub lyapunov_initial: f64,
    /// V at the last tick, m².
    pub lyapunov_final: f64,
    /// Smallest hull gap over the run, m.
    pub min_clearance: f64,
    /// Smallest gap between a hull and an obstacle or the target over the run, m (absent:
    /// the world has neither). Not part of `min_clearance`, which stays hull to hull.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_obstacle_clearance: Option<f64>,
    /// Distance from the centroid of the live tanks to the target's centre at the last
    /// tick, m (absent: no target).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target_distance_m: Option<f64>,
    /// Times the box spawn was drawn again because its sensing graph was not connected
    /// at the lidar range (see [`spawn_poses`]).
    pub spawn_resamples: u32,
    /// Worst turret error at the last tick, degrees (None when turrets are held): the
    /// largest angle between a turret and its goal, outward from the true centroid in
    /// `defensive` mode, the turrets' circular mean in `offensive` mode.
    pub final_turret_error_deg: Option<f64>,
    /// Hull contacts started.
    pub contacts: u64,
    /// Lidar ray casts performed.
    pub rays_cast: u64,
    /// Lidar beams produced.
    pub beams: u64,
    /// Radio messages sent (per receiver) and lost.
    pub radio_sent: u64,
    /// Radio messages lost.
    pub radio_lost: u64,
    /// Robots that failed, with the reason.
    pub failed_robots: Vec<(usize, String)>,
    /// Tanks destroyed (failed robots included), in order.
    pub destroyed: Vec<DestroyedTank>,
    /// Robots alive at the end (ground truth), ascending.
    pub survivors: Vec<usize>,
    /// Whether every survivor's own survivor set equals `survivors` at the end (None when
    /// no tank was destroyed or the robots keep no survivor watch).
    pub survivors_agree: Option<bool>,
    /// Time from the last destruction to the first tick of the held window after it, s
    /// (None: nothing destroyed, or not re-formed).
    pub reformed_s: Option<f64>,
    /// Detections that live robots named, summed over ticks.
    pub named_detections: u64,
    /// Of those, names that were wrong by ground truth: the named robot's hull centre is
    /// more than 1.5 m from where the detection puts it (a wreck taken for a live peer
    /// counts here).
    pub wrong_names: u64,
    /// Of those, the wrong names from the first destruction on.
    pub wrong_names_since_damage: u64,
    /// How the team moved under orders to move (None: no order moved it).
    pub motion: Option<crate::motion_watch::MotionSummary>,
    /// Whether the run was stopped early (Ctrl-C or the stop flag).
    pub interrupted: bool,
    /// Wall-clock figures.
    #[serde(flatten)]
    pub timing: Timing,
}

/// One destroyed tank, for the summary.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DestroyedTank {
    /// Robot id.
    pub robot: usize,
    /// Simulated time, s.
    pub at_s: f64,
    /// Why (order, fault process, robot failure).
    pub cause: String,
    /// Whether its robot thread was stopped and joined.
    pub thread_ended: bool,
}

/// Why a run could not start.
#[derive(Debug, Error)]
pub enum RunError {
    /// The scenario is invalid.
    #[error(transparent)]
    Invalid(#[from] FormationError),
    /// The spawn box cannot hold the robots with the requested clearance.
    #[error(
        "spawn: could not place robot {robot} in the box after {attempts} tries (box too small for the clearance?)"
    )]
    Spawn {
        /// The robot that did not fit.
        robot: usize,
        /// Tries made.
        attempts: u32,
    },
    /// No box spawn had a connected sensing graph.
    #[error(
        "spawn: none of {draws} draws of the box had every robot linked to the others within the lidar range ({range} m); shrink the box or raise lidar.range_max"
    )]
    Disconnected {
        /// Draws made.
        draws: u32,
        /// The lidar range, m.
        range: f64,
    },
    /// A robot thread could not be started.
    #[error("could not start robot threads: {0}")]
    Threads(#[from] std::io::Error),
}

/// Run a scenario with the crate's robots.
pub fn run(scenario: &Scenario, observer: &mut dyn Observer) -> Result<RunSummary, RunError> {
    let never = AtomicBool::new(false);
    run_with(scenario, observer, &never, None)
}

/// Robot configuration for robot `id` of a scenario.
pub fn robot_config(scenario: &Scenario, id: usize) -> RobotConfig {
    let d = &scenario.drive;
    RobotConfig {
        id,
        formation: scenario.formation.clone(),
        law: scenario.law,
        law_params: scenario.gains.clone(),
        drive: match d.kind {
            DriveKind::Tracked => DriveMode::Tracked(formation_core::law::DriveLimits {
                max_speed: d.max_speed,
                max_yaw_rate: d.max_yaw_rate,
                heading_gain: d.heading_gain,
                turn_speed: d.turn_speed,
            }),
            DriveKind::Holonomic => DriveMode::Holonomic {
                max_speed: d.max_speed,
            },
        },
        perception: scenario.perception(),
        association: scenario.association.clone(),
        turret: formation_core::orientation::TurretParams {
            mode: scenario.turret.mode,
            gain: scenario.turret.gain,
            max_rate: scenario.drive.max_turret_rate,
        },
        edge_estimate: scenario.edge_estimate,
        patrol_rate: scenario.patrol_rate,
        advance: 0.0,
        period_s: scenario.dt,
        approach: None,
        survivors: scenario.survivor_params(),
    }
}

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

/// Run with a stop flag (checked every tick) and, optionally, custom controllers (one per
/// robot; tests use this to inject faults).
pub fn run_with(
    scenario: &Scenario,
    observer: &mut dyn Observer,
    stop: &AtomicBool,
    controllers: Option<Vec<Box<dyn Controller>>>,
) -> Result<RunSummary, RunError> {
    scenario.validate()?;
    let controllers = match controllers {
        Some(c) => c,
        None => {
            let n = scenario.formation.len();
            let mut c: Vec<Box<dyn Controller>> = Vec::with_capacity(n);
            for id in 0..n {
                c.push(Box::new(Robot::new(robot_config(scenario, id))?));
            }
            c
        }
    };
    run_on(
        scenario,
        observer,
        stop,
        Box::new(Team::spawn(controllers)?),
    )
}

/// Run with robots behind any [`Transport`] (one per formation vertex, ids `0..n`), with
/// a stop flag checked every tick. The same seed gives the same run whatever the
/// transport: it only carries `RobotInput`s and `RobotOutput`s.
pub fn run_on(
    scenario: &Scenario,
    observer: &mut dyn Observer,
    stop: &AtomicBool,
    mut team: Box<dyn Transport>,
) -> Result<RunSummary, RunError> {
    let started = Instant::now();
    scenario.validate()?;
    // The formation commanded now: scheduled orders replace it during the run.
    let mut formation = scenario.formation.clone();
    let mut next_order = 0;
    let mut motion = crate::motion_watch::MotionWatch::default();
    let n = formation.len();
    let (poses0, spawn_resamples) = spawn_poses(scenario)?;
    let mut world = World::new(&poses0, &scenario.hull, &scenario.drive, scenario.dt);
    world.add_obstacles(&crate::obstacles::obstacles_of(scenario)?);
    if let Some(target) = &scenario.target {
        world.add_target(target);
    }
    let mut lidars: Vec<Lidar> = (0..n)
        .map(|i| {
            let spec = crate::scenario::LidarSpec {
                bias: scenario.lidar.bias_of(i),
                ..scenario.lidar.clone()
            };
            Lidar::new(&spec, stream(scenario.seed, Purpose::Lidar(i)))
        })
        .collect();
    // Every lidar has the scenario's range (only biases differ).
    let reach = lidars.first().map_or(0.0, |l| l.reach(&world));
    let mut radio = Radio::new(&scenario.radio, stream(scenario.seed, Purpose::Radio));
    let mut odometers: Vec<Odometer> = (0..n)
        .map(|i| {
            Odometer::new(
                &scenario.odometry,
                stream(scenario.seed, Purpose::Odometry(i)),
            )
        })
        .collect();
    let timeout = Duration::from_millis(scenario.robot_timeout_ms);
    let dt_ns = (scenario.dt * 1e9).round() as u64;
    let hold_ticks = (scenario.convergence.hold_s / scenario.dt).ceil() as u64;

    let mut odometry = vec![EgoMotion::default(); n];
    let mut failed: Vec<(usize, String)> = Vec::new();
    let mut timing = Timing::default();
    let mut round_trip_total = Duration::ZERO;
    let (mut rays_cast, mut beams) = (0u64, 0u64);
    let mut window_start: Option<u64> = None;
    let mut converged_step: Option<u64> = None;
    let mut lyapunov_initial = f64::NAN;
    let mut last_errors = metrics::distance_errors(
        &formation,
        &poses0.iter().map(Pose2D::position).collect::<Vec<_>>(),
    );
    let mut min_clearance = f64::INFINITY;
    let mut min_obstacle_clearance: Option<f64> = None;
    let mut last_target: Option<Vector2<f64>> = None;
    let mut contacts_seen = 0u64;
    let mut steps_run = 0u64;
    let mut interrupted = false;
    let mut final_poses = poses0.clone();
    let mut last_turret_error = None;
    let mut damage = Damage::new(scenario, n);
    let (mut named_detections, mut wrong_names, mut wrong_since_damage) = (0u64, 0u64, 0u64);

    for tick in 0..scenario.steps {
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        let t_s = tick as f64 * scenario.dt;
        for (robot, cause) in damage.due(scenario, tick) {
            let thread_ended = team.destroy(robot);
            damage.wreck(
                &mut world,
                &formation,
                robot,
                t_s,
                cause,
                thread_ended,
                tick,
                observer,
            );
        }
        if damage.reduced_changed() {
            window_start = None;
            converged_step = None;
        }
        radio.jam(scenario.radio.jammed_at(t_s));
        let poses = world.poses();
        let mut clock = Instant::now();
        let mut scans = Vec::with_capacity(n);
        let grid = HullGrid::new(&world, reach);
        for (i, lidar) in lidars.iter_mut().enumerate() {
            if !damage.alive[i] {
                scans.push(lidar.silent());
                continue;
            }
            let (scan, stats) = lidar.scan_in(&world, &grid, i, &poses[i]);
            rays_cast += stats.rays_cast;
            beams += stats.beams;
            scans.push(scan);
        }
        timing.lidar_s += lap(&mut clock);
        let inboxes = radio.deliver(tick, n);
        timing.radio_s += lap(&mut clock);
        let mut orders = Vec::new();
        while let Some(due) = scenario
            .schedule
            .get(next_order)
            .filter(|o| o.at_s <= tick as f64 * scenario.dt + 1e-9)
        {
            formation = due.order.formation.clone();
            damage.reduce(&formation);
            motion.order(tick, &due.order);
            // A new target: convergence is judged afresh.
            window_start = None;
            converged_step = None;
            observer.on_event(&Event::OrderSent {
                tick,
                order: due.order.clone(),
            });
            orders.push(due.order.clone());
            next_order += 1;
        }
        let inputs: Vec<RobotInput> = scans
            .iter()
            .zip(inboxes)
            .zip(&odometry)
            .enumerate()
            .map(|(i, ((scan, inbox), odo))| RobotInput {
                // Not the runner's loop index: each robot thread numbers its own ticks
                // (see `actor`), so no clock is shared.
                tick: 0,
                scan: scan.clone(),
                inbox,
                odometry: *odo,
                turret_in_body: world.turret(i),
                orders: orders.clone(),
            })
            .collect();
        let exchange_started = Instant::now();
        let mut newly_failed = team.send(tick, inputs);
        timing.exchange_s += lap(&mut clock);
        // Ground-truth metrics while the robots think.
        let positions: Vec<Vector2<f64>> = poses.iter().map(Pose2D::position).collect();
        let (errors, shape_error) = judged(&formation, damage.reduced.as_ref(), &positions);
        let live: Vec<Vector2<f64>> = (0..n)
            .filter(|&i| damage.alive[i])
            .map(|i| positions[i])
            .collect();
        motion.tick(tick, &live, errors.max_error_rel, scenario.dt);
        let clearance = world.min_clearance();
        let obstacle_clearance = world.min_obstacle_clearance();
        let target_now = world.target_position();
        if let Some(target) = target_now {
            let live_ids: Vec<(usize, Vector2<f64>)> = (0..n)
                .filter(|&i| damage.alive[i])
                .map(|i| (i, positions[i]))
                .collect();
            motion.target(target, &formation, &live_ids, scenario.dt);
        }
        timing.metrics_s += lap(&mut clock);
        let (outputs, late_failures) = team.collect(tick, timeout);
        newly_failed.extend(late_failures);
        round_trip_total += exchange_started.elapsed();
        timing.exchange_s += lap(&mut clock);
        for (robot, why) in newly_failed {
            let reason = match why {
                RobotFailure::Died => team.died_reason().to_owned(),
                RobotFailure::TimedOut => {
                    format!("no answer within {} ms", scenario.robot_timeout_ms)
                }
                RobotFailure::Destroyed => "destroyed".to_owned(),
            };
            observer.on_event(&Event::RobotFailed {
                tick,
                robot,
                reason: reason.clone(),
            });
            // A robot that fails is a wreck from now on, like a destroyed one.
            let cause = format!("robot failed: {reason}");
            let ended = why == RobotFailure::Died;
            damage.wreck(
                &mut world, &formation, robot, t_s, cause, ended, tick, observer,
            );
            failed.push((robot, reason));
        }
        damage.hear_views(tick, &outputs, observer);
        let (named, wrong) = check_names(&poses, &outputs);
        named_detections += named;
        wrong_names += wrong;
        if !damage.destroyed.is_empty() {
            wrong_since_damage += wrong;
        }
        radio.place(&positions);
        for (i, out) in outputs.iter().enumerate() {
            if let Some(out) = out {
                radio.broadcast(tick, i, &out.broadcast);
            }
        }
        timing.radio_s += lap(&mut clock);

        if tick == 0 {
            lyapunov_initial = errors.lyapunov;
        }
        min_clearance = min_clearance.min(clearance);
        if let Some(c) = obstacle_clearance {
            min_obstacle_clearance = Some(min_obstacle_clearance.map_or(c, |m| m.min(c)));
        }
        last_target = target_now;
        let turrets: Vec<f64> = (0..n).map(|i| world.turret(i)).collect();
        let turret_error = turret_error(scenario.turret.mode, &poses, &turrets);
        last_turret_error = turret_error;
        timing.metrics_s += lap(&mut clock);
        observer.on_tick(&TickRecord {
            tick,
            time_ns: tick * dt_ns,
            poses: &poses,
            turrets: &turrets,
            scans: &scans,
            formation: &formation,
            outputs: &outputs,
            errors,
            shape_error,
            contacts: world.contacts(),
            clearance,
            turret_error,
            reduced: damage.reduced.as_ref(),
            obstacle_clearance,
            target: target_now,
        });

        // Convergence: the criterion must hold for `hold_ticks` consecutive ticks.
        if errors.max_error_rel < scenario.convergence.max_error_rel {
            let start = *window_start.get_or_insert(tick);
            if converged_step.is_none() && tick + 1 - start >= hold_ticks {
                converged_step = Some(start);
                observer.on_event(&Event::Converged {
                    tick,
                    since_tick: start,
                });
            }
        } else {
            window_start = None;
            converged_step = None;
        }
        timing.observer_s += lap(&mut clock);

        let commands: Vec<DriveCommand> = outputs
            .iter()
            .map(|o| o.as_ref().map_or(DriveCommand::STOP, |o| o.command))
            .collect();
        let turret_rates: Vec<f64> = outputs
            .iter()
            .map(|o| o.as_ref().map_or(0.0, |o| o.turret_rate))
            .collect();
        world.step(&commands, &turret_rates);
        if world.contacts() > contacts_seen {
            for (a, b) in world.touching_pairs() {
                observer.on_event(&Event::Contact { tick, a, b });
            }
            for (robot, thing) in world.touching_things() {
                observer.on_event(&Event::ThingContact {
                    tick,
                    robot,
                    with: thing.to_string(),
                });
            }
            contacts_seen = world.contacts();
        }
        let after = world.poses();
        for i in 0..n {
            let truth = EgoMotion {
                translation: Rotation2::new(-poses[i].heading)
                    * (after[i].position() - poses[i].position()),
                rotation: crate::world::wrap_angle(after[i].heading - poses[i].heading),
            };
            odometry[i] = odometers[i].measure(truth, scenario.dt);
        }
        timing.physics_s += lap(&mut clock);
        last_errors = errors;
        final_poses = poses;
        steps_run = tick + 1;
    }
    for (id, msg) in team.shutdown() {
        if let Some(entry) = failed.iter_mut().find(|(r, _)| *r == id) {
            entry.1 = msg;
        } else {
            failed.push((id, msg));
        }
    }
    let final_positions: Vec<Vector2<f64>> = final_poses.iter().map(Pose2D::position).collect();
    let judged_formation = damage.reduced.as_ref().map_or(&formation, |r| &r.formation);
    let shape = match &damage.reduced {
        Some(r) => metrics::shape_error(&r.formation, &members_at(r, &final_positions)),
        None => metrics::shape_error(&formation, &final_positions),
    };
    let s = formation.scale();
    let reformed_s = damage
        .last_destroyed_tick
        .zip(converged_step)
        .filter(|(at, step)| step >= at)
        .map(|(at, step)| (step - at) as f64 * scenario.dt);
    let converged = converged_step.is_some();
    let (radio_sent, radio_lost) = radio.counts();
    timing.wall_s = started.elapsed().as_secs_f64();
    timing.actor_round_trip_us = round_trip_total.as_secs_f64() * 1e6 / steps_run.max(1) as f64;
    Ok(RunSummary {
        robots: n,
        steps: steps_run,
        dt: scenario.dt,
        seed: scenario.seed,
        law: scenario.law.name().to_owned(),
        formation: judged_formation.name().to_owned(),
        scale: s,
        converged,
        converged_step,
        convergence_threshold_rel: scenario.convergence.max_error_rel,
        convergence_hold_s: scenario.convergence.hold_s,
        wrong_shape: !converged && shape / s > scenario.convergence.wrong_shape_rel,
        final_max_error: last_errors.max_error,
        final_max_error_rel: last_errors.max_error_rel,
        final_rms_error: last_errors.rms_error,
        final_rms_error_rel: last_errors.rms_error_rel,
        shape_error: shape,
        shape_error_rel: shape / s,
        lyapunov_initial,
        lyapunov_final: last_errors.lyapunov,
        min_clearance,
        min_obstacle_clearance,
        target_distance_m: last_target.map(|t| {
            let live: Vec<Vector2<f64>> = damage
                .survivors()
                .iter()
                .filter_map(|&i| final_positions.get(i).copied())
                .collect();
            (live.iter().sum::<Vector2<f64>>() / live.len().max(1) as f64 - t).norm()
        }),
        spawn_resamples,
        final_turret_error_deg: last_turret_error.map(f64::to_degrees),
        contacts: world.contacts(),
        rays_cast,
        beams,
        radio_sent,
        radio_lost,
        failed_robots: failed,
        survivors_agree: damage.agree(scenario),
        survivors: damage.survivors(),
        destroyed: damage.destroyed,
        reformed_s,
        named_detections,
        wrong_names,
        wrong_names_since_damage: wrong_since_damage,
        motion: motion.summary(scenario.dt, scenario.convergence.max_error_rel),
        interrupted,
        timing,
    })
}

/// Seconds since `*clock`, which moves on to now: consecutive laps time consecutive
/// phases of a tick.
fn lap(clock: &mut Instant) -> f64 {
    let now = Instant::now();
    let s = now.duration_since(*clock).as_secs_f64();
    *clock = now;
    s
}

/// Distance errors and (small teams) the shape error the run is judged on: of the reduced
/// formation over the survivors once tanks are destroyed, else of the commanded one.
fn judged(
    formation: &formation_core::Formation,
    reduced: Option<&Reduced>,
    positions: &[Vector2<f64>],
) -> (DistanceErrors, Option<f64>) {
    let (f, at) = match reduced {
        Some(r) => (
            &r.formation,
            std::borrow::Cow::Owned(members_at(r, positions)),
        ),
        None => (formation, std::borrow::Cow::Borrowed(positions)),
    };
    let shape = (f.len() <= PER_TICK_SHAPE_ERROR_MAX_ROBOTS).then(|| metrics::shape_error(f, &at));
    (metrics::distance_errors(f, &at), shape)
}

/// Largest distance between a named detection's hull centre and the named robot's true
/// centre for the name to count as right, m (a hull is 2.4 m long; perception errors
/// are centimetres).
pub const WRONG_NAME_DISTANCE_M: f64 = 1.5;

/// Named detections of this tick and how many of those names are wrong by ground truth.
fn check_names(poses: &[Pose2D], outputs: &[Option<RobotOutput>]) -> (u64, u64) {
    let (mut named, mut wrong) = (0, 0);
    for (i, out) in outputs.iter().enumerate() {
        let Some(out) = out else { continue };
        let Some(me) = poses.get(i) else { continue };
        let world_from_body = Rotation2::new(me.heading);
        for (d, id) in out.detections.iter().zip(&out.identities) {
            let Some(j) = *id else { continue };
            named += 1;
            let seen = me.position() + world_from_body * d.centre_in_body;
            let right = poses
                .get(j)
                .is_some_and(|p| (p.position() - seen).norm() <= WRONG_NAME_DISTANCE_M);
            wrong += u64::from(!right);
        }
    }
    (named, wrong)
}

/// The positions of a reduced formation's members, in its vertex order.
fn members_at(r: &Reduced, positions: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
    r.members
        .iter()
        .map(|&k| positions.get(k).copied().unwrap_or_default())
        .collect()
}

/// Battle damage during a run: which tanks are alive, the destructions due (scheduled
/// and the seeded fault process), the reduced formation of the true survivors, and what
/// each robot believes about who survives.
struct Damage {
    alive: Vec<bool>,
    next_order: usize,
    rng: rand_chacha::ChaCha8Rng,
    by_faults: usize,
    destroyed: Vec<DestroyedTank>,
    last_destroyed_tick: Option<u64>,
    reduced: Option<Reduced>,
    reduced_changed: bool,
    /// Each robot's latest survivor set, as it reported it (None: never changed).
    views: Vec<Option<Vec<usize>>>,
    shape: survivors::ReducedShape,
}

impl Damage {
    fn new(scenario: &Scenario, n: usize) -> Self {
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
    fn due(&mut self, scenario: &Scenario, tick: u64) -> Vec<(usize, String)> {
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
        if f.destroy_per_minute > 0.0 && t_s + 1e-9 >= f.from_s && self.by_faults < f.max_destroyed
        {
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
    fn wreck(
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
    fn reduce(&mut self, formation: &formation_core::Formation) {
        if self.destroyed.is_empty() {
            return;
        }
        self.reduced = survivors::reduce(formation, &self.survivors(), self.shape);
        self.reduced_changed = true;
    }

    /// Whether the judged formation changed since the last call.
    fn reduced_changed(&mut self) -> bool {
        std::mem::replace(&mut self.reduced_changed, false)
    }

    /// Record (and log) each robot's new survivor set.
    fn hear_views(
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

    fn survivors(&self) -> Vec<usize> {
        (0..self.alive.len()).filter(|&i| self.alive[i]).collect()
    }

    /// Whether every survivor's own set is the true one (None: nothing destroyed, or
    /// no survivor watch).
    fn agree(&self, scenario: &Scenario) -> Option<bool> {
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

/// Worst turret error, rad, from ground truth (None in `hold` mode).
pub fn turret_error(mode: TurretMode, poses: &[Pose2D], turrets: &[f64]) -> Option<f64> {
    let n = poses.len() as f64;
    let world_turret = |i: usize| poses[i].heading + turrets.get(i).copied().unwrap_or(0.0);
    match mode {
        TurretMode::Hold => None,
        TurretMode::Defensive => {
            let (cx, cy) = poses
                .iter()
                .fold((0.0, 0.0), |a, p| (a.0 + p.x / n, a.1 + p.y / n));
            (0..poses.len())
                .map(|i| {
                    let goal = (poses[i].y - cy).atan2(poses[i].x - cx);
                    crate::world::wrap_angle(world_turret(i) - goal).abs()
                })
                .reduce(f64::max)
        }
        TurretMode::Offensive => {
            let (s, c) = (0..poses.len()).fold((0.0, 0.0), |a, i| {
                (a.0 + world_turret(i).sin(), a.1 + world_turret(i).cos())
            });
            let mean = s.atan2(c);
            (0..poses.len())
                .map(|i| crate::world::wrap_angle(world_turret(i) - mean).abs())
                .reduce(f64::max)
        }
    }
}

/// Whether `law` is one the crate's robots run (all of [`Law::ALL`]).
pub fn supported_law(law: Law) -> bool {
    Law::ALL.contains(&law)
}
