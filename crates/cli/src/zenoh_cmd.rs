//! `--transport zenoh` and `formation robot`: the world and each robot as processes.

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use formation_core::robot::Robot;
use formation_sim::run::{robot_config, run_on, run_with};
use formation_sim::{Observer, RunSummary, Scenario};
use formation_zenoh::world::{WorldOptions, ZenohTeam, free_loopback_endpoint};

use crate::Failure;

/// What carries a run's robots.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum TransportKind {
    /// One thread per robot in this process, on channels.
    Threads,
    /// One `formation robot` process per robot, over Zenoh (ROS 2's wire format).
    Zenoh,
}

/// How a run reaches its robots.
#[derive(clap::Args, Clone, Debug)]
pub struct TransportArgs {
    /// threads: one thread per robot in this process; zenoh: the world is a Zenoh peer and
    /// each robot its own `formation robot` process. Same seed, same log.
    #[arg(long, value_enum, default_value_t = TransportKind::Threads)]
    pub transport: TransportKind,
    /// Endpoint the world listens on (default: a free port on 127.0.0.1, printed).
    #[arg(long, value_name = "ENDPOINT")]
    pub zenoh_listen: Option<String>,
    /// Robots the world does not start but waits for, e.g. `0,2` or `all`: a `formation
    /// robot --connect ENDPOINT` started elsewhere, or any ROS 2 node that publishes
    /// `robot_<i>/cmd_vel` (it then answers each scan with its latest Twist).
    #[arg(long, value_name = "IDS")]
    pub external_robots: Option<String>,
    /// How long the world waits for every robot to connect, s.
    #[arg(long, value_name = "S", default_value_t = 60.0)]
    pub connect_timeout_s: f64,
}

impl TransportArgs {
    fn uses_zenoh(&self) -> bool {
        self.transport == TransportKind::Zenoh
    }
}

/// Run `scenario` with the robots where `args` puts them.
pub fn run(
    scenario: &Scenario,
    observer: &mut dyn Observer,
    stop: &AtomicBool,
    args: &TransportArgs,
    quiet: bool,
) -> Result<RunSummary, Failure> {
    if !args.uses_zenoh() {
        if args.zenoh_listen.is_some() || args.external_robots.is_some() {
            return Err(Failure::BadInput(anyhow::anyhow!(
                "--zenoh-listen and --external-robots need --transport zenoh"
            )));
        }
        return run_with(scenario, observer, stop, None).map_err(|e| Failure::Run(e.into()));
    }
    scenario
        .validate()
        .map_err(|e| Failure::BadInput(e.into()))?;
    let n = scenario.formation.len();
    let configs: Vec<_> = (0..n).map(|id| robot_config(scenario, id)).collect();
    for c in &configs {
        Robot::new(c.clone()).map_err(|e| Failure::BadInput(e.into()))?;
    }
    let external = parse_ids(args.external_robots.as_deref(), n).map_err(Failure::BadInput)?;
    let listen = match &args.zenoh_listen {
        Some(e) => e.clone(),
        None => free_loopback_endpoint().map_err(|e| Failure::Run(e.into()))?,
    };
    if !(args.connect_timeout_s.is_finite() && args.connect_timeout_s > 0.0) {
        return Err(Failure::BadInput(anyhow::anyhow!(
            "--connect-timeout-s must be a positive number of seconds, got {}",
            args.connect_timeout_s
        )));
    }
    let program = std::env::current_exe().map_err(|e| Failure::Run(e.into()))?;
    let options = WorldOptions {
        listen: listen.clone(),
        spawn: (0..n).filter(|i| !external.contains(i)).collect(),
        program,
        connect_timeout: Duration::from_secs_f64(args.connect_timeout_s.min(86_400.0)),
        period_s: scenario.dt,
    };
    if listen.ends_with(":0") {
        return Err(Failure::BadInput(anyhow::anyhow!(
            "--zenoh-listen {listen}: name a port (robots must know where to connect)"
        )));
    }
    let mut team = ZenohTeam::open(configs, &options).map_err(|e| match e {
        formation_zenoh::world::WorldError::Zenoh(why) => Failure::BadInput(anyhow::anyhow!(
            "--zenoh-listen {listen}: zenoh cannot listen there: {why}"
        )),
        other => Failure::Run(other.into()),
    })?;
    // With external robots someone must be told where to connect, even with --quiet.
    if !quiet || !external.is_empty() {
        eprintln!("zenoh: world listening on {listen}");
    }
    if !external.is_empty() {
        let ids: Vec<String> = external.iter().map(usize::to_string).collect();
        eprintln!(
            "zenoh: waiting for external robots {} (formation robot --id I --connect {listen})",
            ids.join(",")
        );
    }
    team.wait_for_robots(&options)
        .map_err(|e| Failure::Run(e.into()))?;
    run_on(scenario, observer, stop, Box::new(team)).map_err(|e| Failure::Run(e.into()))
}

/// `all`, or comma-separated ids below `n`.
fn parse_ids(text: Option<&str>, n: usize) -> Result<Vec<usize>, anyhow::Error> {
    let Some(text) = text else {
        return Ok(Vec::new());
    };
    if text.trim() == "all" {
        return Ok((0..n).collect());
    }
    let mut ids = Vec::new();
    for part in text.split(',') {
        let id: usize = part.trim().parse().map_err(|_| {
            anyhow::anyhow!("--external-robots: {part:?} is not a robot id (0..{n}) or `all`")
        })?;
        if id >= n {
            anyhow::bail!("--external-robots: robot {id} does not exist (the team has {n})");
        }
        if !ids.contains(&id) {
            ids.push(id);
        }
    }
    Ok(ids)
}

/// `formation robot`: one robot's brain as its own process.
#[derive(clap::Args, Clone, Debug)]
pub struct RobotArgs {
    /// The robot's id (its vertex of the formation).
    #[arg(long)]
    pub id: usize,
    /// The world's endpoint, e.g. tcp/127.0.0.1:7447.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: String,
    /// A scenario (built-in or TOML) to build this robot's configuration from, instead of
    /// taking the world's.
    pub scenario: Option<String>,
    /// With SCENARIO: its team size, as for `formation run --robots`.
    #[arg(long, requires = "scenario")]
    pub robots: Option<usize>,
    /// How long to try to reach the world, and to wait for its answer, s.
    #[arg(long, value_name = "S", default_value_t = 10.0)]
    pub connect_timeout_s: f64,
}

/// Serve one robot until the world stops it.
pub fn robot(args: &RobotArgs) -> Result<(), Failure> {
    if !(args.connect_timeout_s.is_finite() && args.connect_timeout_s > 0.0) {
        return Err(Failure::BadInput(anyhow::anyhow!(
            "--connect-timeout-s must be a positive number of seconds, got {}",
            args.connect_timeout_s
        )));
    }
    let own = match &args.scenario {
        Some(name) => {
            let s = crate::scenarios::build(&crate::ScenarioArgs {
                scenario: name.clone(),
                seed: None,
                steps: None,
                law: None,
                robots: args.robots,
            })
            .map_err(Failure::BadInput)?;
            if args.id >= s.formation.len() {
                return Err(Failure::BadInput(anyhow::anyhow!(
                    "--id {}: {name} has robots 0..{}",
                    args.id,
                    s.formation.len()
                )));
            }
            Some(robot_config(&s, args.id))
        }
        None => None,
    };
    let timeout = Duration::from_secs_f64(args.connect_timeout_s.min(86_400.0));
    formation_zenoh::robot::serve(args.id, &args.connect, own, timeout)
        .map(|_| ())
        .map_err(|e| Failure::BadInput(e.into()))
}
