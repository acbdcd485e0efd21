//! One robot's whole decision per tick: scan + radio inbox + odometry in, command and
//! radio report out. Pure and deterministic; the simulator wraps it in an actor thread,
//! another team calls it from its own control loop.
//!
//! [`RobotInput`] is the *only* thing a robot receives. It is built from types of this
//! crate, which depends on no simulator, so it cannot carry ground truth: a robot never
//! knows its own pose, nor any peer's, except through what it measures.

use crate::{
    Formation, FormationError, RobotId,
    association::{AssociationParams, Associator, EgoMotion, PeerReport},
    law::{
        DriveCommand, DriveLimits, Law, LawParams, NeighbourView,
        motion::{FormationPose, Motion, MotionControl},
    },
    orientation::{self, TurretMode, TurretParams},
    perception::{Detection, LidarScan, PerceptionParams, detect, perceive},
};

/// How the robot moves.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum DriveMode {
    /// A tracked vehicle: forward speed and yaw rate.
    Tracked(DriveLimits),
    /// A point robot that moves in any direction (the source report's model), m/s limit.
    Holonomic {
        /// Speed limit, m/s.
        max_speed: f64,
    },
}

/// Which length a robot acts on for the edge to a named neighbour.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum EdgeEstimate {
    /// Its own lidar's: with noise or bias the two ends of an edge disagree, and a
    /// rigid formation whose robots disagree on edge lengths drifts in a steady
    /// rotation (DESIGN.md fact 3).
    #[default]
    Own,
    /// The mean of its own range and the range the neighbour radioed for the same edge
    /// (the neighbour's detection it named as me), so that both ends act on the same
    /// length; its own bearing is kept. Falls back to its own range while the
    /// neighbour has not named it.
    Shared,
}

/// Everything a robot is configured with before it starts.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct RobotConfig {
    /// Its own identity.
    pub id: RobotId,
    /// The commanded formation (reference distances, graph).
    pub formation: Formation,
    /// Control law.
    pub law: Law,
    /// Gains.
    pub law_params: LawParams,
    /// Drive model.
    pub drive: DriveMode,
    /// Perception settings.
    pub perception: PerceptionParams,
    /// Association settings.
    pub association: AssociationParams,
    /// Turret control.
    pub turret: TurretParams,
    /// Own or shared edge lengths.
    pub edge_estimate: EdgeEstimate,
    /// Patrol: turn the formation about its centre at this rate, rad/s
    /// (counter-clockwise positive; 0 holds it still). See [`crate::law::motion`]; a
    /// robot that fits no formation turns about the centroid of what it sees,
    /// [`crate::law::patrol_velocity`].
    pub patrol_rate: f64,
    /// Advance: the formation drives along its own forward axis at this speed, m/s (0
    /// holds it still; see [`crate::law::motion`]).
    pub advance: f64,
    /// The robot's own control period, s: how long one tick's command is applied (it
    /// turns the commanded rates of motion into steps).
    pub period_s: f64,
    /// Advance on the target ([`crate::target`]); None: move as `advance` and
    /// `patrol_rate` say.
    pub approach: Option<crate::target::ApproachOrder>,
    /// Judge who is alive and hold the reduced formation when peers die (see
    /// [`crate::survivors`]); None: every peer is taken to be alive, always.
    pub survivors: Option<crate::survivors::SurvivorParams>,
}

impl RobotConfig {
    /// Check every part, naming the first bad field.
    pub fn validate(&self) -> Result<(), FormationError> {
        if self.id >= self.formation.len() {
            return Err(FormationError::BadParameter {
                field: "robot.id",
                value: self.id as f64,
                reason: "must be below the number of robots in the formation",
            });
        }
        self.law_params.validate()?;
        if !self.patrol_rate.is_finite() {
            return Err(FormationError::BadParameter {
                field: "patrol_rate",
                value: self.patrol_rate,
                reason: "must be finite",
            });
        }
        if !self.advance.is_finite() {
            return Err(FormationError::BadParameter {
                field: "advance",
                value: self.advance,
                reason: "must be finite",
            });
        }
        crate::law::positive("period_s", self.period_s)?;
        self.perception.validate()?;
        self.turret.validate()?;
        match &self.drive {
            DriveMode::Tracked(limits) => limits.validate(),
            DriveMode::Holonomic { max_speed } => {
                crate::law::positive("drive.max_speed", *max_speed)
            }
        }
    }
}

/// A command from the operator, received over the radio: hold another formation (robot
/// i takes vertex i of it), patrol at another rate, point the turrets another way.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Order {
    /// The formation to hold from now on; an order for a team of another size is
    /// ignored (it cannot be followed).
    pub formation: Formation,
    /// Patrol rate, rad/s (0: hold still).
    pub patrol_rate: f64,
    /// Advance speed of the formation along its forward axis, m/s (0: hold still).
    pub advance: f64,
    /// Advance on the target instead (`advance` and `patrol_rate` are then ignored).
    pub approach: Option<crate::target::ApproachOrder>,
    /// Turret mode.
    pub turret: TurretMode,
}

/// What a robot receives each tick.
#[derive(Debug, Clone, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct RobotInput {
    /// The robot's own tick counter (its local clock; no shared clock is implied: in the
    /// simulator each robot thread counts the ticks it was given).
    pub tick: u64,
    /// Its own lidar scan.
    pub scan: LidarScan,
    /// Radio reports received since the last tick (shared: one broadcast reaches many).
    pub inbox: Vec<std::sync::Arc<PeerReport>>,
    /// Its own motion over the last tick as its wheel odometry measured it, in its
    /// previous body frame. The simulator gives the ground-truth change with each robot's
    /// own scale error and gyro bias and per-tick noise (`[odometry]`; all 0: exact).
    pub odometry: EgoMotion,
    /// Its own turret angle relative to its hull (turret encoder), rad.
    pub turret_in_body: f64,
    /// Operator orders received since the last tick, oldest first.
    pub orders: Vec<Order>,
}

