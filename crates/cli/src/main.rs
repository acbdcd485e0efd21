//! The `formation` command line: glue between the user and `formation-sim`.
//!
//! It parses arguments, builds a [`Scenario`], calls the simulator and reports. Errors are
//! printed once, with context; exit codes: 0 success, 2 bad input, 1 a run that could not
//! complete.

mod bench;
mod plot;
mod scale;
mod scenarios;
mod sweep;
mod zenoh_cmd;

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Context;
use clap::{Parser, Subcommand};
use formation_core::law::Law;
use formation_sim::{Observer, RunSummary, TickRecord, log::McapLogger};

/// jemalloc, not glibc's malloc: with glibc a long run's resident set stepped up by a
/// megabyte or two every few minutes while its live heap stayed flat (README, "Memory on
/// long runs"); jemalloc hands freed pages back to the OS by itself, by a time-based
/// decay (its default: about ten seconds).
#[global_allocator]
static ALLOCATOR: tikv_jemallocator::Jemalloc = tikv_jemallocator::Jemalloc;

/// Decentralized, lidar-only formation control: run, sweep, check, benchmark.
#[derive(Parser)]
#[command(name = "formation", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Let the OS spread a run's robot threads over all cores. By default each run's
    /// threads share one core (sweeps: one core per job), which makes the lockstep
    /// exchange a context switch instead of a cross-core wake-up, 2-3x faster on a VM.
    /// Cores are counted from those the process may use: two runs started side by side
    /// both take the first, unless one is started with `taskset -c 1`.
    #[arg(long, global = true)]
    no_pin: bool,
}

/// Options shared by every command that builds a scenario.
#[derive(clap::Args, Clone)]
struct ScenarioArgs {
    /// Built-in scenario (defensive, offensive, ring, advance, …: the README's table) or a
    /// TOML file.
    scenario: String,
    /// Run seed (spawn, lidar noise, radio loss all derive from it).
    #[arg(long)]
    seed: Option<u64>,
    /// Ticks to run (dt = 0.05 s by default).
    #[arg(long)]
    steps: Option<u64>,
    /// Control law: aligned (default), squared, or seed (the source report's).
    #[arg(long, value_parser = parse_law)]
    law: Option<Law>,
    /// Robots: the scenario's family (ring, grid, wedge, line, polygon) with N robots; on
    /// a 4-tank built-in, the regular N-gon of the same side (all pairs joined up to 8
    /// robots, a ring beyond). The spawn box grows with √N to keep the density.
    #[arg(long)]
    robots: Option<usize>,
}

