//! `formation bench`: cost per robot-step, simulated robot-seconds per wall-second, rays
//! per second and actor round trip for 4 to 1024 robots (360 beams, noise on), one core
//! per run. Medians of `repeat` runs. 4 robots: the `defensive` square as built in;
//! 16 and more: the ring family with the large-team ranges (lidar 40 m, radio 80 m) at
//! the source's density (a box of side 15·√N m).

use formation_core::Formation;
use formation_sim::{Scenario, run::NoObserver, scenario::SpawnSpec};

/// (robots, ticks) measured.
const SIZES: [(usize, u64); 5] = [(4, 4000), (16, 1000), (64, 250), (256, 60), (1024, 15)];

/// Run the benchmark and print a table.
/// With `pin`, every run's threads share one core (as `formation run` does by default).
pub fn bench(repeat: usize, pin: bool) -> anyhow::Result<()> {
    if pin {
        formation_sim::actor::pin_current_thread(0);
    }
    println!(
        "robots  ticks  wall_s(med)  robot_steps/s  us/robot_step  robot_s/wall_s  rays/s      round_trip_us  lidar_s  peak_rss_mb"
    );
    let mut per_step = Vec::new();
    for (n, ticks) in SIZES {
        let formation = if n == 4 {
            Formation::defensive(8.0)?
        } else {
            Formation::ring(n, 8.0)?
        };
        let mut s = Scenario::new(formation);
        s.steps = ticks;
        if n > 4 {
            s.lidar.range_max = 40.0;
            s.radio.range = Some(80.0);
        }
        let side = 30.0 * (n as f64 / 4.0).sqrt();
        s.spawn = SpawnSpec::Box {
            min: [0.0, 0.0],
            max: [side, side],
            clearance: 1.0,
        };
        let mut runs = Vec::with_capacity(repeat);
        for k in 0..repeat {
            s.seed = k as u64;
            runs.push(formation_sim::run(&s, &mut NoObserver)?);
        }
        runs.sort_by(|a, b| a.timing.wall_s.total_cmp(&b.timing.wall_s));
        let r = &runs[runs.len() / 2];
        let robot_steps = (n as u64 * r.steps) as f64;
        let us = r.timing.wall_s * 1e6 / robot_steps;
        per_step.push(us);
        println!(
            "{n:>6}  {:>5}  {:>11.3}  {:>13.0}  {:>13.2}  {:>14.0}  {:>10.3e}  {:>13.1}  {:>7.3}  {:>11}",
            r.steps,
            r.timing.wall_s,
            robot_steps / r.timing.wall_s,
            us,
            robot_steps * s.dt / r.timing.wall_s,
            r.rays_cast as f64 / r.timing.wall_s,
            r.timing.actor_round_trip_us,
            r.timing.lidar_s,
            peak_rss_mb().map_or_else(|| "?".to_owned(), |mb| format!("{mb:.0}"))
        );
    }
    if let [_, sixteen, sixty_four, two_fifty_six, ..] = per_step[..] {
        println!(
            "cost per robot-step vs 16 robots: 64 robots {:.2}×, 256 robots {:.2}× (1.00: each robot's work independent of the team size)",
            sixty_four / sixteen,
            two_fifty_six / sixteen
        );
    }
    Ok(())
}

/// The process's peak resident set so far, MB (Linux `VmHWM`; None elsewhere).
fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}
