//! A run in progress, tick by tick, in stages a reader can follow.
//!
//! [`Lockstep::start`] builds the world, sensors, radio and odometers of a scenario around
//! a team of robots behind a [`Transport`]. Each [`Lockstep::tick`] is then:
//!
//! 1. [`damage`](Lockstep::damage): destructions due become wrecks;
//! 2. [`sense`](Lockstep::sense): every live robot is scanned in its pose, radio reports
//!    due are delivered, operator orders due are sent;
//! 3. [`exchange`](Lockstep::exchange): every robot gets its input and answers, while the
//!    runner [`judge`](Lockstep::judge)s the tick's ground truth;
//! 4. [`fail`](Lockstep::fail): robots that did not answer become wrecks;
//! 5. [`hear`](Lockstep::hear): names are checked against ground truth and the robots'
//!    reports go on the radio;
//! 6. [`record`](Lockstep::record): observers see the tick; convergence is judged;
//! 7. [`actuate`](Lockstep::actuate): commands are applied, rapier steps, odometers
//!    measure.
//!
//! [`Lockstep::finish`] stops the robots and returns the [`RunSummary`].

use std::borrow::Cow;
use std::time::{Duration, Instant};

use formation_core::{
    Formation,
    association::EgoMotion,
    law::DriveCommand,
    metrics::{self, DistanceErrors},
    nalgebra::{Rotation2, Vector2},
    perception::LidarScan,
    robot::{Order, RobotInput, RobotOutput},
    survivors::Reduced,
};

use super::damage::{Damage, members_at};
use super::{
    Event, Observer, PER_TICK_SHAPE_ERROR_MAX_ROBOTS, RunError, RunSummary, TickRecord, Timing,
    WRONG_NAME_DISTANCE_M, spawn_poses, turret_error,
};
use crate::{
    lidar::{HullGrid, Lidar},
    motion_watch::MotionWatch,
    odometry::Odometer,
    radio::{Bursts, Radio},
    scenario::{Labels, Scenario},
    seeds::{Purpose, stream},
    transport::{RobotFailure, Transport},
    world::{Pose2D, World},
};

/// What the runner judged of one tick from ground truth.
struct Judged {
    /// Hull centres of the poses judged, m.
    positions: Vec<Vector2<f64>>,
    errors: DistanceErrors,
    shape_error: Option<f64>,
    clearance: f64,
    obstacle_clearance: Option<f64>,
    target: Option<Vector2<f64>>,
}

/// A run in progress.
pub(super) struct Lockstep<'s> {
    scenario: &'s Scenario,
    team: Box<dyn Transport>,
    world: World,
    lidars: Vec<Lidar>,
    /// How far any lidar reaches, m (the hull grid's cell).
    reach: f64,
    radio: Radio,
    /// The jammer's bursts, if the scenario has them.
    bursts: Option<Bursts>,
    odometers: Vec<Odometer>,
    /// Each robot's odometry over the last tick, for its next input.
    odometry: Vec<EgoMotion>,
    timeout: Duration,
    dt_ns: u64,
    hold_ticks: u64,
    started: Instant,
    spawn_resamples: u32,

    /// The formation commanded now: scheduled orders replace it during the run.
    formation: Formation,
    next_order: usize,
    damage: Damage,
    motion: MotionWatch,
    failed: Vec<(usize, String)>,

    // What the summary reports.
    timing: Timing,
    round_trip_total: Duration,
    rays_cast: u64,
    beams: u64,
    window_start: Option<u64>,
    converged_step: Option<u64>,
    lyapunov_initial: f64,
    last_errors: DistanceErrors,
    min_clearance: f64,
    min_obstacle_clearance: Option<f64>,
    last_target: Option<Vector2<f64>>,
    contacts_seen: u64,
    steps_run: u64,
    final_poses: Vec<Pose2D>,
    last_turret_error: Option<f64>,
    named_detections: u64,
    wrong_names: u64,
    wrong_since_damage: u64,
}

