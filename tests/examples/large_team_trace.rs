//! Trace a large-team run: every 5 s of simulated time, the distance error, how far the
//! robots' common frames disagree in the world, and how many detections carry a wrong
//! name (checked against ground truth, which only this observer sees).
//!
//! `cargo run --release -p formation-tests --example large_team_trace -- scenarios/ring.toml 16 1 6000`
//! (scenario file, robots, seed, steps). With `TRACE_NAMES=1` it also prints every wrong
//! name as it appears or goes; `TRACE_EVERY_TICKS=20` prints every second instead.
//! `parts` lists the sizes of the groups the team stands in, robots closer than
//! `TRACE_LINK_M` (default 20 m) to one another being one group: a team that gathered in
//! parts shows there. `TRACE_WORST=k` lists the k edges farthest from their length and
//! the wrong names at their ends; `TRACE_POSES=path` writes, at each line, `path.<tick>`
//! with `id x y heading qx qy cx cy` per robot (its pose, its vertex, and the formation
//! centre it fitted, in the world; NaN when it fitted none). `TRACE_ROBOT=i` prints, every
//! tick, what robot i sees (hulls, the nearest one's range), names, keeps (a common frame,
//! a fitted formation) and commands, and how far the nearest robot truly stands.

use formation_core::nalgebra::{Rotation2, Vector2};
use formation_sim::{
    run::{Observer, TickRecord, run},
    scenario_file::ScenarioFile,
};

/// The robot whose true centre is nearest to `at` (world frame).
fn nearest_robot(poses: &[formation_sim::world::Pose2D], at: Vector2<f64>) -> usize {
    (0..poses.len())
        .min_by(|&a, &b| {
            (poses[a].position() - at)
                .norm()
                .total_cmp(&(poses[b].position() - at).norm())
        })
        .unwrap_or(0)
}

/// `names`: print every change of the name robot i gives robot j (set by `TRACE_NAMES=1`);
/// `last`: the name each (observer, truth) pair had last tick.
struct Trace {
    names: bool,
    /// Print the figures every this many ticks (`TRACE_EVERY_TICKS`, default 100: 5 s).
    every_ticks: u64,
    last: std::collections::BTreeMap<(usize, usize), Option<usize>>,
    /// Robots closer than this are in one part of the team, m (`TRACE_LINK_M`).
    link_m: f64,
    /// Print this many of the worst edges at each line (`TRACE_WORST`, default 0).
    worst: usize,
    /// Write `id x y heading qx qy cx cy` per robot to `path.<tick>` at each line
    /// (`TRACE_POSES=path`).
    poses_to: Option<std::path::PathBuf>,
    /// Print this robot's view every tick (`TRACE_ROBOT`).
    robot: Option<usize>,
}

/// How many robots each group (see [`part_labels`]) holds, by label.
fn part_sizes(labels: &[usize]) -> std::collections::BTreeMap<usize, usize> {
    let mut sizes = std::collections::BTreeMap::new();
    for &l in labels {
        *sizes.entry(l).or_default() += 1;
    }
    sizes
}

/// The group sizes, largest first.
fn parts(sizes: &std::collections::BTreeMap<usize, usize>) -> Vec<usize> {
    let mut sizes: Vec<usize> = sizes.values().copied().collect();
    sizes.sort_unstable_by(|a, b| b.cmp(a));
    sizes
}

/// Each robot's group (robots closer than `link` to one another, m, are one group), as
/// the index of one robot of it.
fn part_labels(poses: &[formation_sim::world::Pose2D], link: f64) -> Vec<usize> {
    let mut part: Vec<usize> = (0..poses.len()).collect();
    fn root(part: &mut [usize], mut i: usize) -> usize {
        while part[i] != i {
            part[i] = part[part[i]];
            i = part[i];
        }
        i
    }
    for i in 0..poses.len() {
        for j in i + 1..poses.len() {
            if (poses[i].position() - poses[j].position()).norm() < link {
                let (a, b) = (root(&mut part, i), root(&mut part, j));
                part[a] = b;
            }
        }
    }
    (0..poses.len()).map(|i| root(&mut part, i)).collect()
}

