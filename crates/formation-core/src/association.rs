//! Giving detections neighbour identities.
//!
//! Two sources of identity, combined:
//!
//! 1. **Radio views** (the source report's idea, extended with bearings). Every robot
//!    radios the ranges and bearings of what it detected. If my detection k is peer j,
//!    j must have measured a range equal to |p_k| (the shared edge), and j's view,
//!    rotated so that its detection of me points back at me, must put its other
//!    detections where I see mine from p_k (except those a nearer hull hides from j).
//!    The peer whose view agrees best is the candidate. A peer that radios no bearings
//!    is matched on its ranges alone, as in the source.
//!    Peers also radio the names they gave. A peer that names at least three robots I
//!    name too (me included) is placed in my frame by them alone, with no shared edge
//!    needed (it may not see me); and a geometric match under which a peer's names put
//!    a robot I know somewhere I do not see it is no match. In a symmetric pattern (a
//!    converged ring or grid) many peers' views fit the same detection; names tell
//!    them apart.
//! 2. **Tracking over time.** Once a detection has an identity, it keeps it by gated
//!    nearest-neighbour optimal assignment against the tracks predicted with the robot's
//!    own ego-motion as its odometry measured it (never ground truth). A name the
//!    named peer's own report keeps contradicting is dropped and found again.
//!
//! New identities are only given when the radio evidence is *unambiguous*: the best
//! candidate is better than every alternative by a margin, for the detection and for the
//! peer. What remains ambiguous (DESIGN.md fact 5): a pattern that looks the same from
//! several robots, as the exact square does ({a, a, a√2} at the same relative bearings
//! from every vertex), so a robot that first sees its neighbours when they already stand
//! in the target square cannot name them; it leaves them unnamed (the law ignores
//! unnamed detections except for collision avoidance; the robot creeps to break the
//! symmetry, see `robot::symmetry_breaking_velocity`). Identities given while the
//! configuration was asymmetric survive the symmetric phase through tracking, as long as
//! no detection is lost for longer than `max_coast_ticks` while neighbours move.

use nalgebra::{Rotation2, Vector2};

use crate::{RobotId, assignment::assign, perception::Detection};

/// What a robot radios about its own measurements. Plain data, derived from its own
/// lidar only.
#[derive(Debug, Clone, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PeerReport {
    /// Sender (the radio header says who speaks, not where it is).
    pub from: RobotId,
    /// The sender's own tick counter when it measured (no shared clock is implied).
    pub sender_tick: u64,
    /// Ranges to the hulls the sender detected, m, in its detection order.
    pub ranges: Vec<f64>,
    /// Bearings of the same detections in the sender's body frame, rad.
    pub bearings: Vec<f64>,
    /// Identity the sender gave each detection, if any.
    pub identities: Vec<Option<RobotId>>,
    /// The sender's turret angle relative to its own hull, rad.
    pub turret_in_body: f64,
    /// The sender's estimate of the common frame's x axis in its own body frame (see
    /// [`crate::law::frame`]); None when its formation needs no common frame.
    #[cfg_attr(feature = "serde", serde(default))]
    pub frame_in_body: Option<[f64; 2]>,
    /// Heartbeats by gossip (see [`crate::survivors`]): entry k is 1 + the highest tick
    /// of robot k's own counter the sender has heard of (0: never); empty when the sender
    /// keeps no survivor watch.
    #[cfg_attr(feature = "serde", serde(default))]
    pub heard: Vec<u64>,
    /// The sender's estimate of the target, in the formation's frame (see
    /// [`crate::target`]); None when it knows of none.
    #[cfg_attr(feature = "serde", serde(default))]
    pub target: Option<crate::target::TargetReport>,
    /// Obstacles the sender sees ahead of the formation, as discs `[x, y, radius]` (m)
    /// in the formation's frame (see [`crate::detour`]); empty when it sees none or
    /// fits no formation.
    #[cfg_attr(feature = "serde", serde(default))]
    pub obstacles: Vec<[f64; 3]>,
    /// The sender's goal (the slot it drives to), relative to where it expects to stand
    /// when the report is read a tick later, in the common frame's axes (see
    /// [`crate::law::frame::slot`]); None when it keeps no common frame or is under
    /// orders to move.
    #[cfg_attr(feature = "serde", serde(default))]
    pub goal_in_frame: Option<[f64; 2]>,
}

