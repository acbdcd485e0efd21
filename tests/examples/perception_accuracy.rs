//! How well perception recovers hull centres from noisy 360-beam scans, and how long one
//! detection takes. Prints, per range band, the median and 99th-percentile centre error
//! over random hulls (any bearing and yaw, ±5 cm uniform range noise).
//!
//! `cargo run --release -p formation-tests --example perception_accuracy`

use std::time::Instant;

use formation_core::{
    nalgebra::Vector2,
    perception::{PerceptionParams, detect},
};
use formation_tests::{Hull, synthetic_scan};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const HULLS_PER_BAND: usize = 2000;

fn main() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let params = PerceptionParams::default();
    println!("band_m     median_m  p99_m   max_m   us/detect");
    for (lo, hi) in [(3.0, 8.0), (8.0, 12.0), (12.0, 18.0), (18.0, 25.0)] {
        let mut errors = Vec::with_capacity(HULLS_PER_BAND);
        let mut detect_s = 0.0;
        for _ in 0..HULLS_PER_BAND {
            let range: f64 = rng.random_range(lo..hi);
            let bearing: f64 = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            let yaw = rng.random_range(0.0..std::f64::consts::PI);
            let noise: Vec<f64> = (0..360).map(|_| rng.random_range(-0.05..0.05)).collect();
            let centre = Vector2::new(range * bearing.cos(), range * bearing.sin());
            let hull = Hull {
                centre,
                yaw,
                length: 2.4,
                width: 1.4,
            };
            let scan = synthetic_scan(&[hull], 360, 40.0, |k| noise[k]);
            let started = Instant::now();
            let found = detect(&scan, &params);
            detect_s += started.elapsed().as_secs_f64();
            let err = found
                .iter()
                .map(|d| (d.centre_in_body - centre).norm())
                .fold(f64::INFINITY, f64::min);
            errors.push(err);
        }
        errors.sort_by(f64::total_cmp);
        let q = |p: f64| errors[((errors.len() - 1) as f64 * p).round() as usize];
        println!(
            "{lo:>4}-{hi:<4}  {:>8.3}  {:>6.3}  {:>6.3}  {:>9.2}",
            q(0.5),
            q(0.99),
            q(1.0),
            detect_s * 1e6 / HULLS_PER_BAND as f64
        );
    }
}