/// What a robot decides each tick.
#[derive(Debug, Clone, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct RobotOutput {
    /// Drive command (body frame).
    pub command: DriveCommand,
    /// Turret slew rate, rad/s (counter-clockwise positive).
    pub turret_rate: f64,
    /// Desired body-frame velocity before the drive model, m/s.
    pub velocity_in_body: [f64; 2],
    /// Hulls detected in the scan.
    pub detections: Vec<Detection>,
    /// Identity given to each detection (same order).
    pub identities: Vec<Option<RobotId>>,
    /// Report to broadcast.
    pub broadcast: PeerReport,
    /// The robots it holds alive (ascending, itself included), on the ticks that set
    /// changed; None on every other tick.
    pub survivors: Option<Vec<RobotId>>,
    /// The formation's pose it fitted this tick (`aligned` law; None without a fit): what
    /// it moves the formation by on orders to move.
    pub formation_pose: Option<FormationPose>,
}

/// Forward creep of a robot that sees hulls but can name none of them, m/s (body frame).
///
/// Names come from the radio only when the team's configuration looks different from
/// different robots (DESIGN.md fact 5). A team that starts in a symmetric pattern (four
/// tanks on the corners of a square, headings symmetric too) looks the same from every
/// robot: nobody can name anyone, every law commands nothing, and nothing ever changes.
/// Each robot knows its own id, so creeping at an id-dependent speed breaks the symmetry
/// within seconds; the braking barrier still applies.
pub fn symmetry_breaking_velocity(id: RobotId) -> nalgebra::Vector2<f64> {
    nalgebra::Vector2::new(0.05 * (1 + id % 8) as f64, 0.0)
}

/// A robot's controller: anything that turns inputs into outputs, one tick at a time.
pub trait Controller: Send {
    /// One control tick.
    fn step(&mut self, input: RobotInput) -> RobotOutput;
}

/// A peer's report that has not expired yet, after [`REPORT_EXPIRY_TICKS`] of silence
/// it is forgotten (the peer is out of radio range, jammed or destroyed).
pub const REPORT_EXPIRY_TICKS: u64 = 40;

/// The latest report of a peer and when (on my own tick counter) it arrived.
#[derive(Debug, Clone)]
struct Heard {
    report: std::sync::Arc<PeerReport>,
    at_tick: u64,
}

/// The formation-keeping robot of this crate.
#[derive(Debug, Clone)]
pub struct Robot {
    config: RobotConfig,
    associator: Associator,
    /// Latest report of every peer heard within [`REPORT_EXPIRY_TICKS`], by peer id:
    /// only peers in radio range take space, and they are visited in id order.
    latest: std::collections::BTreeMap<RobotId, Heard>,
    /// The common frame, for formations on sparse graphs (None on complete graphs,
    /// where each robot's Procrustes fit of the whole shape needs none).
    frame: Option<crate::law::frame::CommonFrame>,
    /// Notices when the safety layers have it stuck far from its slot.
    jam: crate::jam::JamWatch,
    /// The last slot it had, kept fixed in the world by odometry (sparse formations).
    remembered: RememberedSlot,
    /// The formation's pose it last fitted, carried along by its odometry and the
    /// formation's motion while it sees no one under an order to move.
    dead_reckoned: DeadReckonedPose,
    /// Where it last saw whom, and its search for a part of the team it lost (sparse
    /// formations).
    rejoin: crate::rejoin::Rejoin,
    /// Who it holds alive, and the reduced formation they hold.
    survivors: Option<crate::survivors::Survivors>,
    /// The rigid motion it executes, ramping toward the ordered one.
    motion: MotionControl,
    /// Where it believes the target is.
    target: crate::target::TargetEstimate,
    /// Under an order to advance on the target: the motion that order asked for at the
    /// end of the last tick (from that tick's fit and target estimate).
    approach_motion: Motion,
    /// The side of the target's bearing its last detour around an obstacle took.
    detour_side: crate::detour::Side,
    /// The way it slides along the obstacles in its way, while it closes on one.
    obstacle_slide: Option<crate::law::obstacles::Slide>,
    /// The label-free fit's memory, for ticks when the radio has been silent too long to
    /// name anyone ([`crate::law::label_free`]).
    label_free: crate::law::label_free::LabelFree,
    /// My tick when I last heard a peer's report, or my first tick before any.
    last_heard_tick: Option<u64>,
    /// Whether I have ever heard a peer's report.
    heard_any: bool,
    /// The goal of the common-frame law, in the body frame: the last tick's slot carried
    /// by odometry, the memory of the consensus on goals ([`crate::law::frame::slot`]).
    goal: Option<nalgebra::Vector2<f64>>,
    /// Where it saw each robot it named last tick, by id (its first sighting of one named
    /// twice), in last tick's body frame: the constellation whose turn carries the common
    /// frame ([`crate::law::frame::constellation_turn`], see `my_turn_in_formation`).
    last_named: Vec<(RobotId, nalgebra::Vector2<f64>)>,
}

/// A robot turns its hull onto its course before the team sets off (see
/// [`crate::law::motion`]) only while it stands within this fraction of S of its slot.
pub const ALIGN_IN_PLACE: f64 = 0.05;

/// A robot that names no one and has heard no peer for this long, s, falls back to the
/// label-free fit ([`crate::law::label_free`]): its radio is jammed or there is none.
/// Long enough that the first reports of a run (or a short loss) never trigger it.
pub const LABEL_FREE_AFTER_S: f64 = 3.0;

/// Ticks a robot keeps driving to its last slot after losing sight of every named
/// robot (20 s at 20 Hz).
pub const SLOT_MEMORY_TICKS: u32 = 400;

/// The slot a robot last computed from what it saw, carried along by its own odometry.
/// On a large formation the team spreads out while it forms, and a robot whose
/// neighbours have moved out of its sight would otherwise stop where it is, stranded
/// beyond the lidar range of everyone; driving on to where its slot was brings it back
/// among them. Forgotten after [`SLOT_MEMORY_TICKS`] or once reached.
#[derive(Debug, Clone, Default)]
struct RememberedSlot {
    slot_in_body: Option<nalgebra::Vector2<f64>>,
    age: u32,
}

