//! A scenario: everything a run is made of. SI units throughout; angles in radians.

use formation_core::{
    Formation, FormationError,
    association::AssociationParams,
    law::{DriveLimits, Law, LawParams},
    perception::{Mount, PerceptionParams},
    robot::{EdgeEstimate, Order},
};
use serde::{Deserialize, Serialize};

/// Tank hull size. All tanks in a run share it (perception assumes so).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HullSpec {
    /// Length along the driving axis, m.
    pub length: f64,
    /// Width, m.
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
    pub max_speed: f64,
    /// Acceleration limit, m/s².
    pub max_accel: f64,
    /// Yaw rate limit, rad/s.
    pub max_yaw_rate: f64,
    /// Yaw rate per radian of heading error, 1/s.
    pub heading_gain: f64,
    /// Below this commanded speed the yaw rate shrinks in proportion, m/s.
    pub turn_speed: f64,
    /// Turret slew rate limit, rad/s.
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
    pub fov: f64,
    /// Maximum range, m.
    pub range_max: f64,
    /// Gaussian range noise standard deviation, m.
    pub noise_sigma: f64,
    /// Probability that a beam returns nothing, per beam.
    pub dropout: f64,
    /// Constant added to every return, m (for mismatch studies).
    pub bias: f64,
    /// Per-robot bias overriding `bias`: entry i is robot i's, m (robots past the end
    /// use `bias`). E.g. `[0.05]` biases robot 0 alone.
    pub bias_per_robot: Vec<f64>,
    /// Sensor origin in the body frame, m.
    pub mount_x: f64,
    /// Sensor origin in the body frame, m.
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
    pub loss: f64,
    /// Delivery delay, ticks (≥ 1: a report sent at tick t is read at t + delay).
    pub delay_ticks: u64,
    /// Largest sender-to-receiver distance a report reaches, m (hull centres, when it is
    /// sent); absent: every robot hears every other.
    pub range: Option<f64>,
}

impl Default for RadioSpec {
    fn default() -> Self {
        Self {
            loss: 0.1,
            delay_ticks: 1,
            range: None,
        }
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
        min: [f64; 2],
        /// Upper corner, m.
        max: [f64; 2],
        /// Minimum gap between hull bounding circles, m.
        clearance: f64,
    },
    /// Explicit poses `[x, y, heading]` (m, m, rad), one per robot.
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
    pub max_error_rel: f64,
    /// How long it must be held, s.
    pub hold_s: f64,
    /// Shape error / S above which a run that stopped moving is a wrong shape.
    pub wrong_shape_rel: f64,
}

impl Default for ConvergenceSpec {
    fn default() -> Self {
        Self {
            max_error_rel: 0.02,
            hold_s: 5.0,
            wrong_shape_rel: 0.05,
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
    /// Control law.
    pub law: Law,
    /// Own or shared edge lengths.
    pub edge_estimate: EdgeEstimate,
    /// Patrol: the formation turns about its centroid at this rate, rad/s (0: holds).
    pub patrol_rate: f64,
    /// Orders to send during the run, in time order.
    pub schedule: Vec<ScheduledOrder>,
    /// Gains.
    pub gains: LawParams,
    /// Association.
    pub association: AssociationParams,
    /// Turrets.
    pub turret: TurretSpec,
    /// Spawn.
    pub spawn: SpawnSpec,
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
            law: Law::Aligned,
            edge_estimate: EdgeEstimate::Own,
            patrol_rate: 0.0,
            schedule: Vec::new(),
            gains: LawParams::default(),
            association: AssociationParams::default(),
            turret: TurretSpec::default(),
            spawn: SpawnSpec::default(),
            convergence: ConvergenceSpec::default(),
            dt: 0.05,
            steps: 4000,
            seed: 0,
            robot_timeout_ms: 5000,
        }
    }

