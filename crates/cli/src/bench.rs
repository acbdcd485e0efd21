//! `formation bench`: where a tick's time goes and how far that is from what the machine
//! allows.
//!
//! 1. Sizes: cost per robot-step, simulated robot-seconds per wall-second, rays per
//!    second and actor round trip for 4 to 1024 robots (360 beams, noise on), one core
//!    per run, medians of `repeat` runs; then the same runs broken down by phase. 4
//!    robots: the `defensive` square as built in; 16 and more: the ring family with the
//!    large-team ranges (lidar 40 m, radio 80 m) at the source's density (a box of side
//!    15·√N m).
//! 2. The paper's run (`formation run defensive --seed 1 --steps 4000` with its MCAP log),
//!    broken down by phase, with the logger thread's own work, against the floor
//!    measured in this binary: the same lockstep exchange with robots that do nothing,
//!    plus parry's ray casts alone for the rays the run cast.
//!
//! 3. Transports: the same runs with the robots as threads and as `formation robot`
//!    processes over Zenoh (`--transport zenoh`), plain robots in both: the cost of a
//!    tick's exchange on each.
//!
//! Robots of parts 1 and 2 are [`formation_sim::profile`]'s profiled robots, which time their own stages
//! (a clock read per stage, a few hundred ns per robot-step) and decide exactly as the
//! plain ones do.

use formation_core::Formation;
use formation_sim::profile::{self, StageTimes};
use formation_sim::{RunSummary, Scenario, log::LogStats, scenario::SpawnSpec};

/// (robots, ticks) measured.
const SIZES: [(usize, u64); 5] = [(4, 4000), (16, 1000), (64, 250), (256, 60), (1024, 15)];

/// One profiled run.
struct Measured {
    summary: RunSummary,
    stages: StageTimes,
    log: Option<LogStats>,
    /// Wall time including finishing the log, s.
    wall_s: f64,
}

/// Run `s` once with profiled robots, logging to `log` if given, on a thread of its own
/// (as `formation run` does: the logger thread is started first, free to use any core,
/// then with `pin` the run's thread and the robot threads it spawns share core 0).
fn measure(s: &Scenario, log: Option<&std::path::Path>, pin: bool) -> anyhow::Result<Measured> {
    std::thread::scope(|scope| {
        scope
            .spawn(|| measure_here(s, log, pin))
            .join()
            .map_err(|_| anyhow::anyhow!("a benchmark run panicked"))?
    })
}

fn measure_here(
    s: &Scenario,
    log: Option<&std::path::Path>,
    pin: bool,
) -> anyhow::Result<Measured> {
    let started = std::time::Instant::now();
    let (controllers, stages) = profile::profiled_controllers(s)?;
    let never = std::sync::atomic::AtomicBool::new(false);
    let (summary, log) = match log {
        Some(path) => {
            let mut logger = formation_sim::log::McapLogger::create(path, s)?;
            if pin {
                formation_sim::actor::pin_current_thread(0);
            }
            let summary = formation_sim::run::run_with(s, &mut logger, &never, Some(controllers));
            let (_, stats) = logger.finish_with_stats()?;
            (summary?, Some(stats))
        }
        None => (
            {
                if pin {
                    formation_sim::actor::pin_current_thread(0);
                }
                formation_sim::run::run_with(
                    s,
                    &mut formation_sim::run::NoObserver,
                    &never,
                    Some(controllers),
                )?
            },
            None,
        ),
    };
    let wall_s = started.elapsed().as_secs_f64();
    let stages = *stages.lock().unwrap_or_else(|p| p.into_inner());
    Ok(Measured {
        summary,
        stages,
        log,
        wall_s,
    })
}

/// How the runs whose median is taken differ.
#[derive(Clone, Copy)]
enum Seeds {
    /// The scenario's seed every time (one run, timed `repeat` times).
    Same,
    /// Seeds `s.seed`, `s.seed + 1`, …
    Successive,
}

