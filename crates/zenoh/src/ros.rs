//! The ROS 2 messages robots exchange with the world, and where rmw_zenoh puts them.
//!
//! A ROS 2 node on rmw_zenoh (Jazzy or later) publishes a topic's samples on the key
//! expression `<domain>/<topic>/<type>/<type hash>` (rmw_zenoh's `docs/design.md`), with
//! the topic's leading slash dropped and the type mangled as DDS names it
//! (`sensor_msgs::msg::dds_::LaserScan_`). The world publishes each robot's scan there
//! and reads its drive command from there, so such a node can subscribe to a scan or
//! drive a robot with nothing of ours.

use serde::{Deserialize, Serialize};

/// The ROS 2 domain the world and its robots use.
pub const DOMAIN: u32 = 0;

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

impl Time {
    /// A time `ns` nanoseconds after zero (the run's start), saturating at i32 seconds.
    pub fn from_ns(ns: u64) -> Time {
        Time {
            sec: i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX),
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Header {
    /// When the data was measured (simulated time since the run started).
    pub stamp: Time,
    /// The frame the data is in.
    pub frame_id: String,
}

/// `sensor_msgs/msg/LaserScan`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct LaserScan {
    /// Stamp and sensor frame (`robot_<i>/lidar`).
    pub header: Header,
    /// Angle of the first beam, rad.
    pub angle_min: f32,
    /// Angle of the last beam, rad.
    pub angle_max: f32,
    /// Angle between beams, rad.
    pub angle_increment: f32,
    /// Time between beams, s (0: the simulated lidar takes a revolution at once).
    pub time_increment: f32,
    /// Time between scans, s.
    pub scan_time: f32,
    /// Shortest range reported, m.
    pub range_min: f32,
    /// Longest range reported, m.
    pub range_max: f32,
    /// One range per beam, m (+inf: no return).
    pub ranges: Vec<f32>,
    /// Empty: the simulated lidar measures no intensity.
    pub intensities: Vec<f32>,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Twist`: a drive command in the body frame (REP 103: x forward,
/// y left, z up).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Twist {
    /// m/s.
    pub linear: Vector3,
    /// rad/s.
    pub angular: Vector3,
}

impl From<formation_core::law::DriveCommand> for Twist {
    fn from(c: formation_core::law::DriveCommand) -> Twist {
        Twist {
            linear: Vector3 {
                x: c.forward,
                y: c.lateral,
                z: 0.0,
            },
            angular: Vector3 {
                x: 0.0,
                y: 0.0,
                z: c.yaw_rate,
            },
        }
    }
}

impl From<Twist> for formation_core::law::DriveCommand {
    fn from(t: Twist) -> formation_core::law::DriveCommand {
        formation_core::law::DriveCommand {
            forward: t.linear.x,
            lateral: t.linear.y,
            yaw_rate: t.angular.z,
        }
    }
}

/// A ROS 2 message type as rmw_zenoh names it in key expressions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RosType {
    /// DDS-mangled name, e.g. `sensor_msgs::msg::dds_::LaserScan_`.
    pub dds_name: &'static str,
    /// The type's RIHS01 hash (REP 2011) as ROS 2 Jazzy computes it.
    pub hash: &'static str,
}

/// `sensor_msgs/msg/LaserScan`.
pub const LASER_SCAN: RosType = RosType {
    dds_name: "sensor_msgs::msg::dds_::LaserScan_",
    hash: LASER_SCAN_HASH,
};

/// `geometry_msgs/msg/Twist`.
pub const TWIST: RosType = RosType {
    dds_name: "geometry_msgs::msg::dds_::Twist_",
    hash: TWIST_HASH,
};

// The hashes ROS 2 Jazzy computes (`ros2 topic info -v`; rosbags' `hash_rihs01` with its
// Jazzy typestore gives the same).
const LASER_SCAN_HASH: &str =
    "RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828";
const TWIST_HASH: &str = "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a";

/// The key expression rmw_zenoh publishes `topic` (absolute, e.g. `/robot_0/scan`) of
/// type `ty` on, in [`DOMAIN`].
pub fn topic_key(topic: &str, ty: RosType) -> String {
    format!(
        "{DOMAIN}/{}/{}/{}",
        topic.trim_start_matches('/'),
        ty.dds_name,
        ty.hash
    )
}

/// The attachment rmw_zenoh (Jazzy 0.2.4 and later) requires on every sample, and drops
/// a sample without: the sequence number (i64, from 1), the source timestamp (i64 ns)
/// and the publisher's gid (a length byte, 16, then 16 bytes), little endian
/// (zenoh-ext's serialization of that tuple).
pub fn attachment(sequence_number: i64, source_timestamp_ns: i64, gid: [u8; 16]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(33);
    bytes.extend_from_slice(&sequence_number.to_le_bytes());
    bytes.extend_from_slice(&source_timestamp_ns.to_le_bytes());
    bytes.push(16);
    bytes.extend_from_slice(&gid);
    bytes
}

/// A publisher gid that names what publishes: `role` (b's' the world's scan of a robot,
/// b'c' a robot's command) and the robot id.
pub fn gid(role: u8, id: usize) -> [u8; 16] {
    let mut g = [0u8; 16];
    g[..8].copy_from_slice(b"formatio");
    g[8] = role;
    g[9..13].copy_from_slice(&(id as u32).to_le_bytes());
    g
}

/// `formation_core`'s scan as a ROS 2 `LaserScan` of robot `id` at `time_ns` (ranges
/// narrowed to f32, as the message has them).
pub fn laser_scan(
    id: usize,
    scan: &formation_core::perception::LidarScan,
    time_ns: u64,
    period_s: f64,
) -> LaserScan {
    let last = scan.ranges.len().saturating_sub(1);
    LaserScan {
        header: Header {
            stamp: Time::from_ns(time_ns),
            frame_id: format!("robot_{id}/lidar"),
        },
        angle_min: scan.angle_min as f32,
        angle_max: scan.beam_angle(last) as f32,
        angle_increment: scan.angle_increment as f32,
        time_increment: 0.0,
        scan_time: period_s as f32,
        range_min: 0.0,
        range_max: scan.range_max as f32,
        ranges: scan.ranges.iter().map(|&r| r as f32).collect(),
        intensities: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cdr::{decode, encode};

    #[test]
    fn a_twist_is_48_bytes_of_f64_after_the_header() {
        let t = Twist {
            linear: Vector3 {
                x: 0.5,
                y: 0.0,
                z: 0.0,
            },
            angular: Vector3 {
                x: 0.0,
                y: 0.0,
                z: -0.25,
            },
        };
        let bytes = encode(&t);
        assert_eq!(bytes.len(), 4 + 48);
        assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
        assert_eq!(&bytes[4..12], &0.5f64.to_le_bytes());
        assert_eq!(&bytes[44..52], &(-0.25f64).to_le_bytes());
        assert_eq!(decode::<Twist>(&bytes), Ok(t));
    }

    #[test]
    fn a_laser_scan_lays_out_as_ros_2_does() {
        let scan = LaserScan {
            header: Header {
                stamp: Time { sec: 3, nanosec: 7 },
                frame_id: "ab".into(),
            },
            ranges: vec![1.0, f32::INFINITY],
            ..LaserScan::default()
        };
        let bytes = encode(&scan);
        // stamp (8), frame_id: length 3 then "ab\0" (7), pad to 4 (1), 7 f32 (28),
        // ranges: length then 2 f32 (12), intensities: length 0 (4).
        assert_eq!(bytes.len(), 4 + 8 + 7 + 1 + 28 + 12 + 4);
        assert_eq!(&bytes[12..16], &3u32.to_le_bytes());
        assert_eq!(&bytes[16..19], b"ab\0");
        assert_eq!(decode::<LaserScan>(&bytes), Ok(scan));
    }

    #[test]
    fn the_attachment_is_33_bytes_as_rmw_zenoh_reads_it() {
        let a = attachment(1, 50_000_000, gid(b's', 3));
        assert_eq!(a.len(), 33);
        assert_eq!(&a[..8], &1i64.to_le_bytes());
        assert_eq!(&a[8..16], &50_000_000i64.to_le_bytes());
        assert_eq!(a[16], 16);
    }

    #[test]
    fn keys_follow_rmw_zenoh() {
        assert_eq!(
            topic_key("/robot_0/scan", LASER_SCAN),
            "0/robot_0/scan/sensor_msgs::msg::dds_::LaserScan_/\
             RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828"
        );
        assert_eq!(
            topic_key("/robot_12/cmd_vel", TWIST),
            "0/robot_12/cmd_vel/geometry_msgs::msg::dds_::Twist_/\
             RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
        );
    }
}
