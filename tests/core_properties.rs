//! Properties of `formation-core`, one module per topic. Cheap properties run under
//! proptest with many cases; each test name states the property it checks.

use formation_core::nalgebra::{Rotation2, Vector2};
use formation_core::{
    Formation,
    law::{Law, LawParams},
    metrics, rigidity,
};
use formation_tests::views;
use proptest::prelude::*;

fn point() -> impl Strategy<Value = Vector2<f64>> {
    (0.0..30.0f64, 0.0..30.0f64).prop_map(|(x, y)| Vector2::new(x, y))
}

/// Smallest |triangle area| over all triples: > 0 means no three points are collinear.
fn min_triangle_area(p: &[Vector2<f64>]) -> f64 {
    let mut m = f64::INFINITY;
    for i in 0..p.len() {
        for j in i + 1..p.len() {
            for k in j + 1..p.len() {
                let (a, b) = (p[j] - p[i], p[k] - p[i]);
                m = m.min(0.5 * (a.x * b.y - a.y * b.x).abs());
            }
        }
    }
    m
}

fn min_pair_distance(p: &[Vector2<f64>]) -> f64 {
    let mut m = f64::INFINITY;
    for i in 0..p.len() {
        for j in i + 1..p.len() {
            m = m.min((p[i] - p[j]).norm());
        }
    }
    m
}

/// World-frame velocity of every robot under `law`, each robot computing in its own
/// body frame with its own heading.
fn world_velocities(
    law: Law,
    f: &Formation,
    p: &[Vector2<f64>],
    headings: &[f64],
    params: &LawParams,
) -> Vec<Vector2<f64>> {
    (0..p.len())
        .map(|i| {
            Rotation2::new(headings[i]) * law.velocity(f, i, &views(p, headings[i], i), params)
        })
        .collect()
}

mod lyapunov {
    use super::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// Noise-free, no repulsion, small dt: V(t + dt) ≤ V(t) at every step.
        #[test]
        fn seed_law_never_increases_lyapunov(
            p0 in prop::collection::vec(point(), 4),
            headings in prop::collection::vec(-3.2..3.2f64, 4),
            shape in 0usize..3,
        ) {
            prop_assume!(min_pair_distance(&p0) > 0.5);
            let f = match shape { 0 => Formation::defensive(8.0), 1 => Formation::offensive(8.0), _ => Formation::offensive1(8.0) }.unwrap();
            let params = LawParams { repulsion_distance: 0.0, ..LawParams::default() };
            let dt = 1e-3;
            let mut p = p0;
            let mut v_prev = metrics::lyapunov(&f, &p);
            for _ in 0..300 {
                let v = world_velocities(Law::Seed, &f, &p, &headings, &params);
                for (pi, vi) in p.iter_mut().zip(&v) { *pi += dt * vi; }
                let v_now = metrics::lyapunov(&f, &p);
                prop_assert!(v_now <= v_prev + 1e-9 * v_prev.max(1.0), "V rose from {v_prev} to {v_now}");
                v_prev = v_now;
            }
        }
    }
}

mod equivariance {
    use super::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        /// Rotating and translating the whole world (headings held) rotates every robot's
        /// body-frame command by the same angle; moving the robots' headings with the world
        /// leaves the body-frame commands unchanged.
        #[test]
        fn commands_rotate_with_the_body_frame(
            p in prop::collection::vec(point(), 4),
            headings in prop::collection::vec(-3.2..3.2f64, 4),
            angle in -3.2..3.2f64,
            shift in point(),
            law_index in 0usize..Law::ALL.len(),
        ) {
            prop_assume!(min_pair_distance(&p) > 0.5);
            let law = Law::ALL[law_index];
            let f = Formation::defensive(8.0).unwrap();
            let params = LawParams::default();
            let rot = Rotation2::new(angle);
            let moved: Vec<_> = p.iter().map(|x| rot * x + shift).collect();
            for i in 0..4 {
                let before = law.velocity(&f, i, &views(&p, headings[i], i), &params);
                let after_fixed = law.velocity(&f, i, &views(&moved, headings[i], i), &params);
                prop_assert!((after_fixed - rot * before).norm() < 1e-9 * (1.0 + before.norm()));
                let after_turned = law.velocity(&f, i, &views(&moved, headings[i] + angle, i), &params);
                prop_assert!((after_turned - before).norm() < 1e-9 * (1.0 + before.norm()));
            }
        }
    }
}

