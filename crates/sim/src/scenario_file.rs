//! Scenario files (TOML). Unknown fields are errors; every value is validated and an
//! error names the file, the field and the value. The reference for every field is
//! `scenarios/README.md`; the built-in scenarios are files in `scenarios/` too.

use formation_core::{
    Formation,
    association::AssociationParams,
    law::{Law, LawParams},
    robot::EdgeEstimate,
};
use serde::Deserialize;
use thiserror::Error;

use crate::Scenario;
use crate::scenario::{
    ConvergenceSpec, DriveSpec, FaultSpec, HullSpec, LidarSpec, OdometrySpec, RadioSpec, SpawnSpec,
    SurvivorSpec, TurretSpec, limits,
};

/// Why a scenario file was rejected. The message names the origin (file path or
/// built-in name) and the offending field.
#[derive(Debug, Error)]
#[error("{origin}: {message}")]
pub struct ScenarioFileError {
    /// File path or built-in name.
    pub origin: String,
    /// What is wrong, naming the field and value.
    pub message: String,
}

/// Longest message an error carries, in characters: a value is quoted, not echoed whole.
pub const MAX_MESSAGE_CHARS: usize = 300;

impl ScenarioFileError {
    /// An error about `origin`, made one line and at most [`MAX_MESSAGE_CHARS`] long (a
    /// 1 MB string value must not come back as a 1 MB message).
    pub fn new(origin: &str, message: impl AsRef<str>) -> Self {
        Self {
            origin: one_line(origin),
            message: one_line(message.as_ref()),
        }
    }
}

/// `text` on one line (newlines and tabs become spaces) and cut to
/// [`MAX_MESSAGE_CHARS`] with "…".
fn one_line(text: &str) -> String {
    let mut out = String::new();
    for (k, c) in text.chars().enumerate() {
        if k == MAX_MESSAGE_CHARS {
            out.push('…');
            break;
        }
        out.push(if c.is_control() { ' ' } else { c });
    }
    out
}

/// Line and column (from 1) of byte `offset` of `text`.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = text.get(..offset).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// The `table.key` whose line holds byte `offset` of `text`, if that line is a
/// `key = value` line: the parser's own messages name the type, not the field.
fn field_at(text: &str, offset: usize) -> Option<String> {
    let start = text.get(..offset)?.rfind('\n').map_or(0, |k| k + 1);
    let line = text[start..].lines().next()?.trim();
    if line.starts_with('[') {
        let table = line.trim_matches(|c| c == '[' || c == ']').trim();
        return (!table.is_empty()).then(|| table.to_owned());
    }
    let key = line.split_once('=')?.0.trim();
    if key.is_empty() || key.starts_with('#') {
        return None;
    }
    let table = text[..start].lines().rev().find_map(|l| {
        let l = l.trim();
        l.starts_with('[')
            .then(|| l.trim_matches(|c| c == '[' || c == ']').trim().to_owned())
    });
    Some(match table {
        Some(t) if !t.is_empty() => format!("{t}.{key}"),
        _ => key.to_owned(),
    })
}

/// The `[formation]` table: exactly one of `builtin`, `vertices`, `distances`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FormationSpec {
    /// `defensive`, `offensive`, `offensive1`, `patrol`, or a family for any team size
    /// (with `robots`): `polygon`, `ring`, `grid`, `wedge`, `line`.
    pub builtin: Option<String>,
    /// Unit-scale vertices `[[x, y], …]`.
    #[serde(default, deserialize_with = "crate::units::some_exact_each")]
    pub vertices: Option<Vec<[f64; 2]>>,
    /// Unit-scale distance matrix.
    pub distances: Option<Vec<Vec<f64>>>,
    /// For a family: the team size. For a 4-robot built-in: replace it by a regular
    /// n-gon of the same side (a ring graph beyond [`COMPLETE_POLYGON_MAX_ROBOTS`]).
    pub robots: Option<usize>,
    /// S, metres per unit (default 8).
    #[serde(default, deserialize_with = "crate::units::some_metres")]
    pub scale: Option<f64>,
    /// Sensing/control graph `[[i, j], …]` (default: complete).
    #[serde(default, deserialize_with = "crate::units::some_exact_each")]
    pub edges: Option<Vec<[usize; 2]>>,
}

