//! What a scenario puts in the world besides the tanks: static obstacles (`[[obstacles]]`
//! and a seeded `[obstacle_field]`) and a `[target]`, with their checks.
//!
//! Every obstacle is a rectangle or a circle on the ground: a `box` (centre, size, yaw),
//! a `cylinder` (centre, radius) or a `wall` (a segment `from` → `to` with a thickness,
//! built as the rectangle around it). The field's obstacles are drawn from the run seed's
//! own stream ([`crate::seeds::Purpose::Obstacles`]), so a scenario
//! without a field draws nothing and replays as before.
//!
//! Perception tells an obstacle from a tank by its shape against the known hull size, so
//! an obstacle the size of a hull would be a hull to the lidar: boxes and walls must be
//! longer than a hull by [`HULL_MARGIN_M`] on their long side (and a box's short side
//! under `hull.width − 0.4` m or at least `hull.length + 1` m), cylinders at least
//! [`MIN_CYLINDER_RADIUS_M`] in radius and clearly off the target's radius.

use formation_core::FormationError;
use formation_core::nalgebra::Vector2;
use rand::Rng;
use serde::{Deserialize, Deserializer, Serialize};

use crate::scenario::{HullSpec, Scenario, SpawnSpec, limits};
use crate::seeds::{Purpose, stream};
use crate::units;

/// A static obstacle, world frame, SI units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum ObstacleSpec {
    /// A rectangle `size = [along its yaw axis, across]` (m) centred at `centre`, its
    /// first side turned `yaw` rad from the world's x axis.
    Box {
        /// Centre, m.
        #[serde(deserialize_with = "finite_pair")]
        centre: [f64; 2],
        /// Side lengths, m.
        #[serde(deserialize_with = "metres_pair")]
        size: [f64; 2],
        /// Rotation, rad (default 0).
        #[serde(default, deserialize_with = "crate::units::finite")]
        yaw: f64,
    },
    /// A circle.
    Cylinder {
        /// Centre, m.
        #[serde(deserialize_with = "finite_pair")]
        centre: [f64; 2],
        /// Radius, m.
        #[serde(deserialize_with = "crate::units::metres")]
        radius: f64,
    },
    /// The rectangle of width `thickness` whose centre line runs `from` → `to`.
    Wall {
        /// One end of the centre line, m.
        #[serde(deserialize_with = "finite_pair")]
        from: [f64; 2],
        /// The other end, m.
        #[serde(deserialize_with = "finite_pair")]
        to: [f64; 2],
        /// Thickness, m.
        #[serde(deserialize_with = "crate::units::metres")]
        thickness: f64,
    },
}

/// The ground footprint of an obstacle: a rectangle or a circle, world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Footprint {
    /// Centre, half sides (along its yaw, across), yaw.
    Rectangle {
        /// Centre, m.
        centre: Vector2<f64>,
        /// Half side lengths, m.
        half: [f64; 2],
        /// Rotation, rad.
        yaw: f64,
    },
    /// Centre and radius.
    Circle {
        /// Centre, m.
        centre: Vector2<f64>,
        /// Radius, m.
        radius: f64,
    },
}

impl Footprint {
    /// Centre, m.
    pub fn centre(&self) -> Vector2<f64> {
        match *self {
            Footprint::Rectangle { centre, .. } | Footprint::Circle { centre, .. } => centre,
        }
    }

    /// Radius of the smallest circle about the centre that holds it, m.
    pub fn bounding_radius(&self) -> f64 {
        match *self {
            Footprint::Rectangle { half, .. } => half[0].hypot(half[1]),
            Footprint::Circle { radius, .. } => radius,
        }
    }
}