impl<'s> Lockstep<'s> {
    /// Spawn the world of `scenario` around `team`.
    pub(super) fn start(
        scenario: &'s Scenario,
        team: Box<dyn Transport>,
    ) -> Result<Self, RunError> {
        let started = Instant::now();
        scenario.validate()?;
        let formation = scenario.formation.clone();
        let n = formation.len();
        let (poses0, spawn_resamples) = spawn_poses(scenario)?;
        let mut world = World::new(&poses0, &scenario.hull, &scenario.drive, scenario.dt);
        world.add_obstacles(&crate::obstacles::obstacles_of(scenario)?);
        if let Some(target) = &scenario.target {
            world.add_target(target);
        }
        let lidars: Vec<Lidar> = (0..n)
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
        let odometers = (0..n)
            .map(|i| {
                Odometer::new(
                    &scenario.odometry,
                    stream(scenario.seed, Purpose::Odometry(i)),
                )
            })
            .collect();
        let last_errors = metrics::distance_errors(
            &formation,
            &poses0.iter().map(Pose2D::position).collect::<Vec<_>>(),
        );
        Ok(Lockstep {
            scenario,
            team,
            world,
            lidars,
            reach,
            radio: Radio::new(&scenario.radio, stream(scenario.seed, Purpose::Radio)),
            bursts: scenario
                .radio
                .bursts
                .as_ref()
                .map(|b| Bursts::new(b, scenario.dt, stream(scenario.seed, Purpose::RadioBursts))),
            odometers,
            odometry: vec![EgoMotion::default(); n],
            timeout: Duration::from_millis(scenario.robot_timeout_ms),
            dt_ns: (scenario.dt * 1e9).round() as u64,
            hold_ticks: (scenario.convergence.hold_s / scenario.dt).ceil() as u64,
            started,
            spawn_resamples,
            formation,
            next_order: 0,
            damage: Damage::new(scenario, n),
            motion: MotionWatch::default(),
            failed: Vec::new(),
            timing: Timing::default(),
            round_trip_total: Duration::ZERO,
            rays_cast: 0,
            beams: 0,
            window_start: None,
            converged_step: None,
            lyapunov_initial: f64::NAN,
            last_errors,
            min_clearance: f64::INFINITY,
            min_obstacle_clearance: None,
            last_target: None,
            contacts_seen: 0,
            steps_run: 0,
            final_poses: poses0,
            last_turret_error: None,
            named_detections: 0,
            wrong_names: 0,
            wrong_since_damage: 0,
        })
    }

    /// One tick, every stage.
    pub(super) fn tick(&mut self, tick: u64, observer: &mut dyn Observer) {
        self.damage(tick, observer);
        let poses = self.world.poses();
        let mut clock = Instant::now();
        let (scans, inputs) = self.sense(tick, &poses, &mut clock, observer);
        let (outputs, judged, newly_failed) = self.exchange(tick, &poses, inputs, &mut clock);
        self.fail(tick, newly_failed, observer);
        self.hear(tick, &poses, &judged.positions, &outputs, observer);
        self.timing.radio_s += lap(&mut clock);
        self.record(tick, &poses, &scans, &outputs, judged, observer);
        self.timing.observer_s += lap(&mut clock);
        self.actuate(tick, &poses, &outputs, observer);
        self.timing.physics_s += lap(&mut clock);
        self.final_poses = poses;
        self.steps_run = tick + 1;
    }

    /// Stage 1: destructions due (scheduled, or drawn by the fault process).
    fn damage(&mut self, tick: u64, observer: &mut dyn Observer) {
        let t_s = tick as f64 * self.scenario.dt;
        for (robot, cause) in self.damage.due(self.scenario, tick) {
            let thread_ended = self.team.destroy(robot);
            self.wreck(tick, robot, cause, thread_ended, observer);
        }
        if self.damage.reduced_changed() {
            self.window_start = None;
            self.converged_step = None;
        }
        // Drawn every tick, before the blackout check, so the bursts replay whatever the
        // blackout windows.
        let burst = self.bursts.as_mut().is_some_and(Bursts::tick);
        self.radio.jam(burst || self.scenario.radio.jammed_at(t_s));
    }

