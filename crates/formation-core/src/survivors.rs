//! Who is still alive, decided by each robot alone, and the reduced formation the
//! survivors hold.
//!
//! **Heartbeats by gossip.** Every report a robot radios carries, for each robot of the
//! team, the highest tick of that robot's own counter the sender has heard of, directly
//! or through others' reports ([`crate::association::PeerReport::heard`]). A live robot's
//! entry keeps rising everywhere its reports (or reports that relay them) reach; a
//! destroyed robot's entry freezes. A robot declares peer `k` dead when `k`'s entry has
//! not risen for [`SurvivorParams::silence_ticks`] of its own ticks *on which it heard
//! anyone at all*: ticks with an empty inbox (a jammed radio, a blackout) do not count, so
//! a blackout kills no one. A dead peer whose entry rises again (it was out of reach, not
//! destroyed) is alive again.
//!
//! **Agreement with no leader.** Every survivor hears the same frozen entries and the same
//! rising ones, so each reaches the same survivor set on its own, within a few ticks of the
//! others; nobody decides for anyone. The reduced formation and who takes which vertex are
//! a deterministic function of that set and the commanded formation ([`reduce`]), so equal
//! sets give equal assignments.
//!
//! **Wrecks.** A detection the robot's tracker names as a dead peer is an obstacle, not a
//! neighbour: the robot drops the name (the braking barrier and the repulsion still see
//! the hull). A wreck never radios, so only a chance fit of a live peer's radioed view
//! could name it again.

use std::borrow::Cow;
use std::sync::Arc;

use nalgebra::Vector2;

use crate::{Formation, RobotId, association::PeerReport, law::NeighbourView};

/// The reduced formation survivors hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum ReducedShape {
    /// `polygon` on the complete graph (the 4-tank built-ins: square, trapezium, wedge →
    /// an equilateral triangle), `drop` on sparse graphs (the families).
    #[default]
    Auto,
    /// A regular m-gon of side S for m survivors (complete graph up to 8, the `ring`
    /// graph beyond), vertices taken in the survivors' order around the old shape.
    Polygon,
    /// The commanded shape less the dead robots' vertices, on the edges left; a regular
    /// m-gon instead when that is not infinitesimally rigid.
    Drop,
}

/// How a robot judges who is alive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SurvivorParams {
    /// A peer whose heartbeat has not risen for this many of my ticks on which I heard
    /// someone is dead (≥ 1).
    pub silence_ticks: u32,
    /// The shape the survivors hold.
    pub reduced: ReducedShape,
}

impl Default for SurvivorParams {
    /// 60 ticks (3 s at 20 Hz): with 50% loss on every link and two relays, a live
    /// robot's heartbeat stalls that long with probability below 1e-20.
    fn default() -> Self {
        Self {
            silence_ticks: 60,
            reduced: ReducedShape::Auto,
        }
    }
}

/// One robot's view of who is alive.
#[derive(Debug, Clone)]
pub struct SurvivorWatch {
    me: RobotId,
    params: SurvivorParams,
    /// Per robot: 1 + the highest tick of its own counter heard of (0: never).
    heard: Vec<u64>,
    /// Per robot: ticks that heard someone since its heartbeat last rose.
    silent: Vec<u32>,
    dead: Vec<bool>,
}

impl SurvivorWatch {
    /// The watch of robot `me` in a team of `robots`: everyone alive.
    pub fn new(me: RobotId, robots: usize, params: SurvivorParams) -> Self {
        Self {
            me,
            params,
            heard: vec![0; robots],
            silent: vec![0; robots],
            dead: vec![false; robots],
        }
    }