/// One `[[schedule]]` entry: at `at_s`, switch every robot to a built-in formation
/// (at the scenario's scale; absent: the one in force), a patrol rate, an advance speed
/// and a turret mode.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduleSpec {
    /// When, s of simulated time.
    #[serde(deserialize_with = "crate::units::non_negative")]
    pub at_s: f64,
    /// Built-in formation name (absent: the formation in force, when the entry moves the
    /// team; otherwise the entry only destroys).
    pub formation: Option<String>,
    /// Robots destroyed at `at_s`.
    #[serde(default)]
    pub destroy: Vec<usize>,
    /// Patrol rate, rad/s (default 0).
    #[serde(default, deserialize_with = "crate::units::finite")]
    pub patrol_rate: f64,
    /// Advance speed of the formation along its forward axis, m/s (default 0); with
    /// `target_stand_off`, the largest speed of the advance on the target.
    #[serde(default, deserialize_with = "crate::units::finite")]
    pub advance: f64,
    /// Advance on the target until the formation's centre stands this far from it, m.
    #[serde(default, deserialize_with = "crate::units::some_metres")]
    pub target_stand_off: Option<f64>,
    /// Turret mode (default: the scenario's).
    pub turret: Option<formation_core::orientation::TurretMode>,
}

/// `[gains]`: formation-core's [`LawParams`], each field parsed through its rule (so a
/// bad value is an error at its line and column). The one cross-field rule
/// (`safe_distance` below `repulsion_distance`) is `Scenario::validate`'s.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GainsSpec {
    /// `seed` law gain, 1/s.
    #[serde(deserialize_with = "crate::units::positive")]
    pub k_v: f64,
    /// `squared` law gain, 1/s (divided by S²).
    #[serde(deserialize_with = "crate::units::positive")]
    pub k_squared: f64,
    /// `aligned` law gain, 1/s.
    #[serde(deserialize_with = "crate::units::positive")]
    pub k_aligned: f64,
    /// Speed limit, m/s.
    #[serde(deserialize_with = "crate::units::positive")]
    pub max_speed: f64,
    /// Repulsion threshold between hull centres, m.
    #[serde(deserialize_with = "crate::units::non_negative")]
    pub repulsion_distance: f64,
    /// Repulsion gain relative to the law's.
    #[serde(deserialize_with = "crate::units::non_negative")]
    pub repulsion_gain: f64,
    /// Centre distance the safety layers keep, m.
    #[serde(deserialize_with = "crate::units::non_negative")]
    pub safe_distance: f64,
    /// Deceleration the braking barrier assumes, m/s².
    #[serde(deserialize_with = "crate::units::positive")]
    pub barrier_decel: f64,
    /// Distance from a hull's centre to an obstacle's surface kept, m.
    #[serde(deserialize_with = "crate::units::positive")]
    pub obstacle_distance: f64,
    /// Frames farther than this from the group's mean are left out, rad.
    #[serde(deserialize_with = "crate::units::positive")]
    pub frame_outlier_angle: f64,
    /// Offsets are left out as strays only within this many S of the median.
    #[serde(deserialize_with = "crate::units::some_non_negative")]
    pub offset_stray_max_rel: Option<f64>,
    /// A part of the team's offsets weigh by distance, not by the shape.
    pub part_weight_by_distance: bool,
}

impl Default for GainsSpec {
    fn default() -> Self {
        let d = LawParams::default();
        GainsSpec {
            k_v: d.k_v,
            k_squared: d.k_squared,
            k_aligned: d.k_aligned,
            max_speed: d.max_speed,
            repulsion_distance: d.repulsion_distance,
            repulsion_gain: d.repulsion_gain,
            safe_distance: d.safe_distance,
            barrier_decel: d.barrier_decel,
            obstacle_distance: d.obstacle_distance,
            frame_outlier_angle: d.frame_outlier_angle,
            offset_stray_max_rel: d.offset_stray_max_rel,
            part_weight_by_distance: d.part_weight_by_distance,
        }
    }
}