#[derive(Subcommand)]
enum Command {
    /// Run one scenario and print a summary.
    Run {
        #[command(flatten)]
        scenario: ScenarioArgs,
        /// MCAP log to write (default: runs/<scenario>-seed<seed>.mcap).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Write no log: nothing is encoded (`--out /dev/null` still encodes and
        /// compresses every message). For timing the simulation alone.
        #[arg(long, conflicts_with_all = ["out", "live"])]
        no_log: bool,
        /// Write the run summary as JSON to this file.
        #[arg(long)]
        summary: Option<PathBuf>,
        /// Write an SVG plot (trajectories, target shape, error and V over time).
        #[arg(long)]
        plot: Option<PathBuf>,
        /// Print nothing but errors.
        #[arg(long)]
        quiet: bool,
        /// Also serve the run live over the Foxglove WebSocket protocol on ADDR (default
        /// 127.0.0.1:8765): the run waits for a viewer, then keeps to real time while one
        /// is connected.
        #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = formation_sim::live::DEFAULT_ADDR)]
        live: Option<String>,
        /// Simulated seconds per wall-clock second in the live view.
        #[arg(long, default_value_t = 1.0, requires = "live")]
        live_speed: f64,
        #[command(flatten)]
        transport: zenoh_cmd::TransportArgs,
    },
    /// Run one robot's brain as its own process, a client of a `run --transport zenoh`
    /// world at ENDPOINT; it ends when the world stops it or goes away.
    Robot(zenoh_cmd::RobotArgs),
    /// Run many seeds in parallel and report success rate and failure modes.
    Sweep {
        #[command(flatten)]
        scenario: ScenarioArgs,
        /// Number of seeds (0..N, offset by --seed).
        #[arg(long, default_value_t = 100)]
        seeds: u64,
        /// Parallel runs (default: available cores).
        #[arg(long)]
        jobs: Option<usize>,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
        /// Also write each run's summary (the object `run --summary` writes) to this file,
        /// one JSON line per run as it ends: a sweep stopped part way keeps its runs.
        #[arg(long, value_name = "FILE")]
        runs: Option<PathBuf>,
    },
    /// Sweep scenarios at several team sizes: success and convergence time against N,
    /// as a table and an SVG.
    Scale {
        /// Scenarios (built-in names or TOML files), one curve each.
        #[arg(required_unless_present = "from")]
        scenarios: Vec<String>,
        /// Instead of sweeping, read these reports of `formation sweep … --json` (one
        /// curve per family, e.g. `16-grid` and `64-grid` on one curve).
        #[arg(long, num_args = 1.., value_name = "FILE", conflicts_with_all = ["scenarios", "robots", "seeds", "steps", "jobs"])]
        from: Vec<PathBuf>,
        /// Team sizes, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "4,16,64")]
        robots: Vec<usize>,
        /// Seeds per scenario and size.
        #[arg(long, default_value_t = 10)]
        seeds: u64,
        /// Ticks per run (default: the scenario's).
        #[arg(long)]
        steps: Option<u64>,
        /// Parallel runs (default: available cores).
        #[arg(long)]
        jobs: Option<usize>,
        /// Write the SVG here.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the points as JSON instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Validate a scenario and print its formation's rigidity report and which edges a third
    /// robot's hull covers where the shape stands, without running.
    Check {
        #[command(flatten)]
        scenario: ScenarioArgs,
    },
    /// Read an MCAP log back: topics, schemas, counts, time span, final errors.
    Inspect {
        /// The .mcap file.
        file: PathBuf,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Rewrite every complete chunk of a damaged or truncated log into a finished file.
    Recover {
        /// The damaged .mcap file.
        input: PathBuf,
        /// The finished .mcap file to write (must differ from the input).
        output: PathBuf,
    },
    /// Measure µs per robot-step, robot-seconds per wall-second, rays/s, actor round trip
    /// and peak RSS for 4 to 1024 robots.
    Bench {
        /// Repetitions per size (the median is printed).
        #[arg(long, default_value_t = 3)]
        repeat: usize,
    },
}

fn parse_law(s: &str) -> Result<Law, String> {
    Law::from_name(s).ok_or_else(|| {
        let names: Vec<_> = Law::ALL.iter().map(|l| l.name()).collect();
        format!("unknown law {s:?}; expected one of: {}", names.join(", "))
    })
}

/// `formation check defensive | head -2`: when the reader closes the pipe, `println!`
/// panics ("failed printing to stdout: Broken pipe"). The reader has what it wanted, so
/// exit quietly with success instead of printing a panic. Every log has been finished
/// by the time anything is printed to stdout.
fn quiet_on_closed_stdout() {
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let message = payload
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| payload.downcast_ref::<&str>().copied())
            .unwrap_or("");
        if message.starts_with("failed printing to stdout") && message.contains("Broken pipe") {
            std::process::exit(0);
        }
        default_hook(info);
    }));
}

/// A failure and the exit code it deserves.
enum Failure {
    BadInput(anyhow::Error),
    Run(anyhow::Error),
}