/// How the robot moved during the last tick, in its previous body frame, as its own
/// odometry measured it (whatever errors that odometry has).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct EgoMotion {
    /// Translation, m, in the previous body frame.
    pub translation: Vector2<f64>,
    /// Rotation, rad.
    pub rotation: f64,
}

impl EgoMotion {
    /// Where a static point seen at `p_in_old_body` appears in the new body frame.
    pub fn apply(&self, p_in_old_body: Vector2<f64>) -> Vector2<f64> {
        Rotation2::new(-self.rotation) * (p_in_old_body - self.translation)
    }

    /// How a direction or velocity `v_in_old_body` reads in the new body frame.
    pub fn turn(&self, v_in_old_body: Vector2<f64>) -> Vector2<f64> {
        Rotation2::new(-self.rotation) * v_in_old_body
    }
}

/// The 2-D Kabsch fit of point pairs `(a, b)` (see [`kabsch`]).
pub(crate) struct Kabsch {
    /// Centroid of the `a`s.
    pub from: Vector2<f64>,
    /// Centroid of the `b`s.
    pub to: Vector2<f64>,
    /// The rotation angle maximizing Σ (b − to) · R (a − from), rad.
    pub angle: f64,
    /// Σ |a − from|², m²: how well the points determine the angle.
    pub spread: f64,
}

/// The rotation (about the centroids) that best takes each pair's `a` onto its `b`.
/// `pairs` must not be empty.
pub(crate) fn kabsch(pairs: &[(Vector2<f64>, Vector2<f64>)]) -> Kabsch {
    let count = pairs.len() as f64;
    let (from, to) = pairs
        .iter()
        .fold((Vector2::zeros(), Vector2::zeros()), |(a, b), (x, y)| {
            (a + x, b + y)
        });
    let (from, to) = (from / count, to / count);
    let (dot, cross, spread) = pairs.iter().fold((0.0, 0.0, 0.0), |(d, c, s), (x, y)| {
        let (x, y) = (x - from, y - to);
        (d + x.dot(&y), c + x.perp(&y), s + x.norm_squared())
    });
    Kabsch {
        from,
        to,
        angle: cross.atan2(dot),
        spread,
    }
}

/// Association settings. SI units.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct AssociationParams {
    /// Largest jump of a tracked neighbour between ticks, m.
    pub gate: f64,
    /// Largest radio range disagreement accepted for a new identity, m.
    pub range_tolerance: f64,
    /// How much better the best radio candidate must be than any other, m.
    pub ambiguity_margin: f64,
    /// Ticks a track survives without a detection.
    pub max_coast_ticks: u32,
    /// A hull whose centre is this close to the line of sight between two robots may
    /// hide one from the other, m (about half the hull diagonal).
    pub occlusion_radius: f64,
}

impl Default for AssociationParams {
    fn default() -> Self {
        Self {
            gate: 1.5,
            range_tolerance: 0.6,
            ambiguity_margin: 0.3,
            max_coast_ticks: 20,
            occlusion_radius: 1.5,
        }
    }
}

/// One named neighbour being tracked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Track {
    /// Its identity.
    pub id: RobotId,
    /// Last estimate of its hull centre, body frame, m.
    pub position_in_body: Vector2<f64>,
    /// Ticks since it was last detected.
    pub missed: u32,
    /// Ticks the named peer's own report has contradicted it without a check in
    /// between that it passed (see `Signature::contradicted_by`); 0 when the last check
    /// passed.
    pub conflicts: u32,
    /// Ticks since its name was last checked against the named peer's report (at most
    /// [`NAME_CHECKS_PER_TICK`] names are checked a tick, those checked longest ago
    /// first).
    pub unchecked: u32,
}

/// Per-robot association state.
#[derive(Debug, Clone)]
pub struct Associator {
    me: RobotId,
    robots: usize,
    params: AssociationParams,
    tracks: Vec<Track>,
}

impl Associator {
    /// An associator for robot `me` in a team of `robots`.
    pub fn new(me: RobotId, robots: usize, params: AssociationParams) -> Self {
        Self {
            me,
            robots,
            params,
            tracks: Vec::new(),
        }
    }