impl ObstacleSpec {
    /// Its footprint (a wall is the rectangle around its centre line).
    pub fn footprint(&self) -> Footprint {
        match *self {
            ObstacleSpec::Box { centre, size, yaw } => Footprint::Rectangle {
                centre: Vector2::new(centre[0], centre[1]),
                half: [size[0] / 2.0, size[1] / 2.0],
                yaw,
            },
            ObstacleSpec::Cylinder { centre, radius } => Footprint::Circle {
                centre: Vector2::new(centre[0], centre[1]),
                radius,
            },
            ObstacleSpec::Wall {
                from,
                to,
                thickness,
            } => {
                let (a, b) = (Vector2::new(from[0], from[1]), Vector2::new(to[0], to[1]));
                let d = b - a;
                Footprint::Rectangle {
                    centre: 0.5 * (a + b),
                    half: [0.5 * d.norm(), 0.5 * thickness],
                    yaw: d.y.atan2(d.x),
                }
            }
        }
    }

    /// The kind's name as the file spells it.
    pub fn kind(&self) -> &'static str {
        match self {
            ObstacleSpec::Box { .. } => "box",
            ObstacleSpec::Cylinder { .. } => "cylinder",
            ObstacleSpec::Wall { .. } => "wall",
        }
    }
}

/// A seeded random field of obstacles: `count = round(density · area / 1000)` obstacles,
/// alternately cylinders (diameter drawn in `size`) and square boxes (side drawn in
/// `size`, yaw uniform), centres uniform in the region, redrawn while the obstacle would
/// come within `keep_clear` of the spawn (box or poses) or of the target's start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleFieldSpec {
    /// Lower corner of the region, m.
    #[serde(deserialize_with = "finite_pair")]
    pub min: [f64; 2],
    /// Upper corner of the region, m.
    #[serde(deserialize_with = "finite_pair")]
    pub max: [f64; 2],
    /// Obstacles per 1000 m² of the region.
    #[serde(deserialize_with = "crate::units::non_negative")]
    pub density: f64,
    /// Range `[smallest, largest]` of a cylinder's diameter or a box's side, m.
    #[serde(default = "default_field_size", deserialize_with = "metres_pair")]
    pub size: [f64; 2],
    /// Gap kept between any field obstacle and the spawn and the target, m.
    #[serde(
        default = "default_keep_clear",
        deserialize_with = "crate::units::non_negative"
    )]
    pub keep_clear: f64,
}

fn default_field_size() -> [f64; 2] {
    [4.5, 8.0]
}

fn default_keep_clear() -> f64 {
    5.0
}

/// A target: a cylinder (a circle on the ground) of stated radius, fixed or moving at a
/// constant velocity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetSpec {
    /// Centre at t = 0, m.
    #[serde(deserialize_with = "finite_pair")]
    pub position: [f64; 2],
    /// Radius, m (default 1).
    #[serde(
        default = "default_target_radius",
        deserialize_with = "crate::units::metres"
    )]
    pub radius: f64,
    /// Constant velocity, m/s (default at rest).
    #[serde(default, deserialize_with = "finite_pair")]
    pub velocity: [f64; 2],
}

fn default_target_radius() -> f64 {
    1.0
}

impl TargetSpec {
    /// A target at rest at `position` with the default radius.
    pub fn at(position: [f64; 2]) -> Self {
        Self {
            position,
            radius: default_target_radius(),
            velocity: [0.0, 0.0],
        }
    }

    /// Centre at simulated time `t_s`, m.
    pub fn position_at(&self, t_s: f64) -> Vector2<f64> {
        Vector2::new(
            self.position[0] + self.velocity[0] * t_s,
            self.position[1] + self.velocity[1] * t_s,
        )
    }

    /// Whether it moves.
    pub fn moves(&self) -> bool {
        self.velocity != [0.0, 0.0]
    }
}

/// How much longer than a hull (its length) a box's or wall's long side must be, m.
pub const HULL_MARGIN_M: f64 = 2.0;
/// Smallest cylinder radius, m.
pub const MIN_CYLINDER_RADIUS_M: f64 = 0.5;
/// How far a cylinder's radius must be from the target's, m.
pub const TARGET_RADIUS_MARGIN_M: f64 = 0.3;
/// Smallest target radius, m.
pub const MIN_TARGET_RADIUS_M: f64 = 0.5;
/// Largest target radius, m.
pub const MAX_TARGET_RADIUS_M: f64 = 50.0;
/// Most `[[obstacles]]` entries.
pub const MAX_OBSTACLES: usize = 1000;
/// Most obstacles a field may draw.
pub const MAX_FIELD_OBSTACLES: usize = 10_000;
/// Most speed of a target, m/s.
pub const MAX_TARGET_SPEED: f64 = 100.0;
/// Tries per field obstacle before the field is refused.
const FIELD_ATTEMPTS: u32 = 10_000;