/// For every two parts of at least 3 robots that see each other: how far apart their
/// consensus stands (the mean of p_i − R_i q_i per part, world frame, R_i the robot's own
/// common frame, in S), and how the robots of each side see the other: observers, hulls
/// seen, named right, named wrong, and how many of those right names the seen robot
/// returns (its report names the observer).
fn across_parts(
    r: &TickRecord<'_>,
    labels: &[usize],
    sizes: &std::collections::BTreeMap<usize, usize>,
) {
    let count = |l: usize| sizes.get(&l).copied().unwrap_or(0);
    let q = r.formation.target_positions();
    let scale = r.formation.scale();
    let mut offset_sum = std::collections::BTreeMap::<usize, (Vector2<f64>, usize)>::new();
    for (i, out) in r.outputs.iter().enumerate() {
        let (Some(out), Some(q_i)) = (out, q.get(i)) else {
            continue;
        };
        let Some(w) = out.broadcast.frame_in_body else {
            continue;
        };
        let w = Rotation2::new(r.poses[i].heading) * Vector2::new(w[0], w[1]);
        let rot = Rotation2::new(w.y.atan2(w.x));
        let e = offset_sum.entry(labels[i]).or_insert((Vector2::zeros(), 0));
        e.0 += r.poses[i].position() - rot * q_i;
        e.1 += 1;
    }
    // (observer's part, seen part) -> [observers, seen, right, wrong, returned]
    let mut seen = std::collections::BTreeMap::<(usize, usize), [usize; 5]>::new();
    let mut observers = std::collections::BTreeSet::<(usize, usize, usize)>::new();
    for (i, out) in r.outputs.iter().enumerate() {
        let Some(out) = out else { continue };
        let to_world = Rotation2::new(r.poses[i].heading);
        for (d, id) in out.detections.iter().zip(&out.identities) {
            let at = r.poses[i].position() + to_world * d.centre_in_body;
            let t = nearest_robot(r.poses, at);
            let (a, b) = (labels[i], labels[t]);
            if a == b || count(a) < 3 || count(b) < 3 {
                continue;
            }
            let e = seen.entry((a, b)).or_default();
            if observers.insert((a, b, i)) {
                e[0] += 1;
            }
            e[1] += 1;
            match id {
                Some(id) if *id == t => {
                    e[2] += 1;
                    let returned = r.outputs[t]
                        .as_ref()
                        .is_some_and(|o| o.broadcast.identities.contains(&Some(i)));
                    if returned {
                        e[4] += 1;
                    }
                }
                Some(_) => e[3] += 1,
                None => {}
            }
        }
    }
    for (&(a, b), e) in &seen {
        let mean = |l: usize| offset_sum.get(&l).map(|(s, n)| s / *n as f64);
        let gap = mean(a)
            .zip(mean(b))
            .map_or(f64::NAN, |(x, y)| (x - y).norm() / scale);
        println!(
            "    part of {} sees part of {}: consensus {gap:.2} S apart; {} observers, {} hulls seen, {} named right ({} named back), {} wrong",
            count(a),
            count(b),
            e[0],
            e[1],
            e[2],
            e[4],
            e[3]
        );
    }
}

impl Trace {
    /// Per observer, the name it gives each robot it detects (nearest hull by ground truth).
    fn name_changes(&mut self, r: &TickRecord<'_>) {
        let mut now = std::collections::BTreeMap::new();
        for (i, out) in r.outputs.iter().enumerate() {
            let Some(out) = out else { continue };
            let pose = &r.poses[i];
            let to_world = Rotation2::new(pose.heading);
            for (d, id) in out.detections.iter().zip(&out.identities) {
                let at = pose.position() + to_world * d.centre_in_body;
                let truth = nearest_robot(r.poses, at);
                now.insert((i, truth), *id);
            }
        }
        for (&(i, j), id) in &now {
            let before = self.last.get(&(i, j)).copied().flatten();
            if *id != before && (id.is_some_and(|x| x != j) || before.is_some_and(|x| x != j)) {
                println!(
                    "  tick {} robot {i} sees {j} at {:.1} m: {before:?} -> {id:?}",
                    r.tick,
                    (r.poses[i].position() - r.poses[j].position()).norm()
                );
            }
        }
        self.last = now;
    }
}