    /// Stage 2: what each robot senses and hears this tick (its scan, radio inbox,
    /// odometry, turret encoder and the orders due), and the scans for the observers.
    fn sense(
        &mut self,
        tick: u64,
        poses: &[Pose2D],
        clock: &mut Instant,
        observer: &mut dyn Observer,
    ) -> (Vec<LidarScan>, Vec<RobotInput>) {
        let n = self.lidars.len();
        let mut scans = Vec::with_capacity(n);
        let grid = HullGrid::new(&self.world, self.reach);
        for (i, lidar) in self.lidars.iter_mut().enumerate() {
            if !self.damage.alive[i] {
                scans.push(lidar.silent());
                continue;
            }
            let (scan, stats) = lidar.scan_in(&self.world, &grid, i, &poses[i]);
            self.rays_cast += stats.rays_cast;
            self.beams += stats.beams;
            scans.push(scan);
        }
        self.timing.lidar_s += lap(clock);
        let inboxes = self.radio.deliver(tick, n);
        self.timing.radio_s += lap(clock);
        let orders = self.orders_due(tick, observer);
        let inputs = scans
            .iter()
            .zip(inboxes)
            .zip(&self.odometry)
            .enumerate()
            .map(|(i, ((scan, inbox), odo))| RobotInput {
                // Not the runner's loop index: each robot numbers its own ticks (see
                // `transport::RobotLoop`), so no clock is shared.
                tick: 0,
                scan: scan.clone(),
                inbox,
                odometry: *odo,
                turret_in_body: self.world.turret(i),
                orders: orders.clone(),
            })
            .collect();
        (scans, inputs)
    }

    /// The scheduled orders due at `tick`: each replaces the commanded formation (and
    /// restarts the convergence judgement) and goes to every robot.
    fn orders_due(&mut self, tick: u64, observer: &mut dyn Observer) -> Vec<Order> {
        let mut orders = Vec::new();
        while let Some(due) = self
            .scenario
            .schedule
            .get(self.next_order)
            .filter(|o| o.at_s <= tick as f64 * self.scenario.dt + 1e-9)
        {
            self.formation = due.order.formation.clone();
            self.damage.reduce(&self.formation);
            self.motion.order(tick, &due.order);
            // A new target: convergence is judged afresh.
            self.window_start = None;
            self.converged_step = None;
            observer.on_event(&Event::OrderSent {
                tick,
                order: due.order.clone(),
            });
            orders.push(due.order.clone());
            self.next_order += 1;
        }
        orders
    }

    /// Stage 3: send every input, judge the tick while the robots think, collect every
    /// answer. Returns the answers, the judgement and the robots that failed.
    #[allow(clippy::type_complexity)]
    fn exchange(
        &mut self,
        tick: u64,
        poses: &[Pose2D],
        inputs: Vec<RobotInput>,
        clock: &mut Instant,
    ) -> (Vec<Option<RobotOutput>>, Judged, Vec<(usize, RobotFailure)>) {
        let exchange_started = Instant::now();
        let mut newly_failed = self.team.send(tick, inputs);
        self.timing.exchange_s += lap(clock);
        let judged = self.judge(tick, poses);
        self.timing.metrics_s += lap(clock);
        let (outputs, late_failures) = self.team.collect(tick, self.timeout);
        newly_failed.extend(late_failures);
        self.round_trip_total += exchange_started.elapsed();
        self.timing.exchange_s += lap(clock);
        (outputs, judged, newly_failed)
    }