fn finite_pair<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 2], D::Error> {
    let [a, b]: [units::Finite; 2] = units::exact(d)?;
    Ok([a.get(), b.get()])
}

fn metres_pair<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 2], D::Error> {
    let [a, b]: [units::Metres; 2] = units::exact(d)?;
    Ok([a.get(), b.get()])
}

type Checked = Result<(), FormationError>;

fn bad(field: &'static str, value: f64, reason: &'static str) -> Checked {
    Err(FormationError::BadParameter {
        field,
        value,
        reason,
    })
}

fn coordinate(field: &'static str, v: f64) -> Checked {
    if !v.is_finite() || v.abs() > limits::MAX_COORDINATE_M {
        return bad(field, v, "must be finite and within ±1e6 m");
    }
    Ok(())
}

fn length(field: &'static str, v: f64) -> Checked {
    units::check::<units::Metres>(field, v, units::Metres::RULE)
}

/// The checks of `[[obstacles]]`, `[obstacle_field]` and `[target]`, each field on its own
/// and across fields (sizes told apart from a hull's, nothing over the spawn).
pub fn check(s: &Scenario) -> Checked {
    if s.obstacles.len() > MAX_OBSTACLES {
        return bad(
            "obstacles",
            s.obstacles.len() as f64,
            "must hold at most 1000 entries (the stated limit)",
        );
    }
    if let Some(t) = &s.target {
        check_target(t, &s.hull)?;
    }
    for o in &s.obstacles {
        check_obstacle(o, &s.hull, s.target.as_ref())?;
    }
    if let Some(f) = &s.obstacle_field {
        check_field(f, &s.hull, s.target.as_ref())?;
    }
    let all = obstacles_of(s)?;
    let spawn = spawn_footprints(s);
    for o in &all {
        let fp = o.footprint();
        if spawn.iter().any(|c| overlaps(&fp, c, 0.0)) {
            return bad(
                "obstacles",
                fp.centre().x,
                "this obstacle (centre x given) overlaps the spawn box or a spawn pose's hull",
            );
        }
        if let Some(t) = &s.target {
            let target = Footprint::Circle {
                centre: t.position_at(0.0),
                radius: t.radius,
            };
            if overlaps(&fp, &target, 0.0) {
                return bad(
                    "obstacles",
                    fp.centre().x,
                    "this obstacle (centre x given) overlaps the target",
                );
            }
        }
    }
    if let Some(t) = &s.target {
        let target = Footprint::Circle {
            centre: t.position_at(0.0),
            radius: t.radius,
        };
        if spawn.iter().any(|c| overlaps(&target, c, 0.0)) {
            return bad(
                "target.position",
                t.position[0],
                "the target overlaps the spawn box or a spawn pose's hull",
            );
        }
    }
    Ok(())
}

fn check_target(t: &TargetSpec, hull: &HullSpec) -> Checked {
    coordinate("target.position", t.position[0])?;
    coordinate("target.position", t.position[1])?;
    length("target.radius", t.radius)?;
    if !(MIN_TARGET_RADIUS_M..=MAX_TARGET_RADIUS_M).contains(&t.radius) {
        return bad("target.radius", t.radius, "must be between 0.5 m and 50 m");
    }
    // Its arc must not pass for a hull face: a hull's shortest face is its width.
    if (2.0 * t.radius - hull.width).abs() < 0.2 {
        return bad(
            "target.radius",
            t.radius,
            "its diameter must differ from the hull width by at least 0.2 m",
        );
    }
    for v in t.velocity {
        if !v.is_finite() || v.abs() > MAX_TARGET_SPEED {
            return bad(
                "target.velocity",
                v,
                "each component must be finite and within ±100 m/s",
            );
        }
    }
    Ok(())
}