    /// Current tracks (named neighbours), in no particular order.
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// Identity of every detection (same order), using tracks first and the radio for
    /// the rest, for a lidar that sees any distance. `reports` are the latest report of
    /// each peer that has spoken.
    pub fn update<R: std::borrow::Borrow<PeerReport>>(
        &mut self,
        detections: &[Detection],
        ego: EgoMotion,
        reports: &[R],
    ) -> Vec<Option<RobotId>> {
        self.update_in_range(detections, f64::INFINITY, ego, reports)
    }

    /// [`Self::update`] for detections of a lidar that sees `range_max` m: a peer the
    /// names place beyond it is one I could not see.
    pub fn update_in_range<R: std::borrow::Borrow<PeerReport>>(
        &mut self,
        detections: &[Detection],
        range_max: f64,
        ego: EgoMotion,
        reports: &[R],
    ) -> Vec<Option<RobotId>> {
        // Views in sender order, each turned into points only when a match needs them:
        // most reports are only ever asked for a range (the shared edge), or nothing.
        let mut views: Vec<PeerView> = reports.iter().map(|r| PeerView::new(r.borrow())).collect();
        views.sort_by_key(|v| v.report.from);
        let view_of = |id: RobotId| {
            views
                .binary_search_by_key(&id, |v| v.report.from)
                .ok()
                .map(|i| &views[i])
        };
        for t in &mut self.tracks {
            t.position_in_body = ego.apply(t.position_in_body);
            t.unchecked = t.unchecked.saturating_add(1);
        }
        let mut identities = vec![None; detections.len()];

        // 1. Tracks: gated optimal assignment on squared distance.
        let gate2 = self.params.gate * self.params.gate;
        let costs: Vec<f64> = detections
            .iter()
            .flat_map(|d| {
                self.tracks.iter().map(move |t| {
                    let c = (d.centre_in_body - t.position_in_body).norm_squared();
                    if c <= gate2 { c } else { f64::INFINITY }
                })
            })
            .collect();
        let matched = assign(&costs, detections.len(), self.tracks.len());
        let mut track_seen = vec![false; self.tracks.len()];
        for (k, m) in matched.iter().enumerate() {
            if let Some(t) = *m {
                identities[k] = Some(self.tracks[t].id);
                track_seen[t] = true;
                self.tracks[t].position_in_body = detections[k].centre_in_body;
                self.tracks[t].missed = 0;
            }
        }
        for (t, seen) in self.tracks.iter_mut().zip(&track_seen) {
            if !seen {
                t.missed += 1;
            }
        }
        // A name the named peer contradicts is dropped: if what peer j radios it sees
        // does not fit where I see "j" (the same geometric match as below, with twice
        // the tolerance, see `Signature::contradicted_by`) for `max_coast_ticks` ticks
        // running, the track has the wrong name (two neighbours crossed close by, or a
        // merged segment), and tracking alone would keep it forever. The detection is
        // then free for the radio match below. In a lattice the geometry can fit a wrong
        // name (the 16-grid of `damaged_grid16.toml`, seed 14: robot 11 named robot 4,
        // seen across the grid, as robot 8, hidden behind two robots in its row, for the
        // whole run), so the names contradict it too: when the robots peer j names and I
        // name place j (see `PeerView::located_by_names`) beyond the gate from "j", where
        // I could not see it (see `out_of_my_sight`). A check is a geometric match per
        // name, the costliest part of a converged robot's tick when every name was
        // checked every tick (a 64-grid run of 3000 ticks: 76 s, 45 s with the bound),
        // so at most NAME_CHECKS_PER_TICK names are checked a tick, those checked
        // longest ago first, and a contradiction counts the ticks since the previous
        // check.
        let tolerance = self.params.range_tolerance;
        let tracked: Vec<(RobotId, Vector2<f64>)> = matched
            .iter()
            .zip(detections)
            .filter_map(|(m, d)| m.map(|t| (self.tracks[t].id, d.centre_in_body)))
            .collect();
        // (detection, track, the named peer's view) for each name its peer has reported.
        let mut due: Vec<(usize, usize, &PeerView)> = matched
            .iter()
            .enumerate()
            .filter_map(|(k, m)| {
                let t = (*m)?;
                view_of(self.tracks[t].id).map(|view| (k, t, view))
            })
            .collect();
        if due.len() > NAME_CHECKS_PER_TICK {
            // Longest unchecked first; ties in detection order (a stable sort).
            due.sort_by_key(|&(_, t, _)| std::cmp::Reverse(self.tracks[t].unchecked));
            due.truncate(NAME_CHECKS_PER_TICK);
            due.sort_by_key(|&(k, _, _)| k);
        }
        for (k, t, view) in due {
            let track = &mut self.tracks[t];
            let signature = Signature::of(detections, k, self.params.occlusion_radius);
            let p_k = detections[k].centre_in_body;
            let contradicted = signature.contradicted_by(view, tolerance)
                || view
                    .located_by_names(self.me, &tracked, NAMES_TO_CONTRADICT, 2.0 * tolerance)
                    .is_some_and(|at| {
                        (at - p_k).norm() > self.params.gate
                            && out_of_my_sight(at, k, detections, range_max, &self.params)
                    });
            track.conflicts = match (contradicted, track.conflicts) {
                (false, _) => 0,
                (true, 0) => 1,
                (true, ticks) => ticks.saturating_add(track.unchecked),
            };
            track.unchecked = 0;
            if track.conflicts > self.params.max_coast_ticks {
                identities[k] = None;
                track.missed = u32::MAX;
            }
        }
        let max_coast = self.params.max_coast_ticks;
        self.tracks.retain(|t| t.missed <= max_coast);

        // 2. Radio: unambiguous agreement of radioed views for the rest.
        let free_detections: Vec<usize> = (0..detections.len())
            .filter(|&k| identities[k].is_none())
            .collect();
        let free_peers: Vec<(RobotId, &PeerView)> = views
            .iter()
            .map(|v| (v.report.from, v))
            .filter(|(id, _)| *id != self.me && *id < self.robots)
            .filter(|(id, _)| !self.tracks.iter().any(|t| t.id == *id))
            .collect();
        if free_detections.is_empty() || free_peers.is_empty() {
            return identities;
        }
        // My named detections this tick, for the peers' names to be checked against.
        let mine: Vec<(RobotId, Vector2<f64>)> = identities
            .iter()
            .zip(detections)
            .filter_map(|(id, d)| id.map(|id| (id, d.centre_in_body)))
            .collect();
        // 2a. Names: a peer that names three robots I name too (me included) is placed
        // in my frame by them, and so is the detection it stands on. This needs no
        // shared edge (it may not see me) and is not fooled by symmetric patterns.
        let located: Vec<(RobotId, usize)> = free_peers
            .iter()
            .filter_map(|(id, view)| {
                let at = view.located_by_names(self.me, &mine, NAMES_TO_LOCATE, 2.0 * tolerance)?;
                let k = free_detections
                    .iter()
                    .copied()
                    .filter(|&k| (detections[k].centre_in_body - at).norm() <= self.params.gate)
                    .min_by(|&a, &b| {
                        let d = |k: usize| (detections[k].centre_in_body - at).norm();
                        d(a).total_cmp(&d(b))
                    })?;
                Some((*id, k))
            })
            .collect();
        for &(id, k) in &located {
            // Two peers placed on one detection: one of them is wrong, name neither.
            if located.iter().filter(|(_, other)| *other == k).count() > 1 {
                continue;
            }
            name(&mut self.tracks, &mut identities, detections, k, id);
        }
        let free_detections: Vec<usize> = free_detections
            .into_iter()
            .filter(|&k| identities[k].is_none())
            .collect();
        let free_peers: Vec<(RobotId, &PeerView)> = free_peers
            .into_iter()
            .filter(|(id, _)| !self.tracks.iter().any(|t| t.id == *id))
            .collect();
        if free_detections.is_empty() || free_peers.is_empty() {
            return identities;
        }

        // 2b. Geometry. Signatures once per detection; a peer's points only once a shared
        // edge is found among its ranges, which rejects most pairs before the costlier
        // geometric check: this match dominates the tick in large teams.
        let signatures: Vec<Signature> = free_detections
            .iter()
            .map(|&k| Signature::of(detections, k, self.params.occlusion_radius))
            .collect();
        let costs: Vec<f64> = signatures
            .iter()
            .flat_map(|sig| {
                free_peers
                    .iter()
                    .map(|(_, view)| sig.disagreement(view, tolerance, self.me, &mine))
            })
            .collect();
        let cols = free_peers.len();
        let best = assign(&costs, free_detections.len(), cols);
        let margin = self.params.ambiguity_margin;
        for (row, col) in best.iter().enumerate() {
            let Some(col) = *col else { continue };
            let c = costs[row * cols + col];
            if c > self.params.range_tolerance {
                continue;
            }
            let rival_peer = (0..cols).any(|o| o != col && costs[row * cols + o] < c + margin);
            let rival_detection =
                (0..free_detections.len()).any(|o| o != row && costs[o * cols + col] < c + margin);
            if rival_peer || rival_detection {
                continue;
            }
            let k = free_detections[row];
            let id = free_peers[col].0;
            name(&mut self.tracks, &mut identities, detections, k, id);
        }
        identities
    }
}

