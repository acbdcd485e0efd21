//! The real `formation` binary, end to end. One module per topic.

use std::path::{Path, PathBuf};

use assert_cmd::Command;

fn formation() -> Command {
    Command::cargo_bin("formation").expect("the formation binary is built with the tests")
}

fn temp_dir(name: &str) -> PathBuf {
    let dir =
        std::env::temp_dir().join(format!("formation-cli-tests-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

fn run_to(dir: &Path, file: &str, extra: &[&str]) -> PathBuf {
    run_steps(dir, file, 300, extra)
}

/// `formation run defensive --seed 3 --quiet --steps <steps>`, to add to.
fn defensive_run(steps: u64) -> Command {
    let mut cmd = formation();
    cmd.args([
        "run",
        "defensive",
        "--seed",
        "3",
        "--quiet",
        "--steps",
        &steps.to_string(),
    ]);
    cmd
}

fn run_steps(dir: &Path, file: &str, steps: u64, extra: &[&str]) -> PathBuf {
    let out = dir.join(file);
    defensive_run(steps)
        .arg("--out")
        .arg(&out)
        .args(extra)
        .assert()
        .success();
    out
}

fn inspect_json(path: &Path) -> serde_json::Value {
    let out = formation()
        .arg("inspect")
        .arg(path)
        .arg("--json")
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("inspect --json prints JSON")
}

mod logs {
    use super::*;

    /// A run writes an MCAP file that `inspect` reads back with every topic, one message
    /// per tick on each per-tick topic, and a time span of (steps − 1) · dt.
    #[test]
    fn run_writes_an_mcap_that_inspect_reads_back() {
        let dir = temp_dir("logs");
        let log = run_to(&dir, "run.mcap", &[]);
        let report = inspect_json(&log);
        assert!(
            report["problems"].as_array().unwrap().is_empty(),
            "{report}"
        );
        let topics = report["topics"].as_array().unwrap();
        let count = |t: &str| {
            topics
                .iter()
                .find(|x| x["topic"] == t)
                .map(|x| x["messages"].as_u64().unwrap())
        };
        for t in ["/tf", "/scene", "/metrics", "/ground_truth"] {
            assert_eq!(count(t), Some(300), "{t}");
        }
        for i in 0..4 {
            assert_eq!(count(&format!("/robot_{i}/scan")), Some(300));
            assert_eq!(count(&format!("/robot_{i}/detections")), Some(300));
            assert_eq!(count(&format!("/robot_{i}/command")), Some(300));
        }
        let schema = |t: &str| {
            topics
                .iter()
                .find(|x| x["topic"] == t)
                .map(|x| x["schema"].as_str().unwrap().to_owned())
        };
        assert_eq!(schema("/tf").as_deref(), Some("foxglove.FrameTransforms"));
        assert_eq!(
            schema("/robot_0/scan").as_deref(),
            Some("foxglove.LaserScan")
        );
        assert_eq!(schema("/scene").as_deref(), Some("foxglove.SceneUpdate"));
        assert!((report["duration_s"].as_f64().unwrap() - 299.0 * 0.05).abs() < 1e-9);
    }

    /// `--no-log` writes no file anywhere (not even the default `runs/…` path) and runs the
    /// same simulation: its summary matches a logged run's but for the wall clock.
    #[test]
    fn a_run_with_no_log_writes_nothing_and_is_the_same_run() {
        let dir = temp_dir("no-log");
        let (logged, unlogged) = (dir.join("logged.json"), dir.join("unlogged.json"));
        run_to(&dir, "run.mcap", &["--summary", logged.to_str().unwrap()]);
        let quiet_dir = dir.join("cwd");
        std::fs::create_dir_all(&quiet_dir).unwrap();
        defensive_run(300)
            .current_dir(&quiet_dir)
            .args(["--no-log", "--summary"])
            .arg(&unlogged)
            .assert()
            .success();
        let left: Vec<_> = std::fs::read_dir(&quiet_dir).unwrap().collect();
        assert!(left.is_empty(), "--no-log wrote {left:?}");
        let read = |p: &Path| -> serde_json::Value {
            let mut v: serde_json::Value =
                serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap();
            // The wall-clock fields (`Timing`, flattened into the summary).
            for k in [
                "wall_s",
                "actor_round_trip_us",
                "lidar_s",
                "radio_s",
                "exchange_s",
                "metrics_s",
                "observer_s",
                "physics_s",
            ] {
                assert!(v.as_object_mut().unwrap().remove(k).is_some(), "{k}");
            }
            v
        };
        assert_eq!(read(&logged), read(&unlogged));
        // A log path with --no-log is a contradiction, refused before anything runs.
        let out = formation()
            .args(["run", "defensive", "--steps", "10", "--no-log", "--out"])
            .arg(dir.join("x.mcap"))
            .output()
            .unwrap();
        assert!(!out.status.success());
        assert!(String::from_utf8_lossy(&out.stderr).contains("--no-log"));
        assert!(!dir.join("x.mcap").exists());
    }

    /// A damaged run (`damaged`: tank 2 destroyed at 60 s) logs the destruction and the
    /// survivors' reduced formation with its members, and `inspect` judges the survivors'
    /// final poses against it, agreeing with the summary.
    #[test]
    fn a_damaged_run_logs_the_reduced_formation_and_inspect_judges_the_survivors() {
        let dir = temp_dir("damaged");
        let (log, summary) = (dir.join("d.mcap"), dir.join("d.json"));
        formation()
            .args([
                "run", "damaged", "--seed", "1", "--steps", "1600", "--quiet",
            ])
            .arg("--out")
            .arg(&log)
            .arg("--summary")
            .arg(&summary)
            .assert()
            .success();
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
        assert_eq!(s["survivors"], serde_json::json!([0, 1, 3]));
        assert_eq!(s["survivors_agree"], true);
        assert_eq!(s["destroyed"][0]["thread_ended"], true);
        assert_eq!(s["converged"], true, "{s}");
        let report = inspect_json(&log);
        assert!(
            report["problems"].as_array().unwrap().is_empty(),
            "{report}"
        );
        assert_eq!(report["formation"]["name"], "defensive less 1");
        assert_eq!(report["formation"]["members"], "[0,1,3]");
        let inspected = report["final_errors"]["max_error"].as_f64().unwrap();
        let summarised = s["final_max_error"].as_f64().unwrap();
        assert!(
            (inspected - summarised).abs() < 1e-6,
            "{inspected} vs {summarised}"
        );
        let topics = report["topics"].as_array().unwrap();
        let count = |t: &str| {
            topics
                .iter()
                .find(|x| x["topic"] == t)
                .map(|x| x["messages"].as_u64().unwrap())
        };
        // Robot 2 answered for 60 s (1200 ticks) and never again.
        assert_eq!(count("/robot_2/command"), Some(1200));
        assert_eq!(count("/robot_0/command"), Some(1600));
    }

    /// The summary JSON has the documented fields, and its final errors agree with what
    /// `inspect` recomputes from the logged ground truth.
    #[test]
    fn summary_json_agrees_with_inspect() {
        let dir = temp_dir("summary");
        let summary_path = dir.join("summary.json");
        let log = run_to(
            &dir,
            "run.mcap",
            &["--summary", summary_path.to_str().unwrap()],
        );
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&summary_path).unwrap()).unwrap();
        for field in [
            "converged",
            "converged_step",
            "final_max_error",
            "final_max_error_rel",
            "final_rms_error",
            "shape_error",
            "lyapunov_initial",
            "lyapunov_final",
            "contacts",
            "min_clearance",
            "rays_cast",
            "wall_s",
            "seed",
            "law",
            "robots",
            "steps",
        ] {
            assert!(
                summary.get(field).is_some(),
                "summary lacks {field}: {summary}"
            );
        }
        let report = inspect_json(&log);
        let fin = &report["final_errors"];
        for (a, b) in [
            ("final_max_error", "max_error"),
            ("final_rms_error", "rms_error"),
            ("shape_error", "shape_error"),
            ("lyapunov_final", "lyapunov"),
        ] {
            let (x, y) = (summary[a].as_f64().unwrap(), fin[b].as_f64().unwrap());
            assert!(
                (x - y).abs() < 1e-9 * (1.0 + x.abs()),
                "{a} = {x} but inspect says {b} = {y}"
            );
        }
    }

    /// After scheduled orders, `inspect` recomputes the final errors against the
    /// formation commanded last (the log holds one `formation` record per order), as the
    /// summary does.
    #[test]
    fn inspect_follows_scheduled_orders() {
        let dir = temp_dir("orders");
        let (log, summary_path) = (dir.join("switch.mcap"), dir.join("switch.json"));
        formation()
            .args(["run", "switching", "--quiet", "--steps", "4900", "--out"])
            .arg(&log)
            .arg("--summary")
            .arg(&summary_path)
            .assert()
            .success();
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&summary_path).unwrap()).unwrap();
        let report = inspect_json(&log);
        assert_eq!(summary["formation"], "offensive");
        assert_eq!(report["formation"]["name"], "offensive");
        let (x, y) = (
            summary["final_max_error"].as_f64().unwrap(),
            report["final_errors"]["max_error"].as_f64().unwrap(),
        );
        assert!((x - y).abs() < 1e-9 * (1.0 + x), "summary {x}, inspect {y}");
    }

    /// Same seed ⇒ byte-identical MCAP files.
    #[test]
    fn same_seed_gives_byte_identical_logs() {
        let dir = temp_dir("bytes");
        let a = std::fs::read(run_to(&dir, "a.mcap", &[])).unwrap();
        let b = std::fs::read(run_to(&dir, "b.mcap", &[])).unwrap();
        assert!(
            a == b,
            "logs of the same seed differ ({} vs {} bytes)",
            a.len(),
            b.len()
        );
    }

    /// The chunk indexes the writer keeps in a temporary file during the run (not in
    /// memory) all reach the summary: a foreign reader (Python `mcap`,
    /// tests/interop/chunk_index.py) finds one per chunk, in order, each pointing at its
    /// chunk, and reads every message through them. `pip install -r
    /// tests/interop/requirements.txt` first.
    #[test]
    fn a_log_of_several_chunks_indexes_every_chunk() {
        let dir = temp_dir("chunk-index");
        // Chunks end after 1000 ticks at most: 3500 ticks make at least 4.
        let log = run_steps(&dir, "long.mcap", 3500, &[]);
        let script =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/interop/chunk_index.py");
        let out = std::process::Command::new("python3")
            .arg(&script)
            .arg(&log)
            .arg("4")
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

    /// A truncated log (a killed writer) is reported as such, and the complete chunks
    /// before the cut are still read.
    #[test]
    fn truncated_log_reports_the_problem_and_what_is_readable() {
        let dir = temp_dir("truncated");
        // Several chunks (a chunk holds about 880 ticks of this run), so that the cut
        // leaves complete ones before it.
        let log = run_steps(&dir, "run.mcap", 3000, &[]);
        let bytes = std::fs::read(&log).unwrap();
        let cut = dir.join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
        let out = formation()
            .arg("inspect")
            .arg(&cut)
            .arg("--json")
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2));
        let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert!(
            report["problems"].to_string().contains("truncated"),
            "{report}"
        );
        assert!(report["messages"].as_u64().unwrap() > 1000, "{report}");
        assert!(!String::from_utf8_lossy(&out.stderr).contains("panicked"));
    }

    /// `--plot` writes an SVG with the trajectories and both panels.
    #[test]
    fn plot_writes_an_svg() {
        let dir = temp_dir("plot");
        let svg = dir.join("run.svg");
        run_to(&dir, "run.mcap", &["--plot", svg.to_str().unwrap()]);
        let text = std::fs::read_to_string(&svg).unwrap();
        assert!(text.starts_with("<svg") || text.contains("<svg"));
        assert!(text.contains("robot 3") && text.contains("max distance error"));
    }
}

