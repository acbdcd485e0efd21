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
            ..OdometrySpec::EXACT
        }
    }

    const TRUTH: EgoMotion = EgoMotion {
        translation: Vector2::new(0.08, 0.06),
        rotation: 0.02,
    };

    /// Exact odometry (every field 0) is the true motion; with errors, the measured
    /// distance and turn have the stated mean and spread (20 000 ticks: standard errors
    /// about 0.0004 on the distance ratio and 0.0001 rad on the turn), and the direction
    /// is kept.
    #[test]
    fn odometry_errors_have_the_stated_statistics() {
        let mut exact = Odometer::new(&OdometrySpec::EXACT, stream(1, Purpose::Odometry(0)));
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

    /// Each robot draws its own constant errors: over 4000 robots' odometers the
    /// distance error and the gyro bias have the stated mean and spread (standard errors
    /// about 0.0003 and 0.00003 rad/s), and a robot's measured distance and turn carry
    /// its own (20 000 ticks of one robot).
    #[test]
    fn each_robot_has_its_own_constant_errors_with_the_stated_spread() {
        let spec = OdometrySpec {
            scale_error: 0.01,
            scale_error_sigma: 0.02,
            yaw_drift: 0.001,
            yaw_drift_sigma: 0.002,
            ..OdometrySpec::EXACT
        };
        let errors: Vec<(f64, f64)> = (0..4000)
            .map(|robot| {
                Odometer::new(&spec, stream(7, Purpose::Odometry(robot))).constant_errors()
            })
            .collect();
        let (mean, sd) = mean_sd(&errors.iter().map(|e| e.0).collect::<Vec<_>>());
        assert!((mean - 0.01).abs() < 0.0015, "scale mean {mean}");
        assert!((sd - 0.02).abs() < 0.0015, "scale σ {sd}");
        let (mean, sd) = mean_sd(&errors.iter().map(|e| e.1).collect::<Vec<_>>());
        assert!((mean - 0.001).abs() < 0.00015, "bias mean {mean}");
        assert!((sd - 0.002).abs() < 0.00015, "bias σ {sd}");

        let spec = OdometrySpec {
            distance_sigma: 0.05,
            ..spec
        };
        // A robot whose own error is far from the common one, so that the check below
        // tells which of the two its distances carry.
        let robot = (0..100)
            .find(|&r| {
                let (scale, _) =
                    Odometer::new(&spec, stream(7, Purpose::Odometry(r))).constant_errors();
                (scale - 0.01).abs() > 0.01
            })
            .expect("σ 0.02: most robots are more than 0.01 off");
        let mut odo = Odometer::new(&spec, stream(7, Purpose::Odometry(robot)));
        let (scale, bias) = odo.constant_errors();
        let samples: Vec<EgoMotion> = (0..20_000).map(|_| odo.measure(TRUTH, 0.05)).collect();
        let ratio: Vec<f64> = samples
            .iter()
            .map(|m| m.translation.norm() / TRUTH.translation.norm())
            .collect();
        let (mean, _) = mean_sd(&ratio);
        assert!(
            (mean - (1.0 + scale)).abs() < 0.002,
            "distance ratio mean {mean}, robot's scale {scale}"
        );
        for m in &samples {
            assert!((m.rotation - (TRUTH.rotation + bias * 0.05)).abs() < 1e-15);
        }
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

    /// A scenario gets odometry with errors unless it asks for exact odometry: the code's
    /// default, every built-in scenario file, and a file that sets every field to 0.
    #[test]
    fn odometry_has_errors_unless_a_scenario_asks_for_exact() {
        assert!(!OdometrySpec::default().is_exact());
        assert!(!defensive(1).odometry.is_exact());
        let dir = format!("{}/../scenarios", env!("CARGO_MANIFEST_DIR"));
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        files.sort();
        assert_eq!(files.len(), 14, "the built-in scenario files: {files:?}");
        for file in files {
            let (path, name) = (file.display().to_string(), file.display().to_string());
            let text = std::fs::read_to_string(&path).unwrap();
            let s = formation_sim::scenario_file::ScenarioFile::parse(&text, &path)
                .and_then(|f| f.into_scenario(&path))
                .unwrap();
            assert_eq!(s.odometry, OdometrySpec::default(), "{name}");
        }
        let text = "[formation]\nbuiltin = \"defensive\"\n[odometry]\nscale_error = 0.0\nscale_error_sigma = 0.0\ndistance_sigma = 0.0\nrotation_sigma = 0.0\nyaw_drift = 0.0\nyaw_drift_sigma = 0.0\n";
        let s = formation_sim::scenario_file::ScenarioFile::parse(text, "t.toml")
            .and_then(|f| f.into_scenario("t.toml"))
            .unwrap();
        assert!(s.odometry.is_exact());
        assert_eq!(s.odometry, OdometrySpec::EXACT);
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

/// Per tick: the poses, which robots answered, and the names that were wrong by ground
/// truth (the runner's own rule, repeated here so the test does not trust it).
#[derive(Default)]
struct Watcher {
    poses: Vec<Vec<formation_sim::world::Pose2D>>,
    answered: Vec<Vec<bool>>,
    wrong_names: Vec<u64>,
    events: Vec<formation_sim::run::Event>,
}

impl formation_sim::Observer for Watcher {
    fn on_tick(&mut self, r: &formation_sim::TickRecord<'_>) {
        use formation_core::nalgebra::Rotation2;
        self.poses.push(r.poses.to_vec());
        self.answered
            .push(r.outputs.iter().map(Option::is_some).collect());
        let mut wrong = 0;
        for (i, out) in r.outputs.iter().enumerate() {
            let Some(out) = out else { continue };
            let me = r.poses[i];
            for (d, id) in out.detections.iter().zip(&out.identities) {
                let Some(j) = *id else { continue };
                let seen = me.position() + Rotation2::new(me.heading) * d.centre_in_body;
                wrong += u64::from((r.poses[j].position() - seen).norm() > 1.5);
            }
        }
        self.wrong_names.push(wrong);
    }
    fn on_event(&mut self, e: &formation_sim::run::Event) {
        self.events.push(e.clone());
    }
}

mod destroyed {
    use super::*;
    use formation_sim::{run::run, scenario::Destruction};

    /// A tank destroyed after the team has formed: its thread ends, its hull stays where
    /// it was (a fixed wreck) and never answers again; every survivor reaches the true
    /// survivor set on its own, the survivors re-form the reduced shape (a triangle)
    /// without touching each other or the wreck, and no survivor names the wreck as a
    /// live peer. Each 4-tank built-in shape, one fixed seed each.
    #[test]
    fn survivors_agree_and_re_form_contact_free_around_the_wreck() {
        for (formation, victim) in [
            (Formation::defensive(8.0).unwrap(), 2),
            (Formation::offensive(8.0).unwrap(), 0),
            (Formation::offensive1(8.0).unwrap(), 3),
        ] {
            let name = formation.name().to_owned();
            let mut s = Scenario::new(formation);
            s.seed = 3;
            s.steps = 1200;
            s.destroy = vec![Destruction {
                at_s: 25.0,
                robots: vec![victim],
            }];
            let mut w = Watcher::default();
            let r = run(&s, &mut w).unwrap();
            assert_eq!(r.destroyed.len(), 1, "{name}");
            assert!(r.destroyed[0].thread_ended, "{name}: {:?}", r.destroyed);
            assert_eq!(r.survivors.len(), 3);
            assert!(!r.survivors.contains(&victim));
            assert_eq!(r.survivors_agree, Some(true), "{name}");
            assert!(r.converged, "{name}: did not re-form: {r:?}");
            let reformed = r.reformed_s.expect("re-formed after the destruction");
            assert!(reformed < 30.0, "{name}: re-formed in {reformed} s");
            assert_eq!(r.contacts, 0, "{name}");
            assert!(r.formation.contains("less 1"), "{}", r.formation);
            let at = 500; // tick of the destruction (25 s at 20 Hz)
            let wreck = w.poses[at][victim];
            for t in at..w.poses.len() {
                assert_eq!(
                    w.poses[t][victim], wreck,
                    "{name}: the wreck moved at tick {t}"
                );
                assert!(!w.answered[t][victim]);
            }
            assert!(w.answered[at - 1][victim]);
            let wrong_after: u64 = w.wrong_names[at..].iter().sum();
            assert_eq!(wrong_after, 0, "{name}: wrong names after the destruction");
        }
    }

    /// Two of four destroyed before the team has formed (the diagonal pair 0 and 2
    /// survives): both reach the true survivor set, and, with no shape left to hold,
    /// close to their commanded distance (the square's diagonal) without contact; the
    /// run is judged on that one edge.
    #[test]
    fn two_survivors_agree_and_hold_their_distance() {
        let mut s = defensive(3);
        s.steps = 1200;
        s.destroy = vec![Destruction {
            at_s: 5.0,
            robots: vec![1, 3],
        }];
        let mut w = Watcher::default();
        let r = run(&s, &mut w).unwrap();
        assert_eq!(r.survivors, vec![0, 2]);
        assert_eq!(r.survivors_agree, Some(true));
        assert!(r.converged, "{r:?}");
        assert_eq!(r.contacts, 0);
        let last = w.poses.last().expect("poses");
        let d = (last[0].position() - last[2].position()).norm();
        let diagonal = 8.0 * std::f64::consts::SQRT_2;
        assert!((d - diagonal).abs() < 0.02 * 8.0, "{d} m apart");
        let at_destruction = &w.poses[100];
        let d0 = (at_destruction[0].position() - at_destruction[2].position()).norm();
        assert!(
            (d0 - diagonal).abs() > 0.02 * 8.0,
            "already {d0} m apart: nothing tested"
        );
    }

    /// A robot whose thread panics becomes a wreck too: the run completes, the failure is
    /// in the summary, and the others agree it is gone and re-form.
    #[test]
    fn a_panicking_robot_becomes_a_wreck_and_the_others_re_form() {
        use formation_core::robot::{Controller, Robot, RobotInput, RobotOutput};
        use formation_sim::run::{NoObserver, robot_config, run_with};
        struct PanicsAt(Robot, u64);
        impl Controller for PanicsAt {
            fn step(&mut self, input: RobotInput) -> RobotOutput {
                assert!(input.tick < self.1, "robot hit by a shell");
                self.0.step(input)
            }
        }
        let mut s = defensive(4);
        s.steps = 1200;
        let controllers: Vec<Box<dyn Controller>> = (0..4)
            .map(|id| {
                let robot = Robot::new(robot_config(&s, id)).unwrap();
                if id == 1 {
                    Box::new(PanicsAt(robot, 500)) as Box<dyn Controller>
                } else {
                    Box::new(robot)
                }
            })
            .collect();
        let stop = std::sync::atomic::AtomicBool::new(false);
        let r = run_with(&s, &mut NoObserver, &stop, Some(controllers)).unwrap();
        assert_eq!(r.steps, 1200);
        assert_eq!(r.failed_robots.len(), 1);
        assert!(r.failed_robots[0].1.contains("robot hit by a shell"));
        assert_eq!(r.destroyed.len(), 1);
        assert_eq!(r.destroyed[0].robot, 1);
        assert!(r.destroyed[0].cause.contains("robot failed"));
        assert_eq!(r.survivors, vec![0, 2, 3]);
        assert_eq!(r.survivors_agree, Some(true));
        assert!(r.converged && r.reformed_s.is_some(), "{r:?}");
        assert_eq!(r.contacts, 0);
    }

    /// The fault process is seeded: the same seed destroys the same tank at the same
    /// time, and a run without it draws nothing (the square forms as before).
    #[test]
    fn the_fault_process_replays_with_its_seed() {
        let mut s = defensive(6);
        s.steps = 400;
        s.faults.destroy_per_minute = 20.0;
        s.faults.from_s = 5.0;
        let a = run(&s, &mut formation_sim::run::NoObserver).unwrap();
        let b = run(&s, &mut formation_sim::run::NoObserver).unwrap();
        assert_eq!(a.destroyed.len(), 1, "{:?}", a.destroyed);
        assert_eq!(a.destroyed, b.destroyed);
        assert!(a.destroyed[0].at_s >= 5.0);
        assert!(a.destroyed[0].cause.contains("fault"));
    }

    /// `until_s` closes the fault window: a run that loses tanks to the process loses
    /// none when the window closes at the moment of its first loss (the fault stream is
    /// the same up to then, and a loss at `until_s` itself is outside the window).
    #[test]
    fn the_fault_process_stops_at_until_s() {
        let mut s = defensive(6);
        s.steps = 400;
        s.faults.destroy_per_minute = 20.0;
        s.faults.from_s = 2.0;
        s.faults.max_destroyed = 3;
        let open = run(&s, &mut formation_sim::run::NoObserver).unwrap();
        let first = open
            .destroyed
            .first()
            .expect("the open window destroys a tank");
        s.faults.until_s = Some(first.at_s);
        let closed = run(&s, &mut formation_sim::run::NoObserver).unwrap();
        assert!(closed.destroyed.is_empty(), "{:?}", closed.destroyed);
    }
}

mod jamming {
    use super::*;
    use formation_sim::run::run;

    /// A 30 s total blackout after the square has formed: the formation holds on lidar
    /// and tracking alone (the held window that began before the blackout is never
    /// broken), no name is wrong by ground truth during or after it, and no one is taken
    /// for dead (every report of the blackout is lost).
    #[test]
    fn a_30_s_blackout_keeps_the_shape_and_the_names() {
        let mut s = defensive(2);
        s.steps = 1500;
        s.radio.blackout = vec![[30.0, 60.0]];
        let mut w = Watcher::default();
        let r = run(&s, &mut w).unwrap();
        let formed = r.converged_step.expect("converged") as f64 * s.dt;
        assert!(
            formed < 30.0,
            "formed at {formed} s: the blackout broke the hold"
        );
        let wrong: u64 = w.wrong_names[600..].iter().sum();
        assert_eq!(wrong, 0);
        assert!(r.destroyed.is_empty());
        assert!(
            !w.events
                .iter()
                .any(|e| matches!(e, formation_sim::run::Event::SurvivorsChanged { .. })),
            "someone was taken for dead"
        );
        assert!(r.radio_lost >= 3 * 4 * 600, "{} lost", r.radio_lost);
    }
}

mod radio_off {
    use super::*;
    use formation_sim::run::{NoObserver, run};
    use formation_sim::scenario::Labels;

    /// With no radio at all (every report lost) no robot can name another; the robots
    /// fall back to the label-free fit and every 4-tank built-in still forms (the patrol
    /// while turning), judged label-free, without contact. Each on one fixed seed (the
    /// README sweeps 200 to 1000).
    #[test]
    fn every_built_in_shape_forms_with_the_radio_off() {
        // (name, patrol rate): `patrol` is the square turning at 0.1 rad/s.
        for (name, patrol_rate) in [
            ("defensive", 0.0),
            ("offensive", 0.0),
            ("offensive1", 0.0),
            ("patrol", 0.1),
        ] {
            let formation = Formation::builtin(name, 8.0).expect("built-in").unwrap();
            let mut s = Scenario::new(formation);
            s.law = Law::Aligned;
            s.seed = 3;
            s.steps = 1000;
            s.patrol_rate = patrol_rate;
            s.radio.loss = 1.0;
            s.convergence.labels = Labels::Free;
            let r = run(&s, &mut NoObserver).unwrap();
            assert_eq!(r.radio_lost, r.radio_sent, "{name}: a report got through");
            assert_eq!(r.named_detections, 0, "{name}: someone was named");
            assert!(r.converged, "{name}: not formed: {r:?}");
            assert_eq!(r.contacts, 0, "{name}");
        }
    }

    /// A 16-tank grid with no radio from the start (lidar 40 m) forms label-free by the
    /// searched fit, without contact, on one fixed seed (converged at 38.35 s when
    /// written); the README sweeps every large family and says which do not.
    #[test]
    fn a_sixteen_tank_grid_forms_with_the_radio_off() {
        let file = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../scenarios/variants/radio_off_grid16.toml"
        );
        let text = std::fs::read_to_string(file).unwrap();
        let mut s = formation_sim::scenario_file::ScenarioFile::parse(&text, file)
            .and_then(|f| f.into_scenario(file))
            .unwrap();
        s.seed = 1;
        s.steps = 1200;
        assert_eq!(s.convergence.labels, Labels::Free);
        let r = run(&s, &mut NoObserver).unwrap();
        assert_eq!(r.radio_lost, r.radio_sent, "a report got through");
        assert_eq!(r.named_detections, 0, "someone was named");
        assert!(r.converged, "not formed: {r:?}");
        assert_eq!(r.contacts, 0);
    }
}

mod config {
    use formation_sim::scenario_file::ScenarioFile;

    fn parse(extra: &str) -> Result<formation_sim::Scenario, String> {
        let text = format!("[formation]\nbuiltin = \"defensive\"\n{extra}");
        ScenarioFile::parse(&text, "t.toml")
            .and_then(|f| f.into_scenario("t.toml"))
            .map_err(|e| e.to_string())
    }

    /// Damage and jamming fields are typed; a bad one names the file, field and value.
    #[test]
    fn bad_damage_fields_name_the_field_and_value() {
        let ok = parse("[[schedule]]\nat_s = 60.0\ndestroy = [2]\n[faults]\ndestroy_per_minute = 0.5\n[radio]\nblackout = [[5.0, 35.0]]\n").unwrap();
        assert_eq!(ok.destroy.len(), 1);
        assert!(ok.schedule.is_empty());
        for (extra, says) in [
            (
                "[[schedule]]\nat_s = 6.0\ndestroy = [7]\n",
                "schedule.destroy = 7",
            ),
            (
                "[[schedule]]\nat_s = 6.0\ndestroy = [1, 1]\n",
                "destroyed twice",
            ),
            (
                "[[schedule]]\nat_s = 6.0\n",
                "schedule[0]: give `formation`",
            ),
            (
                "[[schedule]]\nat_s = 6.0\ndestroy = [1]\n[[schedule]]\nat_s = 2.0\nformation = \"offensive\"\n",
                "schedule[1].at_s = 2",
            ),
            (
                "[faults]\ndestroy_per_minute = -1.0\n",
                "faults.destroy_per_minute = -1",
            ),
            ("[faults]\nmax_destroyed = 9\n", "faults.max_destroyed = 9"),
            (
                "[faults]\nfrom_s = 40.0\nuntil_s = 30.0\n",
                "faults.until_s = 30",
            ),
            ("[radio]\nblackout = [[5.0, 2.0]]\n", "radio.blackout = 2"),
            ("[radio]\nblackout = [[5.0]]\n", "exactly 2 elements"),
            (
                "[odometry]\nscale_error = 0.7\n",
                "odometry.scale_error = 0.7",
            ),
            (
                "[odometry]\nscale_error_sigma = -0.01\n",
                "odometry.scale_error_sigma = -0.01",
            ),
            (
                "[odometry]\nscale_error_sigma = 0.2\n",
                "odometry.scale_error_sigma = 0.2",
            ),
            (
                "[odometry]\nyaw_drift_sigma = -0.001\n",
                "odometry.yaw_drift_sigma = -0.001",
            ),
            ("[survivors]\nsilence_s = 0.0\n", "survivors.silence_s = 0"),
            ("[survivors]\nreduced = \"star\"\n", "survivors.reduced"),
        ] {
            let e = parse(extra).expect_err(extra);
            assert!(e.starts_with("t.toml: "), "{e}");
            assert!(e.contains(says), "{extra:?}: {e}");
        }
    }
}
