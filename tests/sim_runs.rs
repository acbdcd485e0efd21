//! Simulator runs (fixed seeds: each run is a few hundred milliseconds).

use formation_core::{Formation, law::Law};
use formation_sim::{Scenario, run, run::NoObserver};

fn defensive(law: Law, seed: u64) -> Scenario {
    let mut s = Scenario::new(Formation::defensive(8.0).unwrap());
    s.law = law;
    s.seed = seed;
    s
}

#[test]
fn explore() {
    for law in [Law::Squared, Law::Seed] {
        for seed in 0..10 {
            let r = run(&defensive(law, seed), &mut NoObserver).unwrap();
            println!(
                "{} seed {seed}: conv {} step {:?} maxrel {:.3} shape {:.3} V {:.1}->{:.3} clear {:.2} contacts {} rays {} wall {:.3} rt {:.1}us lidar {:.3}",
                r.law,
                r.converged,
                r.converged_step,
                r.final_max_error_rel,
                r.shape_error_rel,
                r.lyapunov_initial,
                r.lyapunov_final,
                r.min_clearance,
                r.contacts,
                r.rays_cast,
                r.timing.wall_s,
                r.timing.actor_round_trip_us,
                r.timing.lidar_s
            );
        }
    }
}
