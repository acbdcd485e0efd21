//! `--transport zenoh` and `formation robot`, end to end: real processes, real Zenoh
//! sessions on loopback, and a ROS 2-style node written with clients nobody here wrote.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn formation_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_formation"))
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "formation-zenoh-tests-{}-{name}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

fn run_log(dir: &Path, scenario: &str, steps: u64, extra: &[&str]) -> Vec<u8> {
    let out = dir.join(format!("{scenario}-{}.mcap", extra.join("-")));
    let status = Command::new(formation_bin())
        .args(["run", scenario, "--seed", "5", "--quiet", "--steps"])
        .arg(steps.to_string())
        .arg("--out")
        .arg(&out)
        .args(extra)
        .status()
        .expect("formation runs");
    assert!(status.success(), "{scenario} {extra:?}: {status}");
    std::fs::read(&out).expect("log written")
}

/// A world with `--external-robots`, its endpoint, and its stderr drained in the
/// background (so that it never blocks on a full pipe).
fn world_waiting_for(ids: &str, steps: u64, summary: &Path, log: &Path) -> (Child, String) {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut command = Command::new(formation_bin());
    // Its own process group, as a shell gives a job: Ctrl-C goes to the group.
    std::os::unix::process::CommandExt::process_group(&mut command, 0);
    let mut world = command
        .args(["run", "defensive", "--seed", "2", "--quiet"])
        .args(["--transport", "zenoh"])
        .args(["--zenoh-listen", &endpoint, "--external-robots", ids])
        .args(["--steps", &steps.to_string(), "--summary"])
        .arg(summary)
        .arg("--out")
        .arg(log)
        .stderr(Stdio::piped())
        .spawn()
        .expect("world starts");
    let stderr = world.stderr.take().expect("piped");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    // The world says where it listens before it waits for the robots.
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(line) if line.contains("waiting for external robots") => break,
            Ok(_) => continue,
            Err(_) => panic!("the world never said it was waiting"),
        }
    }
    (world, endpoint)
}

fn robot(id: usize, endpoint: &str) -> Child {
    Command::new(formation_bin())
        .args(["robot", "--id", &id.to_string(), "--connect", endpoint])
        .spawn()
        .expect("robot starts")
}

