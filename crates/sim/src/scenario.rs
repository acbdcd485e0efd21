//! A scenario: everything a run is made of. SI units throughout; angles in radians.

use formation_core::{
    Formation, FormationError,
    association::AssociationParams,
    law::{DriveLimits, Law, LawParams},
    perception::{Mount, PerceptionParams},
    robot::{EdgeEstimate, Order},
};
use serde::{Deserialize, Serialize};

use crate::units;

/// Tank hull size. All tanks in a run share it (perception assumes so).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HullSpec {
    /// Length along the driving axis, m.
    #[serde(deserialize_with = "crate::units::metres")]
    pub length: f64,
    /// Width, m.
    #[serde(deserialize_with = "crate::units::metres")]
    pub width: f64,
}

impl Default for HullSpec {
    fn default() -> Self {
        Self {
            length: 2.4,
            width: 1.4,
        }
    }
}

/// Drive model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum DriveKind {
    /// Forward speed + yaw rate (a tank).
    #[default]
    Tracked,
    /// Any direction (the source report's point robots).
    Holonomic,
}

/// Drive and turret limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveSpec {
    /// Tracked or holonomic.
    pub kind: DriveKind,
    /// Speed limit, m/s.
    #[serde(deserialize_with = "crate::units::positive")]
    pub max_speed: f64,
    /// Acceleration limit, m/s².
    #[serde(deserialize_with = "crate::units::positive")]
    pub max_accel: f64,
    /// Yaw rate limit, rad/s.
    #[serde(deserialize_with = "crate::units::positive")]
    pub max_yaw_rate: f64,
    /// Yaw rate per radian of heading error, 1/s.
    #[serde(deserialize_with = "crate::units::positive")]
    pub heading_gain: f64,
    /// Below this commanded speed the yaw rate shrinks in proportion, m/s.
    #[serde(deserialize_with = "crate::units::non_negative")]
    pub turn_speed: f64,
    /// Turret slew rate limit, rad/s.
    #[serde(deserialize_with = "crate::units::positive")]
    pub max_turret_rate: f64,
}

impl Default for DriveSpec {
    fn default() -> Self {
        let d = DriveLimits::default();
        Self {
            kind: DriveKind::Tracked,
            max_speed: d.max_speed,
            max_accel: 2.0,
            max_yaw_rate: d.max_yaw_rate,
            heading_gain: d.heading_gain,
            turn_speed: d.turn_speed,
            max_turret_rate: 1.0,
        }
    }
}

/// Lidar model, one per robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarSpec {
    /// Beams per scan.
    pub beams: usize,
    /// Field of view, rad (2π = all round), centred on the sensor's x axis.
    #[serde(deserialize_with = "crate::units::field_of_view")]
    pub fov: f64,
    /// Maximum range, m.
    #[serde(deserialize_with = "crate::units::metres")]
    pub range_max: f64,
    /// Gaussian range noise standard deviation, m.
    #[serde(deserialize_with = "crate::units::non_negative")]
    pub noise_sigma: f64,
    /// Probability that a beam returns nothing, per beam.
    #[serde(deserialize_with = "crate::units::probability")]
    pub dropout: f64,
    /// Constant added to every return, m (for mismatch studies).
    #[serde(deserialize_with = "crate::units::finite")]
    pub bias: f64,
    /// Per-robot bias overriding `bias`: entry i is robot i's, m (robots past the end
    /// use `bias`). E.g. `[0.05]` biases robot 0 alone.
    #[serde(deserialize_with = "crate::units::finite_each")]
    pub bias_per_robot: Vec<f64>,
    /// Sensor origin in the body frame, m.
    #[serde(deserialize_with = "crate::units::finite")]
    pub mount_x: f64,
    /// Sensor origin in the body frame, m.
    #[serde(deserialize_with = "crate::units::finite")]
    pub mount_y: f64,
}

impl Default for LidarSpec {
    fn default() -> Self {
        Self {
            beams: 360,
            fov: std::f64::consts::TAU,
            range_max: 60.0,
            noise_sigma: 0.02,
            dropout: 0.01,
            bias: 0.0,
            bias_per_robot: Vec::new(),
            mount_x: 0.0,
            mount_y: 0.0,
        }
    }
}

impl LidarSpec {
    /// Robot `robot`'s range bias, m.
    pub fn bias_of(&self, robot: usize) -> f64 {
        self.bias_per_robot.get(robot).copied().unwrap_or(self.bias)
    }
}