impl RememberedSlot {
    /// The slot to drive to: `seen` when there is one (and remember it), else the
    /// remembered one moved into the new body frame.
    fn update(
        &mut self,
        seen: Option<nalgebra::Vector2<f64>>,
        ego: EgoMotion,
    ) -> Option<nalgebra::Vector2<f64>> {
        if let Some(slot) = seen {
            self.slot_in_body = Some(slot);
            self.age = 0;
            return seen;
        }
        self.age = self.age.saturating_add(1);
        self.slot_in_body = self
            .slot_in_body
            .map(|p| ego.apply(p))
            .filter(|p| self.age <= SLOT_MEMORY_TICKS && p.norm() > 1.0);
        self.slot_in_body
    }
}

impl Robot {
    /// A robot from a validated configuration.
    pub fn new(config: RobotConfig) -> Result<Self, FormationError> {
        config.validate()?;
        let n = config.formation.len();
        Ok(Self {
            associator: Associator::new(config.id, n, config.association.clone()),
            latest: std::collections::BTreeMap::new(),
            frame: needs_common_frame(&config.formation)
                .then(crate::law::frame::CommonFrame::default),
            jam: crate::jam::JamWatch::default(),
            remembered: RememberedSlot::default(),
            dead_reckoned: DeadReckonedPose::default(),
            rejoin: crate::rejoin::Rejoin::default(),
            survivors: config
                .survivors
                .map(|p| crate::survivors::Survivors::new(config.id, n, p)),
            motion: MotionControl::default(),
            target: crate::target::TargetEstimate::default(),
            approach_motion: Motion::default(),
            detour_side: crate::detour::Side::default(),
            obstacle_slide: None,
            label_free: crate::law::label_free::LabelFree::default(),
            last_heard_tick: None,
            heard_any: false,
            goal: None,
            last_named: Vec::new(),
            config,
        })
    }

    /// Its configuration.
    pub fn config(&self) -> &RobotConfig {
        &self.config
    }

    /// Its estimate of the common frame's x axis in its body frame (sparse formations).
    pub fn common_frame(&self) -> Option<nalgebra::Vector2<f64>> {
        self.frame.map(|f| f.x_axis_in_body)
    }
}

/// Whether robots of `formation` agree on a common frame by consensus instead of each
/// fitting the whole shape to what it sees: on every graph but the complete one, where a
/// robot's neighbours are not the whole team (see [`crate::law::frame`]).
pub fn needs_common_frame(formation: &Formation) -> bool {
    !formation.is_complete()
}

impl Robot {
    /// Where robot `id`, seen at `seen_in_body`, is taken to be: as seen, or (shared
    /// edges) at the mean of my range and the range `id` radioed for me, on my bearing.
    fn edge(&self, id: RobotId, seen_in_body: nalgebra::Vector2<f64>) -> nalgebra::Vector2<f64> {
        if self.config.edge_estimate == EdgeEstimate::Own {
            return seen_in_body;
        }
        let me = self.config.id;
        let theirs = self
            .latest
            .get(&id)
            .map(|heard| &heard.report)
            .and_then(|report| {
                let k = report.identities.iter().position(|x| *x == Some(me))?;
                report
                    .ranges
                    .get(k)
                    .copied()
                    .filter(|r| r.is_finite() && *r > 0.0)
            });
        let mine = seen_in_body.norm();
        match theirs {
            Some(theirs) if mine > 0.0 => seen_in_body * (0.5 * (mine + theirs) / mine),
            _ => seen_in_body,
        }
    }

    /// Turret rate for this tick from the named neighbours and the latest reports;
    /// `unnamed_team`: every hull seen, when it holds the shape without names (the
    /// defensive turret then faces away from their centre instead of the named ones').
    fn turret_rate(
        &self,
        neighbours: &[NeighbourView],
        unnamed_team: Option<&[nalgebra::Vector2<f64>]>,
        turret_in_body: f64,
    ) -> f64 {
        let p = &self.config.turret;
        match p.mode {
            TurretMode::Hold => 0.0,
            // Offensive turrets with a known target aim at it.
            TurretMode::Offensive if self.target.in_body().is_some() => {
                let t = self.target.in_body().unwrap_or_default();
                orientation::track(t.y.atan2(t.x), turret_in_body, p.gain, p.max_rate)
            }
            TurretMode::Defensive => {
                let named: Vec<_>;
                let team = match unnamed_team {
                    Some(all) => all,
                    None => {
                        named = neighbours.iter().map(|n| n.position_in_body).collect();
                        &named
                    }
                };
                orientation::defensive_target(team).map_or(0.0, |target| {
                    orientation::track(target, turret_in_body, p.gain, p.max_rate)
                })
            }
            TurretMode::Offensive => {
                // For each named neighbour that named me back: (θ_j − θ_i, τ_j).
                let me = self.config.id;
                let coupled: Vec<(f64, f64)> = neighbours
                    .iter()
                    .filter_map(|n| {
                        let report = &self.latest.get(&n.id)?.report;
                        let k = report.identities.iter().position(|id| *id == Some(me))?;
                        let bearing_ji = *report.bearings.get(k)?;
                        let bearing_ij = n.position_in_body.y.atan2(n.position_in_body.x);
                        Some((
                            orientation::relative_heading(bearing_ij, bearing_ji),
                            report.turret_in_body,
                        ))
                    })
                    .collect();
                orientation::consensus_rate(turret_in_body, &coupled, p.gain)
                    .clamp(-p.max_rate, p.max_rate)
            }
        }
    }
}

impl Robot {
    /// Whether no peer has been heard for [`LABEL_FREE_AFTER_S`] (counted from my first
    /// tick when none ever was).
    fn radio_silent(&self, now: u64) -> bool {
        let since = self.last_heard_tick.unwrap_or(now);
        let after_ticks = (LABEL_FREE_AFTER_S / self.config.period_s).round() as u64;
        now.saturating_sub(since) >= after_ticks
    }

    /// Keep the freshest report per peer (late deliveries do not overwrite) and forget
    /// peers silent for [`REPORT_EXPIRY_TICKS`] of my own ticks.
    fn hear(&mut self, now: u64, inbox: Vec<std::sync::Arc<PeerReport>>) {
        self.last_heard_tick.get_or_insert(now);
        for report in inbox {
            let from = report.from;
            if from >= self.config.formation.len() || from == self.config.id {
                continue;
            }
            self.last_heard_tick = Some(now);
            self.heard_any = true;
            let newer = self
                .latest
                .get(&from)
                .is_none_or(|old| old.report.sender_tick <= report.sender_tick);
            if newer {
                self.latest.insert(
                    from,
                    Heard {
                        report,
                        at_tick: now,
                    },
                );
            }
        }
        self.latest
            .retain(|_, heard| now.saturating_sub(heard.at_tick) <= REPORT_EXPIRY_TICKS);
    }
}