fn wait_with_timeout(child: &mut Child, limit: Duration) -> Option<std::process::ExitStatus> {
    let deadline = Instant::now() + limit;
    while Instant::now() < deadline {
        if let Ok(Some(status)) = child.try_wait() {
            return Some(status);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    None
}

/// Ctrl-C at a terminal: SIGINT to the child's whole process group.
fn interrupt(child: &Child) {
    let status = Command::new("kill")
        .args(["-INT", "--", &format!("-{}", child.id())])
        .status()
        .expect("kill runs");
    assert!(status.success());
}

mod same_log {
    use super::*;

    /// The transport only carries: a seed gives the same log, byte for byte, with the
    /// robots as threads or as processes over Zenoh. `switching` sends its first order (a
    /// new formation) over the wire at 120 s (tick 2400); `advance` orders the team to
    /// move at 60 s (tick 1200).
    #[test]
    fn a_seed_gives_a_byte_identical_log_over_zenoh_and_over_threads() {
        let dir = temp_dir("same-log");
        for (scenario, steps) in [("switching", 2500), ("advance", 1400)] {
            let threads = run_log(&dir, scenario, steps, &[]);
            let zenoh = run_log(&dir, scenario, steps, &["--transport", "zenoh"]);
            assert!(threads.len() > 10_000, "{scenario}: a real log");
            assert!(
                threads == zenoh,
                "{scenario}: logs differ ({} vs {} bytes)",
                threads.len(),
                zenoh.len()
            );
        }
    }
}

mod faults {
    use super::*;

    /// A robot process killed mid-run is a failed robot (a wreck) in the summary, and the
    /// world goes on with the others; Ctrl-C then stops the world, which stops the robots
    /// it started (they are not in its process group, so Ctrl-C does not kill them).
    #[test]
    fn a_killed_robot_process_is_a_failed_robot_and_the_world_goes_on() {
        let dir = temp_dir("killed");
        let summary = dir.join("summary.json");
        let (mut world, endpoint) =
            world_waiting_for("2", 10_000_000, &summary, &dir.join("killed.mcap"));
        let mut victim = robot(2, &endpoint);
        std::thread::sleep(Duration::from_millis(1500));
        victim.kill().expect("kill the robot");
        let _ = victim.wait();
        std::thread::sleep(Duration::from_millis(1000));
        assert_eq!(
            world.try_wait().expect("world status"),
            None,
            "the world died too"
        );
        interrupt(&world);
        let status = wait_with_timeout(&mut world, Duration::from_secs(30)).expect("world ends");
        // Interrupted runs exit 1 with their log and summary complete.
        assert_eq!(status.code(), Some(1));
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&summary).expect("summary written"))
                .expect("summary is JSON");
        let failed = json["failed_robots"].as_array().expect("failed_robots");
        assert_eq!(failed.len(), 1, "{failed:?}");
        assert_eq!(failed[0][0], 2);
        assert!(
            failed[0][1]
                .as_str()
                .is_some_and(|why| why.contains("robot process ended")),
            "{failed:?}"
        );
        assert!(json["steps"].as_u64().is_some_and(|s| s > 10), "{json}");
    }

    /// A robot whose world is gone ends by itself, cleanly.
    #[test]
    fn a_robot_ends_when_its_world_disappears() {
        let dir = temp_dir("world-gone");
        let (mut world, endpoint) =
            world_waiting_for("0", 10_000_000, &dir.join("s.json"), &dir.join("w.mcap"));
        let mut brain = robot(0, &endpoint);
        std::thread::sleep(Duration::from_millis(1500));
        world.kill().expect("kill the world");
        let _ = world.wait();
        let status =
            wait_with_timeout(&mut brain, Duration::from_secs(20)).expect("the robot ends");
        assert!(status.success(), "{status}");
    }

    /// A second process for a robot that is already connected is refused (exit 2, one
    /// line); the first one goes on.
    #[test]
    fn a_second_process_for_the_same_robot_is_refused() {
        let dir = temp_dir("twice");
        let summary = dir.join("s.json");
        let (mut world, endpoint) =
            world_waiting_for("0", 10_000_000, &summary, &dir.join("w.mcap"));
        let mut first = robot(0, &endpoint);
        std::thread::sleep(Duration::from_millis(1000));
        let second = Command::new(formation_bin())
            .args(["robot", "--id", "0", "--connect", &endpoint])
            .output()
            .expect("robot runs");
        assert_eq!(second.status.code(), Some(2));
        let stderr = String::from_utf8_lossy(&second.stderr);
        assert!(stderr.contains("robot 0 is already connected"), "{stderr}");
        assert_eq!(
            first.try_wait().expect("status"),
            None,
            "the first one ended"
        );
        interrupt(&world);
        let status = wait_with_timeout(&mut world, Duration::from_secs(30)).expect("ends");
        assert_eq!(status.code(), Some(1));
        let status = wait_with_timeout(&mut first, Duration::from_secs(20)).expect("ends");
        assert!(status.success(), "{status}");
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&summary).expect("summary"))
                .expect("JSON");
        assert_eq!(json["failed_robots"], serde_json::json!([]), "{json}");
    }

    /// A port of 0 cannot be told to robots: refused before anything starts.
    #[test]
    fn listening_on_port_0_is_bad_input() {
        let out = Command::new(formation_bin())
            .args(["run", "defensive", "--steps", "10", "--transport", "zenoh"])
            .args(["--zenoh-listen", "tcp/127.0.0.1:0"])
            .output()
            .expect("runs");
        assert_eq!(out.status.code(), Some(2));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains("--zenoh-listen tcp/127.0.0.1:0"),
            "{stderr}"
        );
    }

    /// A robot that cannot reach its world says so and exits 2 after its timeout.
    #[test]
    fn a_robot_that_cannot_reach_the_world_exits_2_with_one_line() {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .expect("a free port")
            .port();
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let started = Instant::now();
        let out = Command::new(formation_bin())
            .args(["robot", "--id", "0", "--connect", &endpoint])
            .args(["--connect-timeout-s", "1"])
            .output()
            .expect("robot runs");
        assert_eq!(out.status.code(), Some(2));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains(&format!("cannot reach the world at {endpoint}")),
            "{stderr}"
        );
        assert!(started.elapsed() < Duration::from_secs(15));
    }
}

mod ros2_interop {
    use super::*;

    /// A node written with eclipse-zenoh, rosbags and mcap (tests/interop/ros2_node.py):
    /// it decodes robot 0's scans as LaserScans, drives robot 0 with Twists the world
    /// accepts, and reads the log. `pip install -r tests/interop/requirements.txt` first.
    #[test]
    fn a_ros_2_node_reads_scans_and_drives_an_external_robot() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let script = root.join("tests/interop/ros2_node.py");
        let out = Command::new("python3")
            .arg(&script)
            .arg(formation_bin())
            .arg(temp_dir("ros2"))
            .output()
            .expect("python3 runs");
        let stdout = String::from_utf8_lossy(&out.stdout);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !stderr.contains("ModuleNotFoundError"),
            "install the interop clients: pip install -r tests/interop/requirements.txt\n{stderr}"
        );
        assert!(out.status.success(), "{stdout}\n{stderr}");
        assert!(stdout.starts_with("ok: "), "{stdout}");
    }
}