/// Radio model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RadioSpec {
    /// Probability that one message to one peer is lost.
    #[serde(deserialize_with = "crate::units::probability")]
    pub loss: f64,
    /// Delivery delay, ticks (≥ 1: a report sent at tick t is read at t + delay).
    pub delay_ticks: u64,
    /// Largest sender-to-receiver distance a report reaches, m (hull centres, when it is
    /// sent); absent: every robot hears every other.
    #[serde(default, deserialize_with = "crate::units::some_metres")]
    pub range: Option<f64>,
    /// Jamming: windows `[from_s, to_s]` of simulated time in which every report sent is
    /// lost (from_s ≤ t < to_s).
    #[serde(default, deserialize_with = "crate::units::exact_each")]
    pub blackout: Vec<[f64; 2]>,
    /// Jamming in bursts (`[radio.bursts]`): absent, none.
    #[serde(default)]
    pub bursts: Option<BurstSpec>,
}

/// A jammer that comes and goes: a two-state (Gilbert–Elliott) process over the whole
/// team, clear then jammed, with exponentially distributed durations. While jammed every
/// report sent is lost, as in a blackout; while clear, `loss` applies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BurstSpec {
    /// Mean time clear between bursts, s.
    #[serde(deserialize_with = "crate::units::positive")]
    pub mean_clear_s: f64,
    /// Mean length of a burst, s.
    #[serde(deserialize_with = "crate::units::positive")]
    pub mean_burst_s: f64,
}

impl Default for RadioSpec {
    fn default() -> Self {
        Self {
            loss: 0.1,
            delay_ticks: 1,
            range: None,
            blackout: Vec::new(),
            bursts: None,
        }
    }
}

impl RadioSpec {
    /// Whether a report sent at `t_s` falls in a blackout.
    pub fn jammed_at(&self, t_s: f64) -> bool {
        self.blackout.iter().any(|w| w[0] <= t_s && t_s < w[1])
    }
}

/// Tanks destroyed at a set time (a `[[schedule]]` entry's `destroy`).
#[derive(Debug, Clone, PartialEq)]
pub struct Destruction {
    /// When, s of simulated time.
    pub at_s: f64,
    /// Which robots.
    pub robots: Vec<usize>,
}

/// A random process that destroys tanks (for sweeps): in each tick from `from_s` on (and
/// before `until_s`), one live tank, chosen uniformly, is destroyed with probability
/// `destroy_per_minute · dt / 60`, drawn from the run's fault stream, until
/// `max_destroyed` are.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultSpec {
    /// Mean tanks destroyed per minute of simulated time (0: none).
    #[serde(deserialize_with = "crate::units::non_negative")]
    pub destroy_per_minute: f64,
    /// No tank is destroyed before this time, s.
    #[serde(deserialize_with = "crate::units::non_negative")]
    pub from_s: f64,
    /// No tank is destroyed by the process from this time on, s (> `from_s`); absent:
    /// until the run ends. A sweep leaves the survivors time to re-form and hold.
    #[serde(deserialize_with = "crate::units::some_non_negative")]
    pub until_s: Option<f64>,
    /// At most this many tanks are destroyed by the process.
    pub max_destroyed: usize,
}

impl Default for FaultSpec {
    fn default() -> Self {
        Self {
            destroy_per_minute: 0.0,
            from_s: 0.0,
            until_s: None,
            max_destroyed: 1,
        }
    }
}

/// How robots judge who survives (see `formation_core::survivors`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SurvivorSpec {
    /// Keep a survivor watch; absent: on when the radio reaches everyone (no
    /// `radio.range`), off otherwise (a peer out of range falls silent too).
    pub watch: Option<bool>,
    /// A peer whose heartbeat has not risen for this long, counted over ticks on which a
    /// robot heard anyone, is dead, s.
    #[serde(deserialize_with = "crate::units::positive")]
    pub silence_s: f64,
    /// The reduced shape: `auto`, `polygon` or `drop`.
    pub reduced: formation_core::survivors::ReducedShape,
}

impl Default for SurvivorSpec {
    fn default() -> Self {
        Self {
            watch: None,
            silence_s: 3.0,
            reduced: formation_core::survivors::ReducedShape::Auto,
        }
    }
}

