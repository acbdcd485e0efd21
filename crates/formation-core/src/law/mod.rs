//! Control laws: one robot's body-frame velocity command from its own view.
//!
//! Each law is a pure function of the neighbours the robot has identified (their
//! positions in its body frame), the formation it holds in memory and the gains. A robot
//! with no neighbours in view stops. [`drive`] turns the velocity into what a tracked
//! vehicle can do.

pub mod aligned;
pub mod drive;
pub mod frame;
pub mod label_free;
pub mod label_free_search;
pub mod motion;
pub mod obstacles;
pub mod seed;
pub mod squared;

use nalgebra::Vector2;

use crate::{Formation, FormationError, RobotId};

pub use drive::{DriveCommand, DriveLimits};

/// A neighbour as one robot sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct NeighbourView {
    /// Who it is (from association).
    pub id: RobotId,
    /// Its hull centre in the observer's body frame (x forward, y left), metres.
    pub position_in_body: Vector2<f64>,
}

/// Gains and limits shared by the laws. All fields SI.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct LawParams {
    /// k_v of the `seed` law, 1/s.
    pub k_v: f64,
    /// k of the `squared` law, 1/s; the law divides it by S² so that the response to a
    /// relative error is the same at every formation scale.
    pub k_squared: f64,
    /// k of the `aligned` law, 1/s: speed per metre from the robot's fitted slot.
    pub k_aligned: f64,
    /// Speed limit of the `squared` and `aligned` laws, m/s (the `seed` law has none, as in the source).
    pub max_speed: f64,
    /// Collision threshold δ between hull centres, m: repulsion acts when d < δ.
    pub repulsion_distance: f64,
    /// Repulsion gain relative to the law's own gain (the source uses 0.5).
    pub repulsion_gain: f64,
    /// Centre distance at which the `squared` law's collision filter has removed every
    /// approaching velocity component, m (hull diagonal plus a margin); also the
    /// distance the braking barrier ([`braking_barrier`]) keeps.
    pub safe_distance: f64,
    /// Deceleration the braking barrier assumes each robot can always brake at, m/s²
    /// (at most the drive's; lower leaves room for turning lag and estimate noise).
    pub barrier_decel: f64,
    /// Distance from a hull's centre to an obstacle's surface that the safety layers keep,
    /// m (half the hull diagonal, 1.39 m, plus a margin; see [`obstacles`]).
    pub obstacle_distance: f64,
    /// On sparse graphs the `aligned` law leaves out a neighbour's frame farther than
    /// this from the group's mean, once the group agrees (see
    /// [`frame::CommonFrame::update`]), rad; at π none is left out but one pointing
    /// exactly away from the mean. A frame read through a wrong name is far off; but two
    /// parts of a large team whose frames differ by less stay apart for good, each
    /// leaving out the few frames it reads of the other (measured: the 256-robot grid of
    /// seed 0 with 20°, the old default; hence 60°).
    pub frame_outlier_angle: f64,
    /// The `aligned` law leaves out an offset far from the median as a stray (see
    /// [`frame::slot`]) only while it lies within this many S of the median; farther, it
    /// is a part of the team, and counts. None: no bound; 0: no offset is left out. A
    /// wrong name's offset lies a vertex or two off, a half-hidden hull's a fraction of S;
    /// two parts of a large team lay 16–17 S apart (the 256-robot grid of seed 0), so the
    /// default is 8 S (2 S converged that grid too, but held a 16-robot wedge and line on a
    /// wrong name more often).
    pub offset_stray_max_rel: Option<f64>,
    /// The `aligned` law weighs an offset it counts as a part of the team (beyond
    /// `offset_stray_max_rel` · S of the median, or one of [`frame::SECOND_PART`] outlying
    /// offsets that agree) by how far apart the two robots (or their goals) stand,
    /// 1 / max(1, d / S)², instead of how far apart their vertices lie in the shape (see
    /// [`frame::slot`]). With `offset_stray_max_rel` 0 every offset off the median weighs
    /// so, and a lone wrong name beyond the bound weighs as a near neighbour. Off by
    /// default: measured on two 256-robot grids (seed 2 converges, 9 does not) and the
    /// 16-robot grid and line (README, *Large teams*).
    pub part_weight_by_distance: bool,
}

impl Default for LawParams {
    fn default() -> Self {
        Self {
            k_v: 0.2,
            k_squared: 0.2,
            k_aligned: 0.3,
            max_speed: 2.0,
            repulsion_distance: 4.0,
            repulsion_gain: 0.5,
            safe_distance: 3.2,
            barrier_decel: 1.0,
            obstacle_distance: 1.8,
            frame_outlier_angle: frame::FRAME_OUTLIER_ANGLE,
            offset_stray_max_rel: Some(frame::OFFSET_STRAY_MAX_REL),
            part_weight_by_distance: false,
        }
    }
}