/// Each named detection's name and centre in my body frame, in detection order.
fn named_centres<'a>(
    detections: &'a [Detection],
    identities: &'a [Option<RobotId>],
) -> impl Iterator<Item = (RobotId, nalgebra::Vector2<f64>)> + 'a {
    detections
        .iter()
        .zip(identities)
        .filter_map(|(d, id)| id.map(|id| (id, d.centre_in_body)))
}

/// Where I see each robot I name, in my body frame, sorted by id: a robot named twice by
/// its first detection.
fn named_sightings(
    detections: &[Detection],
    identities: &[Option<RobotId>],
) -> Vec<(RobotId, nalgebra::Vector2<f64>)> {
    let mut named: Vec<_> = named_centres(detections, identities).collect();
    named.sort_by_key(|(id, _)| *id); // stable: a robot's first sighting first
    named.dedup_by_key(|(id, _)| *id);
    named
}

/// My turn over the last tick relative to the formation, rad, which turns my common frame
/// back ([`crate::law::frame::CommonFrame::update`]), and whether it was read from what I
/// see. Moving: my odometry's turn less the constellation's
/// ([`crate::law::frame::constellation_turn`]), in which the gyro's error cancels and the
/// formation's turn is the one the tanks carry out: carried by 16 biased gyros, a 16-grid
/// ordered through 90° turned 78–108°. Holding still, the same once my frame `agrees` with
/// the frames I hear (last tick's frame, before this tick's turn: off by at most one
/// tick's turn, 0.05 rad at the default yaw rate limit, against the 10° it allows) and no
/// robot I name on both ticks moved more than [`SETTLED_JUMP`] relative to me (carried
/// by the gyros, a still 16-grid turned −4.7° in 450 s, at its gyros' mean bias).
/// Otherwise (or with fewer than two robots to read) my odometry's turn less the
/// commanded one.
fn my_turn_in_formation(
    named_before: &[(RobotId, nalgebra::Vector2<f64>)],
    named_now: &[(RobotId, nalgebra::Vector2<f64>)],
    odometry: EgoMotion,
    motion: Motion,
    period_s: f64,
    agrees: bool,
) -> (f64, bool) {
    use crate::law::frame::{constellation_turn, constellation_turn_within};
    let seen = if !motion.is_still() {
        constellation_turn(named_before, named_now, odometry)
    } else if agrees {
        constellation_turn_within(named_before, named_now, odometry, SETTLED_JUMP, true)
    } else {
        None
    };
    let formation_turn = seen.unwrap_or(motion.turn_rate * period_s);
    (odometry.rotation - formation_turn, seen.is_some())
}

/// Holding still, the constellation carries the frame only while no robot in it moved
/// more than this in a tick relative to me, m. At the default 50 ms tick that is 2 m/s,
/// the default top speed: it keeps out a name that moved to another hull, not a team
/// still forming (the frames' agreement gates that, loosely: measured, `grid` seed 1
/// converged at 41.95 s with it against 58.05 s without, so it acts while the team
/// closes in).
const SETTLED_JUMP: f64 = 0.1;

/// The frames of the named neighbours that named me back and radioed one (their
/// relative heading from the bearings both ends measured).
fn neighbour_frames(
    latest: &std::collections::BTreeMap<RobotId, Heard>,
    me: RobotId,
    neighbours: &[NeighbourView],
) -> Vec<(RobotId, crate::law::frame::NeighbourFrame)> {
    neighbours
        .iter()
        .filter_map(|n| {
            let report = &latest.get(&n.id)?.report;
            let w = report.frame_in_body?;
            let k = report.identities.iter().position(|id| *id == Some(me))?;
            let bearing_ji = *report.bearings.get(k)?;
            let bearing_ij = n.position_in_body.y.atan2(n.position_in_body.x);
            Some((
                n.id,
                crate::law::frame::NeighbourFrame {
                    relative_heading: orientation::relative_heading(bearing_ij, bearing_ji),
                    frame_in_their_body: nalgebra::Vector2::new(w[0], w[1]),
                },
            ))
        })
        .collect()
}

/// The parts of a robot's tick, reported in order to the probe of
/// [`Robot::step_probed`] as each one ends (a profiler reads a clock there; this crate
/// reads none).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Stage {
    /// Orders applied and the radio inbox filed; at the end, the report to broadcast built.
    Radio,
    /// Scan → detections ([`detect`]).
    Perception,
    /// Detections named ([`Associator::update`]).
    Association,
    /// Frame, slot, law, safety layers, drive and turret: the command.
    Law,
}

impl Controller for Robot {
    fn step(&mut self, input: RobotInput) -> RobotOutput {
        self.step_probed(input, |_| {})
    }
}

/// The formation's pose a robot last fitted, dead-reckoned while it fits none under an
/// order to move: carried into each new body frame by its own odometry and moved by the
/// formation's motion. A robot that an obstacle hides from every peer (a pocket between
/// two) would otherwise stop where it is while its formation went on without it
/// (`assault` seed 6), and so would two that a box between them split from the other
/// two (one named neighbour fits no formation: `assault_sparse` seeds 840 and 849); while
/// it fits none, it drives on to its vertex of the predicted pose, which keeps it with
/// the formation until it sees the others again.
/// Forgotten after [`SLOT_MEMORY_TICKS`] or when the formation holds still.
#[derive(Debug, Clone, Default)]
struct DeadReckonedPose {
    pose: Option<FormationPose>,
    age: u32,
}

impl DeadReckonedPose {
    /// The pose to steer by when `fitted` is None (None when it has none, or when
    /// `fitted` is Some: then it is remembered).
    fn update(
        &mut self,
        fitted: Option<FormationPose>,
        ego: EgoMotion,
        motion: Motion,
        dt: f64,
    ) -> Option<FormationPose> {
        if let Some(pose) = fitted {
            self.pose = Some(pose);
            self.age = 0;
            return None;
        }
        self.age = self.age.saturating_add(1);
        self.pose = self
            .pose
            .filter(|_| self.age <= SLOT_MEMORY_TICKS && !motion.is_still())
            .map(|pose| pose.predicted(ego, motion, dt));
        self.pose
    }
}