/// Whether a robot at `at` (body frame) would be out of my sight: no detection stands
/// there, and it is beyond my lidar's range (within a gate of it) or a detection nearer
/// than it, other than `k`, lies across the line of sight. The names check drops a
/// track only then. Names shifted by one lattice step (a seam between two regions of a
/// grid that each name consistently, one of them wrongly) place the peer on another
/// hull I see, or behind the hull I track as it, and a right name may be the one
/// dropped: checked everywhere, the names held the 256-grid of seeds 0 and 5 in wrong
/// shapes (names flipping between robots a row apart near a seam to the end of the
/// 400 s run). Beyond the range: in the 64-line of seed 7 robot 22 named robot 13 as
/// 44, whose names placed it about 90 m off, and only the range condition drops that.
fn out_of_my_sight(
    at: Vector2<f64>,
    k: usize,
    detections: &[Detection],
    range_max: f64,
    params: &AssociationParams,
) -> bool {
    let on_a_hull = detections
        .iter()
        .any(|d| (d.centre_in_body - at).norm() <= params.gate);
    let len = at.norm();
    let dir = at / len.max(1e-12);
    let beyond_range = len > range_max - params.gate;
    let radius = params.occlusion_radius;
    let behind_another = detections.iter().enumerate().any(|(m, d)| {
        let w = d.centre_in_body;
        let along = w.dot(&dir);
        m != k && along > 0.0 && along < len - radius && (w - along * dir).norm() < radius
    });
    !on_a_hull && (beyond_range || behind_another)
}