mod bad_input {
    use super::*;

    /// Each bad input exits 2 with one message naming the problem, and never panics.
    #[test]
    fn bad_inputs_exit_2_with_a_message_naming_the_problem() {
        let dir = temp_dir("bad");
        let write = |name: &str, text: &str| {
            let p = dir.join(name);
            std::fs::write(&p, text).unwrap();
            p.to_string_lossy().into_owned()
        };
        let base = "[formation]\nbuiltin = \"defensive\"\n";
        let cases: Vec<(Vec<String>, &str)> = vec![
            (vec!["run".into(), "nosuchshape".into()], "unknown scenario"),
            (
                vec![
                    "run".into(),
                    write(
                        "schedule.toml",
                        &format!("{base}[[schedule]]\nat_s = 5.0\nformation = \"blob\"\n"),
                    ),
                ],
                "schedule[0].formation: unknown built-in \"blob\"",
            ),
            (
                vec![
                    "run".into(),
                    write(
                        "schedule_time.toml",
                        &format!("{base}[[schedule]]\nat_s = -1.0\nformation = \"patrol\"\n"),
                    ),
                ],
                "schedule.at_s = -1",
            ),
            (
                vec![
                    "run".into(),
                    write(
                        "bias.toml",
                        &format!("{base}[lidar]\nbias_per_robot = [0.1, 0, 0, 0, 0]\n"),
                    ),
                ],
                "lidar.bias_per_robot = 5",
            ),
            (
                vec![
                    "run".into(),
                    "switching".into(),
                    "--robots".into(),
                    "5".into(),
                ],
                "schedule[0].formation = 4 robots",
            ),
            (
                vec![
                    "run".into(),
                    dir.join("missing.toml").to_string_lossy().into_owned(),
                ],
                "cannot read scenario file",
            ),
            (
                vec![
                    "run".into(),
                    write("malformed.toml", "[formation\nbuiltin="),
                ],
                "TOML parse error",
            ),
            (
                vec![
                    "run".into(),
                    write("unknown.toml", &format!("{base}colour = 3\n")),
                ],
                "unknown field `colour`",
            ),
            (
                vec![
                    "run".into(),
                    write("type.toml", &format!("{base}steps = \"many\"\n")),
                ],
                "steps",
            ),
            (
                vec![
                    "run".into(),
                    write("nan.toml", &format!("{base}[lidar]\nnoise_sigma = nan\n")),
                ],
                "lidar.noise_sigma",
            ),
            (
                vec![
                    "run".into(),
                    write(
                        "negative.toml",
                        "[formation]\ndistances = [[0, -1, 1], [-1, 0, 1], [1, 1, 0]]\n",
                    ),
                ],
                "distance [0][1] = -1",
            ),
            (
                vec![
                    "run".into(),
                    write(
                        "impossible.toml",
                        "[formation]\ndistances = [[0, 1, 3], [1, 0, 1], [3, 1, 0]]\n",
                    ),
                ],
                "not realizable in the plane",
            ),
            (
                vec![
                    "run".into(),
                    write(
                        "line.toml",
                        "[formation]\nvertices = [[0, 0], [1, 0], [2, 0], [3, 0]]\n",
                    ),
                ],
                "not infinitesimally rigid",
            ),
            (
                vec![
                    "run".into(),
                    write("zero.toml", "[formation]\nvertices = []\n"),
                ],
                "at least 3 robots",
            ),
            (
                vec![
                    "run".into(),
                    write("beams.toml", &format!("{base}[lidar]\nbeams = 0\n")),
                ],
                "lidar.beams",
            ),
            (
                vec![
                    "run".into(),
                    write(
                        "asym.toml",
                        "[formation]\ndistances = [[0, 1, 1], [1, 0, 1], [1, 2, 0]]\n",
                    ),
                ],
                "not symmetric",
            ),
            (
                vec![
                    "run".into(),
                    write(
                        "scale.toml",
                        "[formation]\nbuiltin = \"defensive\"\nscale = -8\n",
                    ),
                ],
                "scale = -8",
            ),
            (
                vec![
                    "run".into(),
                    write("loss.toml", &format!("{base}[radio]\nloss = 1.5\n")),
                ],
                "radio.loss",
            ),
            (
                vec![
                    "run".into(),
                    write(
                        "edges.toml",
                        "[formation]\nbuiltin = \"defensive\"\nedges = [[0, 1], [1, 7]]\n",
                    ),
                ],
                "formation.edges",
            ),
            (
                vec![
                    "run".into(),
                    "defensive".into(),
                    "--law".into(),
                    "magic".into(),
                ],
                "unknown law",
            ),
            (
                vec![
                    "run".into(),
                    "defensive".into(),
                    "--robots".into(),
                    "0".into(),
                ],
                "at least 3 robots",
            ),
            (
                vec!["inspect".into(), write("notmcap.mcap", "hello")],
                "not an MCAP file",
            ),
        ];
        for (args, needle) in &cases {
            let out = formation().args(args).output().unwrap();
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{args:?}: stderr {stderr}");
            assert!(
                stderr.contains(needle),
                "{args:?}: expected {needle:?} in {stderr}"
            );
            assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        }
    }