    /// Ground-truth metrics of the poses the robots were scanned in.
    fn judge(&mut self, tick: u64, poses: &[Pose2D]) -> Judged {
        let n = poses.len();
        let positions: Vec<Vector2<f64>> = poses.iter().map(Pose2D::position).collect();
        let (errors, shape_error) = match self.damage.surviving_pair() {
            Some(pair) => {
                let e = pair_errors(&self.formation, pair, &positions);
                (e, Some(e.max_error))
            }
            None => judged(
                &self.formation,
                self.damage.reduced.as_ref(),
                &positions,
                self.scenario.convergence.labels,
            ),
        };
        let live: Vec<Vector2<f64>> = (0..n)
            .filter(|&i| self.damage.alive[i])
            .map(|i| positions[i])
            .collect();
        self.motion
            .tick(tick, &live, errors.max_error_rel, self.scenario.dt);
        let clearance = self.world.min_clearance();
        let obstacle_clearance = self.world.min_obstacle_clearance();
        let target = self.world.target_position();
        if let Some(target) = target {
            let live_ids: Vec<(usize, Vector2<f64>)> = (0..n)
                .filter(|&i| self.damage.alive[i])
                .map(|i| (i, positions[i]))
                .collect();
            self.motion
                .target(target, &self.formation, &live_ids, self.scenario.dt);
        }
        Judged {
            positions,
            errors,
            shape_error,
            clearance,
            obstacle_clearance,
            target,
        }
    }

    /// Stage 4: a robot that did not answer is reported and is a wreck from now on, like
    /// a destroyed one.
    fn fail(
        &mut self,
        tick: u64,
        newly_failed: Vec<(usize, RobotFailure)>,
        observer: &mut dyn Observer,
    ) {
        for (robot, why) in newly_failed {
            let reason = match why {
                RobotFailure::Died => self.team.died_reason().to_owned(),
                RobotFailure::TimedOut => {
                    format!("no answer within {} ms", self.scenario.robot_timeout_ms)
                }
                RobotFailure::Destroyed => "destroyed".to_owned(),
            };
            observer.on_event(&Event::RobotFailed {
                tick,
                robot,
                reason: reason.clone(),
            });
            let cause = format!("robot failed: {reason}");
            self.wreck(tick, robot, cause, why == RobotFailure::Died, observer);
            self.failed.push((robot, reason));
        }
    }

    /// Make `robot` a wreck at `tick` (see `Damage::wreck`).
    fn wreck(
        &mut self,
        tick: u64,
        robot: usize,
        cause: String,
        thread_ended: bool,
        observer: &mut dyn Observer,
    ) {
        let t_s = tick as f64 * self.scenario.dt;
        self.damage.wreck(
            &mut self.world,
            &self.formation,
            robot,
            t_s,
            cause,
            thread_ended,
            tick,
            observer,
        );
    }

    /// Stage 5: what the robots said. Their survivor sets are recorded, their names
    /// checked against ground truth, and their reports go on the radio.
    fn hear(
        &mut self,
        tick: u64,
        poses: &[Pose2D],
        positions: &[Vector2<f64>],
        outputs: &[Option<RobotOutput>],
        observer: &mut dyn Observer,
    ) {
        self.damage.hear_views(tick, outputs, observer);
        let (named, wrong) = check_names(poses, outputs);
        self.named_detections += named;
        self.wrong_names += wrong;
        if !self.damage.destroyed.is_empty() {
            self.wrong_since_damage += wrong;
        }
        self.radio.place(positions);
        for (i, out) in outputs.iter().enumerate() {
            if let Some(out) = out
                && !self.team.is_silent(i)
            {
                self.radio.broadcast(tick, i, &out.broadcast);
            }
        }
    }

