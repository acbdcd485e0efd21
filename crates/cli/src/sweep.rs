//! `formation sweep`: many seeded runs in parallel, one report.

use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

use formation_sim::{RunSummary, Scenario, run::NoObserver};
use serde::{Deserialize, Serialize};

/// What a sweep found. Stable, snake_case: scripts read it (and `formation scale --from`,
/// which takes a field missing from an older binary's report as its default).
#[derive(Debug, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct SweepReport {
    /// Formation name.
    pub formation: String,
    /// Law name.
    pub law: String,
    /// Runs made.
    pub runs: u64,
    /// Runs that converged.
    pub converged: u64,
    /// Runs that succeeded: converged, or, when orders moved the team, carried them out
    /// (`RunSummary::motion`).
    pub succeeded: u64,
    /// `succeeded / runs`.
    pub success_rate: f64,
    /// Runs in which orders moved the team.
    pub moving_runs: u64,
    /// Over those runs, the median and the largest of each run's p99 max error / S
    /// during the motion.
    pub motion_error_p99_rel_p50: Option<f64>,
    /// See `motion_error_p99_rel_p50`.
    pub motion_error_p99_rel_max: Option<f64>,
    /// Seeds whose orders to move were not carried out.
    pub motion_failed_seeds: Vec<u64>,
    /// Runs that stalled in a wrong shape.
    pub wrong_shape: u64,
    /// Runs that neither converged nor ended in a wrong shape (still moving, relabelled…).
    pub not_converged: u64,
    /// Runs with at least one hull contact.
    pub runs_with_contacts: u64,
    /// Hull contacts over all runs.
    pub contacts: u64,
    /// Smallest hull gap over all runs, m.
    pub min_clearance: f64,
    /// Median convergence step over converged runs.
    pub converged_step_p50: Option<u64>,
    /// 99th percentile convergence step over converged runs.
    pub converged_step_p99: Option<u64>,
    /// Control period, s (step × dt = time).
    pub dt: f64,
    /// Seeds that did not converge, for `formation run --seed`.
    pub failed_seeds: Vec<u64>,
    /// Seeds that ended in a wrong shape.
    pub wrong_shape_seeds: Vec<u64>,
    /// Runs in which at least one tank was destroyed (by order, faults or failure).
    pub runs_with_destruction: u64,
    /// Seeds in which some survivor's own survivor set was not the true one at the end.
    pub survivors_disagree_seeds: Vec<u64>,
    /// Median time from the last destruction to the held reduced shape, s.
    pub reformed_s_p50: Option<f64>,
    /// 99th percentile of that time, s.
    pub reformed_s_p99: Option<f64>,
    /// Named detections over all runs and ticks.
    pub named_detections: u64,
    /// Of those, wrong by ground truth (see `RunSummary::wrong_names`).
    pub wrong_names: u64,
    /// Seeds with at least one wrong name.
    pub wrong_name_seeds: Vec<u64>,
    /// Wrong names from the first destruction on, over all runs.
    pub wrong_names_since_damage: u64,
    /// Wall time of the sweep, s.
    pub wall_s: f64,
    /// Runs per wall-clock second.
    pub runs_per_s: f64,
    /// Worker threads (jobs), each running one seed at a time.
    pub jobs: usize,
}

/// A sweep's progress line on stderr: at most every [`Progress::EVERY`], and at the end.
/// A count every 50 runs said nothing for half an hour on sweeps of slow runs.
struct Progress {
    runs: u64,
    started: std::time::Instant,
    /// Runs done, and when the last line was printed.
    state: Mutex<(u64, std::time::Instant)>,
}

impl Progress {
    const EVERY: std::time::Duration = std::time::Duration::from_secs(10);

    fn new(runs: u64, started: std::time::Instant) -> Self {
        Self {
            runs,
            started,
            state: Mutex::new((0, started)),
        }
    }

    fn run_done(&self) {
        let mut state = self.state.lock().unwrap_or_else(|p| p.into_inner());
        let (done, last_line) = &mut *state;
        *done += 1;
        if *done < self.runs && last_line.elapsed() < Self::EVERY {
            return;
        }
        *last_line = std::time::Instant::now();
        let elapsed = self.started.elapsed().as_secs_f64();
        let left = elapsed / *done as f64 * (self.runs - *done) as f64;
        eprintln!(
            "sweep: {done}/{} runs, {elapsed:.0} s, about {left:.0} s left",
            self.runs
        );
    }
}