/// Give detection `k` the name `id` and start tracking it.
fn name(
    tracks: &mut Vec<Track>,
    identities: &mut [Option<RobotId>],
    detections: &[Detection],
    k: usize,
    id: RobotId,
) {
    identities[k] = Some(id);
    tracks.push(Track {
        id,
        position_in_body: detections[k].centre_in_body,
        missed: 0,
        conflicts: 0,
        unchecked: 0,
    });
}

/// Most distances from a candidate to my other detections used in its signature: the
/// nearest ones, which the candidate is also most likely to see. Bounding it keeps the
/// radio match O(detections × peers) per tick in large teams.
const SIGNATURE_LEN: usize = 8;

/// Nearest detections considered for a signature (its points and what may hide them).
const SIGNATURE_CANDIDATES: usize = 3 * SIGNATURE_LEN;

/// A peer's report as matching reads it: what it saw, in its own body frame. Its points
/// are worked out (a sine and cosine per detection) on first use.
#[derive(Debug)]
struct PeerView<'r> {
    report: &'r PeerReport,
    geometry: std::cell::OnceCell<PeerGeometry>,
}

/// A peer's detections as points in its body frame.
#[derive(Debug)]
struct PeerGeometry {
    /// Its detections' centres (empty when it radioed no bearings).
    points: Vec<Vector2<f64>>,
    /// The detections it has named, with their names: what it says the team looks like
    /// from where it stands (the observer itself included, under the observer's id).
    named: Vec<(RobotId, Vector2<f64>)>,
}

impl<'r> PeerView<'r> {
    fn new(report: &'r PeerReport) -> Self {
        Self {
            report,
            geometry: std::cell::OnceCell::new(),
        }
    }

    /// Distance from `x` to the nearest of its finite ranges (∞ when it has none).
    fn nearest_range(&self, x: f64) -> f64 {
        self.report
            .ranges
            .iter()
            .filter(|r| r.is_finite())
            .map(|r| (r - x).abs())
            .fold(f64::INFINITY, f64::min)
    }