/// `repeat` runs of `s`, the median by wall time.
fn median_of(
    s: &Scenario,
    repeat: usize,
    seeds: Seeds,
    log: Option<&std::path::Path>,
    pin: bool,
) -> anyhow::Result<Measured> {
    let mut runs = Vec::with_capacity(repeat);
    let mut s = s.clone();
    let first = s.seed;
    for k in 0..repeat {
        if let Seeds::Successive = seeds {
            s.seed = first + k as u64;
        }
        runs.push(measure(&s, log, pin)?);
    }
    runs.sort_by(|a, b| a.wall_s.total_cmp(&b.wall_s));
    Ok(runs.swap_remove(runs.len() / 2))
}

/// The scenario of one size.
fn sized(n: usize, ticks: u64) -> anyhow::Result<Scenario> {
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
    Ok(s)
}

/// A run's phases, µs per `per` (ticks or robot-steps): the columns of the breakdown.
fn phases(m: &Measured, per: f64) -> Vec<(&'static str, f64)> {
    let t = &m.summary.timing;
    let us = |s: f64| s * 1e6 / per;
    let st = &m.stages;
    let robots = st.total().as_secs_f64();
    let accounted = t.lidar_s + t.radio_s + t.exchange_s + t.metrics_s + t.observer_s + t.physics_s;
    vec![
        ("lidar", us(t.lidar_s)),
        ("physics", us(t.physics_s)),
        ("perception", us(st.perception.as_secs_f64())),
        ("association", us(st.association.as_secs_f64())),
        ("law", us(st.law.as_secs_f64())),
        ("robot_radio", us(st.radio.as_secs_f64())),
        ("exchange", us((t.exchange_s - robots).max(0.0))),
        ("sim_radio", us(t.radio_s)),
        ("metrics", us(t.metrics_s)),
        ("log_encode", us(t.observer_s)),
        ("other", us((t.wall_s - accounted).max(0.0))),
    ]
}

/// Run the benchmark and print its tables.
/// With `pin`, every run's threads share one core (as `formation run` does by default);
/// a logger thread is started before pinning, so it may use another core, as in a run.
pub fn bench(repeat: usize, pin: bool) -> anyhow::Result<()> {
    paper_run(repeat, pin)?;
    println!();
    sizes(repeat, pin)?;
    println!();
    transports(repeat, pin)
}

/// Part 3: threads against processes over Zenoh, on the paper's run and a 16-ring.
fn transports(repeat: usize, pin: bool) -> anyhow::Result<()> {
    println!(
        "transports: medians of {repeat} runs, no log; round trip = send to last answer, robots' work included"
    );
    println!(
        "scenario                 robots  ticks  transport  wall_s  round_trip_us/tick  vs_threads"
    );
    for (name, s) in [
        ("defensive (paper run)", paper_scenario()?),
        ("ring", sized(16, 1000)?),
    ] {
        let mut threads_us = f64::NAN;
        for zenoh in [false, true] {
            let mut runs = Vec::with_capacity(repeat);
            for _ in 0..repeat {
                runs.push(std::thread::scope(|scope| {
                    scope
                        .spawn(|| transport_run(&s, zenoh, pin))
                        .join()
                        .map_err(|_| anyhow::anyhow!("a transport run panicked"))?
                })?);
            }
            runs.sort_by(|a, b| a.timing.wall_s.total_cmp(&b.timing.wall_s));
            let r = &runs[runs.len() / 2];
            let us = r.timing.actor_round_trip_us;
            if !zenoh {
                threads_us = us;
            }
            println!(
                "{name:<24} {:>6}  {:>5}  {:>9}  {:>6.3}  {us:>18.1}  {:>9.2}x",
                r.robots,
                r.steps,
                if zenoh { "zenoh" } else { "threads" },
                r.timing.wall_s,
                us / threads_us
            );
        }
    }
    Ok(())
}