    /// One tick at my own tick `now`: merge the heartbeats of `inbox`, count silence if I
    /// heard anyone. Returns whether the set of survivors changed.
    pub fn update(&mut self, now: u64, inbox: &[Arc<PeerReport>]) -> bool {
        let n = self.heard.len();
        if let Some(mine) = self.heard.get_mut(self.me) {
            *mine = now + 1;
        }
        let mut rose = vec![false; n];
        for r in inbox {
            let direct = (r.from, r.sender_tick.saturating_add(1));
            let relayed = r.heard.iter().copied().enumerate().take(n);
            for (k, h) in relayed.chain(std::iter::once(direct)) {
                if k < n && h > self.heard[k] {
                    self.heard[k] = h;
                    rose[k] = true;
                }
            }
        }
        if inbox.is_empty() {
            return false;
        }
        let mut changed = false;
        for k in (0..n).filter(|&k| k != self.me) {
            if rose[k] {
                self.silent[k] = 0;
                changed |= std::mem::replace(&mut self.dead[k], false);
            } else {
                self.silent[k] = self.silent[k].saturating_add(1);
                if self.silent[k] >= self.params.silence_ticks && !self.dead[k] {
                    self.dead[k] = true;
                    changed = true;
                }
            }
        }
        changed
    }

    /// The heartbeats to radio (see [`PeerReport::heard`]).
    pub fn heartbeats(&self) -> Vec<u64> {
        self.heard.clone()
    }

    /// Whether I hold `id` dead.
    pub fn is_dead(&self, id: RobotId) -> bool {
        self.dead.get(id).copied().unwrap_or(false)
    }

    /// Whether I hold anyone dead.
    pub fn any_dead(&self) -> bool {
        self.dead.iter().any(|d| *d)
    }

    /// The robots I hold alive, ascending (me included).
    pub fn survivors(&self) -> Vec<RobotId> {
        (0..self.dead.len()).filter(|&k| !self.dead[k]).collect()
    }

    /// The settings.
    pub fn params(&self) -> SurvivorParams {
        self.params
    }
}

/// What a robot keeps about survivors: its watch and the reduced formation it holds (the
/// part of [`crate::robot::Robot`] that deals with battle damage, kept here so that the
/// robot's tick calls it in four lines).
#[derive(Debug, Clone)]
pub struct Survivors {
    watch: SurvivorWatch,
    /// None while no one is dead (or fewer than three survive).
    reduced: Option<Reduced>,
}

impl Survivors {
    /// Robot `me` of a team of `robots`, everyone alive.
    pub fn new(me: RobotId, robots: usize, params: SurvivorParams) -> Self {
        Self {
            watch: SurvivorWatch::new(me, robots, params),
            reduced: None,
        }
    }

    /// One tick at my own tick `now` under the commanded `formation` (`ordered`: an order
    /// changed it this tick): update the watch and, when the survivor set or the
    /// formation changed, the reduced formation. The new survivor set when it changed.
    pub fn update(
        &mut self,
        now: u64,
        inbox: &[Arc<PeerReport>],
        formation: &Formation,
        ordered: bool,
    ) -> Option<Vec<RobotId>> {
        let changed = self.watch.update(now, inbox);
        if changed || (ordered && self.watch.any_dead()) {
            let shape = self.watch.params().reduced;
            self.reduced = reduce(formation, &self.watch.survivors(), shape);
        }
        changed.then(|| self.watch.survivors())
    }

    /// A detection my tracker names as a dead peer is a wreck: unnamed, an obstacle.
    /// Returns the indices of the detections it unnamed (the wrecks it knows).
    pub fn forget_the_dead(&self, identities: &mut [Option<RobotId>]) -> Vec<usize> {
        let mut wrecks = Vec::new();
        for (k, id) in identities.iter_mut().enumerate() {
            if id.is_some_and(|k| self.watch.is_dead(k)) {
                *id = None;
                wrecks.push(k);
            }
        }
        wrecks
    }

    /// The heartbeats to radio.
    pub fn heartbeats(&self) -> Vec<u64> {
        self.watch.heartbeats()
    }

    /// The watch.
    pub fn watch(&self) -> &SurvivorWatch {
        &self.watch
    }

    /// The reduced formation held now, if any.
    pub fn reduced(&self) -> Option<&Reduced> {
        self.reduced.as_ref()
    }
}

