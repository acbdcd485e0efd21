//! Orders to move: the formation advances along its own forward axis and turns as one
//! body, judged by ground truth (`formation_sim::motion_watch`). CI-sized versions of the
//! README's `advance` sweeps: shorter legs, fixed seeds.

use formation_core::{Formation, orientation::TurretMode, robot::Order};
use formation_sim::{
    Observer, Scenario, TickRecord, run,
    scenario::{ScheduledOrder, SpawnSpec},
};
use nalgebra::{Rotation2, Vector2};

/// `formation` forms until `form_s`, advances at 1 m/s for `straight_s`, turns 90° to the
/// left at 0.05 rad/s while advancing, and goes on 10 s.
fn advance_and_turn(formation: Formation, form_s: f64, straight_s: f64) -> Scenario {
    let mut s = Scenario::new(formation.clone());
    let order = |at_s: f64, advance: f64, patrol_rate: f64| ScheduledOrder {
        at_s,
        order: Order {
            formation: formation.clone(),
            patrol_rate,
            advance,
            approach: None,
            turret: TurretMode::Hold,
        },
    };
    let turn_s = std::f64::consts::FRAC_PI_2 / 0.05;
    let turn_at = form_s + straight_s;
    s.schedule = vec![
        order(form_s, 1.0, 0.0),
        order(turn_at, 1.0, 0.05),
        order(turn_at + turn_s, 1.0, 0.0),
    ];
    s.steps = ((turn_at + turn_s + 10.0) / s.dt).ceil() as u64;
    s
}

/// Per tick, over the robots that fitted the formation: the largest angle between two
/// robots' estimates of the formation's forward axis, in the world (by their true
/// headings), degrees.
#[derive(Default)]
struct ForwardAgreement {
    from_tick: u64,
    worst_deg: f64,
    ticks_with_three_or_more: u64,
}

impl Observer for ForwardAgreement {
    fn on_tick(&mut self, r: &TickRecord<'_>) {
        if r.tick < self.from_tick {
            return;
        }
        let world: Vec<Vector2<f64>> = r
            .outputs
            .iter()
            .zip(r.poses)
            .filter_map(|(out, pose)| {
                let fwd = out.as_ref()?.formation_pose?.forward_in_body();
                Some(Rotation2::new(pose.heading) * fwd)
            })
            .collect();
        if world.len() >= 3 {
            self.ticks_with_three_or_more += 1;
        }
        for (k, a) in world.iter().enumerate() {
            for b in &world[k + 1..] {
                let angle = a.perp(b).atan2(a.dot(b)).abs().to_degrees();
                self.worst_deg = self.worst_deg.max(angle);
            }
        }
    }
}

/// The 4-tank square, tracked tanks, noise and radio loss: ordered to advance at 60 s and
/// turn at 100 s, it keeps its shape (max error p99 below 2% of S over the motion),
/// drives the commanded path, turns 90° within 10°, with no contact; and every robot's
/// estimate of the formation's forward axis agrees with every other's within 3°
/// throughout the motion (no compass: each takes it from the shape it fits).
#[test]
fn four_tanks_advance_and_turn_as_one_body_and_agree_on_its_front() {
    for seed in [0, 1] {
        let mut s = advance_and_turn(Formation::defensive(8.0).unwrap(), 60.0, 40.0);
        s.seed = seed;
        let mut agreement = ForwardAgreement {
            from_tick: (60.0 / s.dt) as u64,
            ..Default::default()
        };
        let r = run(&s, &mut agreement).expect("a valid scenario runs");
        let m = r.motion.expect("the team was ordered to move");
        println!(
            "seed {seed}: {m:?}; forward axes agree within {:.2}°",
            agreement.worst_deg
        );
        assert_eq!(r.contacts, 0, "seed {seed}");
        assert!(m.carried_out, "seed {seed}: {m:?}");
        assert!((m.turned_deg - 90.0).abs() < 10.0, "seed {seed}: {m:?}");
        assert!(
            agreement.ticks_with_three_or_more > 0 && agreement.worst_deg < 3.0,
            "seed {seed}: forward axes {:.2}° apart",
            agreement.worst_deg
        );
    }
}