/// One run's summary as a JSON line, flushed so that it survives the sweep being stopped.
fn write_run(
    out: &Mutex<std::io::BufWriter<std::fs::File>>,
    run: &RunSummary,
) -> anyhow::Result<()> {
    use std::io::Write;
    let line = serde_json::to_string(run)?;
    let mut out = out.lock().unwrap_or_else(|p| p.into_inner());
    writeln!(out, "{line}")?;
    out.flush()?;
    Ok(())
}

/// Run seeds `base..base + n` of `scenario` on `jobs` threads; with `pin`, worker `k` and
/// the robot threads of its runs share core `k`. With `runs_out`, each run's summary is
/// written there as one JSON line as soon as the run ends (in the order runs end), so a
/// sweep stopped part way keeps what it finished.
pub fn sweep(
    scenario: &Scenario,
    n: u64,
    jobs: Option<usize>,
    pin: bool,
    runs_out: Option<&std::path::Path>,
) -> anyhow::Result<SweepReport> {
    let started = std::time::Instant::now();
    let runs_out = runs_out
        .map(|path| {
            std::fs::File::create(path)
                .map(|f| (path, Mutex::new(std::io::BufWriter::new(f))))
                .map_err(|e| anyhow::anyhow!("--runs {}: {e}", path.display()))
        })
        .transpose()?;
    let jobs = jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |p| p.get()))
        .max(1);
    let base = scenario.seed;
    let next = AtomicU64::new(0);
    let results: Mutex<Vec<RunSummary>> = Mutex::new(Vec::with_capacity(n as usize));
    let errors: Mutex<Vec<String>> = Mutex::new(Vec::new());
    let progress = Progress::new(n, started);
    std::thread::scope(|scope| {
        for worker in 0..jobs {
            let (next, results, errors, progress) = (&next, &results, &errors, &progress);
            let runs_out = runs_out.as_ref();
            scope.spawn(move || {
                if pin {
                    formation_sim::actor::pin_current_thread(worker);
                }
                loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    if k >= n {
                        break;
                    }
                    let mut s = scenario.clone();
                    s.seed = base + k;
                    match formation_sim::run(&s, &mut NoObserver) {
                        Ok(r) => {
                            if let Some((path, out)) = runs_out
                                && let Err(e) = write_run(out, &r)
                            {
                                errors
                                    .lock()
                                    .unwrap_or_else(|p| p.into_inner())
                                    .push(format!("--runs {}: {e}", path.display()));
                            }
                            results.lock().unwrap_or_else(|p| p.into_inner()).push(r)
                        }
                        Err(e) => errors
                            .lock()
                            .unwrap_or_else(|p| p.into_inner())
                            .push(format!("seed {}: {e}", s.seed)),
                    }
                    progress.run_done();
                }
            });
        }
    });
    let errors = errors.into_inner().unwrap_or_else(|p| p.into_inner());
    if let Some(first) = errors.first() {
        anyhow::bail!("{} runs could not complete; first: {first}", errors.len());
    }
    let mut results = results.into_inner().unwrap_or_else(|p| p.into_inner());
    results.sort_by_key(|r| r.seed);
    let mut steps: Vec<u64> = results.iter().filter_map(|r| r.converged_step).collect();
    steps.sort_unstable();
    let percentile = |p: f64| {
        (!steps.is_empty())
            .then(|| steps[((p * (steps.len() - 1) as f64).round() as usize).min(steps.len() - 1)])
    };
    let mut reformed: Vec<f64> = results.iter().filter_map(|r| r.reformed_s).collect();
    reformed.sort_by(f64::total_cmp);
    let reformed_percentile = |p: f64| {
        (!reformed.is_empty()).then(|| {
            reformed[((p * (reformed.len() - 1) as f64).round() as usize).min(reformed.len() - 1)]
        })
    };
    let converged = results.iter().filter(|r| r.converged).count() as u64;
    let succeeded = results
        .iter()
        .filter(|r| r.motion.as_ref().map_or(r.converged, |m| m.carried_out))
        .count() as u64;
    let mut motion_p99: Vec<f64> = results
        .iter()
        .filter_map(|r| r.motion.as_ref().map(|m| m.max_error_rel_p99))
        .collect();
    motion_p99.sort_by(f64::total_cmp);
    let wrong_shape = results.iter().filter(|r| r.wrong_shape).count() as u64;
    Ok(SweepReport {
        formation: scenario.formation.name().to_owned(),
        law: scenario.law.name().to_owned(),
        runs: results.len() as u64,
        converged,
        succeeded,
        success_rate: succeeded as f64 / results.len().max(1) as f64,
        moving_runs: motion_p99.len() as u64,
        motion_error_p99_rel_p50: motion_p99.get(motion_p99.len() / 2).copied(),
        motion_error_p99_rel_max: motion_p99.last().copied(),
        motion_failed_seeds: results
            .iter()
            .filter(|r| r.motion.as_ref().is_some_and(|m| !m.carried_out))
            .map(|r| r.seed)
            .collect(),
        wrong_shape,
        not_converged: results.len() as u64 - converged - wrong_shape,
        runs_with_contacts: results.iter().filter(|r| r.contacts > 0).count() as u64,
        contacts: results.iter().map(|r| r.contacts).sum(),
        min_clearance: results
            .iter()
            .map(|r| r.min_clearance)
            .fold(f64::INFINITY, f64::min),
        converged_step_p50: percentile(0.5),
        converged_step_p99: percentile(0.99),
        dt: scenario.dt,
        failed_seeds: results
            .iter()
            .filter(|r| !r.converged)
            .map(|r| r.seed)
            .collect(),
        wrong_shape_seeds: results
            .iter()
            .filter(|r| r.wrong_shape)
            .map(|r| r.seed)
            .collect(),
        runs_with_destruction: results.iter().filter(|r| !r.destroyed.is_empty()).count() as u64,
        survivors_disagree_seeds: results
            .iter()
            .filter(|r| r.survivors_agree == Some(false))
            .map(|r| r.seed)
            .collect(),
        reformed_s_p50: reformed_percentile(0.5),
        reformed_s_p99: reformed_percentile(0.99),
        named_detections: results.iter().map(|r| r.named_detections).sum(),
        wrong_names: results.iter().map(|r| r.wrong_names).sum(),
        wrong_names_since_damage: results.iter().map(|r| r.wrong_names_since_damage).sum(),
        wrong_name_seeds: results
            .iter()
            .filter(|r| r.wrong_names > 0)
            .map(|r| r.seed)
            .collect(),
        wall_s: started.elapsed().as_secs_f64(),
        runs_per_s: results.len() as f64 / started.elapsed().as_secs_f64().max(1e-9),
        jobs,
    })
}