/// One run of `s` with plain robots as threads, or as processes over Zenoh.
fn transport_run(s: &Scenario, zenoh: bool, pin: bool) -> anyhow::Result<RunSummary> {
    if pin {
        formation_sim::actor::pin_current_thread(0);
    }
    let never = std::sync::atomic::AtomicBool::new(false);
    let observer = &mut formation_sim::run::NoObserver;
    if !zenoh {
        return Ok(formation_sim::run::run_with(s, observer, &never, None)?);
    }
    let configs = (0..s.formation.len())
        .map(|id| formation_sim::run::robot_config(s, id))
        .collect();
    let options = formation_zenoh::world::WorldOptions {
        listen: formation_zenoh::world::free_loopback_endpoint()?,
        spawn: (0..s.formation.len()).collect(),
        program: std::env::current_exe()?,
        connect_timeout: std::time::Duration::from_secs(60),
        period_s: s.dt,
    };
    let team = formation_zenoh::world::ZenohTeam::start(configs, &options)?;
    Ok(formation_sim::run::run_on(
        s,
        observer,
        &never,
        Box::new(team),
    )?)
}

/// The paper's run: `formation run defensive --seed 1 --steps 4000`.
fn paper_scenario() -> anyhow::Result<Scenario> {
    let (_, text) = crate::scenarios::BUILTINS
        .iter()
        .find(|(name, _)| *name == "defensive")
        .ok_or_else(|| anyhow::anyhow!("no built-in defensive scenario"))?;
    let mut file = formation_sim::scenario_file::ScenarioFile::parse(text, "defensive")?;
    file.seed = Some(1);
    file.steps = Some(4000);
    Ok(file.into_scenario("defensive")?)
}

/// Part 1: the size table and its breakdown.
fn sizes(repeat: usize, pin: bool) -> anyhow::Result<()> {
    println!(
        "sizes: medians of {repeat} runs (seeds 0..{repeat}), 360 beams, noise on, no log, one core"
    );
    println!(
        "robots  ticks  wall_s(med)  robot_steps/s  us/robot_step  ticks_only  robot_s/wall_s  rays/s      round_trip_us  lidar_s  peak_rss_mb"
    );
    let mut per_step = Vec::new();
    let mut per_step_ticks = Vec::new();
    let mut breakdowns = Vec::new();
    for (n, ticks) in SIZES {
        let s = sized(n, ticks)?;
        let m = median_of(&s, repeat, Seeds::Successive, None, pin)?;
        let r = &m.summary;
        let robot_steps = (n as u64 * r.steps) as f64;
        let us = r.timing.wall_s * 1e6 / robot_steps;
        per_step.push(us);
        let t = &r.timing;
        let ticks_s =
            t.lidar_s + t.radio_s + t.exchange_s + t.metrics_s + t.observer_s + t.physics_s;
        let us_ticks = ticks_s * 1e6 / robot_steps;
        per_step_ticks.push(us_ticks);
        println!(
            "{n:>6}  {:>5}  {:>11.3}  {:>13.0}  {:>13.2}  {:>10.2}  {:>14.0}  {:>10.3e}  {:>13.1}  {:>7.3}  {:>11}",
            r.steps,
            r.timing.wall_s,
            robot_steps / r.timing.wall_s,
            us,
            us_ticks,
            robot_steps * s.dt / r.timing.wall_s,
            r.rays_cast as f64 / r.timing.wall_s,
            r.timing.actor_round_trip_us,
            r.timing.lidar_s,
            peak_rss_mb().map_or_else(|| "?".to_owned(), |mb| format!("{mb:.0}"))
        );
        breakdowns.push((n, phases(&m, robot_steps)));
    }
    for (what, figures) in [("whole run", &per_step), ("ticks only", &per_step_ticks)] {
        if let [_, sixteen, sixty_four, two_fifty_six, ..] = figures[..] {
            println!(
                "cost per robot-step vs 16 robots ({what}): 64 robots {:.2}×, 256 robots {:.2}× (1.00: each robot's work independent of the team size)",
                sixty_four / sixteen,
                two_fifty_six / sixteen
            );
        }
    }
    println!(
        "ticks_only: the tick loop alone (lidar, radio, exchange with the robots' work, metrics, observers, physics), without the run's setup (spawn, threads) and final summary (the label-free shape error)"
    );
    println!();
    println!("the same runs by phase, us per robot-step");
    print_breakdown(&breakdowns);
    Ok(())
}

