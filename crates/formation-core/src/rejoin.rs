//! Rejoining the rest of the team.
//!
//! On a large team the robots gather in parts while the shape forms, and a part that
//! stands beyond the lidar range of every other one is complete in itself: each of its
//! robots is at its slot relative to the robots it sees, the law commands nothing, and
//! nothing ever brings the parts together (measured: the 64-robot grid's seed 11 ended as
//! a part of 61 and a part of 3, some 40 m apart, for good). No robot can know where the
//! rest stands, but one can notice that it is missing and remember where it last saw it.
//!
//! A robot at its slot notices it from the formation it holds: a neighbour of its vertex
//! (an edge of that formation's graph) that it does not name should stand where its fit
//! puts that vertex. When that place is within the lidar's range, no seen hull lies
//! across the line of sight to it, and no seen hull stands within [`VACANT_REL`] · S of
//! it, the vertex is vacant. After [`REJOIN_AFTER_TICKS`] of a vacant vertex, the robot
//! drives to the mean of the places where it last saw robots it named (remembered for
//! [`MEMORY_TICKS`], carried by its own odometry) that no seen hull explains now: none
//! within [`EXPLAINED_M`] and none across the line of sight. A part whose members do so
//! walks back toward where the rest of the team was; once the parts see each other, the
//! law joins them. It gives up when it gets there, when it names every neighbour of its
//! vertex, or after [`REJOIN_MAX_TICKS`], and forgets the memories it went to. Only a
//! robot holding still looks: under an order to move, memories of the world lag behind.
//!
//! A robot that sees no hull (wrecks count as hulls; obstacles do not) nearer than
//! [`EDGE_OF_SIGHT_M`] inside its lidar's range, see [`alone`], for [`REJOIN_AFTER_TICKS`] has
//! lost the whole team, whether or not it fits a slot, and follows the radio (measured: in
//! the 256-grid of seed 2 robot 0, a corner, stood 70 m from the nearest robot at 300 s, saw
//! no hull and commanded nothing to the end of the run). Its peers' reports still reach it
//! from farther than its lidar sees (80 m against 40 m in the large-team scenarios), and it
//! knows the shape: the robots it hears are the side of the team nearest it, those it does
//! not hear lie beyond. So it drives toward a point a lidar range ahead, from the centroid
//! of the vertices it hears toward the centroid of those it does not, read in its own
//! estimate of the common frame (a frame off by θ sends it θ off its way), and stops as soon
//! as it is no longer alone. Where the radio gives no way, because it hears every robot of
//! its shape (a small team is all within radio range long before it is in view) or no one,
//! it keeps to the last point the radio gave since it became alone, until it gets there;
//! when the radio gives no way at the end of the 20 s, it walks back to its memories as
//! above (measured: in the 64-annulus of seed 6 robot 5 reached the edge of everyone's lidar
//! range by 40 s, saw no hull from about 80 s, and stood 55–60 m from the nearest robot to
//! the end of the run), and when that walk ends with it alone it waits for the radio to give
//! a way. The radio comes first because memories are of a team that kept moving: in the
//! 256-grid of seed 4 robot 240, a corner, lost sight of the team at 55 s while the team
//! gathered inward (its spawn box is twice the grid's width), and its walk to its memories
//! (73–100 s) brought it no nearer (68, 64, then 68 m from the nearest robot, 75 m at 110 s).

use std::collections::BTreeMap;

use nalgebra::{Rotation2, Vector2};

use crate::association::EgoMotion;
use crate::formation::{Formation, RobotId};

