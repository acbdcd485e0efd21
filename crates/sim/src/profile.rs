//! Where a tick's time goes, and the floor this machine allows (for `formation bench`).
//!
//! - [`profiled_controllers`]: the crate's robots, each timing the [`Stage`]s of its own
//!   step with [`Robot::step_probed`] (the robot reads no clock; its probe does).
//! - [`exchange_floor_us`]: the same lockstep exchange as a run (inputs with a full
//!   scan out, outputs back, one thread per robot) with robots that do nothing.
//! - [`ray_floor_ns`]: parry's ray–cuboid cast alone, the lidar's only irreducible work.
//!
//! A run's cost per tick divided by the sum of the two floors (at the rays per tick the
//! run cast) says how far from the limit it is.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use formation_core::FormationError;
use formation_core::perception::LidarScan;
use formation_core::robot::{Controller, Robot, RobotInput, RobotOutput, Stage};
use rapier2d::prelude::*;

use crate::Scenario;
use crate::actor::Team;
use crate::run::robot_config;
use crate::scenario::HullSpec;
use crate::transport::Transport;

/// Time the robots of a run spent in each stage of their steps, summed over robots.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    /// Orders, inbox and outgoing report.
    pub radio: Duration,
    /// Scan → detections.
    pub perception: Duration,
    /// Naming detections.
    pub association: Duration,
    /// Frame, slot, law, safety layers, drive, turret.
    pub law: Duration,
    /// Robot-steps timed.
    pub steps: u64,
}

impl StageTimes {
    fn add(&mut self, other: &StageTimes) {
        self.radio += other.radio;
        self.perception += other.perception;
        self.association += other.association;
        self.law += other.law;
        self.steps += other.steps;
    }

    fn slot(&mut self, stage: Stage) -> &mut Duration {
        match stage {
            Stage::Radio => &mut self.radio,
            Stage::Perception => &mut self.perception,
            Stage::Association => &mut self.association,
            Stage::Law => &mut self.law,
        }
    }

    /// All stages together.
    pub fn total(&self) -> Duration {
        self.radio + self.perception + self.association + self.law
    }
}

/// A [`Robot`] that times its stages; its totals are added to the shared ones when it
/// is dropped (when its thread ends).
struct ProfiledRobot {
    robot: Robot,
    local: StageTimes,
    shared: Arc<Mutex<StageTimes>>,
}

impl Controller for ProfiledRobot {
    fn step(&mut self, input: RobotInput) -> RobotOutput {
        let local = &mut self.local;
        let mut last = Instant::now();
        let out = self.robot.step_probed(input, |stage| {
            let now = Instant::now();
            *local.slot(stage) += now - last;
            last = now;
        });
        local.steps += 1;
        out
    }
}

impl Drop for ProfiledRobot {
    fn drop(&mut self) {
        let mut shared = self.shared.lock().unwrap_or_else(|p| p.into_inner());
        shared.add(&self.local);
    }
}

/// Stage totals the profiled robots of a run add to when their threads end.
pub type SharedStageTimes = Arc<Mutex<StageTimes>>;

/// The scenario's robots, each timing its own stages, and the totals they fill in once
/// their threads have ended (after the run returns). Their outputs are those of the
/// plain robots: a profiled run replays a plain one.
pub fn profiled_controllers(
    scenario: &Scenario,
) -> Result<(Vec<Box<dyn Controller>>, SharedStageTimes), FormationError> {
    let shared = Arc::new(Mutex::new(StageTimes::default()));
    let mut controllers: Vec<Box<dyn Controller>> = Vec::new();
    for id in 0..scenario.formation.len() {
        controllers.push(Box::new(ProfiledRobot {
            robot: Robot::new(robot_config(scenario, id))?,
            local: StageTimes::default(),
            shared: Arc::clone(&shared),
        }));
    }
    Ok((controllers, shared))
}

/// A robot that does nothing: answers every input at once with an empty output.
struct Idle;

impl Controller for Idle {
    fn step(&mut self, _input: RobotInput) -> RobotOutput {
        RobotOutput::default()
    }
}

/// The lockstep floor, µs per tick: `ticks` ticks of the runner's exchange (each of
/// `robots` threads gets an input holding a `beams`-beam scan and answers) with robots
/// that do nothing. Threads inherit the caller's core affinity, as in a run.
pub fn exchange_floor_us(robots: usize, beams: usize, ticks: u64) -> std::io::Result<f64> {
    let controllers: Vec<Box<dyn Controller>> = (0..robots)
        .map(|_| Box::new(Idle) as Box<dyn Controller>)
        .collect();
    let mut team: Box<dyn Transport> = Box::new(Team::spawn(controllers)?);
    let scan = LidarScan {
        angle_min: -std::f64::consts::PI,
        angle_increment: std::f64::consts::TAU / beams.max(1) as f64,
        range_max: 60.0,
        ranges: vec![f64::INFINITY; beams],
    };
    let input = |tick| RobotInput {
        tick,
        scan: scan.clone(),
        inbox: Vec::new(),
        odometry: Default::default(),
        turret_in_body: 0.0,
        orders: Vec::new(),
    };
    let timeout = Duration::from_secs(10);
    let started = Instant::now();
    for tick in 0..ticks {
        let inputs = (0..robots).map(|_| input(tick)).collect();
        team.send(tick, inputs);
        std::hint::black_box(team.collect(tick, timeout));
    }
    let us = started.elapsed().as_secs_f64() * 1e6 / ticks.max(1) as f64;
    team.shutdown();
    Ok(us)
}

/// Parry's ray–cuboid cast alone, ns per ray: `rays` rays from a sensor 10 m away fanned
/// across a hull of `hull`'s size (most hit, as the lidar's culled rays do), with the same
/// call the lidar makes and nothing else (no culling, noise or bookkeeping).
pub fn ray_floor_ns(hull: &HullSpec, rays: usize) -> f64 {
    let shape = Cuboid::new(Vector::new(
        (hull.length / 2.0) as f32,
        (hull.width / 2.0) as f32,
    ));
    let pose = Pose::new(Vector::new(10.0, 0.0), 0.3);
    let half_angle = (hull.length.hypot(hull.width) / 2.0 / 10.0).asin() as f32;
    let origin = Vector::new(0.0, 0.0);
    let fan: Vec<Ray> = (0..64)
        .map(|k| {
            let a = -half_angle + 2.0 * half_angle * k as f32 / 63.0;
            Ray::new(origin, Vector::new(a.cos(), a.sin()))
        })
        .collect();
    let mut hits = 0u64;
    let started = Instant::now();
    for ray in fan.iter().cycle().take(rays) {
        if std::hint::black_box(&shape)
            .cast_ray(&pose, ray, 60.0, true)
            .is_some()
        {
            hits += 1;
        }
    }
    std::hint::black_box(hits);
    started.elapsed().as_secs_f64() * 1e9 / rays.max(1) as f64
}