impl From<GainsSpec> for LawParams {
    fn from(g: GainsSpec) -> LawParams {
        LawParams {
            k_v: g.k_v,
            k_squared: g.k_squared,
            k_aligned: g.k_aligned,
            max_speed: g.max_speed,
            repulsion_distance: g.repulsion_distance,
            repulsion_gain: g.repulsion_gain,
            safe_distance: g.safe_distance,
            barrier_decel: g.barrier_decel,
            obstacle_distance: g.obstacle_distance,
            frame_outlier_angle: g.frame_outlier_angle,
            offset_stray_max_rel: g.offset_stray_max_rel,
            part_weight_by_distance: g.part_weight_by_distance,
        }
    }
}

/// `[association]`: formation-core's [`AssociationParams`], each field parsed through
/// its rule.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AssociationSpec {
    /// Largest jump of a tracked neighbour between ticks, m.
    #[serde(deserialize_with = "crate::units::positive")]
    pub gate: f64,
    /// Largest radio range disagreement accepted for a new identity, m.
    #[serde(deserialize_with = "crate::units::positive")]
    pub range_tolerance: f64,
    /// How much better the best radio candidate must be than any other, m.
    #[serde(deserialize_with = "crate::units::non_negative")]
    pub ambiguity_margin: f64,
    /// Ticks a track survives without a detection.
    pub max_coast_ticks: u32,
    /// A hull this close to a line of sight may hide one robot from another, m.
    #[serde(deserialize_with = "crate::units::non_negative")]
    pub occlusion_radius: f64,
}

impl Default for AssociationSpec {
    fn default() -> Self {
        let d = AssociationParams::default();
        AssociationSpec {
            gate: d.gate,
            range_tolerance: d.range_tolerance,
            ambiguity_margin: d.ambiguity_margin,
            max_coast_ticks: d.max_coast_ticks,
            occlusion_radius: d.occlusion_radius,
        }
    }
}

impl From<AssociationSpec> for AssociationParams {
    fn from(a: AssociationSpec) -> AssociationParams {
        AssociationParams {
            gate: a.gate,
            range_tolerance: a.range_tolerance,
            ambiguity_margin: a.ambiguity_margin,
            max_coast_ticks: a.max_coast_ticks,
            occlusion_radius: a.occlusion_radius,
        }
    }
}

/// A whole scenario file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// Formation.
    pub formation: FormationSpec,
    /// Control law name.
    pub law: Option<Law>,
    /// `own` or `shared` edge lengths.
    pub edge_estimate: Option<EdgeEstimate>,
    /// Patrol rate, rad/s.
    #[serde(default, deserialize_with = "crate::units::some_finite")]
    pub patrol_rate: Option<f64>,
    /// Orders during the run.
    #[serde(default)]
    pub schedule: Vec<ScheduleSpec>,
    /// `[gains]`, each field typed where it is read.
    #[serde(default)]
    pub gains: GainsSpec,
    /// Hulls.
    #[serde(default)]
    pub hull: HullSpec,
    /// Drive.
    #[serde(default)]
    pub drive: DriveSpec,
    /// Lidar.
    #[serde(default)]
    pub lidar: LidarSpec,
    /// Radio.
    #[serde(default)]
    pub radio: RadioSpec,
    /// `[odometry]`.
    #[serde(default)]
    pub odometry: OdometrySpec,
    /// `[faults]`.
    #[serde(default)]
    pub faults: FaultSpec,
    /// `[survivors]`.
    #[serde(default)]
    pub survivors: SurvivorSpec,
    /// `[association]`, each field typed where it is read.
    #[serde(default)]
    pub association: AssociationSpec,
    /// Turrets.
    #[serde(default)]
    pub turret: TurretSpec,
    /// Spawn.
    #[serde(default)]
    pub spawn: SpawnSpec,
    /// `[[obstacles]]`.
    #[serde(default)]
    pub obstacles: Vec<crate::obstacles::ObstacleSpec>,
    /// `[obstacle_field]`.
    pub obstacle_field: Option<crate::obstacles::ObstacleFieldSpec>,
    /// `[target]`.
    pub target: Option<crate::obstacles::TargetSpec>,
    /// Convergence criterion.
    #[serde(default)]
    pub convergence: ConvergenceSpec,
    /// Control period, s.
    #[serde(default, deserialize_with = "crate::units::some_positive")]
    pub dt: Option<f64>,
    /// Ticks.
    pub steps: Option<u64>,
    /// Seed.
    pub seed: Option<u64>,
    /// Robot answer timeout, ms.
    pub robot_timeout_ms: Option<u64>,
}

