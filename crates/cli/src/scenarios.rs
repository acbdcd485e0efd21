//! Built-in scenarios and command-line overrides.

use anyhow::{Context, bail};
use formation_core::Formation;
use formation_sim::Scenario;

use crate::ScenarioArgs;

/// Side (or scale) of every built-in shape, m.
pub const BUILTIN_SCALE: f64 = 8.0;

/// The scenario a user asked for, validated.
pub fn build(args: &ScenarioArgs) -> anyhow::Result<Scenario> {
    let name = args.scenario.as_str();
    let Some(formation) = Formation::builtin(name, BUILTIN_SCALE) else {
        bail!(
            "unknown scenario {name:?}; built-ins are: {}",
            Formation::BUILTIN_NAMES.join(", ")
        );
    };
    let mut formation = formation.with_context(|| format!("built-in scenario {name}"))?;
    if let Some(n) = args.robots {
        if n < 3 {
            bail!("--robots {n}: a formation needs at least 3 robots");
        }
        if n != formation.len() {
            formation = Formation::regular_polygon(n, BUILTIN_SCALE)?;
        }
    }
    let mut s = Scenario::new(formation);
    if let Some(seed) = args.seed {
        s.seed = seed;
    }
    if let Some(steps) = args.steps {
        s.steps = steps;
    }
    if let Some(law) = args.law {
        s.law = law;
    }
    // Space grows with the team so that spawn clearance stays satisfiable.
    let n = s.formation.len() as f64;
    if n > 4.0 {
        let side = 30.0 * (n / 4.0).sqrt();
        s.spawn = formation_sim::scenario::SpawnSpec::Box {
            min: [0.0, 0.0],
            max: [side, side],
            clearance: 1.0,
        };
    }
    s.validate().with_context(|| format!("scenario {name}"))?;
    Ok(s)
}