    /// Stage 6: the tick for the observers, and whether the formation has converged (the
    /// criterion must hold for the scenario's hold time).
    fn record(
        &mut self,
        tick: u64,
        poses: &[Pose2D],
        scans: &[LidarScan],
        outputs: &[Option<RobotOutput>],
        j: Judged,
        observer: &mut dyn Observer,
    ) {
        if tick == 0 {
            self.lyapunov_initial = j.errors.lyapunov;
        }
        self.min_clearance = self.min_clearance.min(j.clearance);
        if let Some(c) = j.obstacle_clearance {
            self.min_obstacle_clearance = Some(self.min_obstacle_clearance.map_or(c, |m| m.min(c)));
        }
        self.last_target = j.target;
        let n = poses.len();
        let turrets: Vec<f64> = (0..n).map(|i| self.world.turret(i)).collect();
        let turret_error = turret_error(self.scenario.turret.mode, poses, &turrets);
        self.last_turret_error = turret_error;
        observer.on_tick(&TickRecord {
            tick,
            time_ns: tick * self.dt_ns,
            poses,
            turrets: &turrets,
            scans,
            formation: &self.formation,
            outputs,
            errors: j.errors,
            shape_error: j.shape_error,
            contacts: self.world.contacts(),
            clearance: j.clearance,
            turret_error,
            reduced: self.damage.reduced.as_ref(),
            obstacle_clearance: j.obstacle_clearance,
            target: j.target,
        });
        if j.errors.max_error_rel < self.scenario.convergence.max_error_rel {
            let start = *self.window_start.get_or_insert(tick);
            if self.converged_step.is_none() && tick + 1 - start >= self.hold_ticks {
                self.converged_step = Some(start);
                observer.on_event(&Event::Converged {
                    tick,
                    since_tick: start,
                });
            }
        } else {
            self.window_start = None;
            self.converged_step = None;
        }
        self.last_errors = j.errors;
    }

    /// Stage 7: apply the commands (a failed robot stops), step the world, report new
    /// contacts, and let each odometer measure its robot's motion.
    fn actuate(
        &mut self,
        tick: u64,
        poses: &[Pose2D],
        outputs: &[Option<RobotOutput>],
        observer: &mut dyn Observer,
    ) {
        let commands: Vec<DriveCommand> = outputs
            .iter()
            .map(|o| o.as_ref().map_or(DriveCommand::STOP, |o| o.command))
            .collect();
        let turret_rates: Vec<f64> = outputs
            .iter()
            .map(|o| o.as_ref().map_or(0.0, |o| o.turret_rate))
            .collect();
        self.world.step(&commands, &turret_rates);
        if self.world.contacts() > self.contacts_seen {
            for (a, b) in self.world.touching_pairs() {
                observer.on_event(&Event::Contact { tick, a, b });
            }
            for (robot, thing) in self.world.touching_things() {
                observer.on_event(&Event::ThingContact {
                    tick,
                    robot,
                    with: thing.to_string(),
                });
            }
            self.contacts_seen = self.world.contacts();
        }
        let after = self.world.poses();
        for (i, odometer) in self.odometers.iter_mut().enumerate() {
            let truth = EgoMotion {
                translation: Rotation2::new(-poses[i].heading)
                    * (after[i].position() - poses[i].position()),
                rotation: crate::world::wrap_angle(after[i].heading - poses[i].heading),
            };
            self.odometry[i] = odometer.measure(truth, self.scenario.dt);
        }
    }