    /// Check every field, naming the first bad one and its value.
    pub fn validate(&self) -> Result<(), FormationError> {
        use formation_core::FormationError::BadParameter;
        let positive = |field: &'static str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(BadParameter {
                    field,
                    value,
                    reason: "must be a finite number > 0",
                })
            }
        };
        let probability = |field: &'static str, value: f64| {
            if (0.0..=1.0).contains(&value) {
                Ok(())
            } else {
                Err(BadParameter {
                    field,
                    value,
                    reason: "must be a probability in [0, 1]",
                })
            }
        };
        positive("hull.length", self.hull.length)?;
        positive("hull.width", self.hull.width)?;
        positive("drive.max_speed", self.drive.max_speed)?;
        positive("drive.max_accel", self.drive.max_accel)?;
        positive("drive.max_yaw_rate", self.drive.max_yaw_rate)?;
        positive("drive.heading_gain", self.drive.heading_gain)?;
        positive("drive.max_turret_rate", self.drive.max_turret_rate)?;
        if self.lidar.beams == 0 {
            return Err(BadParameter {
                field: "lidar.beams",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        positive("lidar.fov", self.lidar.fov)?;
        if self.lidar.fov > std::f64::consts::TAU + 1e-9 {
            return Err(BadParameter {
                field: "lidar.fov",
                value: self.lidar.fov,
                reason: "must be at most 2π",
            });
        }
        positive("lidar.range_max", self.lidar.range_max)?;
        if !(self.lidar.noise_sigma.is_finite() && self.lidar.noise_sigma >= 0.0) {
            return Err(BadParameter {
                field: "lidar.noise_sigma",
                value: self.lidar.noise_sigma,
                reason: "must be >= 0",
            });
        }
        probability("lidar.dropout", self.lidar.dropout)?;
        if !self.lidar.bias.is_finite() {
            return Err(BadParameter {
                field: "lidar.bias",
                value: self.lidar.bias,
                reason: "must be finite",
            });
        }
        if let Some(bad) = self.lidar.bias_per_robot.iter().find(|b| !b.is_finite()) {
            return Err(BadParameter {
                field: "lidar.bias_per_robot",
                value: *bad,
                reason: "must be finite",
            });
        }
        if self.lidar.bias_per_robot.len() > self.formation.len() {
            return Err(BadParameter {
                field: "lidar.bias_per_robot",
                value: self.lidar.bias_per_robot.len() as f64,
                reason: "has more entries than the formation has robots",
            });
        }
        let bad = |field: &'static str, value: f64, reason: &'static str| {
            Err(BadParameter {
                field,
                value,
                reason,
            })
        };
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
            if !o.order.patrol_rate.is_finite() {
                return bad(
                    "schedule.patrol_rate",
                    o.order.patrol_rate,
                    "must be finite",
                );
            }
        }
        if !self.patrol_rate.is_finite() {
            return Err(BadParameter {
                field: "patrol_rate",
                value: self.patrol_rate,
                reason: "must be finite",
            });
        }
        probability("radio.loss", self.radio.loss)?;
        if let Some(range) = self.radio.range {
            positive("radio.range", range)?;
        }
        if self.radio.delay_ticks == 0 {
            return Err(BadParameter {
                field: "radio.delay_ticks",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        positive("dt", self.dt)?;
        if self.steps == 0 {
            return Err(BadParameter {
                field: "steps",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        positive("convergence.max_error_rel", self.convergence.max_error_rel)?;
        positive("convergence.hold_s", self.convergence.hold_s)?;
        positive(
            "convergence.wrong_shape_rel",
            self.convergence.wrong_shape_rel,
        )?;
        positive("turret.gain", self.turret.gain)?;
        self.gains.validate()?;
        match &self.spawn {
            SpawnSpec::Box {
                min,
                max,
                clearance,
            } => {
                for (field, v) in [("spawn.box.min", min), ("spawn.box.max", max)] {
                    if let Some(bad) = v.iter().find(|x| !x.is_finite()) {
                        return Err(BadParameter {
                            field,
                            value: *bad,
                            reason: "must be finite",
                        });
                    }
                }
                if max[0] <= min[0] || max[1] <= min[1] {
                    return Err(BadParameter {
                        field: "spawn.box.max",
                        value: max[0].min(max[1]),
                        reason: "must exceed spawn.box.min on both axes",
                    });
                }
                if !(clearance.is_finite() && *clearance >= 0.0) {
                    return Err(BadParameter {
                        field: "spawn.box.clearance",
                        value: *clearance,
                        reason: "must be >= 0",
                    });
                }
            }
            SpawnSpec::Poses(poses) => {
                if poses.len() != self.formation.len() {
                    return Err(BadParameter {
                        field: "spawn.poses",
                        value: poses.len() as f64,
                        reason: "must give one pose per robot of the formation",
                    });
                }
                if let Some(bad) = poses.iter().flatten().find(|x| !x.is_finite()) {
                    return Err(BadParameter {
                        field: "spawn.poses",
                        value: *bad,
                        reason: "must be finite",
                    });
                }
            }
        }
        Ok(())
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
            ..PerceptionParams::default()
        }
    }
}