mod target {
    use super::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// At its target (any pose, any headings) a formation has zero command, zero
        /// distance errors and zero shape error; scaling S scales every target distance.
        #[test]
        fn formation_at_target_has_zero_command_and_errors(
            n in 3usize..9,
            scale in 5.0..20.0f64,
            factor in 0.1..10.0f64,
            angle in -3.2..3.2f64,
            shift in point(),
            headings in prop::collection::vec(-3.2..3.2f64, 8),
            builtin in 0usize..4,
        ) {
            let f = if builtin < 3 && n == 4 {
                [Formation::defensive(scale), Formation::offensive(scale), Formation::offensive1(scale)][builtin].clone().unwrap()
            } else {
                Formation::regular_polygon(n, scale).unwrap()
            };
            let rot = Rotation2::new(angle);
            let p: Vec<_> = f.target_positions().iter().map(|x| rot * x + shift).collect();
            let params = LawParams { repulsion_distance: 0.0, ..LawParams::default() };
            for law in Law::ALL {
                for v in world_velocities(law, &f, &p, &headings[..f.len()], &params) {
                    prop_assert!(v.norm() < 1e-9, "{law:?} command {v}");
                }
            }
            let e = metrics::distance_errors(&f, &p);
            prop_assert!(e.lyapunov < 1e-18 && e.max_error < 1e-9);
            prop_assert!(metrics::shape_error(&f, &p) < 1e-6);
            let g = f.clone().with_scale(scale * factor).unwrap();
            for i in 0..f.len() {
                for j in 0..f.len() {
                    prop_assert!((g.target_distance(i, j) - factor * f.target_distance(i, j)).abs() < 1e-9 * scale * factor);
                }
            }
        }
    }

    #[test]
    fn robot_with_no_neighbours_in_view_stops() {
        let f = Formation::defensive(8.0).unwrap();
        for law in Law::ALL {
            assert_eq!(
                law.velocity(&f, 0, &[], &LawParams::default()),
                Vector2::zeros()
            );
        }
    }
}

mod aligned_law {
    use super::*;

    /// Noise-free point robots that all see all, integrated with dt = 0.05 s.
    fn integrate(law: Law, f: &Formation, p0: &[Vector2<f64>], steps: usize) -> Vec<Vector2<f64>> {
        let params = LawParams {
            repulsion_distance: 0.0,
            safe_distance: 0.0,
            ..LawParams::default()
        };
        let headings = vec![0.0; p0.len()];
        let mut p = p0.to_vec();
        for _ in 0..steps {
            let v = world_velocities(law, f, &p, &headings, &params);
            for (pi, vi) in p.iter_mut().zip(&v) {
                *pi += 0.05 * vi;
            }
        }
        p
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]

        /// The aligned law has no wrong-shape equilibrium: from any start in general
        /// position, every built-in shape is reached (label-free shape error below 0.1%
        /// of S after 150 s), where the gradient laws can stall (see the next test).
        #[test]
        fn aligned_law_reaches_the_shape_from_any_start(
            p0 in prop::collection::vec(point(), 4),
            shape in 0usize..3,
        ) {
            prop_assume!(min_pair_distance(&p0) > 0.5 && min_triangle_area(&p0) > 0.5);
            let f = [Formation::defensive(8.0), Formation::offensive(8.0), Formation::offensive1(8.0)][shape].clone().unwrap();
            let p = integrate(Law::Aligned, &f, &p0, 3000);
            let e = metrics::shape_error(&f, &p);
            prop_assert!(e < 1e-3 * f.scale(), "shape error {e} m");
            prop_assert!(metrics::distance_errors(&f, &p).max_error_rel < 1e-3);
        }
    }

    /// The start DESIGN.md fact 1 describes: a square whose robots sit on a rectangle's
    /// corners with the diagonals' labels crossed. The seed law stays on the wrong
    /// shape; the aligned law leaves it.
    #[test]
    fn aligned_law_escapes_a_start_where_the_seed_law_stalls() {
        let f = Formation::defensive(8.0).unwrap();
        // Target order 0,1,2,3 around the square; here 0 and 1 are swapped on a wide
        // rectangle, which the seed law's flow keeps (found by the sim's seed sweep).
        let p0 = [
            Vector2::new(12.0, 0.0),
            Vector2::new(0.0, 0.0),
            Vector2::new(12.0, 5.0),
            Vector2::new(0.0, 5.0),
        ];
        let seed = integrate(Law::Seed, &f, &p0, 3000);
        let aligned = integrate(Law::Aligned, &f, &p0, 3000);
        assert!(metrics::shape_error(&f, &aligned) < 1e-3 * f.scale());
        assert!(
            metrics::distance_errors(&f, &seed).max_error_rel > 0.05,
            "the seed law was expected to stall on this start"
        );
    }
}

mod jam {
    use super::*;
    use formation_core::{association::EgoMotion, jam::*};