/// A team that holds still is not judged as moving, and one ordered to advance that
/// cannot (every tank but one is pinned by the spawn: here, nobody sees anybody) is not
/// reported as having carried the order out.
#[test]
fn a_team_that_cannot_see_itself_does_not_carry_out_an_order_to_advance() {
    let f = Formation::defensive(8.0).unwrap();
    let mut s = advance_and_turn(f, 1.0, 20.0);
    // Out of each other's lidar range: no fit, so no robot knows where the front is.
    s.lidar.range_max = 5.0;
    s.spawn = SpawnSpec::Poses(vec![
        [0.0, 0.0, 0.0],
        [50.0, 0.0, 0.0],
        [50.0, 50.0, 0.0],
        [0.0, 50.0, 0.0],
    ]);
    let r = run(&s, &mut formation_sim::run::NoObserver).expect("a valid scenario runs");
    let m = r.motion.expect("the team was ordered to move");
    assert!(!m.carried_out, "{m:?}");
    assert!(m.path_m < 1.0, "{m:?}");
}

/// The 16-tank grid with the large-team ranges (lidar 40 m, radio 80 m): formed by
/// 100 s, it advances and turns as one body on its sparse graph, where the common frame
/// itself must turn with it.
#[test]
fn a_16_tank_grid_advances_and_turns_as_one_body() {
    let f = Formation::grid(16, 8.0).unwrap();
    let mut s = advance_and_turn(f, 100.0, 30.0);
    s.lidar.range_max = 40.0;
    s.radio.range = Some(80.0);
    s.spawn = SpawnSpec::Box {
        min: [0.0, 0.0],
        max: [60.0, 60.0],
        clearance: 1.0,
    };
    s.seed = 1;
    let r = run(&s, &mut formation_sim::run::NoObserver).expect("a valid scenario runs");
    let m = r.motion.expect("the team was ordered to move");
    println!("{m:?}");
    assert_eq!(r.contacts, 0);
    assert!(m.carried_out, "{m:?}");
}

/// `advance_grid16` (the README's row) for seed 10, with the default odometry: its
/// gyros' biases (σ 0.002 rad/s each) turned the team 106.7° for the 90° ordered while
/// the common frame was carried by them, and 101.6° in a variant (not kept) where it was
/// carried by the constellation the robots see but kept the lead it had gained on the
/// tanks while they formed; with the frame also pulled to what each robot sees, 90.1°
/// (exact odometry: 89.9°).
#[test]
fn a_16_tank_grid_turns_as_ordered_although_each_gyro_has_its_own_bias() {
    let r = run_file("scenarios/variants/advance_grid16.toml", 10);
    let m = r.motion.expect("the team was ordered to move");
    println!("{m:?}");
    assert_eq!(r.contacts, 0);
    assert!(
        (m.turned_deg - m.commanded_turn_deg).abs() < 3.0,
        "turned {:.1}° for {:.1}°",
        m.turned_deg,
        m.commanded_turn_deg
    );
    assert!(m.carried_out, "{m:?}");
}

/// The world rotation of the team's shape (the Procrustes rotation of the formation's
/// vertices onto the true positions) at two ticks.
struct ShapeRotation {
    formation: Formation,
    at_ticks: [u64; 2],
    read: Vec<f64>,
}

impl Observer for ShapeRotation {
    fn on_tick(&mut self, r: &TickRecord<'_>) {
        if !self.at_ticks.contains(&r.tick) {
            return;
        }
        let q = self.formation.target_positions();
        let p: Vec<Vector2<f64>> = r.poses.iter().map(|p| p.position()).collect();
        let (qc, pc) = (
            q.iter().sum::<Vector2<f64>>() / q.len() as f64,
            p.iter().sum::<Vector2<f64>>() / p.len() as f64,
        );
        let (dot, cross) = q.iter().zip(&p).fold((0.0, 0.0), |(d, c), (q, p)| {
            let (a, b) = (q - qc, p - pc);
            (d + a.dot(&b), c + a.perp(&b))
        });
        self.read.push(cross.atan2(dot));
    }
}

/// A formed 16-grid holding still does not turn in the world although each robot's gyro
/// has its own bias: with the common frame carried by the gyros while still, `grid` seed 1
/// turned −4.70° between 100 s and 550 s here (their mean bias); carried by the settled
/// constellation, +0.06°.
#[test]
fn a_still_16_tank_grid_keeps_its_heading_although_each_gyro_has_its_own_bias() {
    let path = format!("{}/../scenarios/grid.toml", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).expect("the file is in the repository");
    let mut file =
        formation_sim::scenario_file::ScenarioFile::parse(&text, &path).expect("the file parses");
    file.seed = Some(1);
    let mut s = file.into_scenario(&path).expect("the file is valid");
    assert!(
        s.odometry.yaw_drift_sigma > 0.0,
        "each gyro has its own bias"
    );
    s.steps = 11_000;
    let mut watch = ShapeRotation {
        formation: s.formation.clone(),
        at_ticks: [2_000, 11_000 - 1],
        read: Vec::new(),
    };
    let r = run(&s, &mut watch).expect("a valid scenario runs");
    assert!(
        r.converged_step.is_some_and(|t| t < 2_000),
        "formed by 100 s: {r:?}"
    );
    assert!(r.converged, "{r:?}");
    let [early, late] = watch.read[..] else {
        panic!("both ticks observed: {:?}", watch.read);
    };
    let turned = (late - early + std::f64::consts::PI)
        .rem_euclid(std::f64::consts::TAU)
        .to_degrees()
        - 180.0;
    assert!(turned.abs() < 0.5, "the still grid turned {turned:.2}°");
}