/// Wheel odometry errors, the same model for every robot, each robot with its own
/// constant errors and its own stream: see [`crate::odometry`]. The default is a tracked
/// vehicle's odometry with errors ([`OdometrySpec::default`]); every field 0 asks for
/// exact odometry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OdometrySpec {
    /// Constant error of the distance travelled, as a fraction (0.01: reads 1% long),
    /// common to every robot; |scale_error| < 0.5.
    #[serde(deserialize_with = "crate::units::finite")]
    pub scale_error: f64,
    /// Spread of each robot's own constant distance error around `scale_error`: σ of a
    /// draw made once per robot, fraction.
    #[serde(deserialize_with = "crate::units::non_negative")]
    pub scale_error_sigma: f64,
    /// Per-tick Gaussian error of the distance travelled, σ as a fraction of that tick's
    /// distance.
    #[serde(deserialize_with = "crate::units::non_negative")]
    pub distance_sigma: f64,
    /// Per-tick Gaussian error of the turn, σ as a fraction of that tick's turn.
    #[serde(deserialize_with = "crate::units::non_negative")]
    pub rotation_sigma: f64,
    /// Constant yaw drift added to every measured turn, rad/s (a gyro bias), common to
    /// every robot.
    #[serde(deserialize_with = "crate::units::finite")]
    pub yaw_drift: f64,
    /// Spread of each robot's own gyro bias around `yaw_drift`: σ of a draw made once per
    /// robot, rad/s.
    #[serde(deserialize_with = "crate::units::non_negative")]
    pub yaw_drift_sigma: f64,
}

impl Default for OdometrySpec {
    /// Distance from the tracks, turn from a gyro, each robot with its own errors: the
    /// tracks slip, so a robot's distance reads long or short by its own constant error
    /// (σ 2% over robots) with 5% per-tick noise; its turn has 1% per-tick noise and its
    /// own constant gyro bias (σ 0.002 rad/s over robots, about 0.11°/s: an uncalibrated
    /// consumer MEMS gyro; a calibrated one does ten to a hundred times better).
    fn default() -> Self {
        Self {
            scale_error: 0.0,
            scale_error_sigma: 0.02,
            distance_sigma: 0.05,
            rotation_sigma: 0.01,
            yaw_drift: 0.0,
            yaw_drift_sigma: 0.002,
        }
    }
}

impl OdometrySpec {
    /// Exact odometry: the true change of the pose, nothing drawn.
    pub const EXACT: OdometrySpec = OdometrySpec {
        scale_error: 0.0,
        scale_error_sigma: 0.0,
        distance_sigma: 0.0,
        rotation_sigma: 0.0,
        yaw_drift: 0.0,
        yaw_drift_sigma: 0.0,
    };

    /// Whether the odometry is the exact ground-truth change (nothing drawn).
    pub fn is_exact(&self) -> bool {
        *self == Self::EXACT
    }
}

/// Where the tanks start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum SpawnSpec {
    /// Uniform in an axis-aligned box, uniform headings, rejection-sampled so that hull
    /// centres are at least `clearance` + the hull diagonal apart.
    Box {
        /// Lower corner, m.
        #[serde(deserialize_with = "crate::units::exact")]
        min: [f64; 2],
        /// Upper corner, m.
        #[serde(deserialize_with = "crate::units::exact")]
        max: [f64; 2],
        /// Minimum gap between hull bounding circles, m.
        #[serde(deserialize_with = "crate::units::non_negative")]
        clearance: f64,
    },
    /// Explicit poses `[x, y, heading]` (m, m, rad), one per robot.
    #[serde(deserialize_with = "crate::units::exact_each")]
    Poses(Vec<[f64; 3]>),
}

impl Default for SpawnSpec {
    fn default() -> Self {
        SpawnSpec::Box {
            min: [0.0, 0.0],
            max: [30.0, 30.0],
            clearance: 1.0,
        }
    }
}

/// Turret control of every robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TurretSpec {
    /// `hold`, `defensive` (face away from the locally estimated centre) or `offensive`
    /// (agree on one direction by consensus).
    pub mode: formation_core::orientation::TurretMode,
    /// Gain, 1/s.
    #[serde(deserialize_with = "crate::units::positive")]
    pub gain: f64,
}

impl Default for TurretSpec {
    fn default() -> Self {
        Self {
            mode: formation_core::orientation::TurretMode::Hold,
            gain: 1.0,
        }
    }
}

/// When a run counts as converged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConvergenceSpec {
    /// Max distance error / S below which the shape is held.
    #[serde(deserialize_with = "crate::units::positive")]
    pub max_error_rel: f64,
    /// How long it must be held, s.
    #[serde(deserialize_with = "crate::units::positive")]
    pub hold_s: f64,
    /// Shape error / S above which a run that stopped moving is a wrong shape.
    #[serde(deserialize_with = "crate::units::positive")]
    pub wrong_shape_rel: f64,
    /// Whether robot i must hold vertex i (`given`), or any robot may hold any vertex
    /// (`free`: the distance errors are those of the best labelling; for teams whose
    /// radio is off, see `formation_core::law::label_free`).
    pub labels: Labels,
}