    /// Hostile scenario files, one class of the "hostile input" issue each: exit 2 and
    /// one bounded line naming the file and the field (and no panic, hang or abort).
    #[test]
    fn hostile_scenario_files_name_the_field() {
        let dir = temp_dir("hostile");
        let base = "[formation]\nbuiltin = \"defensive\"\n";
        let many_vertices: String = (0..1000).map(|k| format!("[{k}, {}], ", k * k)).collect();
        let cases: Vec<(&str, String, &str)> = vec![
            (
                "beams",
                format!("{base}[lidar]\nbeams = 100000000\n"),
                "lidar.beams",
            ),
            (
                "robots",
                "[formation]\nbuiltin = \"polygon\"\nrobots = 1000\n".into(),
                "formation.robots",
            ),
            (
                "million",
                "[formation]\nbuiltin = \"polygon\"\nrobots = 1000000\n".into(),
                "formation.robots",
            ),
            (
                "vertices",
                format!("[formation]\nvertices = [{many_vertices}]\n"),
                "formation.vertices",
            ),
            (
                "huge_box",
                format!("{base}[spawn.box]\nmin = [0, 0]\nmax = [1e300, 1e300]\nclearance = 1\n"),
                "spawn.box.max",
            ),
            (
                "labels",
                format!("{base}[convergence]\nlabels = \"any\"\n"),
                "convergence.labels",
            ),
            (
                "labels_free_large",
                "[formation]\nbuiltin = \"ring\"\nrobots = 64\n[convergence]\nlabels = \"free\"\n"
                    .into(),
                "convergence.labels",
            ),
            (
                "small_box",
                format!("{base}[spawn.box]\nmin = [0, 0]\nmax = [3, 3]\nclearance = 1\n"),
                "spawn.box",
            ),
            (
                "overlap",
                format!("{base}[spawn]\nposes = [[0, 0, 0], [1, 0, 0], [20, 0, 0], [0, 20, 0]]\n"),
                "spawn.poses[1] = [1.0, 0.0, 0.0] is invalid: its hull overlaps that of spawn.poses[0]",
            ),
            (
                "gate",
                format!("{base}[association]\ngate = nan\n"),
                "association.gate",
            ),
            (
                "tolerance",
                format!("{base}[association]\nrange_tolerance = -1\n"),
                "association.range_tolerance",
            ),
            (
                "turn",
                format!("{base}[drive]\nturn_speed = -1\n"),
                "drive.turn_speed",
            ),
            ("dt", format!("dt = 1000000.0\n{base}"), "dt"),
            (
                "mount",
                format!("{base}[lidar]\nmount_x = nan\n"),
                "lidar.mount_x",
            ),
            (
                "timeout",
                format!("robot_timeout_ms = 0\n{base}"),
                "robot_timeout_ms",
            ),
            (
                "gains",
                format!("{base}[gains]\nk_aligned = -1\n"),
                "gains.k_aligned",
            ),
            (
                "scale",
                "[formation]\nbuiltin = \"defensive\"\nscale = 1e300\n".into(),
                "formation.scale",
            ),
            (
                "overflow",
                "[formation]\nvertices = [[1e308, 1e308], [-1e308, 0], [0, 1]]\n".into(),
                "formation.vertices",
            ),
            ("steps", format!("steps = 100000000\n{base}"), "steps"),
            (
                "order",
                format!(
                    "{base}[[schedule]]\nat_s = 10.0\nformation = \"patrol\"\n[[schedule]]\nat_s = 5.0\nformation = \"defensive\"\n"
                ),
                "schedule[1].at_s = 5 is invalid: earlier than schedule[0].at_s = 10",
            ),
            (
                "vertex_xyz",
                "[formation]\nvertices = [[0, 0, 5], [1, 0], [0, 1]]\n".into(),
                "formation.vertices",
            ),
            (
                "edge_triple",
                format!("{base}edges = [[0, 1, 2], [1, 2], [2, 3], [3, 0], [0, 2]]\n"),
                "formation.edges",
            ),
            (
                "pose_pair",
                format!("{base}[spawn]\nposes = [[0, 0, 0], [10, 0], [20, 0, 0], [0, 20, 0]]\n"),
                "spawn",
            ),
            (
                "hull",
                format!("{base}[hull]\nlength = -2\n"),
                "hull.length = -2",
            ),
            ("fov", format!("{base}[lidar]\nfov = 7\n"), "lidar.fov = 7"),
            (
                "both_spawns",
                format!("{base}[spawn]\nposes = [[0, 0, 0]]\n[spawn.box]\nmin = [0, 0]\n"),
                "`spawn`): give one way only",
            ),
            ("type", format!("steps = \"many\"\n{base}"), "steps"),
            (
                "negative",
                format!("{base}[lidar]\nbeams = -3\n"),
                "lidar.beams",
            ),
            (
                "long_string",
                format!("[formation]\nbuiltin = \"{}\"\n", "a".repeat(1_000_000)),
                "formation.builtin",
            ),
            (
                "deep",
                format!("{base}x = {}{}\n", "[".repeat(100_000), "]".repeat(100_000)),
                "x",
            ),
            (
                "big_file",
                format!("{base}# {}\n", "x".repeat(2 << 20)),
                "at most 1048576",
            ),
        ];
        for (name, text, field) in &cases {
            let path = dir.join(format!("{name}.toml"));
            std::fs::write(&path, text).unwrap();
            let out = formation().arg("check").arg(&path).output().unwrap();
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{name}: {stderr:.500}");
            assert!(
                stderr.contains(*field),
                "{name}: expected {field:?} in {stderr:.500}"
            );
            assert!(
                stderr.contains(&format!("{name}.toml")),
                "{name}: {stderr:.500}"
            );
            assert_eq!(
                stderr.trim_end().lines().count(),
                1,
                "{name}: {stderr:.500}"
            );
            assert!(stderr.len() < 1000, "{name}: {} bytes", stderr.len());
        }
        let path = dir.join("utf8.toml");
        std::fs::write(&path, b"[formation]\nbuiltin = \"def\xffensive\"\n").unwrap();
        let out = formation().arg("check").arg(&path).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2));
        assert!(stderr.contains("offset 26"), "{stderr}");
    }

    /// A file-level error names the file.
    #[test]
    fn file_errors_name_the_file() {
        let dir = temp_dir("named");
        let p = dir.join("named.toml");
        std::fs::write(
            &p,
            "[formation]\nbuiltin = \"defensive\"\n[drive]\nmax_speed = -1\n",
        )
        .unwrap();
        let out = formation().arg("check").arg(&p).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2));
        assert!(
            stderr.contains("named.toml") && stderr.contains("drive.max_speed = -1"),
            "{stderr}"
        );
    }
}