    /// Stuck (no motion), far from its slot, hulls close around: after one window the
    /// robot backs away from them for `ESCAPE_TICKS`, then gives the law back. Moving,
    /// or at its slot, or alone, it never escapes.
    #[test]
    fn a_stuck_robot_backs_away_and_a_moving_one_does_not() {
        let near = [Vector2::new(3.2, 0.0), Vector2::new(0.0, 3.2)];
        let still = EgoMotion::default();
        let mut w = JamWatch::default();
        let mut escapes = Vec::new();
        for _ in 0..WINDOW_TICKS + ESCAPE_TICKS + 10 {
            escapes.push(w.update(still, true, &near));
        }
        assert!(escapes[..WINDOW_TICKS as usize].iter().all(Option::is_none));
        let during = &escapes[WINDOW_TICKS as usize..(WINDOW_TICKS + ESCAPE_TICKS) as usize];
        for v in during {
            let v = v.expect("escaping");
            assert!((v.norm() - ESCAPE_SPEED).abs() < 1e-12);
            assert!(
                near.iter().all(|p| v.dot(p) < 0.0),
                "away from every hull: {v}"
            );
        }
        assert!(
            escapes[(WINDOW_TICKS + ESCAPE_TICKS) as usize..]
                .iter()
                .all(Option::is_none)
        );

        let moving = EgoMotion {
            translation: Vector2::new(0.05, 0.0),
            rotation: 0.0,
        };
        for (ego, far, hulls) in [
            (moving, true, &near[..]),
            (still, false, &near[..]),
            (still, true, &[][..]),
        ] {
            let mut w = JamWatch::default();
            for _ in 0..3 * WINDOW_TICKS {
                assert!(w.update(ego, far, hulls).is_none());
            }
        }
    }
}

mod barrier {
    use super::*;
    use formation_core::law::{DriveCommand, braking_barrier};

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(1024))]

        /// After the braking barrier the command's closing speed on every hull seen is
        /// at most √(decel · (d − safe)) (zero inside `safe`), the yaw rate is untouched,
        /// and a command that already satisfied every bound is left as it was.
        #[test]
        fn barrier_bounds_closing_speed_on_every_hull(
            forward in -2.0..2.0f64,
            lateral in -2.0..2.0f64,
            yaw_rate in -1.0..1.0f64,
            seen in prop::collection::vec((-12.0..12.0f64, -12.0..12.0f64), 0..6),
            decel in 0.2..3.0f64,
        ) {
            let safe = 3.2;
            let seen: Vec<Vector2<f64>> = seen.into_iter().map(|(x, y)| Vector2::new(x, y)).collect();
            let cmd = DriveCommand { forward, lateral, yaw_rate };
            let out = braking_barrier(cmd, &seen, safe, decel);
            prop_assert_eq!(out.yaw_rate, yaw_rate);
            let v = Vector2::new(out.forward, out.lateral);
            let v_in = Vector2::new(forward, lateral);
            let mut all_fine = true;
            for p in &seen {
                let d = p.norm();
                if d <= 0.0 { continue; }
                let limit = (decel * (d - safe).max(0.0)).sqrt();
                prop_assert!(v.dot(p) / d <= limit + 1e-12, "closing {} > {limit}", v.dot(p) / d);
                all_fine &= v_in.dot(p) / d <= limit;
            }
            if all_fine {
                prop_assert_eq!(out, cmd);
            }
            // Only scaled down, never turned or sped up.
            prop_assert!(v.norm() <= v_in.norm() + 1e-12 && v.dot(&v_in) >= -1e-12);
        }
    }
}

mod rigidity_props {
    use super::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        /// Every complete graph on n ≥ 3 points in general position is infinitesimally
        /// rigid and globally rigid.
        #[test]
        fn complete_graphs_in_general_position_are_rigid(p in (3usize..9).prop_flat_map(|n| prop::collection::vec(point(), n))) {
            prop_assume!(min_triangle_area(&p) > 0.5);
            let f = Formation::from_vertices("random", &p, 1.0).unwrap();
            let r = f.rigidity();
            prop_assert!(r.infinitesimally_rigid, "rank {} of {}", r.rank, r.required_rank);
            prop_assert!(r.rigidity_eigenvalue > 0.0);
            prop_assert_eq!(r.global, rigidity::GlobalRigidity::Yes);
        }

        /// Points on a line are never infinitesimally rigid, whatever the graph.
        #[test]
        fn collinear_frameworks_are_not_rigid(
            ts in prop::collection::vec(-20.0..20.0f64, 3..9),
            angle in -3.2..3.2f64,
        ) {
            let dir = Vector2::new(angle.cos(), angle.sin());
            let p: Vec<_> = ts.iter().map(|t| dir * *t).collect();
            prop_assume!(min_pair_distance(&p) > 0.1);
            let r = Formation::from_vertices("line", &p, 1.0).unwrap().rigidity();
            prop_assert!(!r.infinitesimally_rigid);
        }
    }

    #[test]
    fn a_four_cycle_is_not_rigid() {
        let f = Formation::defensive(8.0)
            .unwrap()
            .with_edges(&[(0, 1), (1, 2), (2, 3), (3, 0)])
            .unwrap();
        let r = f.rigidity();
        assert!(!r.infinitesimally_rigid);
        assert_eq!(r.rank, 4);
        assert_eq!(r.required_rank, 5);
        assert_eq!(r.global, rigidity::GlobalRigidity::Unknown);
    }

    /// DESIGN.md fact 6: the unit square's rigidity eigenvalue is 2, the trapezium's is
    /// smaller; the K4 Laplacian's λ2 is 4 regardless of shape.
    #[test]
    fn rigidity_eigenvalue_not_laplacian_sets_the_rate() {
        let square = Formation::defensive(1.0).unwrap().rigidity();
        let trapezium = Formation::offensive(1.0).unwrap().rigidity();
        assert!((square.rigidity_eigenvalue - 2.0).abs() < 1e-9);
        assert!(trapezium.rigidity_eigenvalue < square.rigidity_eigenvalue);
        assert!((square.laplacian_lambda2 - 4.0).abs() < 1e-9);
        assert!((trapezium.laplacian_lambda2 - 4.0).abs() < 1e-9);
    }
}