/// Who must hold which vertex for a run to count as converged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Labels {
    /// Robot i at vertex i.
    #[default]
    Given,
    /// Any robot at any vertex: the labelling with the smallest max distance error.
    Free,
}

impl Default for ConvergenceSpec {
    fn default() -> Self {
        Self {
            max_error_rel: 0.02,
            hold_s: 5.0,
            wrong_shape_rel: 0.05,
            labels: Labels::Given,
        }
    }
}

/// An operator order the runner radios to every robot once simulated time reaches
/// `at_s` (delivered reliably: the operator's link is not the peers' lossy radio).
#[derive(Debug, Clone, PartialEq)]
pub struct ScheduledOrder {
    /// When, s of simulated time.
    pub at_s: f64,
    /// What.
    pub order: Order,
}

/// A complete run description.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Commanded formation (its size is the number of robots).
    pub formation: Formation,
    /// Hulls.
    pub hull: HullSpec,
    /// Drive.
    pub drive: DriveSpec,
    /// Lidar.
    pub lidar: LidarSpec,
    /// Radio.
    pub radio: RadioSpec,
    /// Odometry errors.
    pub odometry: OdometrySpec,
    /// Control law.
    pub law: Law,
    /// Own or shared edge lengths.
    pub edge_estimate: EdgeEstimate,
    /// Patrol: the formation turns about its centroid at this rate, rad/s (0: holds).
    pub patrol_rate: f64,
    /// Orders to send during the run, in time order.
    pub schedule: Vec<ScheduledOrder>,
    /// Tanks to destroy during the run, in time order.
    pub destroy: Vec<Destruction>,
    /// The random destruction process.
    pub faults: FaultSpec,
    /// Survivor watch.
    pub survivors: SurvivorSpec,
    /// Gains.
    pub gains: LawParams,
    /// Association.
    pub association: AssociationParams,
    /// Turrets.
    pub turret: TurretSpec,
    /// Spawn.
    pub spawn: SpawnSpec,
    /// Static obstacles (`[[obstacles]]`), see [`crate::obstacles`].
    pub obstacles: Vec<crate::obstacles::ObstacleSpec>,
    /// A seeded random field of obstacles (`[obstacle_field]`).
    pub obstacle_field: Option<crate::obstacles::ObstacleFieldSpec>,
    /// A target (`[target]`).
    pub target: Option<crate::obstacles::TargetSpec>,
    /// Convergence criterion.
    pub convergence: ConvergenceSpec,
    /// Control period and physics step, s.
    pub dt: f64,
    /// Ticks to run.
    pub steps: u64,
    /// Run seed.
    pub seed: u64,
    /// How long the runner waits for a robot's answer each tick before reporting it, ms.
    pub robot_timeout_ms: u64,
}

impl Scenario {
    /// A scenario with every default around a formation.
    pub fn new(formation: Formation) -> Self {
        Self {
            formation,
            hull: HullSpec::default(),
            drive: DriveSpec::default(),
            lidar: LidarSpec::default(),
            radio: RadioSpec::default(),
            odometry: OdometrySpec::default(),
            law: Law::Aligned,
            edge_estimate: EdgeEstimate::Own,
            patrol_rate: 0.0,
            schedule: Vec::new(),
            destroy: Vec::new(),
            faults: FaultSpec::default(),
            survivors: SurvivorSpec::default(),
            gains: LawParams::default(),
            association: AssociationParams::default(),
            turret: TurretSpec::default(),
            spawn: SpawnSpec::default(),
            obstacles: Vec::new(),
            obstacle_field: None,
            target: None,
            convergence: ConvergenceSpec::default(),
            dt: 0.05,
            steps: 4000,
            seed: 0,
            robot_timeout_ms: 5000,
        }
    }

    /// Check every field, naming the first bad one and its value: the stages below, in
    /// order (sizes first, so that nothing large is walked before it is bounded).
    pub fn validate(&self) -> Result<(), FormationError> {
        self.check_sizes()?;
        self.check_bodies()?;
        self.check_lidar()?;
        self.check_radio()?;
        self.check_odometry()?;
        self.check_schedule()?;
        self.check_damage()?;
        self.check_timing()?;
        self.check_gains()?;
        self.check_association()?;
        self.check_spawn()?;
        crate::obstacles::check(self)
    }