impl Robot {
    /// [`Controller::step`], calling `probe` as each [`Stage`] ends (`Radio` twice: the
    /// inbox at the start, the report at the end). The output does not depend on the probe.
    pub fn step_probed(&mut self, input: RobotInput, mut probe: impl FnMut(Stage)) -> RobotOutput {
        let ordered = !input.orders.is_empty();
        self.obey(input.orders);
        let motion = self.ramp_motion();
        let survivors_changed = self
            .survivors
            .as_mut()
            .and_then(|s| s.update(input.tick, &input.inbox, &self.config.formation, ordered));
        if ordered || survivors_changed.is_some() {
            // The formation it holds may have changed.
            self.rejoin.reset();
        }
        self.hear(input.tick, input.inbox);
        probe(Stage::Radio);
        let Sighting {
            detections,
            target: target_seen,
            obstacle_returns,
        } = self.look(&input.scan);
        probe(Stage::Perception);
        let (identities, wrecks) = self.name(&detections, input.scan.range_max, input.odometry);
        probe(Stage::Association);
        let neighbours = self.named_neighbours(&detections, &identities);
        let reports: Vec<&PeerReport> = self.latest.values().map(|h| &*h.report).collect();
        let me = self.config.id;
        let (f, law_me, law_neighbours) = crate::survivors::law_view(
            &self.config.formation,
            me,
            self.survivors.as_ref(),
            &neighbours,
        );
        let params = &self.config.law_params;
        let aligned = self.config.law == Law::Aligned;
        // The aligned law's slot, computed once: the law drives to it and the jam watch
        // asks whether it is still far.
        // The pose of the formation it fits, for orders to move (None: no fit this tick).
        let my_vertex = f.target_position(law_me).unwrap_or_default();
        let (slot, pose) = if !aligned {
            (None, None)
        } else if let Some(frame) = &mut self.frame {
            let mut heard_from = neighbour_frames(&self.latest, me, &neighbours);
            let heard: Vec<_> = heard_from.iter().map(|(_, frame)| *frame).collect();
            heard_from.sort_by_key(|(from, _)| *from); // stable: a robot's first frame first
            // The common frame turns with the formation: by my own turn relative to it.
            let named_now = named_sightings(&detections, &identities);
            let (my_turn, seen) = my_turn_in_formation(
                &self.last_named,
                &named_now,
                input.odometry,
                motion,
                self.config.period_s,
                frame.agrees_with(&heard),
            );
            self.last_named = named_now;
            frame.update(my_turn, &heard, params.frame_outlier_angle);
            frame.heard(!heard.is_empty());
            if seen {
                frame.pull_to_what_i_see(f, law_me, &law_neighbours);
            } else {
                frame.hold_to_what_i_see(f, law_me, &law_neighbours);
            }
            let rotation = frame.rotation();
            // Consensus on goals while holding still: my last goal and my neighbours'
            // radioed goals (where they are going, not where they stand), so that a
            // correction crosses the formation at the radio's pace, not the tanks'.
            // Only once my frame agrees with every frame I read: goals kept through a frame
            // still turning into agreement carried the team's goal about 70 m off in the first
            // 3 s of the 16-grid of seed 0, and nothing brings a goal back to the tanks.
            let holding = motion.is_still()
                && !ordered
                && survivors_changed.is_none()
                && frame.agrees_with(&heard);
            let own_goal = self
                .goal
                .take()
                .filter(|_| holding)
                .map(|g| input.odometry.apply(g))
                .unwrap_or_default();
            // Where I see them, not the edge's range averaged with theirs: a range they
            // radioed ticks ago lags their motion, and goals, unlike positions, keep
            // every such error (robots closing in would push their goals apart).
            let goals: Option<Vec<NeighbourView>> = rotation.filter(|_| holding).map(|r| {
                named_centres(&detections, &identities)
                    .map(|(id, seen)| {
                        let ahead = self
                            .latest
                            .get(&id)
                            .filter(|h| h.at_tick == input.tick)
                            .and_then(|h| h.report.goal_in_frame)
                            .map_or_else(nalgebra::Vector2::zeros, |[x, y]| {
                                crate::law::motion::rotate(r, nalgebra::Vector2::new(x, y))
                            });
                        // The edge read in the mean of both ends' frames, so that it closes.
                        // Its first frame, as `slot` takes a robot named twice by its first view.
                        let theirs = heard_from
                            .get(heard_from.partition_point(|(from, _)| *from < id))
                            .filter(|(from, _)| *from == id);
                        let q_j = crate::survivors::law_vertex(me, self.survivors.as_ref(), id)
                            .and_then(|v| f.target_position(v));
                        let edge = theirs.zip(q_j).map_or_else(
                            nalgebra::Vector2::zeros,
                            |((_, theirs), q_j)| {
                                crate::law::frame::shared_edge_correction(
                                    r,
                                    theirs,
                                    q_j - my_vertex,
                                )
                            },
                        );
                        NeighbourView {
                            id,
                            position_in_body: seen + ahead - edge,
                        }
                    })
                    .collect()
            });
            let goal_view = goals.as_deref().map(|goals| {
                crate::survivors::law_view(
                    &self.config.formation,
                    me,
                    self.survivors.as_ref(),
                    goals,
                )
                .2
            });
            let slot_neighbours = goal_view.as_deref().unwrap_or(&law_neighbours);
            let seen_slot = rotation.and_then(|r| {
                crate::law::frame::slot(
                    f,
                    law_me,
                    slot_neighbours,
                    r,
                    own_goal,
                    params.offset_stray_max_rel,
                    params.part_weight_by_distance,
                )
            });
            self.goal = seen_slot.filter(|_| holding);
            let pose = rotation
                .zip(seen_slot)
                .map(|(r, at)| FormationPose::from_slot(r, at, my_vertex));
            (self.remembered.update(seen_slot, input.odometry), pose)
        } else {
            let fit = crate::law::aligned::fit(f, law_me, &law_neighbours);
            let pose = fit.map(|(at, r)| FormationPose::from_slot(r, at, my_vertex));
            (fit.map(|(at, _)| at), pose)
        };
        // Only the reports heard this tick: a report kept from an earlier tick (the
        // radio lost the peer's newer ones) would pass for younger than it is, by the
        // ticks it was kept, and its position in the formation's frame would be read
        // through today's pose; under a turning formation, robots then passed a
        // remembered target around among themselves, and it turned with the formation
        // (`assault_sparse` seed 203: the team chased it in circles for 190 s).
        let fresh: Vec<&PeerReport> = self
            .latest
            .values()
            .filter(|h| h.at_tick == input.tick)
            .map(|h| &*h.report)
            .collect();
        self.target.update(
            input.odometry,
            target_seen,
            &fresh,
            pose.as_ref(),
            self.config.period_s,
        );
        // The obstacles it sees ahead of the formation, radioed (advancing on a target).
        let mut obstacles_ahead = Vec::new();
        if let Some(order) = self.config.approach {
            // Without a fit this tick, the last motion stands (the peers' reports cannot
            // be read); with one but no target known, search.
            match (pose, self.target.in_body()) {
                (Some(p), Some(t)) => {
                    let own = crate::detour::discs(&obstacle_returns, input.scan.angle_increment);
                    // Not an obstacle: what stands at a vertex (tanks) or on the target.
                    let hull = self.config.perception.hull_length;
                    let keep_out: Vec<_> =
                        f.target_positions()
                            .into_iter()
                            .map(|centre| crate::detour::Disc {
                                centre,
                                radius: hull,
                            })
                            .chain(self.config.perception.target_radius.map(|r| {
                                crate::detour::Disc {
                                    centre: p.to_formation(t),
                                    radius: r + hull,
                                }
                            }))
                            .collect();
                    obstacles_ahead = crate::detour::report(&own, &p, &keep_out);
                    let heading = detour(
                        &order,
                        &p,
                        t,
                        &obstacles_ahead,
                        &reports,
                        f,
                        &self.config.perception,
                        &mut self.detour_side,
                    );
                    self.approach_motion = crate::target::approach(
                        &order,
                        &p,
                        t,
                        self.target.velocity_in_body(),
                        f.radius(),
                        heading,
                    );
                }
                (Some(_), None) => self.approach_motion = crate::target::search(&order),
                (None, _) => {}
            }
        }
        // Under an order to move, a robot that fits no formation this tick steers by the
        // one it last fitted, dead-reckoned (see `DeadReckonedPose`); reports and the
        // target keep the fitted pose only.
        let fitted_pose = pose;
        let predicted =
            self.dead_reckoned
                .update(pose, input.odometry, motion, self.config.period_s);
        let (slot, pose) = match predicted {
            Some(p) => (Some(p.vertex_in_body(my_vertex)), Some(p)),
            None => (slot, pose),
        };
        // A robot on a sparse formation that has lost sight of every named robot keeps
        // going to the slot it last had (see `RememberedSlot`); others creep to break a
        // symmetric start.
        let lost = neighbours.is_empty()
            && !(slot.is_some() && (self.frame.is_some() || predicted.is_some()));
        let seen: Vec<_> = detections.iter().map(|d| d.centre_in_body).collect();
        // Names none and hears no one: hold the shape without names. Where the fit is a
        // search (large teams, sparse graphs), only with no radio from the start: a robot
        // that lost its names later keeps its memory of the slot and the walk back
        // (`rejoin`), as before the search existed.
        let searched_ok = crate::law::label_free::exhaustive(f) || !self.heard_any;
        let label_free = if lost
            && aligned
            && !seen.is_empty()
            && searched_ok
            && self.radio_silent(input.tick)
        {
            let team: Vec<_> = seen
                .iter()
                .enumerate()
                .filter(|(k, _)| !wrecks.contains(k))
                .map(|(_, p)| *p)
                .collect();
            self.label_free
                .update(f, &team, input.odometry, input.scan.range_max)
        } else {
            self.label_free.forget();
            None
        };
        let mut v = if let Some(fit) = label_free {
            crate::law::guarded(
                params.k_aligned * fit.goal_in_body,
                &[],
                params,
                params.k_aligned,
            )
        } else if lost && !detections.is_empty() {
            symmetry_breaking_velocity(me)
        } else if aligned {
            crate::law::aligned::velocity_toward(slot, f, law_me, &law_neighbours, params)
        } else {
            self.config.law.velocity(f, law_me, &law_neighbours, params)
        };
        match pose {
            Some(pose) if !motion.is_still() => v += motion.velocity_in_body(&pose),
            // Laws that fit no formation still turn, about the centroid of what they see.
            None => v += crate::law::patrol_velocity(&neighbours, motion.turn_rate),
            Some(_) => {}
        }
        if let Some(fit) = label_free {
            // Turn with the team, but do not advance: which of a symmetric shape's
            // copies is "forward" is what names would tell (the square has four).
            let turning = Motion {
                advance: 0.0,
                ..motion
            };
            let at = f.target_position(fit.my_vertex).unwrap_or_default();
            v += turning.velocity_in_body(&FormationPose::from_slot(
                fit.rotation,
                fit.goal_in_body,
                at,
            ));
        }
        // A part of the team that has lost the rest goes back to where it saw it; only
        // on sparse formations (the team can gather in parts), holding still, with names.
        let search = if self.frame.is_none() || !motion.is_still() || label_free.is_some() {
            self.rejoin.reset();
            None
        } else {
            let named: Vec<_> = neighbours
                .iter()
                .map(|n| (n.id, n.position_in_body))
                .collect();
            let named_in_f: Vec<_> = law_neighbours.iter().map(|n| n.id).collect();
            let at_slot = slot.is_some_and(|s| s.norm() < crate::rejoin::AT_SLOT_REL * f.scale());
            // Who it hears matters only to a robot alone (see `rejoin::alone`).
            let heard: Vec<RobotId> = if crate::rejoin::alone(&seen, input.scan.range_max) {
                self.latest.keys().copied().collect()
            } else {
                Vec::new()
            };
            let view = crate::rejoin::View {
                named: &named,
                seen: &seen,
                range_max: input.scan.range_max,
                occlusion_radius: self.config.association.occlusion_radius,
                heard: &heard,
                frame: self.frame.and_then(|fr| fr.rotation()),
            };
            let pose = pose.as_ref().filter(|_| at_slot);
            self.rejoin
                .update(input.odometry, view, f, law_me, &named_in_f, pose)
        };
        if let Some(goal) = search {
            v = crate::law::guarded(
                params.k_aligned * goal,
                &law_neighbours,
                params,
                params.k_aligned,
            );
        }
        if aligned {
            let far = slot
                .or(label_free.map(|fit| fit.goal_in_body))
                .is_some_and(|goal| goal.norm() > 0.1 * f.scale());
            let near_within = params.repulsion_distance + 1.0;
            let near: Vec<_> = seen
                .iter()
                .copied()
                .filter(|p| p.norm() < near_within)
                .collect();
            if let Some(escape) = self.jam.update(input.odometry, far, &near) {
                v = escape;
            }
        }
        let mut obstacle_slide = self.obstacle_slide;
        let (v, unnamed) = self.keep_clear(
            v,
            &detections,
            &identities,
            &obstacle_returns,
            &mut obstacle_slide,
        );
        self.obstacle_slide = obstacle_slide;
        let command = if lost && unnamed == 0 && search.is_none() {
            DriveCommand::STOP
        } else {
            self.drive(
                v,
                slot,
                pose,
                f.scale(),
                !neighbours.is_empty() || label_free.is_some(),
            )
        };
        let command = self.brake(command, &seen, &obstacle_returns);
        // My goal as my peers will read it next tick: from where this command takes me,
        // in the common frame's axes.
        let goal_in_frame =
            self.goal
                .zip(self.frame.and_then(|fr| fr.rotation()))
                .map(|(goal, (c, s))| {
                    let dt = self.config.period_s;
                    let g = goal - nalgebra::Vector2::new(command.forward, command.lateral) * dt;
                    let g = crate::law::motion::rotate((c, -s), g);
                    [g.x, g.y]
                });
        // Feed the hull's own turn forward so the turret holds its world direction.
        let unnamed_team = label_free.is_some().then_some(seen.as_slice());
        let turret_rate =
            self.turret_rate(&neighbours, unnamed_team, input.turret_in_body) - command.yaw_rate;
        probe(Stage::Law);
        let broadcast = PeerReport {
            goal_in_frame,
            ..self.report(
                input.tick,
                &detections,
                &identities,
                input.turret_in_body,
                fitted_pose.as_ref(),
                obstacles_ahead,
            )
        };
        probe(Stage::Radio);
        RobotOutput {
            command,
            turret_rate,
            velocity_in_body: [v.x, v.y],
            detections,
            identities,
            broadcast,
            survivors: survivors_changed,
            formation_pose: fitted_pose,
        }
    }
}