impl Observer for Trace {
    fn on_tick(&mut self, r: &TickRecord<'_>) {
        if self.names {
            self.name_changes(r);
        }
        if let Some(i) = self.robot {
            one_robot(r, i);
        }
        if r.tick % self.every_ticks != 0 {
            return;
        }
        let (mut wrong, mut unnamed, mut named) = (0, 0, 0);
        let mut range_errors: Vec<f64> = Vec::new();
        let mut angles = Vec::new();
        for (i, out) in r.outputs.iter().enumerate() {
            let Some(out) = out else { continue };
            let pose = &r.poses[i];
            let to_world = Rotation2::new(pose.heading);
            for (d, id) in out.detections.iter().zip(&out.identities) {
                let at = pose.position() + to_world * d.centre_in_body;
                let truth = nearest_robot(r.poses, at);
                range_errors.push((r.poses[truth].position() - at).norm());
                match id {
                    Some(id) if *id == truth => named += 1,
                    Some(_) => wrong += 1,
                    None => unnamed += 1,
                }
            }
            if let Some(w) = out.broadcast.frame_in_body {
                let w = to_world * Vector2::new(w[0], w[1]);
                angles.push(w.y.atan2(w.x));
            }
        }
        let spread = angles
            .iter()
            .map(|a| {
                angles
                    .iter()
                    .map(|b| formation_sim::world::wrap_angle(a - b).abs())
                    .fold(0.0, f64::max)
            })
            .fold(0.0, f64::max);
        range_errors.sort_by(f64::total_cmp);
        let centre_p50 = range_errors
            .get(range_errors.len() / 2)
            .copied()
            .unwrap_or(0.0);
        let centre_p90 = range_errors
            .get(range_errors.len() * 9 / 10)
            .copied()
            .unwrap_or(0.0);
        let labels = part_labels(r.poses, self.link_m);
        let sizes = part_sizes(&labels);
        let fastest = r
            .outputs
            .iter()
            .flatten()
            .map(|o| o.velocity_in_body[0].hypot(o.velocity_in_body[1]))
            .fold(0.0, f64::max);
        println!(
            "t={:6.1}s v_max={fastest:.3}m/s centre_err p50={centre_p50:.3} p90={centre_p90:.3}m max_err={:.3}S rms={:.3}S frame_spread={:.1}deg named={} wrong={} unnamed={} clearance={:.2} parts={:?}",
            r.time_ns as f64 * 1e-9,
            r.errors.max_error_rel,
            r.errors.rms_error_rel,
            spread.to_degrees(),
            named,
            wrong,
            unnamed,
            r.clearance,
            parts(&sizes)
        );
        across_parts(r, &labels, &sizes);
        loners(r, &labels, &sizes);
        worst_edges(r, self.worst);
        if let Some(path) = &self.poses_to {
            let lines: String = (0..r.poses.len())
                .map(|i| {
                    let q = r.formation.target_position(i).unwrap_or_default();
                    let p = &r.poses[i];
                    // The formation centre robot i fitted, in the world (NaN: none).
                    let c = r.outputs[i]
                        .as_ref()
                        .and_then(|o| o.formation_pose)
                        .map_or(Vector2::new(f64::NAN, f64::NAN), |f| {
                            p.position() + Rotation2::new(p.heading) * f.centre_in_body
                        });
                    format!(
                        "{i} {} {} {} {} {} {} {}\n",
                        p.x, p.y, p.heading, q.x, q.y, c.x, c.y
                    )
                })
                .collect();
            let path = path.with_extension(format!("{}", r.tick));
            if let Err(e) = std::fs::write(&path, lines) {
                eprintln!("TRACE_POSES: cannot write {}: {e}", path.display());
            }
        }
    }
}

/// The `k` edges farthest from their length (`TRACE_WORST=k`), with each end's wrong
/// names: where a shape that will not converge is out of shape, and whether names are why.
/// Judged on the commanded formation: after a destruction, edges to wrecks show too.
fn worst_edges(r: &TickRecord<'_>, k: usize) {
    let s = r.formation.scale();
    let mut errors: Vec<(f64, usize, usize)> = r
        .formation
        .edges()
        .iter()
        .map(|&(i, j)| {
            let d = (r.poses[i].position() - r.poses[j].position()).norm();
            ((d - r.formation.target_distance(i, j)) / s, i, j)
        })
        .collect();
    errors.sort_by(|a, b| b.0.abs().total_cmp(&a.0.abs()));
    for &(e, i, j) in errors.iter().take(k) {
        let wrong = |me: usize| -> Vec<(usize, usize)> {
            let Some(out) = &r.outputs[me] else {
                return Vec::new();
            };
            let pose = &r.poses[me];
            let to_world = Rotation2::new(pose.heading);
            out.detections
                .iter()
                .zip(&out.identities)
                .filter_map(|(d, id)| {
                    let truth =
                        nearest_robot(r.poses, pose.position() + to_world * d.centre_in_body);
                    id.filter(|id| *id != truth).map(|id| (truth, id))
                })
                .collect()
        };
        println!(
            "    edge {i}-{j}: {e:+.3} S; {i} names (truth, as) {:?} wrongly, {j} {:?}",
            wrong(i),
            wrong(j)
        );
    }
}