    /// Stop the robots and sum the run up.
    pub(super) fn finish(mut self, interrupted: bool) -> RunSummary {
        for (id, msg) in self.team.shutdown() {
            if let Some(entry) = self.failed.iter_mut().find(|(r, _)| *r == id) {
                entry.1 = msg;
            } else {
                self.failed.push((id, msg));
            }
        }
        let scenario = self.scenario;
        let n = self.formation.len();
        let damage = &self.damage;
        let final_positions: Vec<Vector2<f64>> =
            self.final_poses.iter().map(Pose2D::position).collect();
        let judged_formation = damage
            .reduced
            .as_ref()
            .map_or(&self.formation, |r| &r.formation);
        let shape = match (&damage.reduced, damage.surviving_pair()) {
            (Some(r), _) => metrics::shape_error(&r.formation, &members_at(r, &final_positions)),
            (None, Some(pair)) => pair_errors(&self.formation, pair, &final_positions).max_error,
            (None, None) => metrics::shape_error(&self.formation, &final_positions),
        };
        let s = self.formation.scale();
        let reformed_s = damage
            .last_destroyed_tick
            .zip(self.converged_step)
            .filter(|(at, step)| step >= at)
            .map(|(at, step)| (step - at) as f64 * scenario.dt);
        let converged = self.converged_step.is_some();
        let (radio_sent, radio_lost) = self.radio.counts();
        let mut timing = self.timing.clone();
        timing.wall_s = self.started.elapsed().as_secs_f64();
        timing.actor_round_trip_us =
            self.round_trip_total.as_secs_f64() * 1e6 / self.steps_run.max(1) as f64;
        let last = &self.last_errors;
        RunSummary {
            robots: n,
            steps: self.steps_run,
            dt: scenario.dt,
            seed: scenario.seed,
            law: scenario.law.name().to_owned(),
            formation: judged_formation.name().to_owned(),
            scale: s,
            converged,
            converged_step: self.converged_step,
            convergence_threshold_rel: scenario.convergence.max_error_rel,
            convergence_hold_s: scenario.convergence.hold_s,
            wrong_shape: !converged && shape / s > scenario.convergence.wrong_shape_rel,
            final_max_error: last.max_error,
            final_max_error_rel: last.max_error_rel,
            final_rms_error: last.rms_error,
            final_rms_error_rel: last.rms_error_rel,
            shape_error: shape,
            shape_error_rel: shape / s,
            lyapunov_initial: self.lyapunov_initial,
            lyapunov_final: last.lyapunov,
            min_clearance: self.min_clearance,
            min_obstacle_clearance: self.min_obstacle_clearance,
            target_distance_m: self.last_target.map(|t| {
                let live: Vec<Vector2<f64>> = damage
                    .survivors()
                    .iter()
                    .filter_map(|&i| final_positions.get(i).copied())
                    .collect();
                (live.iter().sum::<Vector2<f64>>() / live.len().max(1) as f64 - t).norm()
            }),
            spawn_resamples: self.spawn_resamples,
            final_turret_error_deg: self.last_turret_error.map(f64::to_degrees),
            contacts: self.world.contacts(),
            rays_cast: self.rays_cast,
            beams: self.beams,
            radio_sent,
            radio_lost,
            failed_robots: std::mem::take(&mut self.failed),
            survivors_agree: damage.agree(scenario),
            survivors: damage.survivors(),
            destroyed: damage.destroyed.clone(),
            reformed_s,
            named_detections: self.named_detections,
            wrong_names: self.wrong_names,
            wrong_names_since_damage: self.wrong_since_damage,
            motion: self
                .motion
                .summary(scenario.dt, scenario.convergence.max_error_rel),
            interrupted,
            timing,
        }
    }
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
    formation: &Formation,
    reduced: Option<&Reduced>,
    positions: &[Vector2<f64>],
    labels: Labels,
) -> (DistanceErrors, Option<f64>) {
    let (f, at) = match reduced {
        Some(r) => (&r.formation, Cow::Owned(members_at(r, positions))),
        None => (formation, Cow::Borrowed(positions)),
    };
    let shape = (f.len() <= PER_TICK_SHAPE_ERROR_MAX_ROBOTS).then(|| metrics::shape_error(f, &at));
    let errors = match labels {
        Labels::Given => metrics::distance_errors(f, &at),
        Labels::Free => metrics::label_free_distance_errors(f, &at),
    };
    (errors, shape)
}

/// The distance error of the one edge two survivors hold: their distance in the
/// commanded formation.
fn pair_errors(
    formation: &Formation,
    (a, b): (usize, usize),
    positions: &[Vector2<f64>],
) -> DistanceErrors {
    let e = (positions[a] - positions[b]).norm() - formation.target_distance(a, b);
    let s = formation.scale();
    DistanceErrors {
        lyapunov: 0.5 * e * e,
        max_error: e.abs(),
        rms_error: e.abs(),
        max_error_rel: e.abs() / s,
        rms_error_rel: e.abs() / s,
    }
}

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