/// Ticks a vertex must stay vacant before a robot goes looking (20 s at the default
/// 0.05 s tick: longer than any part of the forming that merely leaves a neighbour
/// behind for a while).
pub const REJOIN_AFTER_TICKS: u32 = 400;
/// Ticks a robot remembers where it last saw a robot it named (180 s).
pub const MEMORY_TICKS: u64 = 3600;
/// Longest a robot drives toward its memories, ticks (60 s).
pub const REJOIN_MAX_TICKS: u32 = 1200;
/// A robot is at its slot within this fraction of S.
pub const AT_SLOT_REL: f64 = 0.1;
/// A vertex is vacant when no hull is within this fraction of S of it.
pub const VACANT_REL: f64 = 0.5;
/// A memory with a seen hull within this of it, m, is explained (that robot, or
/// another, is still there).
pub const EXPLAINED_M: f64 = 3.0;
/// Within this of its goal, m, a robot has got there.
pub const REACHED_M: f64 = 2.0;
/// A hull seen no nearer than this inside the lidar's range, m, does not end a robot's
/// being alone: there it comes and goes as either robot moves, and each sighting would
/// restart the wait. Measured: in the 256-grid of seed 5 robot 244 drove out of sight of
/// the team by 62 s and stood 40–43 m from the nearest robot (lidar 40 m) to the end of
/// the 400 s run, seeing it for 5–100 ticks at a time every 340 ticks or so, so its
/// 400-tick wait never ended and it never followed the radio.
pub const EDGE_OF_SIGHT_M: f64 = 4.0;

/// Whether a robot that sees hulls at `seen` (body frame) with a lidar of `range_max` m
/// is alone: none nearer than [`EDGE_OF_SIGHT_M`] inside the range (or than half the
/// range, for a lidar of less than twice that).
pub fn alone(seen: &[Vector2<f64>], range_max: f64) -> bool {
    let edge = range_max - EDGE_OF_SIGHT_M.min(0.5 * range_max);
    seen.iter().all(|s| s.norm() >= edge)
}

/// Where a robot last saw a robot it named (in the memory frame), and on which of its
/// ticks.
#[derive(Debug, Clone, Copy)]
struct Memory {
    at: Vector2<f64>,
    tick: u64,
}

/// What one tick shows the search, body frame.
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    /// The robots named this tick and where.
    pub named: &'a [(RobotId, Vector2<f64>)],
    /// Every hull seen.
    pub seen: &'a [Vector2<f64>],
    /// The lidar's range, m.
    pub range_max: f64,
    /// A hull within this of a line of sight hides what lies behind it, m.
    pub occlusion_radius: f64,
    /// The peers heard lately (their reports not yet expired). Read only while the robot
    /// is [`alone`]; `Robot` fills it only then.
    pub heard: &'a [RobotId],
    /// The rotation from the formation frame to the body frame, as (cos, sin): the
    /// robot's estimate of the common frame, None when it keeps none.
    pub frame: Option<(f64, f64)>,
}

/// One robot's memory of the team and its search for the missing part.
#[derive(Debug, Clone, Default)]
pub struct Rejoin {
    /// Its own ticks so far.
    tick: u64,
    /// Its body's pose in the memory frame (integrated odometry): memories are stored
    /// there, so that a tick costs what it names, not what it remembers.
    origin: Vector2<f64>,
    heading: f64,
    memories: BTreeMap<RobotId, Memory>,
    /// The neighbours of its vertex in the formation it holds (computed once per
    /// formation: `Formation::neighbours` walks every edge).
    neighbours: Option<Vec<RobotId>>,
    /// Consecutive ticks at its slot with a vertex vacant, or [`alone`].
    vacant_ticks: u32,
    /// Where it is driving (body frame), and for how many ticks it has.
    goal: Option<(Vector2<f64>, u32)>,
    /// Alone, it follows the radio until it is no longer alone: the point it drives to
    /// (body frame), once the radio gave it one.
    following_radio: bool,
    radio_goal: Option<Vector2<f64>>,
}

impl Rejoin {
    /// Forget the search and the neighbour list (the formation it holds changed, it
    /// moves on an order, or it holds the shape without names); memories stay.
    pub fn reset(&mut self) {
        self.neighbours = None;
        self.vacant_ticks = 0;
        self.goal = None;
        self.following_radio = false;
        self.radio_goal = None;
    }

