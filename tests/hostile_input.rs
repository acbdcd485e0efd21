//! Hostile input, as a fuzzer writes it: random bytes and structured mutations of real
//! files fed to the scenario parser and to the MCAP reader. Each property runs a fixed,
//! small number of cases (a few seconds in all) and asserts no panic, a clean error (one
//! line, bounded, naming the origin) and no case taking long.

use std::sync::OnceLock;
use std::time::{Duration, Instant};

use formation_core::Formation;
use formation_sim::log::McapLogger;
use formation_sim::mcap_walk::{self, Visitor};
use formation_sim::scenario_file::{MAX_MESSAGE_CHARS, ScenarioFile};
use formation_sim::{Scenario, log_reader, recover, run};
use proptest::prelude::*;

/// The shipped scenario files.
const SCENARIOS: [&str; 5] = [
    include_str!("../scenarios/defensive.toml"),
    include_str!("../scenarios/offensive.toml"),
    include_str!("../scenarios/offensive1.toml"),
    include_str!("../scenarios/patrol.toml"),
    include_str!("../scenarios/switching.toml"),
];

/// No single case may take longer than this (a hang or unbounded work shows here).
const CASE_LIMIT: Duration = Duration::from_secs(3);

/// Parse and build a scenario the way `formation check` does.
fn check_scenario(text: &str) -> Result<Scenario, String> {
    ScenarioFile::parse(text, "fuzz.toml")
        .and_then(|f| f.into_scenario("fuzz.toml"))
        .map_err(|e| e.to_string())
}

/// A rejected scenario's message: names the origin, one line, bounded.
fn assert_clean_error(message: &str) {
    assert!(message.starts_with("fuzz.toml: "), "{message}");
    assert!(!message.contains('\n'), "more than one line: {message}");
    let chars = message.chars().count();
    assert!(
        chars <= MAX_MESSAGE_CHARS + 20,
        "{chars} characters: {message:.400}"
    );
}

/// Values a careless or hostile user writes.
const HOSTILE_VALUES: [&str; 24] = [
    "nan",
    "inf",
    "-inf",
    "-1",
    "0",
    "1e308",
    "-1e308",
    "5e-324",
    "18446744073709551615",
    "9223372036854775807",
    "-9223372036854775808",
    "\"x\"",
    "\"\"",
    "[]",
    "[1, 2, 3]",
    "[[0, 0, 0], [1, 0], [0, 1]]",
    "[[0, 1, 2]]",
    "{}",
    "true",
    "1000000",
    "257",
    "2",
    "0.5",
    "[[1e308, 1e308], [-1e308, 0], [0, 1]]",
];

/// Lines a hostile file adds (under whatever table they land in).
const HOSTILE_LINES: [&str; 16] = [
    "robots = 1000000",
    "robots = 257",
    "beams = 4000000000",
    "steps = 18446744073709551615",
    "scale = 1e300",
    "vertices = [[0, 0, 9], [1, 0], [0, 1]]",
    "edges = [[0, 1, 2], [1, 2]]",
    "[spawn.box]\nmin = [0, 0]\nmax = [1e300, 1e300]\nclearance = 1",
    "[spawn]\nposes = [[0, 0, 0], [0.5, 0, 0], [20, 0, 0], [0, 20, 0]]",
    "[association]\ngate = nan",
    "[lidar]\nmount_x = nan",
    "dt = 1e-9",
    "robot_timeout_ms = 0",
    "[[schedule]]\nat_s = 1e300\nformation = \"patrol\"",
    "[formation]\nbuiltin = \"polygon\"\nrobots = 100000000",
    "[a.b.c.d.e.f.g.h.i.j.k.l.m.n.o.p]\nx = 1",
];

/// A shipped file with one mutation applied.
fn mutate(file: usize, kind: u8, line: usize, pick: usize, long: bool) -> String {
    let text = SCENARIOS[file % SCENARIOS.len()];
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let at = line % lines.len();
    match kind % 4 {
        // Replace the value of a `key = value` line.
        0 => {
            if let Some((key, _)) = lines[at].split_once('=') {
                let value = if long {
                    format!("\"{}\"", "a".repeat(1 << 20))
                } else {
                    HOSTILE_VALUES[pick % HOSTILE_VALUES.len()].to_owned()
                };
                lines[at] = format!("{key}= {value}");
            }
        }
        // Insert a hostile line.
        1 => lines.insert(at, HOSTILE_LINES[pick % HOSTILE_LINES.len()].to_owned()),
        // Delete a line.
        2 => {
            lines.remove(at);
        }
        // Duplicate a line (a repeated key or table).
        _ => {
            let copy = lines[at].clone();
            lines.insert(at, copy);
        }
    }
    lines.join("\n")
}