fn main() -> ExitCode {
    quiet_on_closed_stdout();
    let cli = Cli::parse();
    match dispatch(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::BadInput(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
        Err(Failure::Run(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn dispatch(cli: Cli) -> Result<(), Failure> {
    let pin = !cli.no_pin;
    match cli.command {
        Command::Run {
            scenario,
            out,
            no_log,
            summary,
            plot,
            quiet,
            live,
            live_speed,
            transport,
        } => {
            let s = scenarios::build(&scenario).map_err(Failure::BadInput)?;
            scenarios::warn_edges_out_of_view(&s);
            let out = out.unwrap_or_else(|| {
                PathBuf::from(format!(
                    "runs/{}-seed{}.mcap",
                    scenarios::short_name(&scenario),
                    s.seed
                ))
            });
            let stop = Arc::new(AtomicBool::new(false));
            let handler_stop = Arc::clone(&stop);
            // Ctrl-C stops the run at the next tick; the log is then finished normally.
            let _ = ctrlc::set_handler(move || handler_stop.store(true, Ordering::Relaxed));
            let live = live
                .map(|addr| formation_sim::live::LiveOptions::new(&addr, live_speed))
                .transpose()
                .map_err(|e| Failure::BadInput(e.into()))?;
            let mut logger = (!no_log)
                .then(|| McapLogger::create(&out, &s))
                .transpose()
                .map_err(|e| Failure::Run(e.into()))?;
            // Clap refuses --live with --no-log, so a live run always has its logger.
            if let (Some(options), Some(logger)) = (&live, logger.as_mut()) {
                let server = logger
                    .serve_live(options)
                    .map_err(|e| Failure::Run(e.into()))?;
                eprintln!(
                    "live: waiting for a viewer on ws://{}:{} (Foxglove or Lichtblick: Open connection → Foxglove WebSocket)",
                    options.host(),
                    server.port()
                );
                server.wait_for_viewer(&stop);
            }
            let progress = Progress::new(!quiet && std::io::stderr().is_terminal(), s.steps);
            // Only `--plot` keeps anything per tick (a decimated record).
            let mut recorder = plot
                .as_ref()
                .map(|_| plot::PlotRecorder::for_world(&s))
                .transpose()
                .map_err(|e| {
                    Failure::BadInput(anyhow::anyhow!(formation_sim::scenario::describe(&e)))
                })?;
            let mut observers = (logger, (progress, &mut recorder));
            // After the logger thread started, so that it alone may use another core.
            if pin {
                formation_sim::actor::pin_current_thread(0);
            }
            let result = zenoh_cmd::run(&s, &mut observers, &stop, &transport, quiet);
            let (logger, (progress, _)) = observers;
            progress.finish();
            // The log is finished whether or not the run succeeded: nothing logged is lost.
            let log_path = logger.map(McapLogger::finish).transpose();
            let r = result?;
            let log_path = log_path.map_err(|e| Failure::Run(e.into()))?;
            if let Some(path) = &summary {
                let json = serde_json::to_string_pretty(&r).map_err(|e| Failure::Run(e.into()))?;
                std::fs::write(path, json + "\n")
                    .with_context(|| format!("writing {}", path.display()))
                    .map_err(Failure::Run)?;
            }
            if let (Some(path), Some(recorder)) = (&plot, &recorder) {
                let title = format!("{} · law {} · seed {}", r.formation, r.law, r.seed);
                plot::render(path, &s.formation, recorder, &title).map_err(Failure::Run)?;
            }
            // A failed robot is news even with --quiet: say so on stderr.
            for (id, why) in &r.failed_robots {
                eprintln!("warning: robot {id} failed: {why} (its hull is a wreck from then on)");
            }
            if !quiet {
                print_summary(&r);
                match &log_path {
                    Some(path) => println!("  log: {}", path.display()),
                    None => println!("  log: none (--no-log)"),
                }
                if let Some(path) = &plot {
                    println!("  plot: {}", path.display());
                }
            }
            if r.interrupted {
                return Err(Failure::Run(anyhow::anyhow!(
                    "interrupted after {} steps; the log is complete up to there",
                    r.steps
                )));
            }
            Ok(())
        }
        Command::Inspect { file, json } => {
            let bytes = read_mcap(&file)?;
            let report = formation_sim::log_reader::inspect(&bytes);
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&report).map_err(|e| Failure::Run(e.into()))?
                );
            } else {
                print_inspection(&file, &report);
            }
            match report.problems.first() {
                None => Ok(()),
                Some(first) => {
                    let more = report.problems.len() - 1;
                    let more = if more > 0 {
                        format!(" (and {more} more problems)")
                    } else {
                        String::new()
                    };
                    Err(Failure::BadInput(anyhow::anyhow!(
                        "{}: {first}{more}",
                        file.display()
                    )))
                }
            }
        }
        Command::Recover { input, output } => recover(&input, &output),
        Command::Robot(args) => zenoh_cmd::robot(&args),
        Command::Sweep {
            scenario,
            seeds,
            jobs,
            json,
            runs,
        } => {
            let s = scenarios::build(&scenario).map_err(Failure::BadInput)?;
            scenarios::warn_edges_out_of_view(&s);
            if seeds == 0 {
                return Err(Failure::BadInput(anyhow::anyhow!(
                    "--seeds must be at least 1"
                )));
            }
            let report =
                sweep::sweep(&s, seeds, jobs, pin, runs.as_deref()).map_err(Failure::Run)?;
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&report).map_err(|e| Failure::Run(e.into()))?
                );
            } else {
                sweep::print(&report);
            }
            Ok(())
        }
        Command::Scale {
            from, out, json, ..
        } if !from.is_empty() => {
            let points = scale::read_points(&from).map_err(Failure::BadInput)?;
            scale::report(&points, out.as_deref(), json).map_err(Failure::Run)
        }
        Command::Scale {
            scenarios: names,
            robots,
            seeds,
            steps,
            jobs,
            out,
            json,
            ..
        } => {
            if seeds == 0 || robots.is_empty() {
                return Err(Failure::BadInput(anyhow::anyhow!(
                    "--seeds must be at least 1 and --robots must name a team size"
                )));
            }
            // Every scenario is built before the first sweep, so a bad name fails at once.
            let mut planned = Vec::new();
            for name in &names {
                for &n in &robots {
                    let args = ScenarioArgs {
                        scenario: name.clone(),
                        seed: None,
                        steps,
                        law: None,
                        robots: Some(n),
                    };
                    let s = scenarios::build(&args).map_err(Failure::BadInput)?;
                    scenarios::warn_edges_out_of_view(&s);
                    planned.push((name.clone(), n, s));
                }
            }
            let mut points = Vec::new();
            if !json {
                scale::print_header();
            }
            for (name, n, s) in planned {
                eprintln!("scale: {name} with {n} robots, {seeds} seeds");
                let report = sweep::sweep(&s, seeds, jobs, pin, None).map_err(Failure::Run)?;
                let point = scale::ScalePoint {
                    scenario: name,
                    robots: n,
                    steps: Some(s.steps),
                    report,
                };
                if !json {
                    scale::print_row(&point);
                }
                points.push(point);
            }
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&points).map_err(|e| Failure::Run(e.into()))?
                );
            }
            if let Some(out) = out {
                scale::plot(&points, &out).map_err(Failure::Run)?;
            }
            Ok(())
        }
        Command::Check { scenario } => {
            let s = scenarios::build(&scenario).map_err(Failure::BadInput)?;
            let r = s.formation.rigidity();
            println!(
                "formation {} ({} robots, {} edges, scale {} m)",
                s.formation.name(),
                r.robots,
                r.edges,
                s.formation.scale()
            );
            println!(
                "rigidity matrix rank {} of {} (tolerance {:e} × largest singular value)",
                r.rank,
                r.required_rank,
                formation_core::rigidity::RANK_TOLERANCE
            );
            println!("infinitesimally rigid: {}", r.infinitesimally_rigid);
            println!("rigidity eigenvalue: {:.4}", r.rigidity_eigenvalue);
            println!("laplacian lambda2: {:.4}", r.laplacian_lambda2);
            println!("globally rigid: {:?}", r.global);
            println!("{}", scenarios::edges_in_view(&s).1);
            if !r.infinitesimally_rigid {
                return Err(Failure::BadInput(anyhow::anyhow!(
                    "formation {} is not infinitesimally rigid (rank {} < {}): distances alone cannot hold its shape",
                    s.formation.name(),
                    r.rank,
                    r.required_rank
                )));
            }
            Ok(())
        }
        Command::Bench { repeat } => bench::bench(repeat.max(1), pin).map_err(Failure::Run),
    }
}