mod shape {
    use super::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        /// The shape error is zero for any relabelled, rotated, translated or reflected
        /// copy of the target.
        #[test]
        fn shape_error_ignores_labels_rotation_translation_reflection(
            n in 3usize..8,
            perm_seed in prop::collection::vec(0usize..100, 8),
            angle in -3.2..3.2f64,
            shift in point(),
            reflect in any::<bool>(),
        ) {
            let f = if n == 4 { Formation::offensive1(7.0) } else { Formation::regular_polygon(n, 7.0) }.unwrap();
            let t = f.target_positions();
            let mut order: Vec<usize> = (0..n).collect();
            for (k, s) in perm_seed.iter().take(n).enumerate() { order.swap(k, s % n); }
            let rot = Rotation2::new(angle);
            let copy: Vec<_> = order.iter().map(|&k| {
                let q = if reflect { Vector2::new(t[k].x, -t[k].y) } else { t[k] };
                rot * q + shift
            }).collect();
            prop_assert!(metrics::shape_error(&f, &copy) < 1e-6);
        }

        /// Moving one robot by δ makes the shape error positive (it can fail).
        #[test]
        fn shape_error_sees_a_distortion(robot in 0usize..4, dx in 0.5..3.0f64) {
            let f = Formation::offensive(8.0).unwrap();
            let mut p = f.target_positions();
            p[robot].x += dx;
            prop_assert!(metrics::shape_error(&f, &p) > 0.05 * dx);
        }
    }
}

mod perception {
    use super::*;
    use formation_core::perception::{PerceptionParams, detect};
    use formation_tests::{Hull, synthetic_scan};
    use std::f64::consts::{FRAC_PI_2, PI};

    /// Stated worst-case tolerance of the hull-centre estimate from a 360-beam scan with
    /// ±5 cm uniform range noise, hulls 3–25 m away, any orientation. Measured over 2000
    /// random hulls per band: median 3–4 cm, p99 0.31 m (3–8 m), 0.12 m (8–12 m),
    /// 0.19 m (12–18 m), 0.29 m (18–25 m); the worst cases are hulls seen end-on, whose
    /// side faces are sampled by one beam or none.
    const CENTRE_TOLERANCE_M: f64 = 0.6;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        #[test]
        fn perception_recovers_hull_centres_from_noisy_scans(
            range in 3.0..25.0f64,
            bearing in -PI..PI,
            yaw in 0.0..PI,
            noise in prop::collection::vec(-0.05..0.05f64, 360),
        ) {
            let centre = Vector2::new(range * bearing.cos(), range * bearing.sin());
            let hull = Hull { centre, yaw, length: 2.4, width: 1.4 };
            let scan = synthetic_scan(&[hull], 360, 40.0, |k| noise[k]);
            let found = detect(&scan, &PerceptionParams::default());
            prop_assert_eq!(found.len(), 1, "detections: {:?}", found);
            let err = (found[0].centre_in_body - centre).norm();
            prop_assert!(err < CENTRE_TOLERANCE_M, "centre off by {err} m");
            // The centre lies behind the surface, not on it.
            prop_assert!(found[0].range() > found[0].nearest_range);
        }
    }

    #[test]
    fn separate_hulls_give_separate_detections_and_empty_scans_none() {
        let hulls = [
            Hull {
                centre: Vector2::new(8.0, 0.0),
                yaw: 0.3,
                length: 2.4,
                width: 1.4,
            },
            Hull {
                centre: Vector2::new(0.0, -6.0),
                yaw: 1.2,
                length: 2.4,
                width: 1.4,
            },
            Hull {
                centre: Vector2::new(-10.0, 10.0),
                yaw: 2.0,
                length: 2.4,
                width: 1.4,
            },
        ];
        let found = detect(
            &synthetic_scan(&hulls, 360, 40.0, |_| 0.0),
            &PerceptionParams::default(),
        );
        assert_eq!(found.len(), 3);
        for h in &hulls {
            assert!(
                found
                    .iter()
                    .any(|d| (d.centre_in_body - h.centre).norm() < CENTRE_TOLERANCE_M)
            );
        }
        assert!(
            detect(
                &synthetic_scan(&[], 360, 40.0, |_| 0.0),
                &PerceptionParams::default()
            )
            .is_empty()
        );
    }

    #[test]
    fn segments_too_large_for_a_hull_are_rejected() {
        let wall = Hull {
            centre: Vector2::new(6.0, 0.0),
            yaw: FRAC_PI_2,
            length: 20.0,
            width: 0.5,
        };
        assert!(
            detect(
                &synthetic_scan(&[wall], 360, 40.0, |_| 0.0),
                &PerceptionParams::default()
            )
            .is_empty()
        );
    }

    #[test]
    fn a_hull_across_the_scan_seam_is_one_detection() {
        // Beam 0 points at −π: a hull straight behind straddles the first and last beams.
        let behind = Hull {
            centre: Vector2::new(-7.0, 0.0),
            yaw: FRAC_PI_2,
            length: 2.4,
            width: 1.4,
        };
        let found = detect(
            &synthetic_scan(&[behind], 360, 40.0, |_| 0.0),
            &PerceptionParams::default(),
        );
        assert_eq!(found.len(), 1);
        assert!((found[0].centre_in_body - behind.centre).norm() < CENTRE_TOLERANCE_M);
    }
}