impl LawParams {
    /// Check every field, naming the first bad one.
    pub fn validate(&self) -> Result<(), FormationError> {
        positive("law.k_v", self.k_v)?;
        positive("law.k_squared", self.k_squared)?;
        positive("law.k_aligned", self.k_aligned)?;
        positive("law.max_speed", self.max_speed)?;
        non_negative("law.repulsion_distance", self.repulsion_distance)?;
        non_negative("law.repulsion_gain", self.repulsion_gain)?;
        non_negative("law.safe_distance", self.safe_distance)?;
        positive("law.barrier_decel", self.barrier_decel)?;
        positive("law.obstacle_distance", self.obstacle_distance)?;
        positive("law.frame_outlier_angle", self.frame_outlier_angle)?;
        if let Some(v) = self.offset_stray_max_rel {
            non_negative("law.offset_stray_max_rel", v)?;
        }
        if self.safe_distance >= self.repulsion_distance && self.repulsion_distance > 0.0 {
            return Err(FormationError::BadParameter {
                field: "law.safe_distance",
                value: self.safe_distance,
                reason: "must be below law.repulsion_distance",
            });
        }
        Ok(())
    }
}

pub(crate) fn positive(field: &'static str, value: f64) -> Result<(), FormationError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(FormationError::BadParameter {
            field,
            value,
            reason: "must be a finite number > 0",
        })
    }
}

pub(crate) fn non_negative(field: &'static str, value: f64) -> Result<(), FormationError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(FormationError::BadParameter {
            field,
            value,
            reason: "must be a finite number >= 0",
        })
    }
}

/// Which control law a robot runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum Law {
    /// The source report's law, kept exactly as the baseline (see [`seed`]).
    Seed,
    /// Gradient of ¼ Σ (d² − d*²)², scale-normalized and speed-limited (see [`squared`]).
    Squared,
    /// Drive to one's own vertex of the shape fitted to what one sees (see [`aligned`]).
    Aligned,
}

impl Law {
    /// Every law, for `--law` parsing and documentation.
    pub const ALL: [Law; 3] = [Law::Seed, Law::Squared, Law::Aligned];

    /// The name used on the command line and in logs.
    pub fn name(self) -> &'static str {
        match self {
            Law::Seed => "seed",
            Law::Squared => "squared",
            Law::Aligned => "aligned",
        }
    }

    /// Parse a name produced by [`Law::name`].
    pub fn from_name(name: &str) -> Option<Law> {
        Law::ALL.into_iter().find(|l| l.name() == name)
    }

    /// The law's own gain, 1/s (the repulsion gain is relative to it).
    pub fn gain(self, params: &LawParams) -> f64 {
        match self {
            Law::Seed => params.k_v,
            Law::Squared => params.k_squared,
            Law::Aligned => params.k_aligned,
        }
    }

    /// Whether the law filters out closing velocity near neighbours (all but the
    /// source's, which only repels).
    pub fn filters_collisions(self) -> bool {
        self != Law::Seed
    }

    /// Body-frame velocity command of robot `me`, m/s. Zero when nothing is in view.
    pub fn velocity(
        self,
        formation: &Formation,
        me: RobotId,
        neighbours: &[NeighbourView],
        params: &LawParams,
    ) -> Vector2<f64> {
        match self {
            Law::Seed => seed::velocity(formation, me, neighbours, params),
            Law::Squared => squared::velocity(formation, me, neighbours, params),
            Law::Aligned => aligned::velocity(formation, me, neighbours, params),
        }
    }
}

/// The source's bounded repulsion, `gain · (δ − d) · (p_i − p_j)/d` for every neighbour
/// closer than δ, in the body frame (p_i = 0). Neighbours at d = 0 are skipped: no
/// direction to flee is defined.
pub fn repulsion(neighbours: &[NeighbourView], delta: f64, gain: f64) -> Vector2<f64> {
    neighbours
        .iter()
        .filter_map(|n| {
            let d = n.position_in_body.norm();
            (d > 0.0 && d < delta).then(|| -gain * (delta - d) * n.position_in_body / d)
        })
        .sum()
}