/// The bytes of an MCAP file to read, refusing one over [`MAX_MCAP_BYTES`] before
/// reading it.
fn read_mcap(path: &std::path::Path) -> Result<Vec<u8>, Failure> {
    let cannot = |e: std::io::Error| {
        Failure::BadInput(anyhow::anyhow!("cannot read {}: {e}", path.display()))
    };
    let len = std::fs::metadata(path).map_err(cannot)?.len();
    if len > MAX_MCAP_BYTES {
        return Err(Failure::BadInput(anyhow::anyhow!(
            "{}: the file is {len} bytes, over the limit of {MAX_MCAP_BYTES} that inspect and recover read",
            path.display()
        )));
    }
    std::fs::read(path).map_err(cannot)
}

/// `inspect` and `recover` hold the whole file in memory.
const MAX_MCAP_BYTES: u64 = 4 << 30;

fn recover(input: &std::path::Path, output: &std::path::Path) -> Result<(), Failure> {
    let same = match (input.canonicalize(), output.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if same {
        return Err(Failure::BadInput(anyhow::anyhow!(
            "{}: recover needs an output file other than its input",
            output.display()
        )));
    }
    let bytes = read_mcap(input)?;
    let r = formation_sim::recover::recover(&bytes, output).map_err(|e| match e {
        formation_sim::recover::RecoverError::NotMcap(m) => {
            Failure::BadInput(anyhow::anyhow!("{}: {m}", input.display()))
        }
        e => Failure::Run(e.into()),
    })?;
    println!(
        "{}: {} messages from {} chunks rewritten to {}",
        input.display(),
        r.messages_written,
        r.walk.chunks,
        output.display()
    );
    if r.walk.chunks_dropped > 0 || r.messages_orphaned > 0 {
        println!(
            "  lost: {} chunks ({} messages or more), {} messages whose channel was lost",
            r.walk.chunks_dropped, r.walk.messages_dropped, r.messages_orphaned
        );
    }
    for p in &r.walk.problems {
        println!("  problem (in the input): {p}");
    }
    Ok(())
}

/// A progress bar on stderr (hidden when not a terminal or `--quiet`).
struct Progress(indicatif::ProgressBar);

impl Progress {
    fn new(visible: bool, steps: u64) -> Self {
        if !visible {
            return Self(indicatif::ProgressBar::hidden());
        }
        let bar = indicatif::ProgressBar::new(steps);
        if let Ok(style) =
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} ticks {elapsed} {msg}")
        {
            bar.set_style(style);
        }
        Self(bar)
    }

    fn finish(&self) {
        self.0.finish_and_clear();
    }
}