/// Human-readable report.
pub fn print(r: &SweepReport) {
    let t = |s: Option<u64>| s.map_or("-".to_owned(), |s| format!("{:.1} s", s as f64 * r.dt));
    println!(
        "{} · law {} · {} runs: success {:.1}% ({} converged, {} wrong shape, {} not converged)",
        r.formation,
        r.law,
        r.runs,
        100.0 * r.success_rate,
        r.converged,
        r.wrong_shape,
        r.not_converged
    );
    println!(
        "  convergence time p50 {} p99 {}; contacts {} in {} runs; worst clearance {:.2} m; {:.1} s wall, {:.1} runs/s on {} jobs",
        t(r.converged_step_p50),
        t(r.converged_step_p99),
        r.contacts,
        r.runs_with_contacts,
        r.min_clearance,
        r.wall_s,
        r.runs_per_s,
        r.jobs
    );
    if r.moving_runs > 0 {
        let pct = |x: Option<f64>| x.map_or("-".to_owned(), |x| format!("{:.2}%", 100.0 * x));
        println!(
            "  ordered to move in {} runs: orders carried out in {}; max error p99 during the motion: median {}, worst {} of S",
            r.moving_runs,
            r.moving_runs - r.motion_failed_seeds.len() as u64,
            pct(r.motion_error_p99_rel_p50),
            pct(r.motion_error_p99_rel_max)
        );
        if !r.motion_failed_seeds.is_empty() {
            let shown: Vec<String> = r
                .motion_failed_seeds
                .iter()
                .take(20)
                .map(u64::to_string)
                .collect();
            println!(
                "  seeds whose orders were not carried out: {}",
                shown.join(" ")
            );
        }
    }
    if r.runs_with_destruction > 0 {
        let t = |s: Option<f64>| s.map_or("-".to_owned(), |s| format!("{s:.1} s"));
        println!(
            "  tanks destroyed in {} runs; survivors disagree in {}; re-formed p50 {} p99 {}; wrong names since the first destruction {}",
            r.runs_with_destruction,
            r.survivors_disagree_seeds.len(),
            t(r.reformed_s_p50),
            t(r.reformed_s_p99),
            r.wrong_names_since_damage
        );
    }
    if r.wrong_names > 0 {
        println!(
            "  wrong names: {} of {} named detections, in {} runs",
            r.wrong_names,
            r.named_detections,
            r.wrong_name_seeds.len()
        );
    }
    if !r.failed_seeds.is_empty() {
        let shown: Vec<String> = r.failed_seeds.iter().take(20).map(u64::to_string).collect();
        println!(
            "  failed seeds: {}{}",
            shown.join(" "),
            if r.failed_seeds.len() > 20 {
                " …"
            } else {
                ""
            }
        );
    }
}