    /// Stated size limits ([`limits`]), each with its own error.
    fn check_sizes(&self) -> Result<(), FormationError> {
        let n = self.formation.len();
        if n > limits::MAX_ROBOTS {
            return bad("formation.robots", n as f64, limits::ROBOTS_REASON);
        }
        if self.lidar.beams > limits::MAX_BEAMS {
            return bad(
                "lidar.beams",
                self.lidar.beams as f64,
                "must be at most 10000 (the stated limit)",
            );
        }
        if self.steps.saturating_mul(n as u64) > limits::MAX_ROBOT_STEPS {
            return bad(
                "steps",
                self.steps as f64,
                "steps × robots must be at most 40000000 (the stated limit)",
            );
        }
        if self.schedule.len() > limits::MAX_ORDERS {
            return bad(
                "schedule",
                self.schedule.len() as f64,
                "must hold at most 1000 orders (the stated limit)",
            );
        }
        Ok(())
    }

    /// Hull, drive and turret.
    fn check_bodies(&self) -> Result<(), FormationError> {
        metres("hull.length", self.hull.length)?;
        metres("hull.width", self.hull.width)?;
        positive("drive.max_speed", self.drive.max_speed)?;
        positive("drive.max_accel", self.drive.max_accel)?;
        positive("drive.max_yaw_rate", self.drive.max_yaw_rate)?;
        positive("drive.heading_gain", self.drive.heading_gain)?;
        non_negative("drive.turn_speed", self.drive.turn_speed)?;
        positive("drive.max_turret_rate", self.drive.max_turret_rate)?;
        positive("turret.gain", self.turret.gain)
    }

    fn check_lidar(&self) -> Result<(), FormationError> {
        let l = &self.lidar;
        if l.beams == 0 {
            return bad("lidar.beams", 0.0, "must be at least 1");
        }
        units::check::<units::FieldOfView>("lidar.fov", l.fov, units::FieldOfView::RULE)?;
        metres("lidar.range_max", l.range_max)?;
        non_negative("lidar.noise_sigma", l.noise_sigma)?;
        probability("lidar.dropout", l.dropout)?;
        finite("lidar.bias", l.bias)?;
        if let Some(b) = l.bias_per_robot.iter().find(|b| !b.is_finite()) {
            return bad("lidar.bias_per_robot", *b, "must be finite");
        }
        if l.bias_per_robot.len() > self.formation.len() {
            return bad(
                "lidar.bias_per_robot",
                l.bias_per_robot.len() as f64,
                "has more entries than the formation has robots",
            );
        }
        finite("lidar.mount_x", l.mount_x)?;
        finite("lidar.mount_y", l.mount_y)
    }

    fn check_radio(&self) -> Result<(), FormationError> {
        probability("radio.loss", self.radio.loss)?;
        if self.radio.delay_ticks == 0 {
            return bad("radio.delay_ticks", 0.0, "must be at least 1");
        }
        if let Some(range) = self.radio.range {
            metres("radio.range", range)?;
        }
        if self.radio.blackout.len() > limits::MAX_ORDERS {
            return bad(
                "radio.blackout",
                self.radio.blackout.len() as f64,
                "must hold at most 1000 windows (the stated limit)",
            );
        }
        for w in &self.radio.blackout {
            non_negative("radio.blackout", w[0])?;
            non_negative("radio.blackout", w[1])?;
            if w[1] <= w[0] {
                return bad(
                    "radio.blackout",
                    w[1],
                    "a window [from_s, to_s] must end after it starts",
                );
            }
        }
        if let Some(b) = &self.radio.bursts {
            positive("radio.bursts.mean_clear_s", b.mean_clear_s)?;
            positive("radio.bursts.mean_burst_s", b.mean_burst_s)?;
        }
        Ok(())
    }

    /// Destruction orders, the fault process and the survivor watch.
    fn check_damage(&self) -> Result<(), FormationError> {
        let n = self.formation.len();
        let mut destroyed = vec![false; n];
        for (k, d) in self.destroy.iter().enumerate() {
            if !(d.at_s.is_finite() && d.at_s >= 0.0) {
                return bad("schedule.at_s", d.at_s, "must be a finite time >= 0");
            }
            if k > 0 && self.destroy[k - 1].at_s > d.at_s {
                return bad("schedule.at_s", d.at_s, "orders must be in time order");
            }
            for &r in &d.robots {
                if r >= n {
                    return bad(
                        "schedule.destroy",
                        r as f64,
                        "is not a robot of the team (ids are 0 to robots - 1)",
                    );
                }
                if std::mem::replace(&mut destroyed[r], true) {
                    return bad(
                        "schedule.destroy",
                        r as f64,
                        "this robot is destroyed twice",
                    );
                }
            }
        }
        if self.destroy.len() > limits::MAX_ORDERS {
            return bad(
                "schedule",
                self.destroy.len() as f64,
                "must hold at most 1000 orders (the stated limit)",
            );
        }
        non_negative("faults.destroy_per_minute", self.faults.destroy_per_minute)?;
        non_negative("faults.from_s", self.faults.from_s)?;
        if let Some(until) = self.faults.until_s {
            non_negative("faults.until_s", until)?;
            if until <= self.faults.from_s {
                return bad("faults.until_s", until, "must be later than faults.from_s");
            }
        }
        if self.faults.max_destroyed > n {
            return bad(
                "faults.max_destroyed",
                self.faults.max_destroyed as f64,
                "must be at most the number of robots",
            );
        }
        positive("survivors.silence_s", self.survivors.silence_s)
    }