/// The formation the law holds, robot `me`'s vertex in it and its named `neighbours` by
/// their vertices: the reduced formation once peers are dead (`survivors`), else the
/// commanded `formation` as it is.
pub fn law_view<'a>(
    formation: &'a Formation,
    me: RobotId,
    survivors: Option<&'a Survivors>,
    neighbours: &'a [NeighbourView],
) -> (&'a Formation, RobotId, Cow<'a, [NeighbourView]>) {
    match held_reduced(me, survivors) {
        Some((r, my_vertex)) => {
            let by_vertex = neighbours
                .iter()
                .filter_map(|n| {
                    Some(NeighbourView {
                        id: r.index_of(n.id)?,
                        position_in_body: n.position_in_body,
                    })
                })
                .collect();
            (&r.formation, my_vertex, Cow::Owned(by_vertex))
        }
        None => (formation, me, Cow::Borrowed(neighbours)),
    }
}

/// Robot `id`'s vertex in the formation [`law_view`] gives robot `me`: its vertex of the
/// reduced formation once `me` holds one (None when `id` is not a member), else `id`.
pub fn law_vertex(me: RobotId, survivors: Option<&Survivors>, id: RobotId) -> Option<RobotId> {
    match held_reduced(me, survivors) {
        Some((r, _)) => r.index_of(id),
        None => Some(id),
    }
}

/// The reduced formation and robot `me`'s vertex in it, when `me` is one of its members.
fn held_reduced(me: RobotId, survivors: Option<&Survivors>) -> Option<(&Reduced, RobotId)> {
    let reduced = survivors.and_then(Survivors::reduced)?;
    Some((reduced, reduced.index_of(me)?))
}

/// A reduced formation and who holds which of its vertices.
#[derive(Debug, Clone, PartialEq)]
pub struct Reduced {
    /// The shape the survivors hold (index k is a vertex of it).
    pub formation: Formation,
    /// `members[k]` is the robot (id in the commanded formation) at vertex k.
    pub members: Vec<RobotId>,
}

impl Reduced {
    /// The vertex of robot `id`, if it is a member.
    pub fn index_of(&self, id: RobotId) -> Option<usize> {
        self.members.iter().position(|&m| m == id)
    }
}

/// The formation `survivors` hold when the others of `formation` are dead: `None` when
/// no one is dead (hold `formation` itself) or when fewer than three survive (no shape
/// to hold; each holds its vertex of `formation` relative to the others it sees).
///
/// A deterministic function of its arguments: survivors that agree on the set agree on
/// the shape and the assignment. For a polygon the survivors take its vertices in the
/// counter-clockwise order their own vertices have around their centroid in the commanded
/// shape (starting from the lowest id), so the reduced shape keeps the team's handedness
/// and nobody has to cross the formation.
pub fn reduce(
    formation: &Formation,
    survivors: &[RobotId],
    shape: ReducedShape,
) -> Option<Reduced> {
    let n = formation.len();
    let mut members: Vec<RobotId> = survivors.iter().copied().filter(|&k| k < n).collect();
    members.sort_unstable();
    members.dedup();
    let m = members.len();
    if m == n || m < 3 {
        return None;
    }
    let name = format!("{} less {}", formation.name(), n - m);
    let dropped = || drop_vertices(formation, &members, &name);
    let polygon = || polygon(formation, &members, &name);
    match shape {
        ReducedShape::Polygon => polygon(),
        ReducedShape::Drop => dropped().or_else(polygon),
        ReducedShape::Auto if formation.is_complete() => polygon(),
        ReducedShape::Auto => dropped().or_else(polygon),
    }
}