    fn geometry(&self) -> &PeerGeometry {
        self.geometry.get_or_init(|| {
            let report = self.report;
            if report.bearings.len() != report.ranges.len() {
                return PeerGeometry {
                    points: Vec::new(),
                    named: Vec::new(),
                };
            }
            let with_names = report.identities.len() == report.ranges.len();
            let mut points = Vec::with_capacity(report.ranges.len());
            let mut named = Vec::new();
            for (k, (r, b)) in report.ranges.iter().zip(&report.bearings).enumerate() {
                if !(r.is_finite() && b.is_finite()) {
                    continue;
                }
                let p = *r * Vector2::new(b.cos(), b.sin());
                points.push(p);
                if let Some(id) = with_names.then(|| report.identities[k]).flatten() {
                    if id != report.from {
                        named.push((id, p));
                    }
                }
            }
            PeerGeometry { points, named }
        })
    }

    /// Where this peer stands in my body frame, from the robots we have both named:
    /// the rigid motion that carries its named points onto mine (me at the origin)
    /// gives its own origin. None with fewer than `needed` shared names (me included), or
    /// when the shared names do not fit one rigid motion within `tolerance` (a wrong
    /// name on either side).
    fn located_by_names(
        &self,
        me: RobotId,
        mine: &[(RobotId, Vector2<f64>)],
        needed: usize,
        tolerance: f64,
    ) -> Option<Vector2<f64>> {
        // Its names alone bound the number of pairs: most peers fall short of
        // NAMES_TO_LOCATE without any of their points being worked out.
        let shared = self
            .report
            .identities
            .iter()
            .flatten()
            .filter(|id| **id == me || mine.iter().any(|(m, _)| m == *id))
            .count();
        if shared < needed {
            return None;
        }
        // Pairs (its frame, my frame).
        let pairs: Vec<(Vector2<f64>, Vector2<f64>)> = self
            .geometry()
            .named
            .iter()
            .filter_map(|(id, theirs)| {
                if *id == me {
                    return Some((*theirs, Vector2::zeros()));
                }
                mine.iter()
                    .find(|(m, _)| m == id)
                    .map(|(_, ours)| (*theirs, *ours))
            })
            .collect();
        if pairs.len() < needed {
            return None;
        }
        let Kabsch {
            from: a0,
            to: b0,
            angle,
            ..
        } = kabsch(&pairs);
        let rotation = Rotation2::new(angle);
        let fits = pairs
            .iter()
            .all(|(x, y)| (rotation * (x - a0) + b0 - y).norm() <= tolerance);
        fits.then(|| b0 - rotation * a0)
    }

    /// Whether the names this peer gives contradict mine when its frame is placed on
    /// mine by `placement` (its point `r` is at `placement(r)` in my frame): a robot we
    /// both named that is not where I see it (within `tolerance`), or its name for
    /// what stands where I am, or where a robot I name stands, is not mine.
    fn names_contradict(
        &self,
        me: RobotId,
        mine: &[(RobotId, Vector2<f64>)],
        placement: impl Fn(&Vector2<f64>) -> Vector2<f64>,
        tolerance: f64,
    ) -> bool {
        let (mut agree, mut disagree) = (0usize, 0usize);
        for (id, theirs) in &self.geometry().named {
            let at = placement(theirs);
            let ours = if *id == me {
                Some(Vector2::zeros())
            } else {
                mine.iter().find(|(m, _)| m == id).map(|(_, p)| *p)
            };
            match ours {
                Some(p) if (p - at).norm() <= tolerance => agree += 1,
                Some(_) => disagree += 1,
                // Named by it, not by me: if it stands where I stand, or where a robot
                // I name otherwise stands, one of us is wrong. In a line, peers whose
                // sights barely overlap share few names while their views fit under a
                // translation by whole places: in `line64_seed7.toml` (scenarios/
                // variants) robot 35 named robot 26 as 52 (68 m off) again and again
                // from 352 s, while 52 named 61 as 35; the two wrong names agree on me
                // and the pair shares no other name. What each names where the other
                // sees and names robots tells them apart.
                None if at.norm() <= tolerance => disagree += 1,
                None if mine.iter().any(|(_, p)| (p - at).norm() <= tolerance) => disagree += 1,
                None => {}
            }
        }
        disagree > agree
    }
}