    /// The survivor watch robots keep, if any (see [`SurvivorSpec::watch`]).
    pub fn survivor_params(&self) -> Option<formation_core::survivors::SurvivorParams> {
        let on = self.survivors.watch.unwrap_or(self.radio.range.is_none());
        on.then(|| formation_core::survivors::SurvivorParams {
            silence_ticks: ((self.survivors.silence_s / self.dt).ceil() as u32).max(1),
            reduced: self.survivors.reduced,
        })
    }

    fn check_odometry(&self) -> Result<(), FormationError> {
        let o = &self.odometry;
        finite("odometry.scale_error", o.scale_error)?;
        if o.scale_error.abs() >= 0.5 {
            return bad(
                "odometry.scale_error",
                o.scale_error,
                "must be a fraction between -0.5 and 0.5",
            );
        }
        non_negative("odometry.scale_error_sigma", o.scale_error_sigma)?;
        if o.scale_error_sigma >= 0.1 {
            return bad(
                "odometry.scale_error_sigma",
                o.scale_error_sigma,
                "must be below 0.1 (a 10% spread of distance errors is no odometer's)",
            );
        }
        non_negative("odometry.distance_sigma", o.distance_sigma)?;
        non_negative("odometry.rotation_sigma", o.rotation_sigma)?;
        finite("odometry.yaw_drift", o.yaw_drift)?;
        non_negative("odometry.yaw_drift_sigma", o.yaw_drift_sigma)
    }

    fn check_schedule(&self) -> Result<(), FormationError> {
        for (k, o) in self.schedule.iter().enumerate() {
            if !(o.at_s.is_finite() && o.at_s >= 0.0) {
                return bad("schedule.at_s", o.at_s, "must be a finite time >= 0");
            }
            if k > 0 && self.schedule[k - 1].at_s > o.at_s {
                return bad("schedule.at_s", o.at_s, "orders must be in time order");
            }
            if o.order.formation.len() != self.formation.len() {
                return bad(
                    "schedule.formation",
                    o.order.formation.len() as f64,
                    "must have as many robots as the team",
                );
            }
            finite("schedule.patrol_rate", o.order.patrol_rate)?;
            finite("schedule.advance", o.order.advance)?;
            if let Some(a) = &o.order.approach {
                if self.target.is_none() {
                    return bad(
                        "schedule.target_stand_off",
                        a.stand_off,
                        "needs a [target] to advance on",
                    );
                }
                if !(a.stand_off.is_finite() && a.stand_off > 0.0) {
                    return bad(
                        "schedule.target_stand_off",
                        a.stand_off,
                        "must be a finite distance > 0",
                    );
                }
            }
            if o.order.advance.abs() > self.drive.max_speed {
                return bad(
                    "schedule.advance",
                    o.order.advance,
                    "must not exceed drive.max_speed: no tank could keep up",
                );
            }
        }
        Ok(())
    }

    /// Control period, run length, robot timeout, patrol rate, convergence criterion.
    fn check_timing(&self) -> Result<(), FormationError> {
        positive("dt", self.dt)?;
        if !(limits::MIN_DT_S..=limits::MAX_DT_S).contains(&self.dt) {
            return bad("dt", self.dt, "must be between 0.001 s and 1 s");
        }
        if self.steps == 0 {
            return bad("steps", 0.0, "must be at least 1");
        }
        if self.robot_timeout_ms == 0 {
            return bad("robot_timeout_ms", 0.0, "must be at least 1");
        }
        finite("patrol_rate", self.patrol_rate)?;
        positive("convergence.max_error_rel", self.convergence.max_error_rel)?;
        positive("convergence.hold_s", self.convergence.hold_s)?;
        positive(
            "convergence.wrong_shape_rel",
            self.convergence.wrong_shape_rel,
        )?;
        let n = self.formation.len();
        if self.convergence.labels == Labels::Free
            && n > formation_core::metrics::LABEL_FREE_ERRORS_MAX
        {
            return bad(
                "formation.robots",
                n as f64,
                "must be at most 32 with convergence.labels = \"free\" (a labelling is searched each tick)",
            );
        }
        Ok(())
    }