    /// One tick of a robot holding formation `f` as vertex `me`. `named_in_f`: the ids
    /// (vertices of `f`) it names this tick; `pose`: the formation's pose it fits, when it
    /// stands at its slot. Returns where to drive (body frame) while it looks.
    pub fn update(
        &mut self,
        ego: EgoMotion,
        view: View<'_>,
        f: &Formation,
        me: RobotId,
        named_in_f: &[RobotId],
        pose: Option<&crate::law::motion::FormationPose>,
    ) -> Option<Vector2<f64>> {
        self.remember(ego, view.named);
        let neighbours = self
            .neighbours
            .get_or_insert_with(|| f.neighbours(me).collect());
        let mut missing = neighbours.iter().filter(|j| !named_in_f.contains(j));
        if let Some((goal, ticks)) = self.goal {
            let goal = ego.apply(goal);
            let ticks = ticks + 1;
            if goal.norm() < REACHED_M || missing.next().is_none() || ticks > REJOIN_MAX_TICKS {
                self.give_up(&view);
                return None;
            }
            self.goal = Some((goal, ticks));
            return Some(goal);
        }
        // A robot that sees no hull (but at the edge of its sight) has lost the whole
        // team (it drove on to its last slot, and stops there): the same wait, then the
        // radio or the walk back.
        let alone = alone(view.seen, view.range_max);
        self.following_radio &= alone;
        self.radio_goal = self
            .radio_goal
            .map(|g| ego.apply(g))
            .filter(|_| self.following_radio);
        if self.following_radio {
            return self.toward_the_radio(&view, f, me);
        }
        let vacant = alone
            || pose.is_some_and(|pose| {
                missing.any(|&j| {
                    let at = pose.vertex_in_body(f.target_position(j).unwrap_or_default());
                    at.norm() < view.range_max
                        && !hidden(at, view.seen, view.occlusion_radius)
                        && view
                            .seen
                            .iter()
                            .all(|s| (s - at).norm() > VACANT_REL * f.scale())
                })
            });
        self.vacant_ticks = if vacant { self.vacant_ticks + 1 } else { 0 };
        if self.vacant_ticks < REJOIN_AFTER_TICKS {
            return None;
        }
        self.vacant_ticks = 0;
        // Alone, the radio first: where the robots it hears stand now says more than
        // where it saw robots up to MEMORY_TICKS ago (see the module's docs).
        if alone {
            if let Some(goal) = self.toward_the_radio(&view, f, me) {
                self.following_radio = true;
                return Some(goal);
            }
        }
        let unexplained = self.unexplained(&view);
        if unexplained.is_empty() {
            // No memory left to walk to: alone, it waits for the radio to give a way.
            self.following_radio = alone;
            return None;
        }
        let goal = unexplained.iter().sum::<Vector2<f64>>() / unexplained.len() as f64;
        if goal.norm() < REACHED_M {
            return None;
        }
        self.goal = Some((goal, 0));
        Some(goal)
    }

    /// Where the radio says the team is, body frame: a lidar range ahead along
    /// [`radio_way`]. When that gives no way (it hears no one of its shape or every one,
    /// or keeps no frame), the last such point until it gets there; None before the radio
    /// gave one.
    fn toward_the_radio(
        &mut self,
        view: &View<'_>,
        f: &Formation,
        me: RobotId,
    ) -> Option<Vector2<f64>> {
        if let Some(way) = radio_way(view, f, me) {
            self.radio_goal = Some(way * view.range_max);
        }
        self.radio_goal = self.radio_goal.filter(|g| g.norm() >= REACHED_M);
        self.radio_goal
    }

    /// Move its body in the memory frame by `ego`, and set where it sees those named now.
    fn remember(&mut self, ego: EgoMotion, named: &[(RobotId, Vector2<f64>)]) {
        self.tick += 1;
        self.origin += Rotation2::new(self.heading) * ego.translation;
        self.heading += ego.rotation;
        for &(id, at_in_body) in named {
            let at = self.origin + Rotation2::new(self.heading) * at_in_body;
            let tick = self.tick;
            self.memories.insert(id, Memory { at, tick });
        }
    }

    /// Where it remembers robots (within [`MEMORY_TICKS`]) that no seen hull explains.
    fn unexplained(&mut self, view: &View<'_>) -> Vec<Vector2<f64>> {
        let (now, origin, heading) = (self.tick, self.origin, self.heading);
        self.memories.retain(|_, m| now - m.tick <= MEMORY_TICKS);
        self.memories
            .values()
            .map(|m| in_body(origin, heading, m))
            .filter(|p| !explained(*p, view))
            .collect()
    }