impl Observer for Progress {
    fn on_tick(&mut self, r: &TickRecord<'_>) {
        if r.tick % 50 == 0 {
            self.0.set_position(r.tick);
            self.0
                .set_message(format!("max error {:.2} m", r.errors.max_error));
        }
    }
}

fn print_inspection(file: &std::path::Path, r: &formation_sim::log_reader::Inspection) {
    println!(
        "{}: {} messages over {:.2} s of simulated time",
        file.display(),
        r.messages,
        r.duration_s
    );
    let meta = |k: &str| r.formation.get(k).map_or("?", String::as_str);
    if !r.formation.is_empty() {
        println!(
            "  formation {} ({} robots, scale {} m), law {}, seed {}",
            meta("name"),
            meta("robots"),
            meta("scale"),
            meta("law"),
            meta("seed")
        );
    }
    for t in &r.topics {
        println!(
            "  {:<24} {:<24} {:<9} {:>7} messages",
            t.topic, t.schema, t.encoding, t.messages
        );
    }
    if let Some(e) = &r.final_errors {
        println!(
            "  final (tick {}): max error {:.3} m ({:.2}% of S), rms {:.3} m, shape error {:.3} m, V {:.4} m²",
            e.tick,
            e.max_error,
            100.0 * e.max_error_rel,
            e.rms_error,
            e.shape_error,
            e.lyapunov
        );
        if let Some(d) = e.target_distance_m {
            println!("  final distance from the team's centre to the target: {d:.2} m");
        }
    }
    if r.chunks_dropped > 0 || !r.finished {
        println!(
            "  read {} chunks; dropped {} chunks ({} messages or more); {}",
            r.chunks,
            r.chunks_dropped,
            r.messages_dropped,
            if r.finished {
                "the file is finished"
            } else {
                "the file is not finished (`formation recover` rewrites what is readable)"
            }
        );
    }
    for p in &r.problems {
        println!("  problem: {p}");
    }
    for n in &r.notes {
        println!("  note: {n}");
    }
}

