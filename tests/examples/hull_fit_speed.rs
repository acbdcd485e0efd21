//! How long the rectangle fit takes, per fit and per return, on the segments of random
//! hulls 3–25 m away (360 beams, ±5 cm uniform range noise, as `perception_accuracy`),
//! and a hash of every result's bits, so that two versions of the fit can be shown to
//! agree exactly on the same 20 000-odd segments while one is faster (compare hashes of
//! binaries built with the same toolchain: the hasher is std's).
//!
//! `cargo run --release -p formation-tests --example hull_fit_speed`

use std::hash::{Hash, Hasher};
use std::time::Instant;

use formation_core::{
    nalgebra::Vector2,
    perception::{PerceptionParams, hull_fit, segment},
};
use formation_tests::{Hull, synthetic_scan};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SEGMENTS: usize = 20_000;
const ROUNDS: usize = 5;

fn main() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let params = PerceptionParams::default();
    let increment = std::f64::consts::TAU / 360.0;
    let mut segments: Vec<(Vec<Vector2<f64>>, f64)> = Vec::with_capacity(SEGMENTS);
    while segments.len() < SEGMENTS {
        let range: f64 = rng.random_range(3.0..25.0);
        let bearing: f64 = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let hull = Hull {
            centre: Vector2::new(range * bearing.cos(), range * bearing.sin()),
            yaw: rng.random_range(0.0..std::f64::consts::PI),
            length: 2.4,
            width: 1.4,
        };
        let noise: Vec<f64> = (0..360).map(|_| rng.random_range(-0.05..0.05)).collect();
        let scan = synthetic_scan(&[hull], 360, 40.0, |k| noise[k]);
        for points in segment::segments(&scan, &params) {
            let mean_range = points.iter().map(|p| p.norm()).sum::<f64>() / points.len() as f64;
            segments.push((points, mean_range * increment));
        }
    }
    let returns: usize = segments.iter().map(|(p, _)| p.len()).sum();
    let mut hash = std::collections::hash_map::DefaultHasher::new();
    let mut times = Vec::with_capacity(ROUNDS);
    for round in 0..ROUNDS {
        let started = Instant::now();
        for (points, spacing) in &segments {
            let fit = hull_fit::fit(points, params.hull_length, params.hull_width, *spacing);
            if round == 0 {
                (fit.centre.x.to_bits(), fit.centre.y.to_bits()).hash(&mut hash);
                (fit.yaw.to_bits(), fit.cost.to_bits()).hash(&mut hash);
            }
            std::hint::black_box(fit);
        }
        times.push(started.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    let median = times[ROUNDS / 2];
    println!(
        "{} segments, {:.1} returns each: median of {ROUNDS} rounds {:.0} ns per fit, {:.1} ns per return; results hash {:016x}",
        segments.len(),
        returns as f64 / segments.len() as f64,
        median * 1e9 / segments.len() as f64,
        median * 1e9 / returns as f64,
        hash.finish()
    );
}
