//! Where a scenario comes from: a built-in name (the files in `scenarios/`, compiled in)
//! or a TOML file, then the command-line overrides.

use anyhow::{Context, bail};
use formation_sim::{Scenario, scenario_file::ScenarioFile};

use crate::ScenarioArgs;

/// Built-in scenarios: the files of `scenarios/`, so that a user copies one and edits it.
pub const BUILTINS: [(&str, &str); 14] = [
    (
        "defensive",
        include_str!("../../../scenarios/defensive.toml"),
    ),
    (
        "offensive",
        include_str!("../../../scenarios/offensive.toml"),
    ),
    (
        "offensive1",
        include_str!("../../../scenarios/offensive1.toml"),
    ),
    ("patrol", include_str!("../../../scenarios/patrol.toml")),
    (
        "switching",
        include_str!("../../../scenarios/switching.toml"),
    ),
    ("ring", include_str!("../../../scenarios/ring.toml")),
    ("annulus", include_str!("../../../scenarios/annulus.toml")),
    ("grid", include_str!("../../../scenarios/grid.toml")),
    ("wedge", include_str!("../../../scenarios/wedge.toml")),
    ("line", include_str!("../../../scenarios/line.toml")),
    ("damaged", include_str!("../../../scenarios/damaged.toml")),
    ("jammed", include_str!("../../../scenarios/jammed.toml")),
    ("advance", include_str!("../../../scenarios/advance.toml")),
    ("assault", include_str!("../../../scenarios/assault.toml")),
];

/// The scenario a user asked for, validated.
pub fn build(args: &ScenarioArgs) -> anyhow::Result<Scenario> {
    let name = args.scenario.as_str();
    let (origin, text) = match BUILTINS.iter().find(|(n, _)| *n == name) {
        Some((n, text)) => (format!("built-in scenario {n}"), (*text).to_owned()),
        None if name.ends_with(".toml") || std::path::Path::new(name).exists() => {
            let limit = formation_sim::scenario::limits::MAX_FILE_BYTES as u64;
            let len = std::fs::metadata(name)
                .with_context(|| format!("cannot read scenario file {name}"))?
                .len();
            if len > limit {
                bail!(
                    "{name}: the file is {len} bytes; a scenario file may have at most {limit} (the stated limit)"
                );
            }
            let text =
                std::fs::read(name).with_context(|| format!("cannot read scenario file {name}"))?;
            let text = String::from_utf8(text).map_err(|e| {
                anyhow::anyhow!(
                    "{name}: not UTF-8 text: invalid byte at offset {}",
                    e.utf8_error().valid_up_to()
                )
            })?;
            (name.to_owned(), text)
        }
        None => {
            let names: Vec<&str> = BUILTINS.iter().map(|(n, _)| *n).collect();
            bail!(
                "unknown scenario {name:?}: not a built-in ({}) and not a .toml file",
                names.join(", ")
            );
        }
    };
    let mut file = ScenarioFile::parse(&text, &origin)?;
    if let Some(n) = args.robots {
        if n < 3 {
            bail!("--robots {n}: a formation needs at least 3 robots");
        }
        if n > formation_sim::scenario::limits::MAX_FILE_ROBOTS {
            bail!(
                "--robots {n}: {}",
                formation_sim::scenario::limits::FILE_ROBOTS_REASON
            );
        }
        if file.formation.builtin.is_none() {
            bail!(
                "--robots applies to built-in shapes only; {origin} gives its own vertices or distances"
            );
        }
        let file_robots = file
            .formation
            .build()
            .map_err(|message| anyhow::anyhow!("{origin}: {message}"))?
            .len();
        file.formation.robots = Some(n);
        // The spawn box keeps the file's density (its side grows with √N), so that the
        // clearance stays satisfiable and the start stays as connected.
        if let formation_sim::scenario::SpawnSpec::Box { max, min, .. } = &mut file.spawn {
            let grow = (n as f64 / file_robots as f64).sqrt().max(1.0);
            max[0] = min[0] + (max[0] - min[0]) * grow;
            max[1] = min[1] + (max[1] - min[1]) * grow;
        }
    }
    if let Some(seed) = args.seed {
        file.seed = Some(seed);
    }
    if let Some(steps) = args.steps {
        file.steps = Some(steps);
    }
    if let Some(law) = args.law {
        file.law = Some(law);
    }
    Ok(file.into_scenario(&origin)?)
}

/// A short name for log paths: the built-in name or the file stem.
pub fn short_name(args: &ScenarioArgs) -> String {
    std::path::Path::new(&args.scenario)
        .file_stem()
        .map_or_else(|| "run".to_owned(), |s| s.to_string_lossy().into_owned())
}

/// How many edges of a scenario's formation a third robot's hull covers where the shape
/// stands ([`formation_core::Formation::edges_out_of_view`] at half a hull's diagonal),
/// and one line saying so: `check` prints it, `run`, `sweep` and `scale` warn with it
/// when the count is not 0.
pub fn edges_in_view(s: &Scenario) -> (usize, String) {
    let radius = 0.5 * s.hull.length.hypot(s.hull.width);
    let hidden = s.formation.edges_out_of_view(radius);
    let edges = s.formation.edges().len();
    let line = match hidden.first() {
        None => format!("edges in view: all {edges} (no third hull across an edge in the shape)"),
        Some(&(i, j)) => {
            let hint = if s.formation.name().ends_with("-ring") {
                "; a large ring's second neighbours hide behind its first: `annulus` is the ring in two ranks"
            } else {
                ""
            };
            format!(
                "edges in view: {} of {edges}; {} pass within {radius:.2} m (half a hull's diagonal) of a third robot's place in the shape, e.g. {i}-{j}, whose ends that robot's hull may hide from each other{hint}",
                edges - hidden.len(),
                hidden.len()
            )
        }
    };
    (hidden.len(), line)
}

/// Warn on stderr, once, when some edge of the formation is out of view.
pub fn warn_edges_out_of_view(s: &Scenario) {
    let (hidden, line) = edges_in_view(s);
    if hidden > 0 {
        eprintln!("warning: {}: {line}", s.formation.name());
    }
}