mod scenarios {
    use super::*;

    /// Every shipped scenario file is valid and rigid.
    #[test]
    fn every_shipped_scenario_checks() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                formation().arg("check").arg(&path).assert().success();
                n += 1;
            }
        }
        assert!(n >= 4);
    }

    /// `check` says which edges a third hull covers: a 64-ring's 64 second-neighbour
    /// edges (pointing to the annulus), none of the 64-annulus's; `run` warns of them.
    #[test]
    fn check_names_the_edges_out_of_view_and_run_warns_of_them() {
        let check = |family: &str| {
            let out = formation()
                .args(["check", family, "--robots", "64"])
                .output()
                .unwrap();
            assert!(out.status.success());
            String::from_utf8(out.stdout).unwrap()
        };
        let ring = check("ring");
        assert!(
            ring.contains("edges in view: 64 of 128; 64 pass within 1.39 m")
                && ring.contains("`annulus`"),
            "{ring}"
        );
        let annulus = check("annulus");
        assert!(annulus.contains("edges in view: all 128"), "{annulus}");
        let run = |family: &str| {
            let out = formation()
                .args([
                    "run", family, "--robots", "64", "--steps", "1", "--no-log", "--quiet",
                ])
                .output()
                .unwrap();
            assert!(out.status.success());
            String::from_utf8(out.stderr).unwrap()
        };
        assert!(run("ring").contains("warning: 64-ring: edges in view: 64 of 128"));
        assert!(!run("annulus").contains("edges in view"));
    }
}