/// The commanded shape less the dead vertices, on the edges among survivors, if rigid.
fn drop_vertices(formation: &Formation, members: &[RobotId], name: &str) -> Option<Reduced> {
    let vertices: Vec<Vector2<f64>> = members
        .iter()
        .map(|&k| formation.target_position(k).map(|p| p / formation.scale()))
        .collect::<Option<_>>()?;
    let edges = edges_among(formation, members);
    let f = Formation::from_vertices(name, &vertices, formation.scale()).ok()?;
    if formation.is_complete() {
        return f.rigidity().infinitesimally_rigid.then(|| Reduced {
            formation: f,
            members: members.to_vec(),
        });
    }
    let kept = f
        .clone()
        .with_edges(&edges)
        .ok()
        .filter(|k| k.rigidity().infinitesimally_rigid);
    let reduced = if let Some(kept) = kept {
        kept
    } else {
        // The holes left flexible joints: brace across them, between survivors no
        // farther apart than BRACE_REACH of the commanded graph's longest edges.
        let braced = braced_edges(formation, members, &edges);
        let f = f.with_edges(&braced).ok()?;
        if !f.rigidity().infinitesimally_rigid {
            return None;
        }
        f
    };
    Some(Reduced {
        formation: reduced,
        members: members.to_vec(),
    })
}

/// The commanded edges between members, by member index.
fn edges_among(formation: &Formation, members: &[RobotId]) -> Vec<(RobotId, RobotId)> {
    formation
        .edges()
        .iter()
        .filter_map(|&(i, j)| {
            let a = members.iter().position(|&m| m == i)?;
            let b = members.iter().position(|&m| m == j)?;
            Some((a, b))
        })
        .collect()
}

/// A sparse reduced shape whose kept edges leave it flexible gains an edge between every
/// two survivors whose commanded distance is at most this many times the commanded
/// graph's longest edge (a grid less a diagonal of robots is braced across the gap, and
/// keeps its shape and every survivor's place).
pub const BRACE_REACH: f64 = 2.0;

/// `kept` (edges among members, by member index) and the braces of [`BRACE_REACH`].
fn braced_edges(
    formation: &Formation,
    members: &[RobotId],
    kept: &[(RobotId, RobotId)],
) -> Vec<(RobotId, RobotId)> {
    let longest = formation
        .edges()
        .iter()
        .map(|&(i, j)| formation.target_distance(i, j))
        .fold(0.0, f64::max);
    let reach = BRACE_REACH * longest + 1e-9;
    let mut edges = kept.to_vec();
    let known: std::collections::HashSet<(RobotId, RobotId)> =
        kept.iter().map(|&(a, b)| (a.min(b), a.max(b))).collect();
    for a in 0..members.len() {
        for b in a + 1..members.len() {
            let close = formation.target_distance(members[a], members[b]) <= reach;
            if close && !known.contains(&(a, b)) {
                edges.push((a, b));
            }
        }
    }
    edges
}