fn check_obstacle(o: &ObstacleSpec, hull: &HullSpec, target: Option<&TargetSpec>) -> Checked {
    let long_enough = |field: &'static str, long_side: f64| {
        if long_side < hull.length + HULL_MARGIN_M {
            bad(
                field,
                long_side,
                "the long side must exceed the hull length by 2 m: perception could take a smaller box for a tank",
            )
        } else {
            Ok(())
        }
    };
    match *o {
        ObstacleSpec::Box { centre, size, yaw } => {
            coordinate("obstacles.box.centre", centre[0])?;
            coordinate("obstacles.box.centre", centre[1])?;
            length("obstacles.box.size", size[0])?;
            length("obstacles.box.size", size[1])?;
            if !yaw.is_finite() {
                return bad("obstacles.box.yaw", yaw, "must be finite");
            }
            long_enough("obstacles.box.size", size[0].max(size[1]))?;
            // A face as long as a hull's, seen alone, looks like a partly hidden hull.
            let short = size[0].min(size[1]);
            if short > hull.width - 0.4 && short < hull.length + HULL_MARGIN_M / 2.0 {
                return bad(
                    "obstacles.box.size",
                    short,
                    "the short side must be under hull.width - 0.4 m or at least hull.length + 1 m: a face the size of a hull's could be taken for a tank",
                );
            }
            Ok(())
        }
        ObstacleSpec::Cylinder { centre, radius } => {
            coordinate("obstacles.cylinder.centre", centre[0])?;
            coordinate("obstacles.cylinder.centre", centre[1])?;
            length("obstacles.cylinder.radius", radius)?;
            check_cylinder_radius("obstacles.cylinder.radius", radius, target)
        }
        ObstacleSpec::Wall {
            from,
            to,
            thickness,
        } => {
            for v in from.iter().chain(&to) {
                coordinate("obstacles.wall.from", *v)?;
            }
            length("obstacles.wall.thickness", thickness)?;
            let d = (to[0] - from[0]).hypot(to[1] - from[1]);
            long_enough("obstacles.wall.to", d.max(thickness))
        }
    }
}

fn check_cylinder_radius(field: &'static str, radius: f64, target: Option<&TargetSpec>) -> Checked {
    if radius < MIN_CYLINDER_RADIUS_M {
        return bad(field, radius, "must be at least 0.5 m");
    }
    if let Some(t) = target {
        if (radius - t.radius).abs() < TARGET_RADIUS_MARGIN_M {
            return bad(
                field,
                radius,
                "must differ from target.radius by at least 0.3 m: perception could take it for the target",
            );
        }
    }
    Ok(())
}

fn check_field(f: &ObstacleFieldSpec, hull: &HullSpec, target: Option<&TargetSpec>) -> Checked {
    for v in f.min.iter().chain(&f.max) {
        coordinate("obstacle_field.min", *v)?;
    }
    if f.max[0] <= f.min[0] || f.max[1] <= f.min[1] {
        return bad(
            "obstacle_field.max",
            f.max[0].min(f.max[1]),
            "must exceed obstacle_field.min on both axes",
        );
    }
    units::check::<units::NonNegative>(
        "obstacle_field.density",
        f.density,
        units::NonNegative::RULE,
    )?;
    if field_count(f) > MAX_FIELD_OBSTACLES {
        return bad(
            "obstacle_field.density",
            f.density,
            "density × area / 1000 must be at most 10000 obstacles (the stated limit)",
        );
    }
    length("obstacle_field.size", f.size[0])?;
    length("obstacle_field.size", f.size[1])?;
    if f.size[1] < f.size[0] {
        return bad(
            "obstacle_field.size",
            f.size[1],
            "must be [smallest, largest]",
        );
    }
    // Boxes are squares of side `size`, cylinders of diameter `size`.
    if f.size[0] < hull.length + HULL_MARGIN_M {
        return bad(
            "obstacle_field.size",
            f.size[0],
            "the smallest size must exceed the hull length by 2 m: perception could take a smaller box for a tank",
        );
    }
    if let Some(t) = target {
        let (lo, hi) = (f.size[0] / 2.0, f.size[1] / 2.0);
        if t.radius + TARGET_RADIUS_MARGIN_M > lo && t.radius - TARGET_RADIUS_MARGIN_M < hi {
            return bad(
                "obstacle_field.size",
                f.size[0],
                "cylinder radii (size / 2) must stay 0.3 m away from target.radius",
            );
        }
    }
    let keep = f.keep_clear;
    units::check::<units::NonNegative>(
        "obstacle_field.keep_clear",
        keep,
        units::NonNegative::RULE,
    )?;
    if keep > limits::MAX_LENGTH_M {
        return bad("obstacle_field.keep_clear", keep, units::Metres::RULE);
    }
    Ok(())
}