/// Names checked against their peers' reports per tick (see the check in
/// [`Associator::update_in_range`]): a robot of a team of four, which tracks at most
/// three, checks every name every tick, as before the bound (so the 4-tank results are
/// unchanged); one that tracks k > 4 checks each about every k / 4 ticks, and its work on
/// names stays the same whatever k is.
pub const NAME_CHECKS_PER_TICK: usize = 4;

/// Shared names needed to place a peer by names alone (two points fix a rigid motion;
/// a third checks it).
const NAMES_TO_LOCATE: usize = 3;

/// Shared names needed for names to contradict a track: one more than a team of four can
/// share, so the 4-tank runs never use the check. With three it changed 436 of the 1000
/// `jammed` runs and raised their wrong names from 75 536 to 82 197 (seed 933: robot 2
/// ended naming robots 0 and 3 each by the other's name); three points of a square can
/// fit it under more than one of its symmetries, which a wrong name may pass for.
const NAMES_TO_CONTRADICT: usize = 4;

/// What peer j should have measured if my detection k is j: the shared edge |p_k|, me
/// at −p_k from it, and my nearest other detections at p_m − p_k that j can see (not
/// hidden behind me or another of them), all in my frame; j's frame differs by a
/// rotation the match finds.
struct Signature {
    edge: f64,
    me_from_k: Vector2<f64>,
    others: Vec<Vector2<f64>>,
}

impl Signature {
    fn of(detections: &[Detection], k: usize, occlusion_radius: f64) -> Self {
        let p_k = detections[k].centre_in_body;
        let mut others: Vec<Vector2<f64>> = detections
            .iter()
            .enumerate()
            .filter(|&(m, _)| m != k)
            .map(|(_, d)| d.centre_in_body - p_k)
            .collect();
        let nearer =
            |a: &Vector2<f64>, b: &Vector2<f64>| a.norm_squared().total_cmp(&b.norm_squared());
        // Only the nearest candidates matter (as points and as what may hide them): this
        // keeps a signature O(detections) in large teams.
        if others.len() > SIGNATURE_CANDIDATES {
            others.select_nth_unstable_by(SIGNATURE_CANDIDATES, nearer);
            others.truncate(SIGNATURE_CANDIDATES);
        }
        others.sort_by(nearer);
        // Seen from p_k, a point is hidden by any nearer hull close to its line of sight.
        // A blocker of u has |w|² = along² + off² < |u|² + r² (along < |u|, off < r), so
        // only the nearest others need a look (they are sorted by distance); the bound
        // is padded by 1 m² so that rounding cannot leave out one the exact test would
        // take at any lidar range (the padding is absolute: it would not suffice at
        // |u| near 10⁸ m), and detections are finite (perception drops the rest), so no
        // NaN sorts first and ends the look early.
        let me = -p_k;
        let hidden = |u: &Vector2<f64>| {
            let (len, dir) = (u.norm(), u / u.norm().max(1e-12));
            let reach2 = (len + occlusion_radius).powi(2) + 1.0;
            let hides = |w: &Vector2<f64>| {
                let along = w.dot(&dir);
                along > 0.0 && along < len && (w - along * dir).norm() < occlusion_radius
            };
            others
                .iter()
                .take_while(|w| w.norm_squared() < reach2)
                .chain([&me])
                .any(hides)
        };
        let others: Vec<Vector2<f64>> = others
            .iter()
            .filter(|u| !hidden(u))
            .take(SIGNATURE_LEN)
            .copied()
            .collect();
        Self {
            edge: p_k.norm(),
            me_from_k: -p_k,
            others,
        }
    }

    /// How badly a peer's report disagrees with this signature, m. The shared edge must
    /// appear among the peer's ranges. Then, for each of the peer's detections that
    /// could be me (range within tolerance of the edge), the rotation that turns it onto
    /// `me_from_k` is applied to the peer's other detections, and each of my other
    /// detections the peer can see is scored by its distance to the nearest of them,
    /// capped at the tolerance. The best candidate's edge error plus mean score is the
    /// disagreement. Bearings make this a match of point patterns up to rotation,
    /// which accidental range coincidences in random spawns do not fool; what remains
    /// ambiguous is a pattern congruent from several robots, as in the exact square.
    /// A peer that radioed no bearings is matched on its ranges alone.
    ///
    /// A placement under which the peer's names contradict mine (see
    /// [`PeerView::names_contradict`]) is no match: in a symmetric pattern (a ring, a
    /// grid) many peers' views fit the same detection, and only names tell them apart.
    fn disagreement(
        &self,
        peer: &PeerView,
        tolerance: f64,
        me: RobotId,
        mine: &[(RobotId, Vector2<f64>)],
    ) -> f64 {
        let m = self.best_match(peer, tolerance);
        let p_k = -self.me_from_k;
        let contradicted = m.rotation.is_some_and(|(c, s)| {
            let placement =
                |r: &Vector2<f64>| p_k + Vector2::new(c * r.x - s * r.y, s * r.x + c * r.y);
            peer.names_contradict(me, mine, placement, 2.0 * tolerance)
        });
        if contradicted { f64::INFINITY } else { m.cost }
    }