/// Default scale of formations in files, m.
pub const DEFAULT_SCALE: f64 = 8.0;

impl ScenarioFile {
    /// Parse TOML text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, ScenarioFileError> {
        if text.len() > limits::MAX_FILE_BYTES {
            return Err(ScenarioFileError::new(
                origin,
                format!(
                    "the file is {} bytes; a scenario file may have at most {} (the stated limit)",
                    text.len(),
                    limits::MAX_FILE_BYTES
                ),
            ));
        }
        toml::from_str(text).map_err(|e| {
            let Some(span) = e.span() else {
                return ScenarioFileError::new(
                    origin,
                    format!("TOML parse error: {}", e.message()),
                );
            };
            let (line, column) = line_column(text, span.start);
            let parser_says = e.message();
            // serde's words for an enum table with two variants given.
            let parser_says = if parser_says.starts_with("wanted exactly 1 element") {
                "give one way only (e.g. `[spawn.box]` or `spawn.poses`, not both)"
            } else {
                parser_says
            };
            let message = match field_at(text, span.start) {
                // A typed value refused its value (crate::units): say it as validation does.
                Some(field) if parser_says.contains(" is invalid: ") => {
                    format!("line {line}, column {column}: {field} = {}", parser_says)
                }
                Some(field) => format!(
                    "TOML parse error at line {line}, column {column} (`{field}`): {}",
                    parser_says
                ),
                None => format!(
                    "TOML parse error at line {line}, column {column}: {}",
                    parser_says
                ),
            };
            ScenarioFileError::new(origin, message)
        })
    }

    /// Build and validate the scenario.
    pub fn into_scenario(self, origin: &str) -> Result<Scenario, ScenarioFileError> {
        let err = |message: String| ScenarioFileError::new(origin, message);
        let formation = self.formation.build().map_err(err)?;
        let mut s = Scenario::new(formation);
        s.law = self.law.unwrap_or(s.law);
        s.edge_estimate = self.edge_estimate.unwrap_or(s.edge_estimate);
        s.patrol_rate = self.patrol_rate.unwrap_or(s.patrol_rate);
        for (k, spec) in self.schedule.iter().enumerate() {
            if let Some(before) = k.checked_sub(1).and_then(|j| self.schedule.get(j)) {
                if before.at_s > spec.at_s {
                    return Err(err(format!(
                        "schedule[{k}].at_s = {} is invalid: earlier than schedule[{}].at_s = {}; orders must be in time order",
                        crate::scenario::show(spec.at_s),
                        k - 1,
                        crate::scenario::show(before.at_s)
                    )));
                }
            }
            if !spec.destroy.is_empty() {
                s.destroy.push(crate::scenario::Destruction {
                    at_s: spec.at_s,
                    robots: spec.destroy.clone(),
                });
            }
            let moves =
                spec.patrol_rate != 0.0 || spec.advance != 0.0 || spec.target_stand_off.is_some();
            let approach = match spec.target_stand_off {
                Some(stand_off) if spec.advance > 0.0 => {
                    Some(formation_core::target::ApproachOrder {
                        stand_off,
                        speed: spec.advance,
                    })
                }
                Some(_) => {
                    return Err(err(format!(
                        "schedule[{k}].advance = {} is invalid: with target_stand_off it is the largest speed of the advance on the target and must be > 0",
                        crate::scenario::show(spec.advance)
                    )));
                }
                None => None,
            };
            let formation = match &spec.formation {
                Some(name) => Formation::builtin(name, s.formation.scale())
                    .ok_or_else(|| {
                        err(format!(
                            "schedule[{k}].formation: unknown built-in {:?}; expected one of: {}",
                            name,
                            Formation::BUILTIN_NAMES.join(", ")
                        ))
                    })?
                    .map_err(|e| err(format!("schedule[{k}].formation: {e}")))?,
                // An order to move (or stop, after moving) keeps the formation in force.
                None if moves || spec.turret.is_some() => s
                    .schedule
                    .last()
                    .map_or_else(|| s.formation.clone(), |o| o.order.formation.clone()),
                None if spec.destroy.is_empty() => {
                    return Err(err(format!(
                        "schedule[{k}]: give `formation`, `advance`, `patrol_rate` or `turret` (an order) and/or `destroy` (robot ids)"
                    )));
                }
                None => continue,
            };
            s.schedule.push(crate::scenario::ScheduledOrder {
                at_s: spec.at_s,
                order: formation_core::robot::Order {
                    formation,
                    patrol_rate: spec.patrol_rate,
                    advance: spec.advance,
                    approach,
                    turret: spec.turret.unwrap_or(self.turret.mode),
                },
            });
        }
        s.gains = self.gains.into();
        s.hull = self.hull;
        s.drive = self.drive;
        s.lidar = self.lidar;
        s.radio = self.radio;
        s.odometry = self.odometry;
        s.faults = self.faults;
        s.survivors = self.survivors;
        s.association = self.association.into();
        s.turret = self.turret;
        s.spawn = self.spawn;
        s.obstacles = self.obstacles;
        s.obstacle_field = self.obstacle_field;
        s.target = self.target;
        s.convergence = self.convergence;
        s.dt = self.dt.unwrap_or(s.dt);
        s.steps = self.steps.unwrap_or(s.steps);
        s.seed = self.seed.unwrap_or(s.seed);
        s.robot_timeout_ms = self.robot_timeout_ms.unwrap_or(s.robot_timeout_ms);
        s.validate().map_err(|e| err(with_index(&s, &e)))?;
        let rigidity = s.formation.rigidity();
        if !rigidity.infinitesimally_rigid {
            return Err(err(format!(
                "formation is not infinitesimally rigid (rigidity matrix rank {} < 2n − 3 = {}): distances alone cannot hold this shape; add edges or move vertices off a line",
                rigidity.rank, rigidity.required_rank
            )));
        }
        Ok(s)
    }
}