mod interrupt {
    use super::*;

    /// Ctrl-C (SIGINT) ends a long run at the next tick with exit code 1, and the log is
    /// finished: `inspect` finds no problem in it.
    #[test]
    fn ctrl_c_finishes_the_log() {
        let dir = temp_dir("sigint");
        let out = dir.join("long.mcap");
        let bin = assert_cmd::cargo::cargo_bin("formation");
        let mut child = std::process::Command::new(bin)
            .args([
                "run",
                "defensive",
                "--steps",
                "10000000",
                "--quiet",
                "--out",
            ])
            .arg(&out)
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(1500));
        let killed = std::process::Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status()
            .unwrap();
        assert!(killed.success());
        let status = child.wait().unwrap();
        assert_eq!(status.code(), Some(1));
        let report = inspect_json(&out);
        assert!(
            report["problems"].as_array().unwrap().is_empty(),
            "{report}"
        );
        assert!(report["messages"].as_u64().unwrap() > 0);
    }
}

mod conformance {
    use super::*;

    /// Every file of the MCAP project's conformance suite (416 sound files, none a
    /// formation log) is read with exactly the messages it holds, no problem, the note
    /// "not a formation log", and exit 0.
    #[test]
    fn every_conformance_file_is_read_exactly_and_is_not_a_problem() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/mcap-conformance");
        let list = std::fs::read_to_string(dir.join("messages.txt")).unwrap();
        let mut n = 0;
        for line in list.lines().filter(|l| !l.starts_with('#')) {
            let (file, expected) = line.split_once(' ').unwrap();
            let expected: u64 = expected.parse().unwrap();
            let out = formation()
                .arg("inspect")
                .arg(dir.join(file))
                .arg("--json")
                .output()
                .unwrap();
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(0), "{file}: {stderr}");
            let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
            assert_eq!(report["messages"], expected, "{file}: {report}");
            assert_eq!(
                report["problems"],
                serde_json::json!([]),
                "{file}: {report}"
            );
            assert!(
                report["notes"].to_string().contains("not a formation log"),
                "{file}: {report}"
            );
            n += 1;
        }
        assert_eq!(n, 416);
    }

    /// A sound file whose chunks are lz4-compressed (MCAP's other compression; the suite
    /// has none), written by the `mcap` crate's writer, is read whole: not damaged.
    #[test]
    fn an_lz4_compressed_file_is_read_exactly() {
        let dir = temp_dir("lz4");
        let path = dir.join("lz4.mcap");
        let file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Lz4))
            .chunk_size(Some(1024))
            .create(file)
            .unwrap();
        let schema = writer.add_schema("demo", "jsonschema", b"{}").unwrap();
        let channel = writer
            .add_channel(schema, "/demo", "json", &Default::default())
            .unwrap();
        for k in 0..500u32 {
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: k,
                log_time: u64::from(k) * 1_000,
                publish_time: u64::from(k) * 1_000,
            };
            let data = format!(
                "{{\"k\": {k}, \"pad\": \"{}\"}}",
                "x".repeat(k as usize % 40)
            );
            writer
                .write_to_known_channel(&header, data.as_bytes())
                .unwrap();
        }
        writer.finish().unwrap();
        drop(writer);
        let out = formation()
            .arg("inspect")
            .arg(&path)
            .arg("--json")
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "{stderr}");
        let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(report["messages"], 500, "{report}");
        assert!(report["chunks"].as_u64().unwrap() > 1, "{report}");
        assert_eq!(report["problems"], serde_json::json!([]), "{report}");
    }
}

mod damaged_logs {
    use super::*;

    /// Exit code and JSON report of `inspect` on `path`.
    fn inspect_any(path: &Path) -> (i32, serde_json::Value, String) {
        let out = formation()
            .arg("inspect")
            .arg(path)
            .arg("--json")
            .output()
            .expect("runs");
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(!stderr.contains("panicked"), "{stderr}");
        let report = serde_json::from_slice(&out.stdout).expect("inspect --json prints JSON");
        (out.status.code().expect("exited"), report, stderr)
    }

    /// Offset of the `n`th chunk record (from 0), found by following the record lengths.
    fn nth_chunk(bytes: &[u8], n: usize) -> usize {
        let mut pos = 8;
        let mut seen = 0;
        loop {
            if bytes[pos] == 0x06 {
                if seen == n {
                    return pos;
                }
                seen += 1;
            }
            let mut len = [0u8; 8];
            len.copy_from_slice(&bytes[pos + 1..pos + 9]);
            pos += 9 + u64::from_le_bytes(len) as usize;
        }
    }