mod association {
    use super::*;
    use formation_core::{
        association::{AssociationParams, Associator, EgoMotion, PeerReport},
        perception::{PerceptionParams, detect},
    };
    use formation_tests::{Hull, synthetic_scan};

    /// Robot `me`'s scan of every other hull (all 2.4 × 1.4 m), noise-free.
    fn scan_of(
        p: &[Vector2<f64>],
        yaw: &[f64],
        me: usize,
    ) -> formation_core::perception::LidarScan {
        let body_from_world = Rotation2::new(-yaw[me]);
        let hulls: Vec<Hull> = (0..p.len())
            .filter(|&j| j != me)
            .map(|j| Hull {
                centre: body_from_world * (p[j] - p[me]),
                yaw: yaw[j] - yaw[me],
                length: 2.4,
                width: 1.4,
            })
            .collect();
        synthetic_scan(&hulls, 360, 60.0, |_| 0.0)
    }

    fn report(p: &[Vector2<f64>], yaw: &[f64], me: usize) -> PeerReport {
        let d = detect(&scan_of(p, yaw, me), &PerceptionParams::default());
        PeerReport {
            from: me,
            ranges: d.iter().map(|x| x.range()).collect(),
            bearings: d.iter().map(|x| x.bearing()).collect(),
            ..PeerReport::default()
        }
    }

    /// Ground-truth identity of a detection: the robot nearest to it.
    fn truth(p: &[Vector2<f64>], yaw: &[f64], me: usize, centre_in_body: Vector2<f64>) -> usize {
        let world = p[me] + Rotation2::new(yaw[me]) * centre_in_body;
        (0..p.len())
            .filter(|&j| j != me)
            .min_by(|&a, &b| (p[a] - world).norm().total_cmp(&(p[b] - world).norm()))
            .unwrap_or(0)
    }

    /// Identities found while the team is asymmetric survive a full turn of the exact
    /// square, where every range list is {a, a, a√2}: robots swap no places, and no
    /// detection is ever given a wrong name.
    #[test]
    fn association_keeps_identities_through_a_full_square_symmetry() {
        let f = Formation::defensive(8.0).unwrap();
        let square: Vec<Vector2<f64>> = f.target_positions();
        let start = [
            Vector2::new(-9.0, -3.0),
            Vector2::new(6.0, -8.0),
            Vector2::new(3.0, 9.5),
            Vector2::new(-2.0, 4.0),
        ];
        let yaw0 = [0.3, -1.0, 2.0, 0.8];
        let me = 0;
        let mut assoc = Associator::new(me, 4, AssociationParams::default());
        let (mut p_prev, mut yaw_prev): (Vec<Vector2<f64>>, Vec<f64>) =
            (start.to_vec(), yaw0.to_vec());
        let mut named_at_end = 0;
        let ticks_in = 150;
        let ticks_turn = 600;
        for tick in 0..ticks_in + ticks_turn {
            // Phase 1: walk into the square. Phase 2: rotate the square a full turn.
            let (p, yaw): (Vec<_>, Vec<_>) = if tick < ticks_in {
                let s = tick as f64 / ticks_in as f64;
                (
                    (0..4)
                        .map(|k| start[k] * (1.0 - s) + square[k] * s)
                        .collect(),
                    (0..4).map(|k| yaw0[k] * (1.0 - s)).collect(),
                )
            } else {
                let a = std::f64::consts::TAU * (tick - ticks_in) as f64 / ticks_turn as f64;
                let r = Rotation2::new(a);
                (
                    (0..4).map(|k| r * square[k]).collect(),
                    (0..4).map(|_| a).collect(),
                )
            };
            // The test plays dead reckoning: the observer's motion in its previous frame.
            let ego = EgoMotion {
                translation: Rotation2::new(-yaw_prev[me]) * (p[me] - p_prev[me]),
                rotation: yaw[me] - yaw_prev[me],
            };
            let detections = detect(&scan_of(&p, &yaw, me), &PerceptionParams::default());
            // Radio is one tick late, as in the simulator.
            let reports: Vec<_> = (1..4).map(|j| report(&p_prev, &yaw_prev, j)).collect();
            let ids = assoc.update(&detections, ego, &reports);
            for (d, id) in detections.iter().zip(&ids) {
                if let Some(id) = id {
                    assert_eq!(
                        *id,
                        truth(&p, &yaw, me, d.centre_in_body),
                        "wrong identity at tick {tick}"
                    );
                }
            }
            if tick == ticks_in + ticks_turn - 1 {
                named_at_end = ids.iter().filter(|x| x.is_some()).count();
            }
            (p_prev, yaw_prev) = (p, yaw);
        }
        assert_eq!(
            named_at_end, 3,
            "all three neighbours keep a name through the turn"
        );
    }