/// Largest `--robots N` polygon kept on the complete graph; larger ones are rings (each
/// robot joined to its first and second neighbours), which robots with a local view
/// can serve.
pub const COMPLETE_POLYGON_MAX_ROBOTS: usize = 8;

/// The regular n-gon a 4-tank built-in becomes with `robots = n`.
fn team_polygon(n: usize, scale: f64) -> Result<Formation, formation_core::FormationError> {
    if n <= COMPLETE_POLYGON_MAX_ROBOTS {
        Formation::regular_polygon(n, scale)
    } else {
        Formation::ring(n, scale)
    }
}

impl FormationSpec {
    /// Team and edge-list sizes against [`limits`], before anything is built.
    fn check_sizes(&self) -> Result<(), String> {
        let too_many = |field: &str, n: usize| {
            format!(
                "{field} = {n} robots is too many: {}",
                limits::FILE_ROBOTS_REASON
            )
        };
        if let Some(n) = self.robots.filter(|&n| n > limits::MAX_FILE_ROBOTS) {
            return Err(too_many("formation.robots", n));
        }
        if let Some(n) = self
            .vertices
            .as_ref()
            .map(Vec::len)
            .filter(|&n| n > limits::MAX_FILE_ROBOTS)
        {
            return Err(too_many("formation.vertices", n));
        }
        if let Some(n) = self
            .distances
            .as_ref()
            .map(Vec::len)
            .filter(|&n| n > limits::MAX_FILE_ROBOTS)
        {
            return Err(too_many("formation.distances", n));
        }
        if let Some(n) = self.robots.filter(|&n| {
            self.builtin.as_deref() == Some("polygon") && n > limits::MAX_COMPLETE_ROBOTS
        }) {
            return Err(format!(
                "formation.robots = {n} robots on the complete graph (builtin = \"polygon\") is too many: use \"ring\" or at most {} robots",
                limits::MAX_COMPLETE_ROBOTS
            ));
        }
        let given = self
            .vertices
            .as_ref()
            .map(|v| ("formation.vertices", v.len()))
            .or_else(|| {
                self.distances
                    .as_ref()
                    .map(|d| ("formation.distances", d.len()))
            });
        if let Some((field, n)) =
            given.filter(|&(_, n)| self.edges.is_none() && n > limits::MAX_COMPLETE_ROBOTS)
        {
            return Err(format!(
                "{field} = {n} robots on the complete graph is too many: give `formation.edges` (a sparse graph) or at most {} robots",
                limits::MAX_COMPLETE_ROBOTS
            ));
        }
        for (k, v) in self.vertices.iter().flatten().enumerate() {
            if let Some(x) = v
                .iter()
                .find(|x| !x.is_finite() || x.abs() > limits::MAX_COORDINATE_M)
            {
                return Err(format!(
                    "formation.vertices[{k}] has coordinate {}: must be finite and within ±{} units",
                    crate::scenario::show(*x),
                    limits::MAX_COORDINATE_M
                ));
            }
        }
        let max_edges = limits::MAX_FILE_ROBOTS * (limits::MAX_FILE_ROBOTS - 1) / 2;
        if let Some(n) = self.edges.as_ref().map(Vec::len).filter(|&n| n > max_edges) {
            return Err(format!(
                "formation.edges has {n} edges, more than any team of at most {} robots has pairs",
                limits::MAX_FILE_ROBOTS
            ));
        }
        Ok(())
    }

