//! `formation-sim`: a world in which `formation-core` robots run.
//!
//! - [`scenario`]: everything a run is made of (formation, hulls, drive, lidar, radio,
//!   spawn, law, timing, seed), with validation that names the bad field.
//! - [`world`]: the rapier2d world of tank hulls, static obstacles and a target (zero
//!   gravity, real contacts) and the drive model that turns commands into body
//!   velocities with limits.
//! - [`lidar`]: parry ray casts against the *other* hulls, the obstacles and the
//!   target, with noise, dropout, bias,
//!   and an angular broad-phase so that only beams that can hit are cast.
//! - [`radio`]: lossy, delayed broadcast of what robots measured.
//! - [`obstacles`]: static obstacles, a seeded obstacle field and a target, with checks.
//! - [`odometry`]: each robot's wheel odometry, exact or with seeded errors.
//! - [`motion_watch`]: whether a team ordered to move kept its shape and went as told.
//! - [`transport`]: the seam between the runner and its robots, and the robot's loop.
//! - [`actor`]: the default transport, one named OS thread per robot on channels.
//! - [`log`]: MCAP logging with Foxglove schemas, written on a logger thread.
//! - [`live`]: the same messages served live over the Foxglove WebSocket protocol.
//! - [`mcap_walk`]: walking an MCAP file's records, trusting nothing in it.
//! - [`profile`]: where a tick's time goes, and the floor (`formation bench`).
//! - [`log_reader`]: reading a log back (topics, counts, errors recomputed).
//! - [`recover`]: rewriting the complete chunks of a damaged log into a finished file.
//! - [`run`](mod@run): the runner, its [`run::Observer`] hook and the [`run::RunSummary`].
//! - [`scenario_file`]: TOML scenario files, validated with errors naming file and field.
//! - [`units`]: typed configuration values (parse, don't validate).
//! - [`seeds`]: one run seed split per purpose and per robot.
//!
//! Ground truth lives in [`world`] and in what the runner hands to observers; robot
//! threads receive only `formation_core::robot::RobotInput` (their scan, radio inbox and
//! odometry), a type from a crate that cannot name anything here.

pub mod actor;
pub mod lidar;
pub mod live;
pub mod log;
pub mod log_reader;
pub mod mcap_walk;
pub mod motion_watch;
pub mod obstacles;
pub mod odometry;
pub mod profile;
pub mod radio;
pub mod recover;
pub mod run;
pub mod scenario;
pub mod scenario_file;
pub mod seeds;
pub mod transport;
pub mod units;
pub mod world;

pub use run::{Observer, RunError, RunSummary, TickRecord, run};
pub use scenario::Scenario;