    /// The `[gains]` table (formation-core names its fields `law.…`; the file says
    /// `gains.…`).
    fn check_gains(&self) -> Result<(), FormationError> {
        self.gains.validate().map_err(|e| match e {
            FormationError::BadParameter {
                field,
                value,
                reason,
            } => FormationError::BadParameter {
                field: gains_field(field),
                value,
                reason: match reason {
                    "must be below law.repulsion_distance" => {
                        "must be below gains.repulsion_distance"
                    }
                    other => other,
                },
            },
            other => other,
        })
    }

    fn check_association(&self) -> Result<(), FormationError> {
        let a = &self.association;
        positive("association.gate", a.gate)?;
        positive("association.range_tolerance", a.range_tolerance)?;
        non_negative("association.ambiguity_margin", a.ambiguity_margin)?;
        non_negative("association.occlusion_radius", a.occlusion_radius)
    }

    /// Spawn: finite and bounded coordinates; a box the team fits in (by area, then by
    /// the seeded sampler itself); explicit poses one per robot, hulls clear of each other.
    fn check_spawn(&self) -> Result<(), FormationError> {
        let n = self.formation.len();
        match &self.spawn {
            SpawnSpec::Box {
                min,
                max,
                clearance,
            } => {
                for (field, v) in [("spawn.box.min", min), ("spawn.box.max", max)] {
                    for x in v {
                        finite(field, *x)?;
                        if x.abs() > limits::MAX_COORDINATE_M {
                            return bad(field, *x, "must be within ±1e6 m");
                        }
                    }
                }
                if max[0] <= min[0] || max[1] <= min[1] {
                    return bad(
                        "spawn.box.max",
                        max[0].min(max[1]),
                        "must exceed spawn.box.min on both axes",
                    );
                }
                non_negative("spawn.box.clearance", *clearance)?;
                if *clearance > limits::MAX_LENGTH_M {
                    return bad("spawn.box.clearance", *clearance, units::Metres::RULE);
                }
                let d = self.hull.length.hypot(self.hull.width) + clearance;
                let area = (max[0] - min[0]) * (max[1] - min[1]);
                if area < n as f64 * d * d {
                    return bad(
                        "spawn.box.max",
                        area,
                        "box area (m²) too small for the team: needs robots × (hull diagonal + clearance)²",
                    );
                }
                if let Err(crate::run::RunError::Spawn { robot, .. }) =
                    crate::run::spawn_poses(self)
                {
                    return bad(
                        "spawn.box",
                        robot as f64,
                        "the seeded sampler could not place this robot: enlarge the box or lower the clearance",
                    );
                }
            }
            SpawnSpec::Poses(poses) => {
                if poses.len() != n {
                    return bad(
                        "spawn.poses",
                        poses.len() as f64,
                        "must give one pose per robot of the formation",
                    );
                }
                for x in poses.iter().flatten() {
                    finite("spawn.poses", *x)?;
                    if x.abs() > limits::MAX_COORDINATE_M {
                        return bad("spawn.poses", *x, "must be within ±1e6 m");
                    }
                }
                if let Some((i, j)) = self.overlapping_poses(poses) {
                    return bad(
                        "spawn.poses",
                        j as f64,
                        if i == 0 {
                            "this robot's hull overlaps robot 0's"
                        } else {
                            "this robot's hull overlaps an earlier robot's"
                        },
                    );
                }
            }
        }
        Ok(())
    }

    /// The first pair of explicit poses whose hull rectangles intersect.
    pub(crate) fn overlapping_poses(&self, poses: &[[f64; 3]]) -> Option<(usize, usize)> {
        use parry2d::math::{Pose, Vector};
        use parry2d::shape::Cuboid;
        let hull = Cuboid::new(Vector::new(
            (self.hull.length / 2.0) as f32,
            (self.hull.width / 2.0) as f32,
        ));
        let at = |p: &[f64; 3]| Pose::new(Vector::new(p[0] as f32, p[1] as f32), p[2] as f32);
        for j in 1..poses.len() {
            for i in 0..j {
                let hit =
                    parry2d::query::intersection_test(&at(&poses[i]), &hull, &at(&poses[j]), &hull);
                if hit.is_ok_and(|h| h.intersecting) {
                    return Some((i, j));
                }
            }
        }
        None
    }