/// A regular m-gon of side S, vertices in the survivors' counter-clockwise order.
fn polygon(formation: &Formation, members: &[RobotId], name: &str) -> Option<Reduced> {
    let m = members.len();
    let f = if m <= 8 {
        Formation::regular_polygon(m, formation.scale())
    } else {
        Formation::ring(m, formation.scale())
    }
    .ok()?
    .named(name);
    let at = |k: RobotId| formation.target_position(k).unwrap_or_default();
    let centroid = members.iter().map(|&k| at(k)).sum::<Vector2<f64>>() / m as f64;
    let angle = |k: RobotId| {
        let d = at(k) - centroid;
        d.y.atan2(d.x)
    };
    let first = angle(members[0]);
    let mut ordered = members.to_vec();
    // Counter-clockwise from the lowest id: angle relative to its, in [0, 2π).
    ordered.sort_by(|&a, &b| {
        let ra = (angle(a) - first).rem_euclid(std::f64::consts::TAU);
        let rb = (angle(b) - first).rem_euclid(std::f64::consts::TAU);
        ra.total_cmp(&rb).then(a.cmp(&b))
    });
    Some(Reduced {
        formation: f,
        members: ordered,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(from: RobotId, tick: u64, heard: Vec<u64>) -> Arc<PeerReport> {
        Arc::new(PeerReport {
            from,
            sender_tick: tick,
            heard,
            ..PeerReport::default()
        })
    }

    #[test]
    fn a_frozen_heartbeat_is_dead_after_the_silence_and_a_blackout_kills_no_one() {
        let params = SurvivorParams {
            silence_ticks: 10,
            ..SurvivorParams::default()
        };
        let mut w = SurvivorWatch::new(0, 3, params);
        // Robot 1 talks every tick and relays robot 2's heartbeat, frozen at tick 5.
        for t in 0..9 {
            assert!(!w.update(t, &[report(1, t, vec![t, t + 1, 6])]));
        }
        // A blackout of 100 ticks: no inbox, no silence counted.
        for t in 9..109 {
            assert!(!w.update(t, &[]));
        }
        assert_eq!(w.survivors(), vec![0, 1, 2]);
        let mut changed_at = None;
        for t in 109..130 {
            if w.update(t, &[report(1, t, vec![t, t + 1, 6])]) {
                changed_at.get_or_insert(t);
            }
        }
        assert_eq!(w.survivors(), vec![0, 1]);
        assert!(changed_at.is_some());
        // Its heartbeat rises again: it was out of reach, not destroyed.
        assert!(w.update(130, &[report(2, 130, vec![])]));
        assert_eq!(w.survivors(), vec![0, 1, 2]);
    }

    #[test]
    fn the_square_less_one_is_a_triangle_taken_in_order_around_the_square() {
        let square = Formation::defensive(8.0).unwrap();
        let r = reduce(&square, &[0, 1, 3], ReducedShape::Auto).unwrap();
        assert_eq!(r.formation.len(), 3);
        assert!((r.formation.target_distance(0, 1) - 8.0).abs() < 1e-9);
        assert_eq!(r.members, vec![0, 1, 3]);
        // The kite's vertices go 0 (nose), 1 (left), 3 (tail), 2 (right) counter-clockwise.
        let kite = Formation::offensive1(8.0).unwrap();
        let r = reduce(&kite, &[0, 2, 3], ReducedShape::Polygon).unwrap();
        assert_eq!(r.members, vec![0, 3, 2]);
        let r = reduce(&kite, &[0, 2, 3], ReducedShape::Drop).unwrap();
        assert_eq!(r.members, vec![0, 2, 3]);
        assert!((r.formation.target_distance(1, 2) - kite.target_distance(2, 3)).abs() < 1e-9);
        assert!(reduce(&square, &[0, 1, 2, 3], ReducedShape::Auto).is_none());
        assert!(reduce(&square, &[0, 1], ReducedShape::Auto).is_none());
    }

    #[test]
    fn a_grid_less_its_anti_diagonal_is_braced_and_every_survivor_keeps_its_place() {
        let grid = Formation::grid(16, 8.0).unwrap();
        let survivors: Vec<RobotId> = (0..16).filter(|k| ![3, 6, 9, 12].contains(k)).collect();
        // The grid's own edges among the survivors leave it flexible ...
        let kept = edges_among(&grid, &survivors);
        let vertices: Vec<Vector2<f64>> = survivors
            .iter()
            .map(|&k| grid.target_position(k).unwrap() / 8.0)
            .collect();
        let bare = Formation::from_vertices("bare", &vertices, 8.0).unwrap();
        let flexible = bare
            .with_edges(&kept)
            .map(|f| f.rigidity().infinitesimally_rigid);
        assert_ne!(
            flexible,
            Ok(true),
            "nothing to brace: the test tests nothing"
        );
        // ... so the drop braces it, and it is the commanded shape less the dead.
        let r = reduce(&grid, &survivors, ReducedShape::Auto).unwrap();
        assert_eq!(r.members, survivors);
        assert!(r.formation.rigidity().infinitesimally_rigid);
        for a in 0..survivors.len() {
            for b in 0..survivors.len() {
                let want = grid.target_distance(survivors[a], survivors[b]);
                assert!((r.formation.target_distance(a, b) - want).abs() < 1e-9);
            }
        }
    }
}