    /// In the exact square with no history, range lists cannot name anyone: the
    /// associator must leave the detections unnamed instead of guessing.
    #[test]
    fn range_lists_alone_do_not_guess_in_a_square() {
        let p = Formation::defensive(8.0).unwrap().target_positions();
        let yaw = [0.0, 0.5, 1.0, 1.5];
        let mut assoc = Associator::new(0, 4, AssociationParams::default());
        let detections = detect(&scan_of(&p, &yaw, 0), &PerceptionParams::default());
        assert_eq!(detections.len(), 3);
        let reports: Vec<_> = (1..4).map(|j| report(&p, &yaw, j)).collect();
        let ids = assoc.update(&detections, EgoMotion::default(), &reports);
        assert!(ids.iter().all(|x| x.is_none()), "{ids:?}");
    }

    /// From an asymmetric start, the radio alone names every neighbour correctly.
    #[test]
    fn radio_range_lists_name_neighbours_in_an_asymmetric_team() {
        let p = [
            Vector2::new(0.0, 0.0),
            Vector2::new(12.0, 1.0),
            Vector2::new(4.0, 15.0),
            Vector2::new(-7.0, 5.0),
        ];
        let yaw = [0.2, 1.0, -2.0, 3.0];
        let mut assoc = Associator::new(0, 4, AssociationParams::default());
        let detections = detect(&scan_of(&p, &yaw, 0), &PerceptionParams::default());
        let reports: Vec<_> = (1..4).map(|j| report(&p, &yaw, j)).collect();
        let ids = assoc.update(&detections, EgoMotion::default(), &reports);
        assert_eq!(ids.len(), 3);
        for (d, id) in detections.iter().zip(&ids) {
            assert_eq!(*id, Some(truth(&p, &yaw, 0, d.centre_in_body)));
        }
    }