    /// A log cut anywhere says the file ends inside a record and still reads every
    /// chunk before the cut.
    #[test]
    fn a_cut_log_ends_inside_a_record() {
        let dir = temp_dir("cut");
        // Several chunks (a chunk holds about 880 ticks of this run), so that the cut
        // leaves complete ones before it.
        let log = run_steps(&dir, "run.mcap", 3000, &[]);
        let bytes = std::fs::read(&log).unwrap();
        let cut = dir.join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() / 2 + 7]).unwrap();
        let (code, report, stderr) = inspect_any(&cut);
        assert_eq!(code, 2);
        assert!(stderr.contains("ends inside a record"), "{stderr}");
        assert_eq!(report["finished"], false);
        assert!(report["chunks"].as_u64().unwrap() >= 1, "{report}");
    }

    /// A flipped byte inside a chunk fails its CRC: that chunk's messages are dropped
    /// and counted, the other chunks are read.
    #[test]
    fn a_chunk_that_fails_its_crc_is_dropped_and_counted() {
        let dir = temp_dir("crc");
        let log = run_steps(&dir, "run.mcap", 1000, &[]);
        let sound = inspect_json(&log);
        let mut bytes = std::fs::read(&log).unwrap();
        // Chunk body: message_start_time, message_end_time, uncompressed_size,
        // uncompressed_crc, ...: flip a bit of the stated CRC.
        // The first chunk holds the schemas and channels; the second, messages.
        let at = nth_chunk(&bytes, 1) + 9 + 24;
        bytes[at] ^= 0x01;
        let bad = dir.join("bad.mcap");
        std::fs::write(&bad, &bytes).unwrap();
        let (code, report, _) = inspect_any(&bad);
        assert_eq!(code, 2, "{report}");
        assert_eq!(report["chunks_dropped"], 1, "{report}");
        let dropped = report["messages_dropped"].as_u64().unwrap();
        assert!(dropped > 0, "{report}");
        assert_eq!(
            report["messages"].as_u64().unwrap() + dropped,
            sound["messages"].as_u64().unwrap(),
            "{report}"
        );
    }

    /// A footer whose summary start points past the end of the file is a problem.
    #[test]
    fn a_summary_offset_past_the_end_is_a_problem() {
        let dir = temp_dir("footer");
        let log = run_steps(&dir, "run.mcap", 100, &[]);
        let mut bytes = std::fs::read(&log).unwrap();
        // Footer: opcode, length 20, summary_start, summary_offset_start, crc; end magic.
        let footer = bytes.len() - 8 - 29;
        assert_eq!(bytes[footer], 0x02);
        let past = (bytes.len() as u64 + 1000).to_le_bytes();
        bytes[footer + 9..footer + 17].copy_from_slice(&past);
        let bad = dir.join("bad.mcap");
        std::fs::write(&bad, &bytes).unwrap();
        let (code, report, _) = inspect_any(&bad);
        assert_eq!(code, 2, "{report}");
        assert!(
            report["problems"].to_string().contains("summary start"),
            "{report}"
        );
    }

    /// A chunk that states more uncompressed bytes than the limit is skipped without
    /// being decompressed.
    #[test]
    fn a_chunk_stating_a_huge_size_is_not_decompressed() {
        let dir = temp_dir("bomb");
        let log = run_steps(&dir, "run.mcap", 100, &[]);
        let mut bytes = std::fs::read(&log).unwrap();
        let chunk = nth_chunk(&bytes, 1);
        // Chunk body: message_start_time, message_end_time, uncompressed_size, ...
        let size = chunk + 9 + 16;
        bytes[size..size + 8].copy_from_slice(&(16u64 << 30).to_le_bytes());
        let bad = dir.join("bomb.mcap");
        std::fs::write(&bad, &bytes).unwrap();
        let start = std::time::Instant::now();
        let (code, report, _) = inspect_any(&bad);
        assert_eq!(code, 2, "{report}");
        assert!(
            report["problems"].to_string().contains("over the limit"),
            "{report}"
        );
        assert!(start.elapsed().as_secs() < 10);
    }

    /// A run killed with SIGKILL leaves a log that `recover` rewrites into a finished,
    /// sound file with every message of its complete chunks and the final errors.
    #[test]
    fn a_sigkilled_run_is_recovered() {
        let dir = temp_dir("sigkill");
        let out = dir.join("killed.mcap");
        let bin = assert_cmd::cargo::cargo_bin("formation");
        let mut child = std::process::Command::new(bin)
            .args([
                "run",
                "defensive",
                "--steps",
                "10000000",
                "--quiet",
                "--out",
            ])
            .arg(&out)
            .spawn()
            .unwrap();
        // Until the file holds more than three chunks' worth (a 16 MiB chunk of this run
        // compresses to about 2.5 MB), so that complete chunks exist whatever the load.
        let start = std::time::Instant::now();
        while std::fs::metadata(&out).map_or(0, |m| m.len()) < 8_000_000
            && start.elapsed().as_secs() < 60
        {
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
        child.kill().unwrap();
        child.wait().unwrap();
        let (code, damaged, _) = inspect_any(&out);
        assert_eq!(code, 2, "{damaged}");
        assert_eq!(damaged["finished"], false);
        let fixed = dir.join("fixed.mcap");
        formation()
            .arg("recover")
            .arg(&out)
            .arg(&fixed)
            .assert()
            .success();
        let report = inspect_json(&fixed);
        assert_eq!(report["problems"], serde_json::json!([]), "{report}");
        assert_eq!(report["finished"], true);
        assert_eq!(report["messages"], damaged["messages"], "{report}");
        assert!(report["messages"].as_u64().unwrap() > 1000, "{report}");
        assert!(report["final_errors"].is_object(), "{report}");
        assert_eq!(report["formation"], damaged["formation"]);
    }
}

mod memory {
    use super::*;

    /// `VmHWM` (peak resident set) and `VmRSS` of a running process, in kB.
    fn memory_kb(pid: u32) -> Option<(u64, u64)> {
        let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
        let field = |name: &str| {
            status
                .lines()
                .find(|l| l.starts_with(name))?
                .split_whitespace()
                .nth(1)?
                .parse()
                .ok()
        };
        Some((field("VmHWM:")?, field("VmRSS:")?))
    }