/// What one scan shows, as a robot's step uses it (body frame, m).
struct Sighting {
    /// Tank hulls.
    detections: Vec<Detection>,
    /// The target's centre, when a target is expected and seen.
    target: Option<nalgebra::Vector2<f64>>,
    /// Returns that are neither a hull nor the target (only when obstacles or a target
    /// are expected; empty otherwise).
    obstacle_returns: Vec<nalgebra::Vector2<f64>>,
}

/// The stages of [`Robot::step_probed`], in the order it runs them.
impl Robot {
    /// Take the orders that fit this team (an order for another team size is ignored).
    fn obey(&mut self, orders: Vec<Order>) {
        for order in orders {
            if order.formation.len() == self.config.formation.len() {
                if needs_common_frame(&order.formation) && self.frame.is_none() {
                    self.frame = Some(crate::law::frame::CommonFrame::default());
                }
                self.config.formation = order.formation;
                self.config.patrol_rate = order.patrol_rate;
                self.config.advance = order.advance;
                self.config.approach = order.approach;
                self.config.turret.mode = order.turret;
            }
        }
    }

    /// Ramp the executed motion toward the ordered one (under an order to advance on
    /// the target, the motion the last tick's approach asked for) and return it.
    fn ramp_motion(&mut self) -> Motion {
        let commanded = if self.config.approach.is_some() {
            self.approach_motion
        } else {
            Motion {
                advance: self.config.advance,
                turn_rate: self.config.patrol_rate,
            }
        };
        self.motion.update(commanded, self.config.period_s);
        self.motion.now
    }