fn print_summary(r: &RunSummary) {
    let outcome = if r.converged {
        format!(
            "converged at step {} ({:.1} s)",
            r.converged_step.unwrap_or(0),
            r.converged_step.unwrap_or(0) as f64 * r.dt
        )
    } else if r.wrong_shape {
        "WRONG SHAPE (stalled away from the target shape)".to_owned()
    } else {
        "not converged".to_owned()
    };
    println!(
        "{} · {} robots · law {} · seed {} · {} steps: {}",
        r.formation, r.robots, r.law, r.seed, r.steps, outcome
    );
    println!(
        "  final max error {:.3} m ({:.2}% of S), rms {:.3} m, shape error {:.3} m ({:.2}% of S)",
        r.final_max_error,
        100.0 * r.final_max_error_rel,
        r.final_rms_error,
        r.shape_error,
        100.0 * r.shape_error_rel
    );
    println!(
        "  V {:.2} → {:.4} m², contacts {}, min clearance {:.2} m",
        r.lyapunov_initial, r.lyapunov_final, r.contacts, r.min_clearance
    );
    println!(
        "  {} rays cast for {} beams, radio {} sent / {} lost, wall {:.3} s",
        r.rays_cast, r.beams, r.radio_sent, r.radio_lost, r.timing.wall_s
    );
    for (id, why) in &r.failed_robots {
        println!("  robot {id} failed: {why}");
    }
    for d in &r.destroyed {
        println!(
            "  robot {} destroyed at {:.2} s ({}){}",
            d.robot,
            d.at_s,
            d.cause,
            if d.thread_ended {
                "; its thread ended"
            } else {
                ""
            }
        );
    }
    if !r.destroyed.is_empty() {
        let agree = match r.survivors_agree {
            Some(true) => "every survivor holds this set",
            Some(false) => "NOT every survivor holds this set",
            None => "no survivor watch",
        };
        let reformed = r.reformed_s.map_or("not re-formed".to_owned(), |s| {
            format!("re-formed {s:.1} s after the last destruction")
        });
        println!("  survivors {:?} ({agree}); {reformed}", r.survivors);
    }
    if let Some(m) = r.motion.as_ref().filter(|m| m.on_target) {
        let reached = m
            .target_reached_s
            .map_or("target NOT reached".to_owned(), |t| {
                format!("target reached at {t:.1} s")
            });
        println!(
            "  moving from {:.1} s: {reached}; at the end the centre is {:.1} m from it, the front {:.1}° off it; max error p99 {:.2}% of S (worst {:.2}%)",
            m.from_s,
            m.target_distance_m.unwrap_or(f64::NAN),
            m.target_off_front_deg.unwrap_or(f64::NAN),
            100.0 * m.max_error_rel_p99,
            100.0 * m.max_error_rel_max,
        );
    } else if let Some(m) = &r.motion {
        println!(
            "  moving from {:.1} s: {}; max error p99 {:.2}% of S (worst {:.2}%), path {:.1} m of {:.1} m, turned {:.1}° of {:.1}°",
            m.from_s,
            if m.carried_out {
                "orders carried out"
            } else {
                "orders NOT carried out"
            },
            100.0 * m.max_error_rel_p99,
            100.0 * m.max_error_rel_max,
            m.path_m,
            m.commanded_path_m,
            m.turned_deg,
            m.commanded_turn_deg
        );
    }
    if r.interrupted {
        println!("  (interrupted)");
    }
}