    /// Stop looking, and forget the memories that no seen hull explains (the search
    /// went to them: they led nowhere, or to the team, and are spent either way).
    fn give_up(&mut self, view: &View<'_>) {
        self.goal = None;
        self.vacant_ticks = 0;
        // Alone at the end of the walk: the radio is all that is left, at once.
        self.following_radio = alone(view.seen, view.range_max);
        let (origin, heading) = (self.origin, self.heading);
        self.memories
            .retain(|_, m| explained(in_body(origin, heading, m), view));
    }
}

/// The way to the team the radio gives, a unit vector in the body frame: from the centroid
/// of the vertices of the robots it hears toward the centroid of those it does not. None
/// when it keeps no frame, or hears no one of its shape or every one.
fn radio_way(view: &View<'_>, f: &Formation, me: RobotId) -> Option<Vector2<f64>> {
    let (c, s) = view.frame?;
    let (heard_sum, heard) = view
        .heard
        .iter()
        .filter(|&&j| j != me)
        .filter_map(|&j| f.target_position(j))
        .fold((Vector2::zeros(), 0usize), |(sum, n), q| (sum + q, n + 1));
    if heard == 0 || heard + 1 >= f.len() {
        return None;
    }
    // The shape's centroid is the formation frame's origin, so the vertices not heard
    // sum to minus mine and those heard.
    let me_at = f.target_position(me).unwrap_or_default();
    let unheard = -(me_at + heard_sum) / (f.len() - 1 - heard) as f64;
    let way = unheard - heard_sum / heard as f64;
    if way.norm() < 1e-9 * f.scale() {
        return None;
    }
    let way = way / way.norm();
    Some(Vector2::new(c * way.x - s * way.y, s * way.x + c * way.y))
}

/// A memory in the body frame of a body at `origin`, `heading` in the memory frame.
fn in_body(origin: Vector2<f64>, heading: f64, m: &Memory) -> Vector2<f64> {
    Rotation2::new(-heading) * (m.at - origin)
}

/// A seen hull stands at `p` (body frame), or lies across the line of sight to it.
fn explained(p: Vector2<f64>, view: &View<'_>) -> bool {
    view.seen.iter().any(|s| (s - p).norm() <= EXPLAINED_M)
        || hidden(p, view.seen, view.occlusion_radius)
}