    /// Whether the peer's report rules out that my detection k is that peer: the shared
    /// edge is missing from its ranges (by twice the tolerance), or, in the best
    /// placement, most of my other detections it should see are where it sees nothing.
    fn contradicted_by(&self, peer: &PeerView, tolerance: f64) -> bool {
        if peer.nearest_range(self.edge) > 2.0 * tolerance {
            return true;
        }
        let m = self.best_match(peer, 2.0 * tolerance);
        2 * m.unmatched > self.others.len()
    }

    /// The best placement of the peer's view on this signature (see
    /// [`Signature::disagreement`]).
    fn best_match(&self, peer: &PeerView, tolerance: f64) -> Match {
        let edge_error = peer.nearest_range(self.edge);
        if edge_error > tolerance || self.others.is_empty() {
            return Match {
                cost: edge_error,
                unmatched: 0,
                rotation: None,
            };
        }
        // Scores of my other detections under one placement: (mean capped score, count
        // of those with nothing within the tolerance).
        let score = |distances: &mut dyn Iterator<Item = f64>| {
            let (mut sum, mut unmatched) = (0.0, 0);
            for d in distances {
                if d >= tolerance {
                    unmatched += 1;
                }
                sum += d.min(tolerance);
            }
            (sum / self.others.len() as f64, unmatched)
        };
        let points = &peer.geometry().points;
        if points.is_empty() {
            let (mean, unmatched) =
                score(&mut self.others.iter().map(|u| peer.nearest_range(u.norm())));
            return Match {
                cost: edge_error + mean,
                unmatched,
                rotation: None,
            };
        }
        let me_dir = self.me_from_k / self.edge.max(1e-12);
        let mut best = Match {
            cost: f64::INFINITY,
            unmatched: self.others.len(),
            rotation: None,
        };
        let mut rotated_points = Vec::with_capacity(points.len());
        for (a, r_a) in points.iter().enumerate() {
            let candidate_edge_error = (r_a.norm() - self.edge).abs();
            if candidate_edge_error > tolerance {
                continue;
            }
            let dir = r_a / r_a.norm().max(1e-12);
            // Rotation taking the peer's frame to mine: dir ↦ me_dir.
            let (c, s) = (dir.dot(&me_dir), dir.perp(&me_dir));
            let rotated = |r: &Vector2<f64>| Vector2::new(c * r.x - s * r.y, s * r.x + c * r.y);
            // Rotated once per placement, not once per point of mine; the nearest is
            // found on squared distances (√ is monotonic: the same value, one root).
            rotated_points.clear();
            rotated_points.extend(points.iter().map(rotated));
            let (mean, unmatched) = score(&mut self.others.iter().map(|u| {
                rotated_points
                    .iter()
                    .enumerate()
                    .filter(|&(b, _)| b != a)
                    .map(|(_, r)| (r - u).norm_squared())
                    .fold(f64::INFINITY, f64::min)
                    .sqrt()
            }));
            let cost = candidate_edge_error + mean;
            if cost < best.cost {
                best = Match {
                    cost,
                    unmatched,
                    rotation: Some((c, s)),
                };
            }
        }
        best
    }
}

/// How well a peer's view fits a signature under its best placement.
struct Match {
    /// Edge error plus mean capped score, m.
    cost: f64,
    /// My other detections with nothing of the peer's within the tolerance.
    unmatched: usize,
    /// The rotation (cos, sin) from the peer's frame to mine of that placement (the
    /// peer's origin is then my detection k); None when matched on ranges alone.
    rotation: Option<(f64, f64)>,
}