fn print_breakdown(rows: &[(usize, Vec<(&'static str, f64)>)]) {
    let Some((_, first)) = rows.first() else {
        return;
    };
    print!("{:>6}", "robots");
    for (name, _) in first {
        print!("  {name:>11}");
    }
    println!();
    for (n, row) in rows {
        print!("{n:>6}");
        for (_, v) in row {
            print!("  {v:>11.2}");
        }
        println!();
    }
}

/// Part 2: the paper's run with its log, by phase, against the floor.
fn paper_run(repeat: usize, pin: bool) -> anyhow::Result<()> {
    let s = paper_scenario()?;
    let dir = std::env::temp_dir().join(format!("formation-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let path = dir.join("bench.mcap");
    let measured = (|| -> anyhow::Result<_> {
        let with_log = median_of(&s, repeat, Seeds::Same, Some(&path), pin)?;
        let without = median_of(&s, repeat, Seeds::Same, None, pin)?;
        let (exchange, rays) = std::thread::scope(|scope| {
            scope
                .spawn(|| floor(pin, s.formation.len(), s.lidar.beams, &s.hull))
                .join()
                .map_err(|_| anyhow::anyhow!("the floor measurement panicked"))?
        })?;
        Ok((with_log, without, exchange, rays))
    })();
    let _ = std::fs::remove_dir_all(&dir);
    let (with_log, without, exchange_us, ray_ns) = measured?;
    let ticks = with_log.summary.steps as f64;
    let rays_per_tick = with_log.summary.rays_cast as f64 / ticks;
    let floor_us = exchange_us + rays_per_tick * ray_ns * 1e-3;
    println!(
        "paper run: defensive, seed 1, {} ticks, 4 robots, 360 beams, MCAP log; medians of {repeat} runs, one core for the loop",
        with_log.summary.steps
    );
    println!("by phase, us per tick (the loop thread; robot stages from the robots' threads)");
    print_breakdown(&[(4, phases(&with_log, ticks))]);
    if let Some(log) = &with_log.log {
        println!(
            "logger thread (overlaps the loop): {} messages, {:.1} MB; busy {:.1} us per tick, of which file writes {:.1} us (the rest: encoding, MCAP framing, zstd)",
            log.messages,
            log.message_bytes as f64 / 1e6,
            log.busy_s * 1e6 / ticks,
            log.write_s * 1e6 / ticks
        );
    }
    println!(
        "floor: lockstep with robots that do nothing {exchange_us:.1} us per tick + ray casting alone {:.1} us per tick ({rays_per_tick:.0} rays at {ray_ns:.1} ns) = {floor_us:.1} us per tick",
        rays_per_tick * ray_ns * 1e-3
    );
    let per_tick = |m: &Measured| m.wall_s * 1e6 / ticks;
    println!(
        "run with its log: {:.3} s = {:.1} us per tick, {:.2}x the floor; without the log: {:.3} s = {:.1} us per tick, {:.2}x the floor",
        with_log.wall_s,
        per_tick(&with_log),
        per_tick(&with_log) / floor_us,
        without.wall_s,
        per_tick(&without),
        per_tick(&without) / floor_us
    );
    Ok(())
}

/// The floor's two parts: µs per tick of the idle lockstep and ns per ray cast.
fn floor(
    pin: bool,
    robots: usize,
    beams: usize,
    hull: &formation_sim::scenario::HullSpec,
) -> anyhow::Result<(f64, f64)> {
    if pin {
        formation_sim::actor::pin_current_thread(0);
    }
    let exchange = profile::exchange_floor_us(robots, beams, 4000)?;
    let rays = profile::ray_floor_ns(hull, 2_000_000);
    Ok((exchange, rays))
}

/// The process's peak resident set so far, MB (Linux `VmHWM`; None elsewhere).
fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}
