//! The formation's own messages and where every message of a run lives.
//!
//! Per robot `<i>`, in ROS 2 domain 0 with rmw_zenoh's key layout ([`crate::ros`]):
//!
//! | key (topic)                | type                         | from → to      |
//! |----------------------------|------------------------------|----------------|
//! | `robot_<i>/scan`           | `sensor_msgs/msg/LaserScan`  | world → anyone |
//! | `robot_<i>/cmd_vel`        | `geometry_msgs/msg/Twist`    | robot → world  |
//! | `robot_<i>/formation/input`  | `formation_msgs/msg/StepInput`  | world → robot |
//! | `robot_<i>/formation/output` | `formation_msgs/msg/StepOutput` | robot → world |
//!
//! and outside ROS's namespace: the queryable `formation/robot_<i>/config` (the robot's
//! `RobotConfig`, asked for once: the robot's hello), the stop key
//! `formation/robot_<i>/stop`, and liveliness tokens `formation/world/alive` and
//! `formation/robot_<i>/alive` (a process that ends, however it ends, loses its token).
//!
//! `StepInput` carries the whole `RobotInput` a robot thread would get, the scan at f64:
//! the `LaserScan` narrows ranges to f32, and a brain fed f32 ranges would not replay the
//! in-process run bit for bit. Both are CDR ([`crate::cdr`]); `msg/formation.idl` gives
//! their layout.

use formation_core::robot::{RobotInput, RobotOutput};
use serde::{Deserialize, Serialize};

use crate::ros::{LASER_SCAN, RosType, TWIST, topic_key};

/// `formation_msgs/msg/StepInput`: the world's question to a robot for one tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepInput {
    /// The world's tick: only pairs the answer with this question (the robot numbers the
    /// ticks it is given on its own counter).
    pub world_tick: u64,
    /// Everything the robot senses and hears this tick.
    pub input: RobotInput,
}

/// `formation_msgs/msg/StepOutput`: a robot's answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepOutput {
    /// The `world_tick` of the question answered.
    pub world_tick: u64,
    /// What the robot decided (its drive command is also published as a `Twist`).
    pub output: RobotOutput,
}

/// `formation_msgs/msg/StepInput`, named as rmw_zenoh names a type without a hash.
pub const STEP_INPUT: RosType = RosType {
    dds_name: "formation_msgs::msg::dds_::StepInput_",
    hash: "TypeHashNotSupported",
};

/// `formation_msgs/msg/StepOutput`.
pub const STEP_OUTPUT: RosType = RosType {
    dds_name: "formation_msgs::msg::dds_::StepOutput_",
    hash: "TypeHashNotSupported",
};

/// The keys of robot `id`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RobotKeys {
    /// `robot_<i>/scan` (LaserScan).
    pub scan: String,
    /// `robot_<i>/cmd_vel` (Twist).
    pub cmd_vel: String,
    /// `robot_<i>/formation/input` (StepInput).
    pub input: String,
    /// `robot_<i>/formation/output` (StepOutput).
    pub output: String,
    /// The robot's configuration (queryable; asking is the robot's hello).
    pub config: String,
    /// Put on it to stop the robot.
    pub stop: String,
    /// The robot process's liveliness token.
    pub alive: String,
}

impl RobotKeys {
    /// The keys of robot `id`.
    pub fn of(id: usize) -> RobotKeys {
        RobotKeys {
            scan: topic_key(&format!("/robot_{id}/scan"), LASER_SCAN),
            cmd_vel: topic_key(&format!("/robot_{id}/cmd_vel"), TWIST),
            input: topic_key(&format!("/robot_{id}/formation/input"), STEP_INPUT),
            output: topic_key(&format!("/robot_{id}/formation/output"), STEP_OUTPUT),
            config: format!("formation/robot_{id}/config"),
            stop: format!("formation/robot_{id}/stop"),
            alive: format!("formation/robot_{id}/alive"),
        }
    }
}

