//! Battle damage (issue 10), one module per property: honest odometry, destroyed tanks
//! and wrecks, survivors that agree and re-form, a jammed radio. Each test is a short
//! fixed-seed run (a few seconds at most).

use formation_core::{Formation, law::Law};
use formation_sim::Scenario;

fn defensive(seed: u64) -> Scenario {
    let mut s = Scenario::new(Formation::defensive(8.0).expect("the built-in square is valid"));
    s.law = Law::Aligned;
    s.seed = seed;
    s
}

mod odometry {
    use super::*;
    use formation_core::{association::EgoMotion, nalgebra::Vector2};
    use formation_sim::{
        odometry::Odometer,
        run::NoObserver,
        run::run,
        scenario::OdometrySpec,
        seeds::{Purpose, stream},
    };

    fn noisy() -> OdometrySpec {
        OdometrySpec {
            scale_error: 0.02,
            distance_sigma: 0.05,
            rotation_sigma: 0.1,
            yaw_drift: 0.01,
        }
    }

    const TRUTH: EgoMotion = EgoMotion {
        translation: Vector2::new(0.08, 0.06),
        rotation: 0.02,
    };

    /// The default odometry is the exact motion; with errors, the measured distance and
    /// turn have the stated mean and spread (20 000 ticks: standard errors about 0.0004
    /// on the distance ratio and 0.0001 rad on the turn), and the direction is kept.
    #[test]
    fn odometry_errors_have_the_stated_statistics() {
        let mut exact = Odometer::new(&OdometrySpec::default(), stream(1, Purpose::Odometry(0)));
        assert_eq!(exact.measure(TRUTH, 0.05), TRUTH);
        let spec = noisy();
        let mut odo = Odometer::new(&spec, stream(1, Purpose::Odometry(0)));
        let samples: Vec<EgoMotion> = (0..20_000).map(|_| odo.measure(TRUTH, 0.05)).collect();
        let ratio: Vec<f64> = samples
            .iter()
            .map(|m| m.translation.norm() / TRUTH.translation.norm())
            .collect();
        let (mean, sd) = mean_sd(&ratio);
        assert!((mean - 1.02).abs() < 0.002, "distance ratio mean {mean}");
        assert!((sd - 0.05).abs() < 0.002, "distance ratio σ {sd}");
        for m in &samples {
            assert!(m.translation.perp(&TRUTH.translation).abs() < 1e-12);
        }
        let turns: Vec<f64> = samples.iter().map(|m| m.rotation).collect();
        let (mean, sd) = mean_sd(&turns);
        assert!(
            (mean - (0.02 + 0.01 * 0.05)).abs() < 1e-4,
            "turn mean {mean}"
        );
        assert!((sd - 0.002).abs() < 1e-4, "turn σ {sd}");
    }

    /// The same seed gives the same odometry errors, another seed others; each robot has
    /// its own stream.
    #[test]
    fn odometry_noise_is_seeded_and_reproducible() {
        let draw = |seed, robot| {
            let mut o = Odometer::new(&noisy(), stream(seed, Purpose::Odometry(robot)));
            (0..50).map(|_| o.measure(TRUTH, 0.05)).collect::<Vec<_>>()
        };
        assert_eq!(draw(3, 0), draw(3, 0));
        assert_ne!(draw(3, 0), draw(4, 0));
        assert_ne!(draw(3, 0), draw(3, 1));
    }

    /// A whole run with noisy odometry replays bit for bit and still forms the square.
    #[test]
    fn a_run_with_noisy_odometry_replays_and_converges() {
        let mut s = defensive(5);
        s.steps = 800;
        s.odometry = noisy();
        let mut a = run(&s, &mut NoObserver).unwrap();
        let mut b = run(&s, &mut NoObserver).unwrap();
        a.timing = Default::default();
        b.timing = Default::default();
        assert_eq!(a, b);
        assert!(a.converged, "{a:?}");
        assert_eq!(a.contacts, 0);
    }

    fn mean_sd(x: &[f64]) -> (f64, f64) {
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
        (mean, var.sqrt())
    }
}
