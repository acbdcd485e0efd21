//! `formation bench`: cost per robot-step, rays per second and actor round trip for
//! 4, 16 and 64 robots (360 beams, noise on). Medians of `repeat` runs.

use formation_core::Formation;
use formation_sim::{Scenario, run::NoObserver, scenario::SpawnSpec};

/// (robots, ticks) measured.
const SIZES: [(usize, u64); 3] = [(4, 4000), (16, 1000), (64, 250)];

/// Run the benchmark and print a table.
/// With `pin`, every run's threads share one core (as `formation run` does by default).
pub fn bench(repeat: usize, pin: bool) -> anyhow::Result<()> {
    if pin {
        formation_sim::actor::pin_current_thread(0);
    }
    println!(
        "robots  ticks  wall_s(med)  robot_steps/s  us/robot_step  rays/s      round_trip_us  lidar_s"
    );
    let mut per_step = Vec::new();
    for (n, ticks) in SIZES {
        let formation = if n == 4 {
            Formation::defensive(8.0)?
        } else {
            Formation::regular_polygon(n, 8.0)?
        };
        let mut s = Scenario::new(formation);
        s.steps = ticks;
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
            "{n:>6}  {:>5}  {:>11.3}  {:>13.0}  {:>13.2}  {:>10.3e}  {:>13.1}  {:>7.3}",
            r.steps,
            r.timing.wall_s,
            robot_steps / r.timing.wall_s,
            us,
            r.rays_cast as f64 / r.timing.wall_s,
            r.timing.actor_round_trip_us,
            r.timing.lidar_s
        );
    }
    if let [_, sixteen, sixty_four] = per_step[..] {
        println!(
            "cost per robot-step, 64 vs 16 robots: {:.2}× (1.00: total cost linear in robots; 4.00: per-robot cost linear)",
            sixty_four / sixteen
        );
    }
    Ok(())
}