mod scenario_parser {
    use super::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(1000))]

        /// Random bytes (as text) are rejected with a clean error, never a panic.
        #[test]
        fn random_bytes_give_a_clean_error(bytes in proptest::collection::vec(any::<u8>(), 0..2000)) {
            let text = String::from_utf8_lossy(&bytes);
            let start = Instant::now();
            if let Err(e) = check_scenario(&text) {
                assert_clean_error(&e);
            }
            prop_assert!(start.elapsed() < CASE_LIMIT);
        }

        /// A shipped file with a hostile value, line, deletion or duplicate either still
        /// builds or is rejected with a clean error, quickly.
        #[test]
        fn mutated_scenario_files_give_a_clean_error_or_a_scenario(
            file in 0usize..5,
            kind in any::<u8>(),
            line in any::<usize>(),
            pick in any::<usize>(),
            long in proptest::bool::weighted(0.02),
        ) {
            let text = mutate(file, kind, line, pick, long);
            let start = Instant::now();
            if let Err(e) = check_scenario(&text) {
                assert_clean_error(&e);
            }
            prop_assert!(start.elapsed() < CASE_LIMIT, "{:?} for {text:.300}", start.elapsed());
        }
    }

    /// Every shipped file checks, so the mutations above start from valid files.
    #[test]
    fn shipped_files_build() {
        for text in SCENARIOS {
            check_scenario(text).expect("a shipped file is valid");
        }
    }
}

/// A real log of a short run, written once.
fn real_log() -> &'static [u8] {
    static LOG: OnceLock<Vec<u8>> = OnceLock::new();
    LOG.get_or_init(|| {
        let path = std::env::temp_dir().join(format!(
            "formation-hostile-input-{}.mcap",
            std::process::id()
        ));
        let mut s = Scenario::new(Formation::defensive(8.0).expect("the built-in square"));
        s.steps = 120;
        let mut logger = McapLogger::create(&path, &s).expect("temp file");
        run(&s, &mut logger).expect("a valid scenario runs");
        logger.finish().expect("the log is finished");
        let bytes = std::fs::read(&path).expect("the log is readable");
        let _ = std::fs::remove_file(&path);
        bytes
    })
}

/// Visits nothing: for walks whose findings alone matter.
struct Nothing;
impl Visitor for Nothing {}

/// `inspect` and `recover` on `bytes`: no panic, one-line problems, a recovered file
/// that is itself sound. Returns the inspection.
fn read_hostile(bytes: &[u8], case: u64) -> log_reader::Inspection {
    let start = Instant::now();
    let report = log_reader::inspect(bytes);
    for p in &report.problems {
        assert!(!p.contains('\n') && p.len() < 1000, "{p:.1000}");
    }
    let out = std::env::temp_dir().join(format!(
        "formation-hostile-recovered-{}-{case}.mcap",
        std::process::id()
    ));
    if recover::recover(bytes, &out).is_ok() {
        let fixed = std::fs::read(&out).expect("recover wrote its output");
        let walk = mcap_walk::walk(&fixed, &mut Nothing);
        assert!(
            walk.problems.is_empty(),
            "recovered file: {:?}",
            walk.problems
        );
        assert!(walk.finished);
    }
    let _ = std::fs::remove_file(&out);
    assert!(start.elapsed() < CASE_LIMIT, "{:?}", start.elapsed());
    report
}

mod mcap_reader {
    use super::*;

    /// One damage to a real log.
    #[derive(Debug, Clone)]
    enum Damage {
        Truncate(usize),
        Flip(Vec<(usize, u8)>),
        Word(usize, u64),
        Splice(usize, usize, usize),
    }