/// The world's liveliness token: robots end when it goes.
pub const WORLD_ALIVE: &str = "formation/world/alive";

/// A Zenoh session configuration with no scouting (no multicast, no gossip): peers
/// meet only at the endpoints given.
pub fn session_config(
    mode: Mode,
    listen: Option<&str>,
    connect: Option<&str>,
) -> Result<zenoh::Config, String> {
    let mut c = zenoh::Config::default();
    let mut set = |key: &str, value: String| {
        c.insert_json5(key, &value)
            .map_err(|e| format!("zenoh config {key} = {value}: {e}"))
    };
    set("mode", format!("\"{}\"", mode.name()))?;
    set("scouting/multicast/enabled", "false".into())?;
    set("scouting/gossip/enabled", "false".into())?;
    let endpoint = |e: &str| serde_json::to_string(&[e]).unwrap_or_default();
    set(
        "listen/endpoints",
        listen.map_or_else(|| "[]".into(), endpoint),
    )?;
    if let Some(e) = connect {
        set("connect/endpoints", endpoint(e))?;
        if let Mode::Client { timeout_ms } = mode {
            // Retry the world for this long, then fail (a robot may start before it).
            set("connect/timeout_ms", timeout_ms.to_string())?;
            set("connect/exit_on_failure", "true".into())?;
        }
    }
    Ok(c)
}

/// How a session takes part.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The world: a peer that listens.
    Peer,
    /// A robot: a client of the world, trying to reach it for `timeout_ms`.
    Client {
        /// How long to try, ms.
        timeout_ms: u64,
    },
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client { .. } => "client",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cdr::{decode, encode};

    /// `msg/formation.idl`'s worked example: a default `StepOutput` is 132 body bytes,
    /// with the broadcast's `from` at body offset 64 and 4 bytes of padding before its
    /// `turret_in_body` at 96.
    #[test]
    fn the_idl_worked_example_is_the_real_layout() {
        let mut step = StepOutput {
            world_tick: 7,
            output: RobotOutput::default(),
        };
        step.output.broadcast.from = 3;
        step.output.broadcast.turret_in_body = 0.5;
        let bytes = encode(&step);
        assert_eq!(bytes.len(), 4 + 132);
        let body = &bytes[4..];
        assert_eq!(&body[0..8], &7u64.to_le_bytes());
        assert_eq!(&body[64..72], &3u64.to_le_bytes());
        assert_eq!(&body[92..96], &[0, 0, 0, 0]);
        assert_eq!(&body[96..104], &0.5f64.to_le_bytes());
        assert_eq!(decode::<StepOutput>(&bytes), Ok(step));
    }

    /// A robot's whole input crosses the wire exactly (f64 scans, NaN and ∞ included),
    /// which is what keeps the log byte-identical.
    #[test]
    fn a_step_input_round_trips_bit_for_bit() {
        let mut input = RobotInput::default();
        input.scan.ranges = vec![1.25, f64::INFINITY, f64::NAN, 1e-300];
        input.odometry.rotation = -0.1;
        let step = StepInput {
            world_tick: 42,
            input,
        };
        let back: StepInput = decode(&encode(&step)).expect("decodes");
        assert_eq!(back.world_tick, 42);
        let bits = |v: &[f64]| v.iter().map(|r| r.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&back.input.scan.ranges), bits(&step.input.scan.ranges));
        assert_eq!(back.input.odometry, step.input.odometry);
    }

    /// Bytes that are not a message are an error, never a panic.
    #[test]
    fn garbage_is_an_error() {
        assert!(decode::<StepInput>(&[]).is_err());
        assert!(decode::<StepInput>(&[0, 1, 0, 0, 9]).is_err());
        assert!(decode::<StepInput>(&[0, 0, 0, 0, 0, 0, 0, 0]).is_err());
        let mut huge = vec![0, 1, 0, 0];
        huge.extend_from_slice(&[0xff; 64]);
        assert!(decode::<StepInput>(&huge).is_err());
    }
}