    /// Hulls, and the target and obstacle returns when the scenario has them.
    fn look(&self, scan: &LidarScan) -> Sighting {
        let params = &self.config.perception;
        if params.expect_obstacles || params.target_radius.is_some() {
            let seen = perceive(scan, params);
            Sighting {
                detections: seen.hulls,
                target: seen.target.map(|t| t.centre_in_body),
                obstacle_returns: seen.obstacles,
            }
        } else {
            Sighting {
                detections: detect(scan, params),
                target: None,
                obstacle_returns: Vec::new(),
            }
        }
    }

    /// Identities of the detections (seen by a lidar of `range_max` m), and which
    /// detections are wrecks (hulls named as dead robots, which the label-free fit must
    /// not count; their names are dropped).
    fn name(
        &mut self,
        detections: &[Detection],
        range_max: f64,
        odometry: EgoMotion,
    ) -> (Vec<Option<RobotId>>, Vec<usize>) {
        let reports: Vec<&PeerReport> = self.latest.values().map(|h| &*h.report).collect();
        let mut identities = self
            .associator
            .update_in_range(detections, range_max, odometry, &reports);
        let wrecks = self
            .survivors
            .as_ref()
            .map_or_else(Vec::new, |s| s.forget_the_dead(&mut identities));
        (identities, wrecks)
    }

    /// The named detections, each at the edge the law uses (see [`Robot::edge`]).
    fn named_neighbours(
        &self,
        detections: &[Detection],
        identities: &[Option<RobotId>],
    ) -> Vec<NeighbourView> {
        detections
            .iter()
            .zip(identities)
            .filter_map(|(d, id)| {
                id.map(|id| NeighbourView {
                    id,
                    position_in_body: self.edge(id, d.centre_in_body),
                })
            })
            .collect()
    }