/// Remove, from a nominal velocity, the part that closes on each neighbour nearer than
/// `start` (centre distance, m): nothing is removed at `start`, all of it at `safe` and
/// closer. Both robots of a pair apply it, so their closing speed vanishes at `safe`.
/// What is removed is given back turned to the right (the pair circles past each other,
/// as on a road), so that a head-on approach, where nothing tangential is left, does not
/// deadlock. A simple decentralized stand-in for a barrier-certificate filter; it does not
/// guarantee safety under actuator limits (a tracked vehicle cannot stop sideways motion
/// it does not have, but it cannot create any either).
pub fn collision_filter(
    v: Vector2<f64>,
    neighbours: &[NeighbourView],
    safe: f64,
    start: f64,
) -> Vector2<f64> {
    let mut out = v;
    for n in neighbours {
        let d = n.position_in_body.norm();
        if d <= 0.0 || d >= start {
            continue;
        }
        let u = n.position_in_body / d;
        let closing = out.dot(&u);
        if closing > 0.0 {
            let weight = if start > safe {
                ((start - d) / (start - safe)).clamp(0.0, 1.0)
            } else {
                1.0
            };
            let right = Vector2::new(u.y, -u.x);
            out += weight * closing * (right - u);
        }
    }
    out
}

/// The last safety layer, on the command a drive will actually execute: its
/// translational velocity `(forward, lateral)` is scaled down until its closing speed
/// on every hull seen (centres in the body frame, named or not) is at most
/// `√(decel · (d − safe))`, and 0 at `safe` or closer. The yaw rate is kept, so a
/// blocked tank can still turn away.
///
/// Why that bound: a robot closing at c can stop within c² / (2·decel); with c² ≤
/// decel · h it stops within h/2 of the gap h = d − safe, and so does the other robot of
/// the pair, which applies the same rule — together they stop before the gap closes,
/// whatever the other does within the rule, as in the braking-distance barrier
/// certificates of Wang, Ames & Egerstedt (2017), split reciprocally between the two
/// ends. Scaling (rather than projecting) keeps a tracked command tracked: its only
/// translational control is the forward speed.
pub fn braking_barrier(
    command: DriveCommand,
    seen: &[Vector2<f64>],
    safe: f64,
    decel: f64,
) -> DriveCommand {
    let v = Vector2::new(command.forward, command.lateral);
    let scale = seen
        .iter()
        .filter_map(|p| {
            let d = p.norm();
            if d <= 0.0 {
                return None;
            }
            let closing = v.dot(p) / d;
            let limit = (decel * (d - safe).max(0.0)).sqrt();
            (closing > limit).then(|| limit / closing)
        })
        .fold(1.0, f64::min);
    DriveCommand {
        forward: command.forward * scale,
        lateral: command.lateral * scale,
        yaw_rate: command.yaw_rate,
    }
}

/// Patrol without a clock, compass or fitted formation: the velocity, in the body frame,
/// that turns robot i about the team's centroid at `omega` rad/s (counter-clockwise
/// positive), where the centroid is the one i estimates from what it sees (itself at the
/// origin and its named neighbours). A robot that fits the formation (the `aligned` law)
/// turns about the centre of its fit instead ([`motion`]); this is for the other laws and
/// for ticks without a fit. A rigid rotation keeps every distance, so the formation laws
/// (which are rotation-invariant) do not oppose it; they only correct the shape. Every
/// robot's frame is right-handed, so "counter-clockwise" means the same to all of them
/// without a shared heading; the source's `r·ω·(cos ωt, sin ωt)` needs a shared clock
/// and compass instead ([`seed::patrol_term`]). Tanks end up on concentric circles,
/// each at its own radius, all at `omega`.
pub fn patrol_velocity(neighbours: &[NeighbourView], omega: f64) -> Vector2<f64> {
    if neighbours.is_empty() || omega == 0.0 {
        return Vector2::zeros();
    }
    let centre = neighbours
        .iter()
        .map(|n| n.position_in_body)
        .sum::<Vector2<f64>>()
        / (neighbours.len() + 1) as f64;
    // ω × (p_i − c) with p_i = 0.
    omega * Vector2::new(centre.y, -centre.x)
}

/// What the `squared` and `aligned` laws do with their nominal velocity: saturate it,
/// remove what closes on near neighbours ([`collision_filter`]), add the bounded
/// repulsion at `repulsion_gain · gain`, and saturate again.
pub fn guarded(
    nominal: Vector2<f64>,
    neighbours: &[NeighbourView],
    params: &LawParams,
    gain: f64,
) -> Vector2<f64> {
    let filtered = collision_filter(
        saturate(nominal, params.max_speed),
        neighbours,
        params.safe_distance,
        params.repulsion_distance,
    );
    let avoid = repulsion(
        neighbours,
        params.repulsion_distance,
        params.repulsion_gain * gain,
    );
    saturate(filtered + avoid, params.max_speed)
}

/// Scale `v` down to at most `max_norm` (keeps direction; zero stays zero).
pub fn saturate(v: Vector2<f64>, max_norm: f64) -> Vector2<f64> {
    let n = v.norm();
    if n > max_norm && n > 0.0 {
        v * (max_norm / n)
    } else {
        v
    }
}