    fn damage() -> impl Strategy<Value = Damage> {
        let len = real_log().len();
        let words = prop_oneof![
            Just(0u64),
            Just(u64::MAX),
            Just(len as u64),
            Just(len as u64 + 1),
            Just(1u64 << 40),
            Just(16u64 << 30),
            any::<u64>(),
        ];
        prop_oneof![
            (0..len).prop_map(Damage::Truncate),
            proptest::collection::vec((0..len, 1u8..=255), 1..8).prop_map(Damage::Flip),
            (0..len.saturating_sub(8), words).prop_map(|(at, w)| Damage::Word(at, w)),
            (0..len, 1..4096usize, 0..len).prop_map(|(from, n, to)| Damage::Splice(from, n, to)),
        ]
    }

    fn apply(damage: &Damage) -> Vec<u8> {
        let mut b = real_log().to_vec();
        match damage {
            Damage::Truncate(n) => b.truncate(*n),
            Damage::Flip(flips) => {
                for &(at, x) in flips {
                    b[at] ^= x;
                }
            }
            Damage::Word(at, w) => b[*at..*at + 8].copy_from_slice(&w.to_le_bytes()),
            Damage::Splice(from, n, to) => {
                let piece: Vec<u8> = b[*from..(*from + *n).min(b.len())].to_vec();
                let to = (*to).min(b.len());
                b.splice(to..to, piece);
            }
        }
        b
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(500))]

        /// Random bytes, with or without the MCAP magic in front: a clean report.
        #[test]
        fn random_bytes_give_a_clean_report(
            magic in any::<bool>(),
            bytes in proptest::collection::vec(any::<u8>(), 0..4096),
        ) {
            let mut b = if magic { b"\x89MCAP0\r\n".to_vec() } else { Vec::new() };
            b.extend_from_slice(&bytes);
            let report = read_hostile(&b, 0);
            prop_assert!(!report.problems.is_empty());
        }

        /// A real log, truncated, bit-flipped, overwritten with extreme lengths or
        /// spliced: a clean report that finds a problem (the writer's data and summary
        /// CRCs cover every byte), and a recovered file that is sound.
        #[test]
        fn a_damaged_log_gives_a_clean_report_naming_a_problem(d in damage()) {
            let bytes = apply(&d);
            let report = read_hostile(&bytes, 1);
            if bytes != real_log() {
                prop_assert!(!report.problems.is_empty(), "{d:?} went unnoticed");
            }
        }
    }

    /// The undamaged log is sound, so the damage above is what is found.
    #[test]
    fn the_real_log_is_sound() {
        let report = read_hostile(real_log(), 2);
        assert!(report.problems.is_empty(), "{:?}", report.problems);
        assert!(report.messages > 1000);
    }
}

mod mcap_limits {
    use super::*;

    /// One record: opcode, length, body.
    fn record(opcode: u8, body: &[u8]) -> Vec<u8> {
        let mut r = vec![opcode];
        r.extend_from_slice(&(body.len() as u64).to_le_bytes());
        r.extend_from_slice(body);
        r
    }

    /// A small file of chunks that each state 64 MiB uncompressed (the per-chunk
    /// limit) stops at the total limit, quickly, saying so.
    #[test]
    fn chunks_stating_more_than_the_total_limit_stop_the_walk() {
        let mut file = b"\x89MCAP0\r\n".to_vec();
        file.extend(record(0x01, &[0; 8]));
        for _ in 0..40 {
            let mut chunk = Vec::new();
            chunk.extend_from_slice(&0u64.to_le_bytes());
            chunk.extend_from_slice(&0u64.to_le_bytes());
            chunk.extend_from_slice(&mcap_walk::MAX_CHUNK_UNCOMPRESSED.to_le_bytes());
            chunk.extend_from_slice(&0u32.to_le_bytes());
            chunk.extend_from_slice(&0u32.to_le_bytes()); // compression "" (none)
            chunk.extend_from_slice(&0u64.to_le_bytes()); // no records
            file.extend(record(0x06, &chunk));
        }
        let start = Instant::now();
        let report = log_reader::inspect(&file);
        assert!(start.elapsed() < CASE_LIMIT);
        let problems = report.problems.join("\n");
        assert!(problems.contains("in all, over the limit"), "{problems}");
        // 1 GiB of 64 MiB chunks: the 17th goes over.
        assert_eq!(report.chunks + report.chunks_dropped, 16, "{problems}");
    }
}