fn field_count(f: &ObstacleFieldSpec) -> usize {
    let area = (f.max[0] - f.min[0]) * (f.max[1] - f.min[1]);
    let count = (f.density * area / 1000.0).round();
    if count.is_finite() && count >= 0.0 {
        count.min(usize::MAX as f64) as usize
    } else {
        usize::MAX
    }
}

/// Every obstacle of the scenario: the `[[obstacles]]` entries, then the field's, drawn
/// from the run seed. Empty (and nothing drawn) without either.
pub fn obstacles_of(s: &Scenario) -> Result<Vec<ObstacleSpec>, FormationError> {
    let mut all = s.obstacles.clone();
    let Some(f) = &s.obstacle_field else {
        return Ok(all);
    };
    let count = field_count(f);
    if count == 0 {
        return Ok(all);
    }
    let mut rng = stream(s.seed, Purpose::Obstacles);
    let mut keep_out = spawn_footprints(s);
    if let Some(t) = &s.target {
        keep_out.push(Footprint::Circle {
            centre: t.position_at(0.0),
            radius: t.radius,
        });
    }
    for k in 0..count {
        let placed = (0..FIELD_ATTEMPTS).find_map(|_| {
            let size = if f.size[1] > f.size[0] {
                rng.random_range(f.size[0]..f.size[1])
            } else {
                f.size[0]
            };
            let centre = [
                rng.random_range(f.min[0]..f.max[0]),
                rng.random_range(f.min[1]..f.max[1]),
            ];
            let o = if k % 2 == 0 {
                ObstacleSpec::Cylinder {
                    centre,
                    radius: size / 2.0,
                }
            } else {
                ObstacleSpec::Box {
                    centre,
                    size: [size, size],
                    yaw: rng.random_range(0.0..std::f64::consts::FRAC_PI_2),
                }
            };
            let fp = o.footprint();
            (!keep_out.iter().any(|c| overlaps(&fp, c, f.keep_clear))).then_some(o)
        });
        match placed {
            Some(o) => all.push(o),
            None => {
                return bad(
                    "obstacle_field",
                    k as f64,
                    "could not place this field obstacle clear of the spawn and target: lower the density or keep_clear",
                )
                .map(|()| Vec::new());
            }
        }
    }
    Ok(all)
}

/// What obstacles must keep off: the spawn box grown by half a hull diagonal (a hull
/// whose centre is in the box reaches that far), or each spawn pose's hull.
fn spawn_footprints(s: &Scenario) -> Vec<Footprint> {
    let reach = 0.5 * s.hull.length.hypot(s.hull.width);
    match &s.spawn {
        SpawnSpec::Box { min, max, .. } => vec![Footprint::Rectangle {
            centre: Vector2::new(0.5 * (min[0] + max[0]), 0.5 * (min[1] + max[1])),
            half: [
                0.5 * (max[0] - min[0]) + reach,
                0.5 * (max[1] - min[1]) + reach,
            ],
            yaw: 0.0,
        }],
        SpawnSpec::Poses(poses) => poses
            .iter()
            .map(|p| Footprint::Rectangle {
                centre: Vector2::new(p[0], p[1]),
                half: [s.hull.length / 2.0, s.hull.width / 2.0],
                yaw: p[2],
            })
            .collect(),
    }
}

