//! Trace a run through obstacles: every 5 s of simulated time, how many of the robots'
//! hull detections are no tank at all (a *phantom*: its centre more than 2 m from every
//! tank's true centre, so an obstacle's or the target's returns fitted as a hull), how
//! many of those carry a name, the wrong names among real tanks (checked against ground
//! truth, which only this observer sees), the distance error and the distance to the
//! target.
//!
//! `cargo run --release -p formation-tests --example obstacle_trace -- scenarios/assault.toml 3 8000`
//! (scenario file, seed, steps). `TRACE_EVERY_TICKS=20` prints every second instead.
//! `TRACE_ROBOTS=1` adds a line per robot: where the formation it fitted stands and
//! where the target it radios is (both turned into the world frame by ground truth),
//! whom it names and its drive command: a team stopped short shows there why.

use formation_core::nalgebra::{Rotation2, Vector2};
use formation_sim::{
    run::{Observer, TickRecord, run},
    scenario_file::ScenarioFile,
};

/// A detection whose centre is farther than this from every tank's true centre is no
/// tank, m (hull fits are within 0.7 m of the truth at the ranges that matter).
const PHANTOM_M: f64 = 2.0;
/// A named detection farther than this from the named robot is a wrong name, m (the
/// summary's `wrong_names` threshold).
const WRONG_NAME_M: f64 = 1.5;

/// Counts since the last line.
#[derive(Default)]
struct Window {
    detections: u64,
    phantoms: u64,
    named_phantoms: u64,
    named_tanks: u64,
    wrong_names: u64,
}

struct Trace {
    every_ticks: u64,
    /// Print each robot's view too (`TRACE_ROBOTS=1`).
    robots: bool,
    window: Window,
    total: Window,
}

impl Observer for Trace {
    fn on_tick(&mut self, r: &TickRecord<'_>) {
        let mut w = Window::default();
        for (i, out) in r.outputs.iter().enumerate() {
            let (Some(out), Some(me)) = (out, r.poses.get(i)) else {
                continue;
            };
            let world_from_body = Rotation2::new(me.heading);
            for (d, id) in out.detections.iter().zip(&out.identities) {
                let seen = me.position() + world_from_body * d.centre_in_body;
                let nearest = r
                    .poses
                    .iter()
                    .enumerate()
                    .filter(|&(j, _)| j != i)
                    .map(|(_, p)| (p.position() - seen).norm())
                    .fold(f64::INFINITY, f64::min);
                w.detections += 1;
                if nearest > PHANTOM_M {
                    w.phantoms += 1;
                    w.named_phantoms += u64::from(id.is_some());
                } else if let Some(j) = *id {
                    w.named_tanks += 1;
                    let right = r
                        .poses
                        .get(j)
                        .is_some_and(|p| (p.position() - seen).norm() <= WRONG_NAME_M);
                    w.wrong_names += u64::from(!right);
                }
            }
        }
        for acc in [&mut self.window, &mut self.total] {
            acc.detections += w.detections;
            acc.phantoms += w.phantoms;
            acc.named_phantoms += w.named_phantoms;
            acc.named_tanks += w.named_tanks;
            acc.wrong_names += w.wrong_names;
        }
        if r.tick % self.every_ticks == 0 {
            let w = std::mem::take(&mut self.window);
            println!(
                "t={:6.1}s max_err={:6.3}S target={} detections={} phantoms={} named_phantoms={} named_tanks={} wrong_names={}",
                r.time_ns as f64 * 1e-9,
                r.errors.max_error_rel,
                r.target_distance()
                    .map_or("-".to_owned(), |d| format!("{d:.1}m")),
                w.detections,
                w.phantoms,
                w.named_phantoms,
                w.named_tanks,
                w.wrong_names
            );
            if self.robots {
                print_robots(r);
            }
        }
    }
}

/// One line per robot: its fitted formation centre and radioed target in the world frame
/// (against the true target), its names and its command.
fn print_robots(r: &TickRecord<'_>) {
    for (i, (out, me)) in r.outputs.iter().zip(r.poses).enumerate() {
        let Some(out) = out else { continue };
        let world = |p: Vector2<f64>| me.position() + Rotation2::new(me.heading) * p;
        let pose = out.formation_pose;
        let centre = pose.map(|p| world(p.centre_in_body));
        let target = pose.zip(out.broadcast.target).map(|(p, t)| {
            let at = p.to_body(Vector2::from(t.in_formation));
            (world(at), t.age_ticks)
        });
        let xy = |v: Vector2<f64>| format!("({:.1}, {:.1})", v.x, v.y);
        println!(
            "    robot {i}: formation centre {} target {} (true {}) names {:?} forward {:.2} m/s yaw {:.2} rad/s",
            centre.map_or("-".to_owned(), xy),
            target.map_or("-".to_owned(), |(t, age)| format!("{} age {age}", xy(t))),
            r.target.map_or("-".to_owned(), xy),
            out.identities,
            out.command.forward,
            out.command.yaw_rate
        );
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).map_or("scenarios/assault.toml", String::as_str);
    let mut file = ScenarioFile::parse(&std::fs::read_to_string(path)?, path)?;
    if let Some(seed) = args.get(2) {
        file.seed = Some(seed.parse()?);
    }
    if let Some(steps) = args.get(3) {
        file.steps = Some(steps.parse()?);
    }
    let scenario = file.into_scenario(path)?;
    let mut trace = Trace {
        every_ticks: std::env::var("TRACE_EVERY_TICKS")
            .ok()
            .and_then(|v| v.parse().ok())
            .filter(|&k| k > 0)
            .unwrap_or(100),
        robots: std::env::var("TRACE_ROBOTS").is_ok_and(|v| v == "1"),
        window: Window::default(),
        total: Window::default(),
    };
    let summary = run(&scenario, &mut trace)?;
    let t = &trace.total;
    println!(
        "total detections={} phantoms={} named_phantoms={} named_tanks={} wrong_names={}",
        t.detections, t.phantoms, t.named_phantoms, t.named_tanks, t.wrong_names
    );
    println!(
        "converged={} target_reached={:?} final_max_err={:.3}S contacts={} wall={:.1}s",
        summary.converged,
        summary.motion.as_ref().map(|m| m.carried_out),
        summary.final_max_error_rel,
        summary.contacts,
        summary.timing.wall_s
    );
    Ok(())
}