    /// Perception settings a robot of this scenario uses (hull size, lidar mount).
    pub fn perception(&self) -> PerceptionParams {
        PerceptionParams {
            hull_length: self.hull.length,
            hull_width: self.hull.width,
            mount: Mount {
                x: self.lidar.mount_x,
                y: self.lidar.mount_y,
                yaw: 0.0,
            },
            max_extent: (self.hull.length.hypot(self.hull.width) + 0.5)
                .max(PerceptionParams::default().max_extent),
            target_radius: self.target.as_ref().map(|t| t.radius),
            expect_obstacles: !self.obstacles.is_empty() || self.obstacle_field.is_some(),
            // Returns of a hull or the target lie on its shape up to the range noise.
            fit_tolerance: (4.0 * self.lidar.noise_sigma)
                .max(PerceptionParams::default().fit_tolerance),
            ..PerceptionParams::default()
        }
    }
}

/// Stated size limits of a scenario (documented in `scenarios/README.md`), each checked
/// with its own error before anything of that size is built or walked.
pub mod limits {
    /// Robots in a team (one OS thread each; `formation bench` measured 240 MB of peak
    /// RSS for 1024).
    pub const MAX_ROBOTS: usize = 1024;
    /// Why a team is too large for a run.
    pub const ROBOTS_REASON: &str = "must be at most 1024 robots (the stated limit)";
    /// Robots in a team of a scenario file: the rigidity test every file passes (a dense
    /// eigen-decomposition of 2n × 2n) takes about 1 s at 256 robots and 60 s at 1024.
    pub const MAX_FILE_ROBOTS: usize = 256;
    /// Why a file's team is too large.
    pub const FILE_ROBOTS_REASON: &str =
        "must be at most 256 robots in a scenario file (the stated limit)";
    /// Robots of a formation on the complete graph (vertices or distances without
    /// `edges`): `check` of a complete graph of 128 takes about 4 s (the rigidity matrix
    /// has n(n − 1)/2 rows of 2n); larger teams give a sparse graph or use a family.
    pub const MAX_COMPLETE_ROBOTS: usize = 128;
    /// Beams per scan.
    pub const MAX_BEAMS: usize = 10_000;
    /// Ticks × robots of one run (a 4-robot run of 10 million ticks).
    pub const MAX_ROBOT_STEPS: u64 = 40_000_000;
    /// Scheduled orders.
    pub const MAX_ORDERS: usize = 1000;
    /// Scenario file size, bytes.
    pub const MAX_FILE_BYTES: usize = 1 << 20;
    /// Any coordinate (spawn box, poses), m.
    pub const MAX_COORDINATE_M: f64 = 1e6;
    /// Any length (hull, lidar range, clearance), m.
    pub const MAX_LENGTH_M: f64 = 1e4;
    /// Control period bounds, s.
    pub const MIN_DT_S: f64 = 1e-3;
    /// Control period bounds, s.
    pub const MAX_DT_S: f64 = 1.0;
}

type Checked = Result<(), FormationError>;

fn bad(field: &'static str, value: f64, reason: &'static str) -> Checked {
    Err(FormationError::BadParameter {
        field,
        value,
        reason,
    })
}

fn finite(field: &'static str, value: f64) -> Checked {
    units::check::<units::Finite>(field, value, units::Finite::RULE)
}

fn positive(field: &'static str, value: f64) -> Checked {
    units::check::<units::Positive>(field, value, units::Positive::RULE)
}

fn non_negative(field: &'static str, value: f64) -> Checked {
    units::check::<units::NonNegative>(field, value, units::NonNegative::RULE)
}

fn metres(field: &'static str, value: f64) -> Checked {
    units::check::<units::Metres>(field, value, units::Metres::RULE)
}

fn probability(field: &'static str, value: f64) -> Checked {
    units::check::<units::Probability>(field, value, units::Probability::RULE)
}

/// formation-core's name of a `[gains]` field → the file's.
fn gains_field(core: &'static str) -> &'static str {
    match core {
        "law.k_v" => "gains.k_v",
        "law.k_squared" => "gains.k_squared",
        "law.k_aligned" => "gains.k_aligned",
        "law.max_speed" => "gains.max_speed",
        "law.repulsion_distance" => "gains.repulsion_distance",
        "law.repulsion_gain" => "gains.repulsion_gain",
        "law.safe_distance" => "gains.safe_distance",
        "law.barrier_decel" => "gains.barrier_decel",
        "law.obstacle_distance" => "gains.obstacle_distance",
        other => other,
    }
}

/// A number as an error message shows it: short (`1e300`, not 301 digits).
pub fn show(x: f64) -> String {
    if x != 0.0 && x.is_finite() && !(1e-3..1e9).contains(&x.abs()) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

/// A validation error as one line, its value shown short.
pub fn describe(e: &FormationError) -> String {
    match e {
        FormationError::BadParameter {
            field,
            value,
            reason,
        } => format!("{field} = {} is invalid: {reason}", show(*value)),
        other => other.to_string(),
    }
}