/// The last tick's poses, turrets and the target (ground truth).
#[derive(Default)]
struct LastTick {
    poses: Vec<(Vector2<f64>, f64)>,
    turrets: Vec<f64>,
    target: Option<Vector2<f64>>,
}

impl Observer for LastTick {
    fn on_tick(&mut self, r: &TickRecord<'_>) {
        self.poses = r.poses.iter().map(|p| (p.position(), p.heading)).collect();
        self.turrets = r.turrets.to_vec();
        self.target = r.target;
    }
}

fn scenario_file(path: &str, seed: u64) -> Scenario {
    let path = format!("{}/../{path}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).expect("the scenario file is in the repository");
    let mut file = formation_sim::scenario_file::ScenarioFile::parse(&text, &path)
        .expect("the scenario file parses");
    file.seed = Some(seed);
    file.into_scenario(&path)
        .expect("the scenario file is valid")
}

/// `scenarios/variants/target_open.toml`: the trapezium, formed, is ordered to advance on
/// a target 135–165 m away that none of it may see yet; it finds the target with its
/// lidar, shares it by radio, and stops with its centre 25 m from the target (within 2 m)
/// and its front facing it (within 5°), held 5 s, with no contact; every turret points
/// at the target (offensive mode) within 5°.
#[test]
fn a_formation_advances_on_the_target_it_finds_and_faces_it_turrets_on_it() {
    for seed in [1, 2] {
        let s = scenario_file("scenarios/variants/target_open.toml", seed);
        let mut last = LastTick::default();
        let r = run(&s, &mut last).expect("a valid scenario runs");
        let m = r.motion.expect("the team was ordered to move");
        println!("seed {seed}: {m:?}");
        assert_eq!(r.contacts, 0, "seed {seed}");
        assert!(m.on_target && m.carried_out, "seed {seed}: {m:?}");
        let target = last.target.expect("the world has a target");
        for (i, ((p, heading), turret)) in last.poses.iter().zip(&last.turrets).enumerate() {
            let to = target - p;
            let aim = heading + turret;
            let off = (to.y.atan2(to.x) - aim)
                .sin()
                .atan2((to.y.atan2(to.x) - aim).cos());
            assert!(
                off.abs().to_degrees() < 5.0,
                "seed {seed}: robot {i}'s turret is {:.1}° off the target",
                off.to_degrees()
            );
        }
    }
}

/// A scenario file of the repository for a fixed seed, run.
fn run_file(relative: &str, seed: u64) -> formation_sim::run::RunSummary {
    run_file_with(relative, seed, |_| {})
}

/// [`run_file`] with the scenario changed by `edit` first.
fn run_file_with(
    relative: &str,
    seed: u64,
    edit: impl FnOnce(&mut formation_sim::Scenario),
) -> formation_sim::run::RunSummary {
    let path = format!("{}/../{relative}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).expect("the file is in the repository");
    let mut file =
        formation_sim::scenario_file::ScenarioFile::parse(&text, &path).expect("the file parses");
    file.seed = Some(seed);
    let mut s = file.into_scenario(&path).expect("the file is valid");
    edit(&mut s);
    run(&s, &mut formation_sim::run::NoObserver).expect("a valid scenario runs")
}

/// Exact odometry: the runs the two tests below were traced in (the failures they guard
/// against were found and fixed before odometry had errors by default).
fn exact_odometry(s: &mut formation_sim::Scenario) {
    s.odometry = formation_sim::scenario::OdometrySpec::EXACT;
}

/// The built-in `assault` for one fixed seed (1) that its sweep counts as a success: the
/// trapezium reaches the target through the obstacle field, with no contact with a tank,
/// an obstacle or the target. The sweep's rate over seeds is in the README; this guards
/// the whole chain (perception of obstacles and target, the radio, the approach, the
/// obstacle barrier) against breaking.
#[test]
fn the_assault_reaches_the_target_through_the_obstacle_field_for_a_fixed_seed() {
    let r = run_file("scenarios/assault.toml", 1);
    let m = r.motion.expect("the team was ordered to move");
    println!("{m:?}, obstacle clearance {:?}", r.min_obstacle_clearance);
    assert_eq!(r.contacts, 0);
    assert!(m.carried_out, "{m:?}");
    assert!(
        r.min_obstacle_clearance.is_some_and(|c| c > 0.1),
        "{:?}",
        r.min_obstacle_clearance
    );
}

/// Seed 7 of `assault_sparse` has two boxes across the straight line from the formed
/// team to the target. Driving straight at them, one tank was held by a box while the
/// others went on, and the run ended 860% of S out of shape, 42 m from the target;
/// steering the whole formation around what its robots see and radio
/// (`formation_core::detour`), it reaches the target holding its shape.
#[test]
fn the_formation_steers_around_obstacles_on_its_straight_path_as_one_body() {
    let r = run_file("scenarios/variants/assault_sparse.toml", 7);
    let m = r.motion.expect("the team was ordered to move");
    println!("{m:?}, obstacle clearance {:?}", r.min_obstacle_clearance);
    assert_eq!(r.contacts, 0);
    assert!(m.carried_out, "{m:?}");
    assert!(m.max_error_rel_p99 < 0.02, "{m:?}");
}

/// Seed 4 of `assault`: a tank met a cylinder with its velocity 45° off the surface's
/// normal, and the safety layer gave the closing part back turned to the right, against
/// the part that slid along it: the two cancelled, the tank stood at the cylinder for
/// good and the others went on (the run ended 10.7 S out of shape, 47 m from the
/// target). Sliding the way the rest of the velocity goes, kept from tick to tick, it
/// passes and the team reaches the target.
#[test]
fn a_tank_meeting_an_obstacle_at_an_angle_slides_around_it_and_the_team_reaches_the_target() {
    let r = run_file("scenarios/assault.toml", 4);
    let m = r.motion.expect("the team was ordered to move");
    println!("{m:?}, obstacle clearance {:?}", r.min_obstacle_clearance);
    assert_eq!(r.contacts, 0);
    assert!(m.carried_out, "{m:?}");
}

/// Seed 10 of `assault`: a box and a cylinder stand on the line of sight from where the
/// team forms to the target, so no robot sees it (by ground truth, every tank's line to
/// it crosses both). A team that knew of no target held still for good; searching, it
/// finds the target and reaches it.
#[test]
fn a_team_that_cannot_see_the_target_from_where_it_formed_searches_and_reaches_it() {
    let r = run_file("scenarios/assault.toml", 10);
    let m = r.motion.expect("the team was ordered to move");
    println!("{m:?}");
    assert_eq!(r.contacts, 0);
    assert!(m.carried_out, "{m:?}");
}

/// Seed 840 of `assault_sparse`: a box came inside the formation, two tanks passed it on
/// one side and two on the other, and each then named only its partner. One named
/// neighbour fits no formation, and only a robot that named no one steered by the
/// formation it last fitted, so all four stopped by the box for good, 98 m short of the
/// target. Steering by the dead-reckoned formation whenever it fits none, the team
/// passes the box, re-forms and reaches the target.
#[test]
fn a_team_split_by_an_obstacle_between_its_tanks_goes_on_and_reaches_the_target() {
    let r = run_file_with(
        "scenarios/variants/assault_sparse.toml",
        840,
        exact_odometry,
    );
    let m = r.motion.expect("the team was ordered to move");
    println!("{m:?}, obstacle clearance {:?}", r.min_obstacle_clearance);
    assert_eq!(r.contacts, 0);
    assert!(m.carried_out, "{m:?}");
}

/// Seed 203 of `assault_sparse`: one robot took a cylinder for the target once (at 3.3 s)
/// and no robot saw the real one for minutes; the robots passed that remembered
/// estimate around by radio, and a report kept from an earlier tick (the
/// peer's newer ones lost) passed for younger than it was and was read through the
/// formation's pose of the tick it was used, not of the tick it was sent; as the
/// formation turned toward the target, the target turned with it, and the team chased it
/// in circles for 190 s and ended 33 m short. Taking only the reports sent last tick,
/// the remembered target stays where it was and the team reaches it.
#[test]
fn a_remembered_target_stays_put_while_the_formation_turns_toward_it() {
    let r = run_file_with(
        "scenarios/variants/assault_sparse.toml",
        203,
        exact_odometry,
    );
    let m = r.motion.expect("the team was ordered to move");
    println!("{m:?}");
    assert_eq!(r.contacts, 0);
    assert!(m.carried_out, "{m:?}");
}