/// Whether two footprints come closer than `gap` (exact, with parry).
pub fn overlaps(a: &Footprint, b: &Footprint, gap: f64) -> bool {
    let (sa, pa) = parry_shape(a);
    let (sb, pb) = parry_shape(b);
    parry2d::query::distance(&pa, sa.as_ref(), &pb, sb.as_ref())
        .map_or(true, |d| (d.distance as f64) < gap.max(1e-9))
}

/// A footprint as a parry shape and its pose.
pub fn parry_shape(f: &Footprint) -> (Box<dyn parry2d::shape::Shape>, parry2d::math::Pose) {
    use parry2d::math::{Pose, Vector};
    match *f {
        Footprint::Rectangle { centre, half, yaw } => (
            Box::new(parry2d::shape::Cuboid::new(Vector::new(
                half[0] as f32,
                half[1] as f32,
            ))),
            Pose::new(Vector::new(centre.x as f32, centre.y as f32), yaw as f32),
        ),
        Footprint::Circle { centre, radius } => (
            Box::new(parry2d::shape::Ball::new(radius as f32)),
            Pose::new(Vector::new(centre.x as f32, centre.y as f32), 0.0),
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario_file::{ScenarioFile, tests::load};

    /// The example file parses, its field draws 12 obstacles clear of the spawn box and
    /// the target, and the same seed draws the same field.
    #[test]
    fn the_example_file_loads_and_its_field_replays() {
        let text = include_str!("../../../scenarios/variants/obstacles.toml");
        let s = ScenarioFile::parse(text, "obstacles.toml")
            .and_then(|f| f.into_scenario("obstacles.toml"))
            .expect("the example loads");
        let a = obstacles_of(&s).expect("draws");
        assert_eq!(a.len(), 3 + 12);
        assert_eq!(a, obstacles_of(&s).expect("draws"));
        let other = Scenario {
            seed: 1,
            ..s.clone()
        };
        assert_ne!(a, obstacles_of(&other).expect("draws"));
    }

    /// Every obstacle kind parses; an unknown field, an obstacle over the spawn box and a
    /// box the size of a hull are refused with the field named.
    #[test]
    fn obstacle_errors_name_the_field() {
        let ok = load(
            "[[obstacles]]\nbox = { centre = [50.0, 0.0], size = [5.0, 0.5] }\n\
             [[obstacles]]\ncylinder = { centre = [60.0, 0.0], radius = 1.5 }\n\
             [[obstacles]]\nwall = { from = [70.0, 0.0], to = [70.0, 10.0], thickness = 0.3 }\n",
        )
        .expect("valid");
        assert_eq!(ok.obstacles.len(), 3);
        let e =
            load("[[obstacles]]\nbox = { centre = [50.0, 0.0], size = [5.0, 0.5], spin = 1 }\n")
                .expect_err("unknown field");
        assert!(e.contains("t.toml") && e.contains("spin"), "{e}");
        let e = load("[[obstacles]]\ncylinder = { centre = [15.0, 15.0], radius = 2.0 }\n")
            .expect_err("over the spawn");
        assert!(e.contains("obstacles") && e.contains("spawn"), "{e}");
        let e = load("[[obstacles]]\nbox = { centre = [50.0, 0.0], size = [2.4, 1.4] }\n")
            .expect_err("hull-sized");
        assert!(e.contains("obstacles.box.size = 2.4"), "{e}");
        let e = load("[target]\nposition = [50.0, 0.0]\nradius = -1.0\n").expect_err("radius");
        assert!(e.contains("radius"), "{e}");
        let e = load(
            "[target]\nposition = [50.0, 0.0]\n[[obstacles]]\ncylinder = { centre = [60.0, 0.0], radius = 1.1 }\n",
        )
        .expect_err("cylinder like the target");
        assert!(e.contains("obstacles.cylinder.radius = 1.1"), "{e}");
    }
}