/// A seen hull nearer than `p` (body frame) lies within `radius` of the line of sight
/// to it.
fn hidden(p: Vector2<f64>, seen: &[Vector2<f64>], radius: f64) -> bool {
    let (len, dir) = (p.norm(), p / p.norm().max(1e-12));
    seen.iter().any(|w| {
        let along = w.dot(&dir);
        along > 0.0 && along < len - radius && (w - along * dir).norm() < radius
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::law::motion::FormationPose;

    /// Three vertices 8 m apart in a line, 0 – 1 – 2; the robot is vertex 0 at its slot,
    /// facing vertex 1, which its fit puts 8 m straight ahead.
    fn line() -> (Formation, FormationPose) {
        let v = [
            Vector2::new(0.0, 0.0),
            Vector2::new(1.0, 0.0),
            Vector2::new(2.0, 0.0),
        ];
        let f = Formation::from_vertices("line", &v, 8.0)
            .and_then(|f| f.with_edges(&[(0, 1), (1, 2)]))
            .expect("valid");
        let me = f.target_position(0).expect("vertex 0");
        let pose = FormationPose::from_slot((1.0, 0.0), Vector2::zeros(), me);
        (f, pose)
    }

    fn view<'a>(named: &'a [(RobotId, Vector2<f64>)], seen: &'a [Vector2<f64>]) -> View<'a> {
        View {
            named,
            seen,
            range_max: 40.0,
            occlusion_radius: 1.5,
            heard: &[],
            frame: Some((1.0, 0.0)),
        }
    }

    /// A 3 × 3 grid 8 m apart (vertex k at column k % 3, row k / 3, rows going down), the
    /// robot its corner 0.
    fn grid() -> Formation {
        let v: Vec<_> = (0..9)
            .map(|k| Vector2::new((k % 3) as f64, -((k / 3) as f64)))
            .collect();
        Formation::from_vertices("grid", &v, 8.0).expect("valid")
    }

    fn still() -> EgoMotion {
        EgoMotion::default()
    }

    /// A hull far from every vertex, memory and line of sight of the tests: seen, the
    /// robot is not alone, so only a vacant vertex can start its search.
    const ELSEWHERE: Vector2<f64> = Vector2::new(-20.0, 10.0);

    /// Robot 2 seen 30 m off, then gone, and vertex 1 vacant: the robot drives to where
    /// it saw robot 2 on the REJOIN_AFTER_TICKS-th tick of the vacancy, not before.
    #[test]
    fn a_robot_with_a_vacant_neighbour_goes_where_it_last_saw_the_team() {
        let (f, pose) = line();
        let mut r = Rejoin::default();
        let far = Vector2::new(30.0, 5.0);
        let first = r.update(still(), view(&[(2, far)], &[far]), &f, 0, &[2], Some(&pose));
        assert_eq!(first, None);
        for _ in 2..REJOIN_AFTER_TICKS {
            assert_eq!(
                r.update(still(), view(&[], &[ELSEWHERE]), &f, 0, &[], Some(&pose)),
                None
            );
        }
        let goal = r.update(still(), view(&[], &[ELSEWHERE]), &f, 0, &[], Some(&pose));
        assert_eq!(goal, Some(far));
    }

    /// A named neighbour is no vacancy, wherever it stands; nor is a vertex hidden
    /// behind a hull, or one that is not at its slot (no pose) while it sees a hull.
    #[test]
    fn named_hidden_or_unfitted_neighbours_start_no_search() {
        let (f, pose) = line();
        let far = Vector2::new(30.0, 5.0);
        let blocker = Vector2::new(3.0, 0.5);
        // (names in the formation, hulls seen, the fit at the slot)
        type Case<'a> = (&'a [RobotId], &'a [Vector2<f64>], Option<&'a FormationPose>);
        let cases: [Case; 3] = [
            (&[1], &[ELSEWHERE], Some(&pose)),
            (&[], &[blocker], Some(&pose)),
            (&[], &[ELSEWHERE], None),
        ];
        for (named_in_f, seen, pose) in cases {
            let mut r = Rejoin::default();
            r.update(still(), view(&[(2, far)], &[far]), &f, 0, &[2], pose);
            for _ in 0..2 * REJOIN_AFTER_TICKS {
                let goal = r.update(still(), view(&[], seen), &f, 0, named_in_f, pose);
                assert_eq!(goal, None, "{named_in_f:?} {seen:?}");
            }
        }
    }

    /// A robot that sees no hull at all, with no fit of its slot, goes back to where it
    /// last saw the team after REJOIN_AFTER_TICKS of it, not before.
    #[test]
    fn a_robot_that_sees_no_one_goes_where_it_last_saw_the_team() {
        let (f, _) = line();
        let mut r = Rejoin::default();
        let (a, b) = (Vector2::new(30.0, 5.0), Vector2::new(34.0, -3.0));
        r.update(
            still(),
            view(&[(1, a), (2, b)], &[a, b]),
            &f,
            0,
            &[1, 2],
            None,
        );
        for _ in 1..REJOIN_AFTER_TICKS {
            assert_eq!(r.update(still(), view(&[], &[]), &f, 0, &[], None), None);
        }
        let goal = r.update(still(), view(&[], &[]), &f, 0, &[], None);
        assert_eq!(goal, Some((a + b) / 2.0));
    }

    /// A memory where a hull still stands, or behind one, is no reason to move.
    #[test]
    fn a_memory_explained_by_a_hull_in_view_is_no_goal() {
        let (f, pose) = line();
        let far = Vector2::new(30.0, 5.0);
        for seen in [[Vector2::new(29.0, 5.0)], [Vector2::new(15.0, 2.5)]] {
            let mut r = Rejoin::default();
            r.update(still(), view(&[(2, far)], &[far]), &f, 0, &[2], Some(&pose));
            for _ in 0..2 * REJOIN_AFTER_TICKS {
                let goal = r.update(still(), view(&[], &seen), &f, 0, &[], Some(&pose));
                assert_eq!(goal, None, "{seen:?}");
            }
        }
    }

    /// The search ends when every neighbour is named again, and its memories are spent.
    #[test]
    fn the_search_ends_once_every_neighbour_is_named() {
        let (f, pose) = line();
        let mut r = Rejoin::default();
        let far = Vector2::new(30.0, 5.0);
        r.update(still(), view(&[(2, far)], &[far]), &f, 0, &[2], Some(&pose));
        let mut goal = None;
        for _ in 1..REJOIN_AFTER_TICKS {
            goal = r.update(still(), view(&[], &[ELSEWHERE]), &f, 0, &[], Some(&pose));
        }
        assert!(goal.is_some());
        assert_eq!(
            r.update(still(), view(&[], &[ELSEWHERE]), &f, 0, &[1], None),
            None
        );
        for _ in 0..2 * REJOIN_AFTER_TICKS {
            let goal = r.update(still(), view(&[], &[ELSEWHERE]), &f, 0, &[], Some(&pose));
            assert_eq!(goal, None);
        }
    }

    /// Memories stay fixed in the world while the robot drives and turns: the goal is
    /// where the remembered point appears in its new body frame.
    #[test]
    fn memories_are_carried_by_the_robots_own_motion() {
        let (f, pose) = line();
        let mut r = Rejoin::default();
        let mut far = Vector2::new(30.0, 5.0);
        r.update(still(), view(&[(2, far)], &[far]), &f, 0, &[2], Some(&pose));
        let ego = EgoMotion {
            translation: Vector2::new(0.01, 0.002),
            rotation: 0.001,
        };
        let mut goal = None;
        for _ in 1..REJOIN_AFTER_TICKS {
            far = ego.apply(far);
            goal = r.update(ego, view(&[], &[ELSEWHERE]), &f, 0, &[], Some(&pose));
        }
        let goal = goal.expect("a goal");
        assert!((goal - far).norm() < 1e-9, "{goal} against {far}");
    }

    /// Alone with no memory, hearing robots 1 and 3 (the corner's side of the grid): after
    /// REJOIN_AFTER_TICKS it drives from their vertices' centroid toward the centroid of
    /// the six it does not hear, read in its frame (here turned a quarter right of the
    /// body), not before.
    #[test]
    fn a_robot_alone_with_no_memory_follows_the_radio() {
        let f = grid();
        let heard = [1, 3];
        let view = View {
            heard: &heard,
            frame: Some((0.0, -1.0)),
            ..view(&[], &[])
        };
        let mut r = Rejoin::default();
        for _ in 1..REJOIN_AFTER_TICKS {
            assert_eq!(r.update(still(), view, &f, 0, &[], None), None);
        }
        // Vertices 1 and 3 average to (0.5, -0.5) · 8 m from the corner, the other six to
        // (4/3, -4/3) · 8 m: the way is along (1, -1) in the formation frame, (-1, -1) in
        // the body.
        let goal = r.update(still(), view, &f, 0, &[], None).expect("a goal");
        let want = Vector2::new(-1.0, -1.0).normalize() * 40.0;
        assert!((goal - want).norm() < 1e-9, "{goal} against {want}");
        // It keeps following while it is alone, to the last point the radio gave when it
        // hears everyone, and stops at the first hull in plain view.
        assert!(r.update(still(), view, &f, 0, &[], None).is_some());
        let all: Vec<RobotId> = (1..9).collect();
        let everyone = View {
            heard: &all,
            ..view
        };
        let ahead = EgoMotion {
            translation: Vector2::new(0.0, -1.0),
            rotation: 0.0,
        };
        let kept = r.update(ahead, everyone, &f, 0, &[], None).expect("a goal");
        assert!((kept - ahead.apply(want)).norm() < 1e-9, "{kept}");
        let seen = [ELSEWHERE];
        let in_view = View {
            seen: &seen,
            ..view
        };
        assert_eq!(r.update(still(), in_view, &f, 0, &[], None), None);
        assert_eq!(r.update(still(), view, &f, 0, &[], None), None);
    }

    /// A hull at the edge of the lidar's range, seen now and then, does not restart the
    /// wait or end the following; one well inside the range ends it.
    #[test]
    fn a_hull_at_the_edge_of_sight_leaves_a_robot_alone() {
        let f = grid();
        let heard = [1, 3];
        let lonely = View {
            heard: &heard,
            frame: Some((0.0, -1.0)),
            ..view(&[], &[])
        };
        // 37 m off in a 40 m lidar: within EDGE_OF_SIGHT_M of its range.
        let edge = [Vector2::new(0.0, 37.0)];
        let glimpse = View {
            seen: &edge,
            ..lonely
        };
        let mut r = Rejoin::default();
        for tick in 1..REJOIN_AFTER_TICKS {
            let view = if tick % 50 < 10 { glimpse } else { lonely };
            assert_eq!(
                r.update(still(), view, &f, 0, &[], None),
                None,
                "tick {tick}"
            );
        }
        assert!(r.update(still(), lonely, &f, 0, &[], None).is_some());
        assert!(r.update(still(), glimpse, &f, 0, &[], None).is_some());
        let near = [Vector2::new(0.0, 30.0)];
        let company = View {
            seen: &near,
            ..lonely
        };
        assert_eq!(r.update(still(), company, &f, 0, &[], None), None);
    }

    /// Hearing no one, hearing every robot of the shape, or keeping no frame: no way to
    /// go.
    #[test]
    fn a_robot_alone_that_hears_no_side_stays() {
        let f = grid();
        let all: Vec<RobotId> = (1..9).collect();
        let one = [1];
        // (the peers heard, the frame)
        type Case<'a> = (&'a [RobotId], Option<(f64, f64)>);
        let cases: [Case; 3] = [
            (&[], Some((1.0, 0.0))),
            (&all, Some((1.0, 0.0))),
            (&one, None),
        ];
        for (heard, frame) in cases {
            let view = View {
                heard,
                frame,
                ..view(&[], &[])
            };
            let mut r = Rejoin::default();
            for _ in 0..2 * REJOIN_AFTER_TICKS {
                assert_eq!(r.update(still(), view, &f, 0, &[], None), None, "{heard:?}");
            }
        }
    }

    /// Alone with memories and hearing one side of the team, it follows the radio, not
    /// its memories; hearing no one, its memories, and when that walk ends with no one
    /// in view, the radio at once (no second wait).
    #[test]
    fn alone_the_radio_comes_before_memories() {
        let f = grid();
        let far = Vector2::new(30.0, 5.0);
        let heard = [1, 3];
        let hearing = View {
            heard: &heard,
            frame: Some((0.0, -1.0)),
            ..view(&[], &[])
        };
        let radio = Vector2::new(-1.0, -1.0).normalize() * 40.0;
        let mut r = Rejoin::default();
        r.update(still(), view(&[(2, far)], &[far]), &f, 0, &[2], None);
        let mut goal = None;
        for _ in 0..REJOIN_AFTER_TICKS {
            goal = r.update(still(), hearing, &f, 0, &[], None);
        }
        let goal = goal.expect("a goal");
        assert!((goal - radio).norm() < 1e-9, "{goal}");

        let mut r = Rejoin::default();
        r.update(still(), view(&[(2, far)], &[far]), &f, 0, &[2], None);
        let mut goal = None;
        for _ in 0..REJOIN_AFTER_TICKS {
            goal = r.update(still(), view(&[], &[]), &f, 0, &[], None);
        }
        assert_eq!(goal, Some(far), "no one heard: the memory");
        // Arrived (the goal carried by a jump onto it), alone: the radio on the next tick.
        let onto = EgoMotion {
            translation: far,
            rotation: 0.0,
        };
        assert_eq!(r.update(onto, view(&[], &[]), &f, 0, &[], None), None);
        let goal = r
            .update(still(), hearing, &f, 0, &[], None)
            .expect("the radio");
        assert!((goal - radio).norm() < 1e-9, "{goal}");
    }
}