    /// In a grid, names shifted by one lattice step fit the geometry as well as the
    /// right ones: a peer that names every robot it sees by the name of the robot one
    /// row further down is placed by those names (which agree with mine up to that
    /// shift) on the hull one row below it, which I see and name myself. That is a seam
    /// between two consistent namings (the 256-grid, seed 0), not a wrong track of mine,
    /// and the name I track is kept. (Before the check asked where the names put the
    /// peer, the name was dropped after `max_coast_ticks` ticks.) Robot 12, the centre
    /// of a 5 × 5 grid at 8 m, lidar 20 m; robot 11, its left-hand neighbour, radios the
    /// shifted names.
    #[test]
    fn a_name_is_kept_when_a_peers_names_are_shifted_by_a_lattice_step() {
        let (cols, n, me, shifted_peer) = (5usize, 25usize, 12usize, 11usize);
        let grid: Vec<Vector2<f64>> = (0..n)
            .map(|k| 8.0 * Vector2::new((k % cols) as f64, -((k / cols) as f64)))
            .collect();
        let offsets: Vec<Vector2<f64>> = {
            use rand::{Rng, SeedableRng};
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
            (0..n)
                .map(|_| Vector2::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0)))
                .collect()
        };
        let yaw: Vec<f64> = (0..n).map(|k| 0.4 * k as f64).collect();
        let scan = |p: &[Vector2<f64>], observer: usize| {
            let body_from_world = Rotation2::new(-yaw[observer]);
            let hulls: Vec<Hull> = (0..p.len())
                .filter(|&j| j != observer)
                .map(|j| Hull {
                    centre: body_from_world * (p[j] - p[observer]),
                    yaw: yaw[j] - yaw[observer],
                    length: 2.4,
                    width: 1.4,
                })
                .collect();
            detect(
                &synthetic_scan(&hulls, 360, 20.0, |_| 0.0),
                &PerceptionParams::default(),
            )
        };
        // Every robot names what it sees rightly, but `shifted` radios for each robot
        // it sees the name of the robot one row below it (none in the last row).
        let reports = |p: &[Vector2<f64>], shifted: Option<usize>| -> Vec<PeerReport> {
            (0..n)
                .filter(|&j| j != me)
                .map(|j| {
                    let d = scan(p, j);
                    let name = |x: &formation_core::perception::Detection| {
                        let truth = truth(p, &yaw, j, x.centre_in_body);
                        if shifted == Some(j) {
                            Some(truth + cols).filter(|&id| id < n)
                        } else {
                            Some(truth)
                        }
                    };
                    PeerReport {
                        from: j,
                        ranges: d.iter().map(|x| x.range()).collect(),
                        bearings: d.iter().map(|x| x.bearing()).collect(),
                        identities: d.iter().map(name).collect(),
                        ..PeerReport::default()
                    }
                })
                .collect()
        };
        let params = AssociationParams::default();
        let mut assoc = Associator::new(me, n, params.clone());
        // Five ticks at an asymmetric start, where the geometry names the neighbours,
        // then a walk onto the exact grid in ten ticks. No name given is wrong.
        let mut ids = Vec::new();
        let mut d = Vec::new();
        for tick in 0..15 {
            let s = (tick.max(5) - 5) as f64 / 10.0;
            let p: Vec<Vector2<f64>> = (0..n).map(|k| grid[k] + offsets[k] * (1.0 - s)).collect();
            d = scan(&p, me);
            ids = assoc.update(&d, EgoMotion::default(), &reports(&p, None));
            for (x, id) in d.iter().zip(&ids) {
                let truth = truth(&p, &yaw, me, x.centre_in_body);
                assert!(
                    id.is_none_or(|id| id == truth),
                    "tick {tick}: {truth} named {id:?}"
                );
            }
        }
        let named = |d: &[formation_core::perception::Detection], ids: &[Option<usize>]| {
            d.iter()
                .zip(ids)
                .find(|(x, _)| truth(&grid, &yaw, me, x.centre_in_body) == shifted_peer)
                .map(|(_, id)| *id)
        };
        assert_eq!(
            named(&d, &ids),
            Some(Some(shifted_peer)),
            "named before the shift"
        );
        for _ in 0..params.max_coast_ticks + 5 {
            ids = assoc.update(
                &d,
                EgoMotion::default(),
                &reports(&grid, Some(shifted_peer)),
            );
        }
        assert_eq!(
            named(&d, &ids),
            Some(Some(shifted_peer)),
            "robot {shifted_peer}'s shifted names took its name away: {ids:?}"
        );
    }

    /// In a regular 12-gon every robot's view is the same up to rotation, so a
    /// neighbour that reappears after being hidden fits several peers' reports equally
    /// well and the geometry alone cannot name it. The names peers radio can: a peer
    /// whose names put a robot I know where I do not see it is ruled out. Lidar sees 20
    /// m (two neighbours each side); the radio reaches everyone.
    #[test]
    fn peers_names_rename_a_neighbour_in_a_symmetric_ring() {
        let n = 12;
        let radius = 8.0 / (2.0 * (std::f64::consts::PI / n as f64).sin());
        let ring: Vec<Vector2<f64>> = (0..n)
            .map(|k| {
                Rotation2::new(std::f64::consts::TAU * k as f64 / n as f64)
                    * Vector2::new(radius, 0.0)
            })
            .collect();
        // An asymmetric start near the ring, where the geometry names everyone.
        let offsets: Vec<Vector2<f64>> = {
            use rand::{Rng, SeedableRng};
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
            (0..n)
                .map(|_| Vector2::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0)))
                .collect()
        };
        let offset = |k: usize| offsets[k];
        let yaw: Vec<f64> = (0..n).map(|k| 0.4 * k as f64).collect();
        let scan = |p: &[Vector2<f64>], me: usize| {
            let body_from_world = Rotation2::new(-yaw[me]);
            let hulls: Vec<Hull> = (0..p.len())
                .filter(|&j| j != me)
                .map(|j| Hull {
                    centre: body_from_world * (p[j] - p[me]),
                    yaw: yaw[j] - yaw[me],
                    length: 2.4,
                    width: 1.4,
                })
                .collect();
            detect(
                &synthetic_scan(&hulls, 360, 20.0, |_| 0.0),
                &PerceptionParams::default(),
            )
        };
        let reports = |p: &[Vector2<f64>], with_names: bool| -> Vec<PeerReport> {
            (1..n)
                .map(|j| {
                    let d = scan(p, j);
                    PeerReport {
                        from: j,
                        ranges: d.iter().map(|x| x.range()).collect(),
                        bearings: d.iter().map(|x| x.bearing()).collect(),
                        identities: d
                            .iter()
                            .map(|x| with_names.then(|| truth(p, &yaw, j, x.centre_in_body)))
                            .collect(),
                        ..PeerReport::default()
                    }
                })
                .collect()
        };
        let params = AssociationParams::default();
        let renamed = |with_names: bool| -> Vec<(usize, Option<usize>)> {
            let mut assoc = Associator::new(0, n, params.clone());
            // Five ticks at the asymmetric start, then a walk onto the exact ring in
            // ten ticks (robot 2 comes into view on the way). No name given is wrong.
            for tick in 0..15 {
                let s = (tick.max(5) - 5) as f64 / 10.0;
                let p: Vec<Vector2<f64>> =
                    (0..n).map(|k| ring[k] + offset(k) * (1.0 - s)).collect();
                let d = scan(&p, 0);
                let ids = assoc.update(&d, EgoMotion::default(), &reports(&p, with_names));
                for (x, id) in d.iter().zip(&ids) {
                    let truth = truth(&p, &yaw, 0, x.centre_in_body);
                    assert!(
                        id.is_none_or(|id| id == truth),
                        "tick {tick}: {truth} named {id:?}"
                    );
                }
            }
            // Robot 2 hidden long enough for its track to go, then back.
            let d = scan(&ring, 0);
            let hidden: Vec<_> = d
                .iter()
                .copied()
                .filter(|x| truth(&ring, &yaw, 0, x.centre_in_body) != 2)
                .collect();
            assert_eq!(hidden.len() + 1, d.len());
            for _ in 0..params.max_coast_ticks + 2 {
                assoc.update(&hidden, EgoMotion::default(), &reports(&ring, with_names));
            }
            let ids = assoc.update(&d, EgoMotion::default(), &reports(&ring, with_names));
            d.iter()
                .zip(&ids)
                .map(|(x, id)| (truth(&ring, &yaw, 0, x.centre_in_body), *id))
                .collect()
        };
        let with_names = renamed(true);
        assert!(
            with_names.iter().all(|(truth, id)| *id == Some(*truth)),
            "names rename robot 2: {with_names:?}"
        );
        let without = renamed(false);
        assert!(
            without
                .iter()
                .any(|(truth, id)| *truth == 2 && id.is_none()),
            "without names the geometry cannot tell robot 2 from its rivals: {without:?}"
        );
    }

    /// A wrong name is not kept forever. Two neighbours swap places between two ticks
    /// (a stand-in for any tracking mistake), so that tracking hands each one the
    /// other's name; what they radio contradicts the names, which are dropped and
    /// corrected within `max_coast_ticks` + 2 ticks.
    #[test]
    fn names_the_named_peer_contradicts_are_corrected() {
        let before = [
            Vector2::new(0.0, 0.0),
            Vector2::new(12.0, 1.0),
            Vector2::new(8.0, 9.0),
            Vector2::new(-7.0, 5.0),
        ];
        let yaw = [0.2, 0.0, 0.0, 3.0];
        swapped_names_are_corrected(
            &before,
            &yaw,
            AssociationParams::default().max_coast_ticks + 2,
        );
    }

    /// The same with eight names to check, twice `NAME_CHECKS_PER_TICK`: each name is
    /// checked every other tick, and the swapped pair is still corrected within
    /// `max_coast_ticks` + 2 check periods + 2 ticks.
    #[test]
    fn names_the_named_peer_contradicts_are_corrected_when_checks_are_spread() {
        let before: Vec<Vector2<f64>> = std::iter::once(Vector2::zeros())
            .chain((0..8).map(|j| {
                let (r, a) = (7.0 + 1.7 * j as f64, 0.3 + 0.79 * j as f64);
                Vector2::new(r * a.cos(), r * a.sin())
            }))
            .collect();
        let yaw: Vec<f64> = (0..9).map(|j| 0.37 * j as f64).collect();
        let checks = formation_core::association::NAME_CHECKS_PER_TICK as u32;
        let period = 8_u32.div_ceil(checks);
        let ticks = AssociationParams::default().max_coast_ticks + 2 * period + 2;
        swapped_names_are_corrected(&before, &yaw, ticks);
    }

    /// Robot 0 names everyone at `before`; robots 1 and 2 then swap places, tracking
    /// hands each the other's name, and within `ticks` every name is right again.
    fn swapped_names_are_corrected(before: &[Vector2<f64>], yaw: &[f64], ticks: u32) {
        let n = before.len();
        let mut after = before.to_vec();
        after.swap(1, 2);
        let mut assoc = Associator::new(0, n, AssociationParams::default());
        let named = |p: &[Vector2<f64>],
                     ids: &[Option<usize>],
                     d: &[formation_core::perception::Detection]| {
            d.iter()
                .zip(ids)
                .map(|(d, id)| id.map(|id| id == truth(p, yaw, 0, d.centre_in_body)))
                .collect::<Vec<_>>()
        };
        let d0 = detect(&scan_of(before, yaw, 0), &PerceptionParams::default());
        assert_eq!(d0.len(), n - 1, "every hull seen");
        let r0: Vec<_> = (1..n).map(|j| report(before, yaw, j)).collect();
        let ids = assoc.update(&d0, EgoMotion::default(), &r0);
        assert!(
            named(before, &ids, &d0).iter().all(|x| *x == Some(true)),
            "{ids:?}"
        );
        let d1 = detect(&scan_of(&after, yaw, 0), &PerceptionParams::default());
        let r1: Vec<_> = (1..n).map(|j| report(&after, yaw, j)).collect();
        let ids = assoc.update(&d1, EgoMotion::default(), &r1);
        let wrong = named(&after, &ids, &d1)
            .iter()
            .filter(|x| **x == Some(false))
            .count();
        assert_eq!(
            wrong, 2,
            "tracking was expected to swap the two names: {ids:?}"
        );
        let mut ids = ids;
        for _ in 0..ticks {
            ids = assoc.update(&d1, EgoMotion::default(), &r1);
        }
        assert!(
            named(&after, &ids, &d1).iter().all(|x| *x == Some(true)),
            "{ids:?}"
        );
    }
}