    /// The formation this table describes.
    pub fn build(&self) -> Result<Formation, String> {
        let scale = self.scale.unwrap_or(DEFAULT_SCALE);
        let given = [
            self.builtin.is_some(),
            self.vertices.is_some(),
            self.distances.is_some(),
        ];
        self.check_sizes()?;
        if given.iter().filter(|g| **g).count() != 1 {
            return Err(
                "formation: give exactly one of `builtin`, `vertices`, `distances`".to_owned(),
            );
        }
        let mut f = if let Some(name) = &self.builtin {
            match (name.as_str(), self.robots) {
                (family, Some(n)) if Formation::FAMILY_NAMES.contains(&family) => {
                    Formation::family(family, n, scale)
                        .ok_or_else(|| format!("formation.builtin = {family:?} is unknown"))?
                        .map_err(|e| format!("formation.robots: {e}"))?
                }
                (family, None) if Formation::FAMILY_NAMES.contains(&family) => {
                    return Err(format!(
                        "formation.builtin = {family:?} needs formation.robots"
                    ));
                }
                (_, robots) => {
                    let f = Formation::builtin(name, scale)
                        .ok_or_else(|| {
                            format!(
                                "formation.builtin = {name:?} is unknown; expected one of: {}, {}",
                                Formation::BUILTIN_NAMES.join(", "),
                                Formation::FAMILY_NAMES.join(", ")
                            )
                        })?
                        .map_err(|e| format!("formation.scale: {e}"))?;
                    match robots {
                        Some(n) if n != f.len() => {
                            team_polygon(n, scale).map_err(|e| format!("formation.robots: {e}"))?
                        }
                        _ => f,
                    }
                }
            }
        } else if let Some(v) = &self.vertices {
            let v: Vec<_> = v
                .iter()
                .map(|p| formation_core::nalgebra::Vector2::new(p[0], p[1]))
                .collect();
            Formation::from_vertices("custom", &v, scale)
                .map_err(|e| format!("formation.vertices: {e}"))?
        } else {
            let d = self.distances.as_deref().unwrap_or_default();
            Formation::from_distances("custom", d, scale)
                .map_err(|e| format!("formation.distances: {e}"))?
        };
        if let Some(edges) = &self.edges {
            let e: Vec<(usize, usize)> = edges.iter().map(|e| (e[0], e[1])).collect();
            f = f
                .with_edges(&e)
                .map_err(|e| format!("formation.edges: {e}"))?;
        }
        Ok(f)
    }
}