    /// A 4-tank run of 10 simulated minutes with `--plot` peaks under 50 MB, its resident
    /// set is flat over the second half (the logger queue is bounded, nothing is kept per
    /// tick), and the plot keeps a decimated record: no curve has more than 2000 points.
    #[test]
    fn a_long_run_has_bounded_memory_and_a_decimated_plot() {
        let dir = temp_dir("memory");
        let svg = dir.join("long.svg");
        let bin = assert_cmd::cargo::cargo_bin("formation");
        let mut child = std::process::Command::new(bin)
            .args(["run", "defensive", "--steps", "12000", "--quiet", "--out"])
            .arg(dir.join("long.mcap"))
            .arg("--plot")
            .arg(&svg)
            .spawn()
            .unwrap();
        let mut samples = Vec::new();
        while child.try_wait().unwrap().is_none() {
            if let Some(m) = memory_kb(child.id()) {
                samples.push(m);
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        assert!(child.wait().unwrap().success());
        assert!(samples.len() > 20, "{} samples", samples.len());
        let peak = samples.iter().map(|m| m.0).max().unwrap();
        assert!(peak < 50_000, "peak RSS {peak} kB");
        let half = samples[samples.len() / 2].1;
        let last = samples[samples.len() - 1].1;
        assert!(
            last < half + 4_000,
            "RSS grew from {half} kB to {last} kB over the second half"
        );
        let text = std::fs::read_to_string(&svg).unwrap();
        let longest = text
            .split("points=\"")
            .skip(1)
            .map(|rest| rest.split('"').next().unwrap().split_whitespace().count())
            .max()
            .unwrap();
        assert!(
            longest > 500 && longest <= 2000,
            "longest curve {longest} points"
        );
    }
}

/// `scale --from` draws the sweeps' own reports: one curve per family, each report's team
/// size read from its formation's name; a report it cannot place is refused by name.
#[test]
fn scale_draws_the_reports_of_earlier_sweeps() {
    let dir = temp_dir("scale-from");
    let sweep = |robots: &str, seeds: &str, file: &str| {
        let out = formation()
            .args(["sweep", "grid", "--robots", robots, "--seeds", seeds])
            .args(["--steps", "100", "--json"])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let path = dir.join(file);
        std::fs::write(&path, &out.stdout).unwrap();
        path
    };
    let (four, nine) = (sweep("4", "2", "grid4.json"), sweep("9", "1", "grid9.json"));
    let svg = dir.join("scale.svg");
    let out = formation()
        .args(["scale", "--json", "--out"])
        .arg(&svg)
        .arg("--from")
        .args([&four, &nine])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let points: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let read: Vec<(String, u64, u64)> = points
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            (
                p["scenario"].as_str().unwrap().to_owned(),
                p["robots"].as_u64().unwrap(),
                p["report"]["runs"].as_u64().unwrap(),
            )
        })
        .collect();
    assert_eq!(read, [("grid".into(), 4, 2), ("grid".into(), 9, 1)]);
    assert!(std::fs::read_to_string(&svg).unwrap().contains("grid"));
    // A sweep of a shape with no team size in its name, and a file that is no report.
    let square = dir.join("defensive.json");
    let out = formation()
        .args([
            "sweep",
            "defensive",
            "--seeds",
            "1",
            "--steps",
            "20",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::write(&square, &out.stdout).unwrap();
    let not_json = dir.join("notes.txt");
    std::fs::write(&not_json, "not a report").unwrap();
    let summary = dir.join("summary.json");
    std::fs::write(
        &summary,
        r#"{"formation": "16-grid", "seed": 3, "robots": 16}"#,
    )
    .unwrap();
    for (bad, says) in [
        (&square, "\"defensive\" does not give its team size"),
        (&not_json, "not the report"),
        (&summary, "runs = 0: not the report"),
    ] {
        let out = formation()
            .args(["scale", "--from"])
            .arg(bad)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains(&*bad.to_string_lossy()) && stderr.contains(says),
            "{stderr}"
        );
    }
    // Two reports of one family at one size would be two points at one N: refused.
    let out = formation()
        .args(["scale", "--from"])
        .args([&four, &nine, &four])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("both 4 robots of grid"), "{stderr}");
}

/// `sweep --runs FILE`: one JSON line per run, each the run's own summary, agreeing with
/// the sweep's report.
#[test]
fn a_sweep_writes_each_runs_summary_as_a_json_line() {
    let dir = temp_dir("sweep-runs");
    let runs = dir.join("runs.jsonl");
    let out = formation()
        .args([
            "sweep",
            "defensive",
            "--seed",
            "5",
            "--seeds",
            "3",
            "--steps",
            "400",
        ])
        .args(["--json", "--runs"])
        .arg(&runs)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let text = std::fs::read_to_string(&runs).unwrap();
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).expect("each line is one JSON object"))
        .collect();
    let mut seeds: Vec<u64> = lines.iter().map(|r| r["seed"].as_u64().unwrap()).collect();
    seeds.sort_unstable();
    assert_eq!(seeds, [5, 6, 7]);
    let converged = lines.iter().filter(|r| r["converged"] == true).count() as u64;
    assert_eq!(Some(converged), report["converged"].as_u64());
    // A file that cannot be written is refused before any run, naming the flag and path.
    let bad = dir.join("no-such-dir").join("runs.jsonl");
    let out = formation()
        .args([
            "sweep",
            "defensive",
            "--seeds",
            "1",
            "--steps",
            "20",
            "--runs",
        ])
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--runs") && stderr.contains("no-such-dir"),
        "{stderr}"
    );
}

mod pipes {
    use std::io::Read;
    use std::process::{Command, Stdio};

    /// `formation … | head -1`: a reader that closes the pipe early gets no panic
    /// message on stderr and a success exit (the output is a sweep report long enough
    /// to outgrow a pipe that nobody reads).
    #[test]
    fn a_closed_stdout_is_not_a_panic() {
        let bin = assert_cmd::cargo::cargo_bin("formation");
        let mut child = Command::new(bin)
            .args([
                "sweep",
                "defensive",
                "--seeds",
                "2",
                "--steps",
                "20",
                "--json",
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take());
        let mut stderr = String::new();
        child
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut stderr)
            .unwrap();
        let status = child.wait().unwrap();
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(status.success(), "{status:?}: {stderr}");
    }
}