    /// The desired velocity made safe: unnamed detections still repel (collision
    /// avoidance must not wait for identity), and obstacles are kept clear of. Returns
    /// it with the count of unnamed detections.
    fn keep_clear(
        &self,
        mut v: nalgebra::Vector2<f64>,
        detections: &[Detection],
        identities: &[Option<RobotId>],
        obstacle_returns: &[nalgebra::Vector2<f64>],
        obstacle_slide: &mut Option<crate::law::obstacles::Slide>,
    ) -> (nalgebra::Vector2<f64>, usize) {
        let params = &self.config.law_params;
        let unnamed: Vec<NeighbourView> = detections
            .iter()
            .zip(identities)
            .filter(|(_, id)| id.is_none())
            .map(|(d, _)| NeighbourView {
                id: self.config.id,
                position_in_body: d.centre_in_body,
            })
            .collect();
        let gain = params.repulsion_gain * self.config.law.gain(params);
        if self.config.law.filters_collisions() {
            v = crate::law::collision_filter(
                v,
                &unnamed,
                params.safe_distance,
                params.repulsion_distance,
            );
        }
        v += crate::law::repulsion(&unnamed, params.repulsion_distance, gain);
        let obstacles = crate::law::obstacles::nearest_per_obstacle(obstacle_returns);
        if obstacles.is_empty() || !self.config.law.filters_collisions() {
            *obstacle_slide = None;
        } else {
            v = crate::law::obstacles::avoid(
                v,
                &obstacles,
                params.obstacle_distance,
                obstacle_slide,
            );
        }
        (v, unnamed.len())
    }

    /// The drive command for velocity `v` (body frame). A tracked robot at its slot
    /// turns onto its course first; one that sees or fits its team feeds the course's
    /// turn forward (`steering_by_team`).
    fn drive(
        &self,
        v: nalgebra::Vector2<f64>,
        slot: Option<nalgebra::Vector2<f64>>,
        pose: Option<FormationPose>,
        scale: f64,
        steering_by_team: bool,
    ) -> DriveCommand {
        match &self.config.drive {
            DriveMode::Tracked(limits) => {
                let mut c = limits.tracked(v);
                // Only a robot at its slot turns onto its course: one still forming
                // (a patrol ordered from the start) steers by its law.
                let in_place = slot.is_some_and(|s| s.norm() < ALIGN_IN_PLACE * scale);
                let heading_goal = pose
                    .filter(|_| in_place)
                    .and_then(|p| self.motion.aligning_toward(&p));
                if let Some(direction) = heading_goal {
                    // Setting off: turn onto the direction of travel first.
                    c.yaw_rate = limits.yaw_toward(direction);
                } else if steering_by_team {
                    // Turning, the commanded direction turns: feed its rate forward so
                    // the hull does not lag it (a lag is a radial error).
                    // (Label-free: the turn alone, as its velocity has no advance.)
                    let course_rate =
                        pose.map_or(self.motion.now.turn_rate, |p| self.motion.course_rate(&p));
                    c.yaw_rate =
                        (c.yaw_rate + course_rate).clamp(-limits.max_yaw_rate, limits.max_yaw_rate);
                }
                c
            }
            DriveMode::Holonomic { max_speed } => {
                DriveCommand::holonomic(crate::law::saturate(v, *max_speed))
            }
        }
    }

    /// The braking barrier, against every hull seen and every obstacle return.
    fn brake(
        &self,
        mut command: DriveCommand,
        seen: &[nalgebra::Vector2<f64>],
        obstacle_returns: &[nalgebra::Vector2<f64>],
    ) -> DriveCommand {
        if self.config.law.filters_collisions() {
            let params = &self.config.law_params;
            command = crate::law::braking_barrier(
                command,
                seen,
                params.safe_distance,
                params.barrier_decel,
            );
            if !obstacle_returns.is_empty() {
                command = crate::law::braking_barrier(
                    command,
                    obstacle_returns,
                    params.obstacle_distance,
                    params.barrier_decel,
                );
            }
        }
        command
    }

    /// What I radio this tick: my own measurements and estimates.
    fn report(
        &self,
        tick: u64,
        detections: &[Detection],
        identities: &[Option<RobotId>],
        turret_in_body: f64,
        pose: Option<&FormationPose>,
        obstacles: Vec<[f64; 3]>,
    ) -> PeerReport {
        PeerReport {
            from: self.config.id,
            sender_tick: tick,
            ranges: detections.iter().map(Detection::range).collect(),
            bearings: detections.iter().map(Detection::bearing).collect(),
            identities: identities.to_vec(),
            turret_in_body,
            frame_in_body: self.frame.map(|f| [f.x_axis_in_body.x, f.x_axis_in_body.y]),
            target: self.target.report(pose),
            heard: self
                .survivors
                .as_ref()
                .map_or_else(Vec::new, crate::survivors::Survivors::heartbeats),
            obstacles,
            // Set by the step, which knows this tick's command.
            goal_in_frame: None,
        }
    }
}

/// The heading around the obstacles a robot and its peers see ahead (`own`: its own, as
/// it radios them; `reports`: its peers'), on an order to advance on the target at
/// `target_in_body`, as a bearing off the formation's forward axis; None when no one
/// sees any. `side` is the side its last detour took, updated.
#[allow(clippy::too_many_arguments)]
fn detour(
    order: &crate::target::ApproachOrder,
    pose: &FormationPose,
    target_in_body: nalgebra::Vector2<f64>,
    own: &[[f64; 3]],
    reports: &[&PeerReport],
    formation: &Formation,
    perception: &PerceptionParams,
    side: &mut crate::detour::Side,
) -> Option<f64> {
    use crate::detour;
    let discs: Vec<detour::Disc> = own
        .iter()
        .chain(reports.iter().flat_map(|r| r.obstacles.iter()))
        .filter_map(|a| detour::Disc::from_array(*a))
        .collect();
    if discs.is_empty() {
        return None;
    }
    let t = pose.to_formation(target_in_body);
    let hull_half_diagonal = 0.5 * perception.hull_length.hypot(perception.hull_width);
    let half_widths = detour::half_widths(formation, hull_half_diagonal);
    let horizon = detour::LOOK_AHEAD.min((t.norm() - order.stand_off).max(0.0) + half_widths[0]);
    let bearing = crate::target::target_bearing(t);
    let heading = detour::steer(bearing, &discs, &half_widths, horizon, *side);
    *side = detour::side_of(heading, bearing, *side);
    Some(heading)
}
