//! The runner: what a run is given and reports ([`Observer`], [`TickRecord`], [`Event`],
//! [`RunSummary`]), and its entry points ([`run`], [`run_with`], [`run_on`]).
//!
//! A run's parts each have a module: `spawn` (where the robots start), `lockstep` (the
//! tick, in stages: damage, sense, exchange, fail, hear, record, actuate) and `damage`
//! (wrecks and the survivors' reduced formation). One tick: every robot is scanned in its
//! current pose; radio messages due are delivered; every robot gets its scan, inbox and
//! odometry and answers; its report goes on the radio; the commands are applied and
//! rapier steps. Observers see each tick's ground truth, scans, outputs and metrics.

use std::sync::atomic::{AtomicBool, Ordering};

use formation_core::{
    FormationError,
    law::Law,
    metrics::DistanceErrors,
    nalgebra::Vector2,
    orientation::TurretMode,
    perception::LidarScan,
    robot::{Controller, DriveMode, Robot, RobotConfig, RobotOutput},
    survivors::Reduced,
};
use serde::Serialize;
use thiserror::Error;

mod damage;
mod lockstep;
mod spawn;

pub use spawn::{MAX_SPAWN_RESAMPLES, sensing_graph_connected, spawn_poses};

use crate::{
    actor::Team,
    scenario::{DriveKind, Scenario},
    transport::Transport,
    world::Pose2D,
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

impl TickRecord<'_> {
    /// Distance from the centroid of the robots judged (the survivors of a reduced
    /// formation, else the whole team) to the target's centre, m (None: no target).
    pub fn target_distance(&self) -> Option<f64> {
        let target = self.target?;
        let judged: Vec<Vector2<f64>> = match self.reduced {
            Some(r) => r
                .members
                .iter()
                .filter_map(|&i| self.poses.get(i).map(Pose2D::position))
                .collect(),
            None => self.poses.iter().map(Pose2D::position).collect(),
        };
        let centroid = judged.iter().sum::<Vector2<f64>>() / judged.len().max(1) as f64;
        Some((centroid - target).norm())
    }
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
    /// Wall time of the run, s: from building the world (the robots' threads or
    /// processes are started before) to the summary.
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
    team: Box<dyn Transport>,
) -> Result<RunSummary, RunError> {
    let mut run = lockstep::Lockstep::start(scenario, team)?;
    for tick in 0..scenario.steps {
        if stop.load(Ordering::Relaxed) {
            return Ok(run.finish(true));
        }
        run.tick(tick, observer);
    }
    Ok(run.finish(false))
}

/// Largest distance between a named detection's hull centre and the named robot's true
/// centre for the name to count as right, m (a hull is 2.4 m long; perception errors
/// are centimetres).
pub const WRONG_NAME_DISTANCE_M: f64 = 1.5;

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
