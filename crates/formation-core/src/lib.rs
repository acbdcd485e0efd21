//! `formation-core`: the embeddable brain of one formation-keeping robot.
//!
//! Everything here is a pure function of its inputs: no I/O, no threads, no clock, no
//! random number generator. Time is passed in as integer nanoseconds; every vector names
//! its frame (`_in_body` = the robot's own body frame, x forward, y left).
//!
//! Layout (one concern per module):
//! - [`formation`]: commanded shapes (vertices or distance matrix, scale, sensing graph)
//!   and their validation.
//! - [`families`]: shapes for any team size on sparse rigid graphs (ring, grid, wedge,
//!   line).
//! - [`rigidity`]: rigidity matrix, rank test, rigidity eigenvalue, Laplacian λ2.
//! - [`law`]: control laws (`aligned`, the default, which on sparse graphs agrees on a
//!   common frame by consensus, [`law::frame`]; `squared`; the source's `seed`),
//!   collision filter and repulsion, the braking barrier on the executed command, orders
//!   to move the formation as one body ([`law::motion`]: advance, turn, patrol), and the
//!   tracked-drive helper that turns a body-frame velocity into (forward speed, yaw rate).
//! - [`jam`]: noticing that the safety layers have a robot stuck far from its slot, and
//!   backing out.
//! - [`metrics`]: Lyapunov function, distance errors, label-free shape error.
//! - [`orientation`]: turret control from relative measurements (defensive, consensus).
//! - [`perception`]: lidar scan → segments → hull detections in the body frame.
//! - [`association`]: detections → neighbour identities (radioed ranges and bearings,
//!   tracking, correction of names a peer contradicts).
//! - [`assignment`]: optimal assignment (Hungarian algorithm) shared by the above.
//! - [`survivors`]: who is still alive, judged by each robot from gossiped radio
//!   heartbeats, and the reduced formation the survivors hold (a deterministic function
//!   of the survivor set, so survivors that agree on the set agree on who goes where).
//! - [`target`]: the target as each robot knows it (own lidar or radio, in the
//!   formation's frame) and the order to advance on it.
//! - [`detour`]: the heading that takes the formation around the obstacles its robots
//!   see and radio, on an order to advance on the target.
//! - [`robot`]: one robot's whole tick (operator orders → survivors → perception →
//!   association → law → drive → barrier → turret) as a pure `step(input) -> output`.
//!
//! # Embedding example
//!
//! A robot that sees two neighbours computes its command from their body-frame positions:
//!
//! ```
//! use formation_core::{Formation, law::{Law, LawParams, NeighbourView}};
//! use nalgebra::Vector2;
//!
//! // A square of side 8 m on the complete graph.
//! let square = Formation::defensive(8.0).unwrap();
//! let me = 0;
//! // Neighbours I identified, in my body frame (x forward, y left), in metres.
//! let seen = [
//!     NeighbourView { id: 1, position_in_body: Vector2::new(9.0, 0.0) },
//!     NeighbourView { id: 3, position_in_body: Vector2::new(0.0, 7.0) },
//! ];
//! let params = LawParams::default();
//! let v_in_body = Law::Squared.velocity(&square, me, &seen, &params);
//! // Too far from 1 (9 > 8): move towards it; too close to 3 (7 < 8): move away.
//! assert!(v_in_body.x > 0.0 && v_in_body.y < 0.0);
//! ```

pub mod assignment;
pub mod association;
pub mod detour;
mod error;
pub mod families;
pub mod formation;
pub mod jam;
pub mod law;
pub mod metrics;
pub mod orientation;
pub mod perception;
pub mod rejoin;
pub mod rigidity;
pub mod robot;
pub mod survivors;
pub mod target;

pub use error::FormationError;
pub use formation::{Formation, RobotId};
pub use rigidity::{GlobalRigidity, RigidityReport};

/// Re-export of the linear algebra crate the public API speaks.
pub use nalgebra;

/// The README's embedding example, compiled as a doc test so it cannot rot.
#[cfg(doctest)]
#[doc = include_str!("../../../README.md")]
struct ReadmeDoctests;