/// How far the robot nearest robot i truly stands, m.
fn nearest_other(poses: &[formation_sim::world::Pose2D], i: usize) -> f64 {
    (0..poses.len())
        .filter(|&j| j != i)
        .map(|j| (poses[j].position() - poses[i].position()).norm())
        .fold(f64::INFINITY, f64::min)
}

/// Robot i's view this tick, on one line.
fn one_robot(r: &TickRecord<'_>, i: usize) {
    let Some(Some(out)) = r.outputs.get(i) else {
        return;
    };
    let nearest_seen = out
        .detections
        .iter()
        .map(|d| d.centre_in_body.norm())
        .fold(f64::INFINITY, f64::min);
    let nearest = nearest_other(r.poses, i);
    println!(
        "  robot {i} tick {}: sees {} (nearest {nearest_seen:.1} m), names {}, frame {}, fitted {}, commands {:.3} m/s; nearest robot {nearest:.1} m",
        r.tick,
        out.detections.len(),
        out.identities.iter().flatten().count(),
        out.broadcast.frame_in_body.is_some(),
        out.formation_pose.is_some(),
        out.velocity_in_body[0].hypot(out.velocity_in_body[1]),
    );
}

/// Each robot alone in its part: how far the nearest robot is, what it sees and names,
/// and the speed it commands (a loner that commands nothing stays alone).
fn loners(r: &TickRecord<'_>, labels: &[usize], sizes: &std::collections::BTreeMap<usize, usize>) {
    for (i, out) in r.outputs.iter().enumerate() {
        if sizes.get(&labels[i]) != Some(&1) {
            continue;
        }
        let Some(out) = out else { continue };
        let nearest = nearest_other(r.poses, i);
        let named = out.identities.iter().flatten().count();
        println!(
            "    loner {i}: nearest robot {nearest:.1} m; sees {} hulls, names {named}; commands {:.3} m/s",
            out.detections.len(),
            out.velocity_in_body[0].hypot(out.velocity_in_body[1]),
        );
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).map_or("scenarios/ring.toml", String::as_str);
    let mut file = ScenarioFile::parse(&std::fs::read_to_string(path)?, path)?;
    if let Some(n) = args.get(2) {
        let n: usize = n.parse()?;
        let before = file.formation.build()?.len();
        file.formation.robots = Some(n);
        if let formation_sim::scenario::SpawnSpec::Box { min, max, .. } = &mut file.spawn {
            let grow = (n as f64 / before as f64).sqrt().max(1.0);
            max[0] = min[0] + (max[0] - min[0]) * grow;
            max[1] = min[1] + (max[1] - min[1]) * grow;
        }
    }
    if let Some(seed) = args.get(3) {
        file.seed = Some(seed.parse()?);
    }
    if let Some(steps) = args.get(4) {
        file.steps = Some(steps.parse()?);
    }
    let scenario = file.into_scenario(path)?;
    let summary = run(
        &scenario,
        &mut Trace {
            names: std::env::var_os("TRACE_NAMES").is_some(),
            every_ticks: std::env::var("TRACE_EVERY_TICKS")
                .ok()
                .and_then(|v| v.parse().ok())
                .filter(|&k| k > 0)
                .unwrap_or(100),
            last: Default::default(),
            poses_to: std::env::var_os("TRACE_POSES").map(Into::into),
            robot: std::env::var("TRACE_ROBOT")
                .ok()
                .and_then(|v| v.parse().ok()),
            worst: std::env::var("TRACE_WORST")
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or(0),
            link_m: std::env::var("TRACE_LINK_M")
                .ok()
                .and_then(|v| v.parse().ok())
                .filter(|&m: &f64| m > 0.0)
                .unwrap_or(20.0),
        },
    )?;
    println!(
        "converged={} step={:?} final_max_err={:.3}S shape={:.3}S contacts={} resamples={} wall={:.1}s",
        summary.converged,
        summary.converged_step,
        summary.final_max_error_rel,
        summary.shape_error_rel,
        summary.contacts,
        summary.spawn_resamples,
        summary.timing.wall_s
    );
    Ok(())
}
