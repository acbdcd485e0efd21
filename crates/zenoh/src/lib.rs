//! `formation-zenoh`: robots as separate processes over Zenoh, in ROS 2's wire format.
//!
//! - [`world`]: the world's side, a `formation_sim::transport::Transport` whose robots
//!   are processes (or ROS 2 nodes) reached through one Zenoh peer.
//! - [`robot`]: one robot's brain as its own process (`formation robot`).
//! - [`ros`]: the ROS 2 messages (`LaserScan`, `Twist`) and rmw_zenoh's key expressions.
//! - [`wire`]: the formation's own messages and every key a run uses.
//! - [`cdr`]: ROS 2's serialized form (encapsulation header + CDR).
//!
//! The lockstep, tick pairing, timeouts and failures are the threads' ([`world`] keeps
//! them), so a seed gives the same run, and the same MCAP log, on either transport.

pub mod cdr;
pub mod robot;
pub mod ros;
pub mod wire;
pub mod world;