/// What Foxglove and Lichtblick accept: they drop a topic whose JSON schema their parser
/// rejects (an array of arrays: "Unsupported type array for array item"; an array without
/// `items`: "Cannot read properties of undefined"), so every channel of a log must keep to
/// that parser's subset, and every message must be what its schema says.
mod viewer_schemas {
    use super::*;
    use serde_json::Value;

    const SCALARS: [&str; 4] = ["boolean", "string", "number", "integer"];

    /// Problems of a JSON schema node against the viewers' subset, `at` naming the field.
    fn subset_problems(at: &str, node: &Value, problems: &mut Vec<String>) {
        let Some(kind) = node["type"].as_str() else {
            problems.push(format!("{at}: `type` is not one string: {}", node["type"]));
            return;
        };
        match kind {
            "object" => match node["properties"].as_object() {
                Some(props) => {
                    for (name, sub) in props {
                        subset_problems(&format!("{at}.{name}"), sub, problems);
                    }
                }
                None => problems.push(format!("{at}: object without `properties`")),
            },
            "array" => {
                let items = &node["items"];
                match items["type"].as_str() {
                    None => problems.push(format!("{at}: array without an `items` type")),
                    Some("array") => problems.push(format!("{at}: array of arrays")),
                    Some(_) => subset_problems(&format!("{at}[]"), items, problems),
                }
            }
            k if SCALARS.contains(&k) => {}
            k => problems.push(format!("{at}: unsupported type {k:?}")),
        }
    }

    /// Problems of a message against its schema: every field the message has is declared,
    /// with the declared type (no null where a number is promised).
    fn message_problems(at: &str, schema: &Value, value: &Value, problems: &mut Vec<String>) {
        let ok = match schema["type"].as_str().unwrap_or("") {
            "object" => {
                if let Some(fields) = value.as_object() {
                    for (name, v) in fields {
                        match schema["properties"].get(name) {
                            Some(sub) => {
                                message_problems(&format!("{at}.{name}"), sub, v, problems)
                            }
                            None => problems.push(format!("{at}.{name}: not in the schema")),
                        }
                    }
                }
                value.is_object()
            }
            "array" => {
                if let Some(items) = value.as_array() {
                    for (k, v) in items.iter().enumerate() {
                        message_problems(&format!("{at}[{k}]"), &schema["items"], v, problems);
                    }
                }
                value.is_array()
            }
            "number" => value.is_number(),
            "integer" => value.is_i64() || value.is_u64(),
            "boolean" => value.is_boolean(),
            "string" => value.is_string(),
            _ => false,
        };
        if !ok {
            problems.push(format!("{at}: {value} is not a {}", schema["type"]));
        }
    }

    /// The checks catch what the viewers rejected before: the old `/ground_truth` and
    /// `/robot_i/command` schemas fail them.
    #[test]
    fn the_subset_check_rejects_nested_arrays_and_arrays_without_items() {
        let old_truth: Value = serde_json::from_str(r#"{"type":"object","properties":{"poses":{"type":"array","items":{"type":"array","items":{"type":"number"}}}}}"#).unwrap();
        let old_command: Value = serde_json::from_str(
            r#"{"type":"object","properties":{"identities":{"type":"array"}}}"#,
        )
        .unwrap();
        for bad in [old_truth, old_command] {
            let mut problems = Vec::new();
            subset_problems("", &bad, &mut problems);
            assert!(!problems.is_empty(), "{bad} passed");
        }
        let mut problems = Vec::new();
        let schema: Value =
            serde_json::from_str(r#"{"type":"object","properties":{"v":{"type":"number"}}}"#)
                .unwrap();
        message_problems("", &schema, &serde_json::json!({"v": null}), &mut problems);
        assert!(!problems.is_empty(), "a null passed for a number");
    }

    /// Every channel of a real log (a scheduled run, so orders and events are in it) has
    /// a schema a viewer accepts: JSON schemas in the subset, protobuf channels with a
    /// Foxglove descriptor; and every JSON message of every channel matches its schema.
    #[test]
    fn every_channel_has_a_schema_the_viewers_accept_and_messages_match_it() {
        let dir = temp_dir("viewer-schemas");
        let log = dir.join("switching.mcap");
        formation()
            .args([
                "run",
                "switching",
                "--seed",
                "2",
                "--quiet",
                "--steps",
                "200",
                "--out",
            ])
            .arg(&log)
            .assert()
            .success();
        let bytes = std::fs::read(&log).unwrap();
        let mut problems = Vec::new();
        // Every channel, from the summary: a topic with no message yet (`/log`) counts.
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        let mut topics = std::collections::BTreeSet::new();
        for channel in summary.channels.values() {
            topics.insert(channel.topic.clone());
            let Some(schema) = channel.schema.as_ref() else {
                problems.push(format!("{}: no schema", channel.topic));
                continue;
            };
            match (channel.message_encoding.as_str(), schema.encoding.as_str()) {
                ("json", "jsonschema") => {
                    let schema: Value = serde_json::from_slice(&schema.data).unwrap();
                    subset_problems(&channel.topic, &schema, &mut problems);
                }
                ("protobuf", "protobuf") => {
                    if !schema.name.starts_with("foxglove.") || schema.data.is_empty() {
                        problems.push(format!(
                            "{}: protobuf schema {:?} without a Foxglove descriptor",
                            channel.topic, schema.name
                        ));
                    }
                }
                (m, s) => problems.push(format!("{}: encoding {m} / {s}", channel.topic)),
            }
        }
        // 5 shared topics and 3 per robot.
        assert_eq!(topics.len(), 5 + 3 * 4, "{topics:?}");
        for message in mcap::MessageStream::new(&bytes).unwrap() {
            let message = message.unwrap();
            let channel = &message.channel;
            if let Some(schema) = channel
                .schema
                .as_ref()
                .filter(|s| s.encoding == "jsonschema")
            {
                let schema: Value = serde_json::from_slice(&schema.data).unwrap();
                let value: Value = serde_json::from_slice(&message.data).unwrap();
                message_problems(&channel.topic, &schema, &value, &mut problems);
            }
        }
        problems.dedup();
        assert!(problems.is_empty(), "{problems:#?}");
    }
}