/// A validation error as one line; for a schedule entry or a spawn pose, naming which one
/// (validation's own errors name the field only).
fn with_index(s: &Scenario, e: &formation_core::FormationError) -> String {
    use crate::scenario::{SpawnSpec, show};
    let formation_core::FormationError::BadParameter { field, reason, .. } = e else {
        return crate::scenario::describe(e);
    };
    let schedule = &s.schedule;
    match *field {
        "schedule.at_s" if reason.contains("time order") => {
            if let Some(k) = (1..schedule.len()).find(|&k| schedule[k - 1].at_s > schedule[k].at_s)
            {
                return format!(
                    "schedule[{k}].at_s = {} is invalid: earlier than schedule[{}].at_s = {}; orders must be in time order",
                    show(schedule[k].at_s),
                    k - 1,
                    show(schedule[k - 1].at_s)
                );
            }
        }
        "schedule.formation" => {
            let n = s.formation.len();
            if let Some(k) = schedule.iter().position(|o| o.order.formation.len() != n) {
                return format!(
                    "schedule[{k}].formation = {} robots is invalid: the team has {n}",
                    schedule[k].order.formation.len()
                );
            }
        }
        "spawn.poses" if reason.contains("overlaps") => {
            if let SpawnSpec::Poses(poses) = &s.spawn {
                if let Some((i, j)) = s.overlapping_poses(poses) {
                    return format!(
                        "spawn.poses[{j}] = {:?} is invalid: its hull overlaps that of spawn.poses[{i}] = {:?}",
                        poses[j], poses[i]
                    );
                }
            }
        }
        _ => {}
    }
    crate::scenario::describe(e)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The defensive square with `extra` appended, built as file `t.toml`.
    pub(crate) fn load(extra: &str) -> Result<Scenario, String> {
        let text = format!("[formation]\nbuiltin = \"defensive\"\n{extra}");
        ScenarioFile::parse(&text, "t.toml")
            .and_then(|f| f.into_scenario("t.toml"))
            .map_err(|e| e.to_string())
    }

    /// An order to move without `formation` keeps the formation in force; the moving
    /// fields are checked where they are given, each error naming file, field and value.
    #[test]
    fn orders_to_move_keep_the_formation_and_bad_ones_name_their_field() {
        let s = load("[[schedule]]\nat_s = 10.0\nadvance = 1.0\npatrol_rate = 0.05\n")
            .expect("an order to move");
        let order = &s.schedule[0].order;
        assert_eq!(order.formation, s.formation);
        assert_eq!((order.advance, order.patrol_rate), (1.0, 0.05));
        let e = load("[[schedule]]\nat_s = 10.0\nadvance = 3.0\n").expect_err("too fast");
        assert!(
            e.contains("t.toml") && e.contains("schedule.advance") && e.contains('3'),
            "{e}"
        );
        let e = load("[[schedule]]\nat_s = 10.0\nadvance = 1.0\ntarget_stand_off = 20.0\n")
            .expect_err("no target");
        assert!(
            e.contains("schedule.target_stand_off") && e.contains("[target]"),
            "{e}"
        );
        let e = load(
            "[target]\nposition = [80.0, 0.0]\n[[schedule]]\nat_s = 10.0\ntarget_stand_off = 20.0\n",
        )
        .expect_err("no speed");
        assert!(e.contains("schedule[0].advance"), "{e}");
        let e = load("[[schedule]]\nat_s = 10.0\n").expect_err("an empty entry");
        assert!(e.contains("schedule[0]"), "{e}");
    }
}
