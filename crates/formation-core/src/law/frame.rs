//! A common frame without a compass, for formations on sparse graphs (DESIGN.md fact 10).
//!
//! A robot on a large formation sees only a few neighbours, so fitting the whole shape
//! to its partial view (the Procrustes fit of [`super::aligned::slot`]) gives every
//! robot a different rotation and the team can settle in a bent shape. Here the robots
//! agree on the rotation first, by consensus, and then each needs only a translation:
//!
//! 1. **Orientation alignment** (after Oh & Ahn, IEEE TAC 2014). Each robot holds `w`,
//!    the common frame's x axis expressed in its own body frame (it starts as its own
//!    forward axis). Its own turn, from odometry, rotates `w` back. A neighbour j's `w_j`
//!    (radioed) reads in my frame as `Rot(θ_j − θ_i) w_j`, and the relative heading
//!    θ_j − θ_i = β_ij − β_ji + π comes from the bearings both ends measured (fact 5).
//!    Each tick `w` moves a fixed fraction of the way to the mean of itself and its
//!    neighbours' `w`s. In world coordinates this is linear consensus of vectors, which
//!    converges on any connected graph, from any start but the measure-zero one where
//!    the vectors cancel; `w` is not normalized, so the iteration stays linear.
//!    While the formation moves, and while it holds still once my frame agrees with my
//!    neighbours' and none of them moved more than 0.1 m relative to me in the tick, `w` is
//!    turned instead by my turn relative to the constellation of named neighbours
//!    ([`constellation_turn`]; with fewer than two of them, by odometry less the
//!    commanded turn) and pulled to the shape I see ([`CommonFrame::pull_to_what_i_see`]):
//!    a gyro's bias, averaged by the consensus, would otherwise turn the whole team.
//! 2. **Displacement law** (Cortés, Automatica 2009). With the rotation R known, robot i's
//!    best translation of the shape onto what it sees is the mean of `p_j − R q_j` over
//!    itself (p = 0) and its named neighbours, and its goal is `R q_i` plus that mean:
//!    `v_i ∝ mean_j ((p_j − p_i) − R (q_j − q_i))`, consensus on the offsets
//!    `p_j − R q_j`, which converges on any connected graph. No rigidity is needed for
//!    the law; the formation's graph says which distances the shape is judged on.
//! 3. **Consensus on goals** (the robots agree on where to go before the tanks get
//!    there: an estimate run at the radio's pace). On positions a correction crosses the team
//!    only as fast as tanks drive: on a chain (a line 32 robots long, a 64-ring) the
//!    slowest mode of the consensus decays as λ₂ ∝ 1/N², and a line that gathered
//!    compressed stays so in the middle, each robot's offsets balanced on either side.
//!    So once its frame agrees with its neighbours' (within [`AGREED_ANGLE`]), and while
//!    the formation holds still, a robot runs the same mean over *goals*: its own last
//!    goal (carried by odometry) and each neighbour's, where it sees it plus the goal it
//!    radioed (`PeerReport::goal_in_frame`, in the common frame's axes, relative to
//!    where its command takes it by the time the report is read). The goals agree at
//!    one exchange per tick while the tanks drive straight to them. Each edge is read
//!    in the mean of its two ends' frames ([`shared_edge_correction`]), so that frames a
//!    little apart still want edges that close: nothing brings goals back to the tanks,
//!    and goals that slid would take the tanks with them.
//!
//! Every quantity is in the robot's own body frame; nothing needs a clock, a compass or
//! a global position.

use nalgebra::{Rotation2, Vector2};

use super::NeighbourView;
use crate::{Formation, RobotId, association::EgoMotion};

/// Fraction of the disagreement with its neighbours' frames a robot removes per tick.
/// At 20 Hz a fully connected group agrees within about a second; noise in the relative
/// headings (about a degree per measurement) is averaged over ~10 ticks.
pub const FRAME_MIXING: f64 = 0.1;

/// A neighbour's frame as I can read it: its relative heading θ_j − θ_i and its `w`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NeighbourFrame {
    /// θ_j − θ_i, rad.
    pub relative_heading: f64,
    /// The common x axis in j's body frame, as j radioed it.
    pub frame_in_their_body: Vector2<f64>,
}

impl NeighbourFrame {
    /// The neighbour's `w` read in my body frame.
    pub fn in_my_body(&self) -> Vector2<f64> {
        Rotation2::new(self.relative_heading) * self.frame_in_their_body
    }
}

/// One robot's estimate of the common frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommonFrame {
    /// The common x axis in my body frame (not unit length: see the module docs).
    pub x_axis_in_body: Vector2<f64>,
    /// Ticks in a row on which no neighbour's frame was heard.
    pub silent_ticks: u32,
}

impl Default for CommonFrame {
    /// The robot's own forward axis: every robot proposes its own heading.
    fn default() -> Self {
        Self {
            x_axis_in_body: Vector2::new(1.0, 0.0),
            silent_ticks: 0,
        }
    }
}

/// Ticks without any neighbour's frame to read after which a robot holds its frame to the
/// formation it sees ([`CommonFrame::hold_to_what_i_see`]); 1 s at 20 Hz. A neighbour's
/// last report is read until it expires (2 s after it was heard), so in a blackout the
/// hold begins about 3 s in; radio loss alone (10% per report) never lasts that long.
pub const SILENT_FRAME_TICKS: u32 = 20;

impl CommonFrame {
    /// One tick: rotate by my own turn `rotation` relative to the formation (rad: from
    /// odometry, less the formation's turn; see [`constellation_turn`]), then move
    /// [`FRAME_MIXING`] of the way to the mean of mine and my neighbours' frames: those
    /// [`agreeing`] with the group within `outlier_angle` (rad).
    pub fn update(&mut self, rotation: f64, neighbours: &[NeighbourFrame], outlier_angle: f64) {
        let mine = Rotation2::new(-rotation) * self.x_axis_in_body;
        let theirs: Vec<Vector2<f64>> = neighbours
            .iter()
            .filter(|n| {
                n.relative_heading.is_finite()
                    && n.frame_in_their_body.iter().all(|x| x.is_finite())
            })
            .map(NeighbourFrame::in_my_body)
            .collect();
        let kept = agreeing(mine, &theirs, outlier_angle);
        let sum = kept.iter().fold(mine, |s, w| s + w);
        let mean = sum / (kept.len() + 1) as f64;
        self.x_axis_in_body = mine + FRAME_MIXING * (mean - mine);
    }

    /// Record whether any neighbour's frame could be read this tick (a named neighbour who
    /// names me back and whose report, heard within its expiry, carries a frame).
    pub fn heard(&mut self, any: bool) {
        self.silent_ticks = if any {
            0
        } else {
            self.silent_ticks.saturating_add(1)
        };
    }

    /// While no neighbour's frame has been there to read for [`SILENT_FRAME_TICKS`] (see
    /// [`CommonFrame::heard`]: a blackout, or no named neighbour who names me back), move
    /// [`FRAME_MIXING`] of the way to the rotation that turns the shape's offsets from my
    /// vertex onto my named neighbours as I see them, counting only the neighbours whose
    /// own rotation lies within [`OUTLIER_ANGLE`] of my frame (a misnamed one, far off,
    /// is left out; a frame already farther than that from all of them is left as it is).
    /// Without the radio each frame turns with its own gyro's bias, and frames that drift
    /// apart bend the shape (a 16-grid under a 30 s blackout drifted out of its 2% of S
    /// with the default odometry); the formation the robot sees holds it instead.
    pub fn hold_to_what_i_see(
        &mut self,
        formation: &Formation,
        me: RobotId,
        neighbours: &[NeighbourView],
    ) {
        if self.silent_ticks >= SILENT_FRAME_TICKS {
            self.pull_to_what_i_see(formation, me, neighbours);
        }
    }

    /// Move [`FRAME_MIXING`] of the way to the rotation that turns the shape's offsets from
    /// my vertex onto my named neighbours as I see them (those within [`OUTLIER_ANGLE`] of
    /// my frame; see [`CommonFrame::hold_to_what_i_see`]). Called every tick the frame is
    /// carried by what the robot sees (holding still too, where it pulls each frame toward
    /// that robot's own partial fit as well as the consensus does toward the neighbours'
    /// frames)
    /// ([`constellation_turn`]): a frame carried so keeps any lead it had on the tanks when
    /// the motion began, the tanks chase it, and the team turns for ever (a 16-grid whose
    /// frames had drifted at its gyros' mean bias while it formed went on turning at 0.04°/s,
    /// 11° too far over 270 s); pulled to the formation it sees, the lead decays.
    pub fn pull_to_what_i_see(
        &mut self,
        formation: &Formation,
        me: RobotId,
        neighbours: &[NeighbourView],
    ) {
        let (Some(q_i), Some((c, s))) = (formation.target_position(me), self.rotation()) else {
            return;
        };
        let current = Vector2::new(c, s);
        let cos_limit = OUTLIER_ANGLE.cos();
        let sum = neighbours
            .iter()
            .filter(|n| n.id != me)
            .filter_map(|n| {
                let d_q = formation.target_position(n.id)? - q_i;
                let d_p = n.position_in_body;
                let (nq, np) = (d_q.norm(), d_p.norm());
                if nq < 1e-9 || np < 1e-9 {
                    return None;
                }
                // The rotation taking d_q's direction onto d_p's, as a unit (cos, sin).
                let u = Vector2::new(d_q.dot(&d_p), d_q.perp(&d_p)) / (nq * np);
                (u.dot(&current) >= cos_limit).then_some(u)
            })
            .fold(Vector2::zeros(), |sum, u| sum + u);
        if sum.norm() < 1e-9 {
            return;
        }
        let seen = sum / sum.norm() * self.x_axis_in_body.norm();
        self.x_axis_in_body += FRAME_MIXING * (seen - self.x_axis_in_body);
    }

    /// Whether my frame lies within [`AGREED_ANGLE`] of every one of `neighbours`' (and
    /// there is at least one): the frames have settled, so a consensus on goals in this
    /// frame can begin (see [`slot`]).
    pub fn agrees_with(&self, neighbours: &[NeighbourFrame]) -> bool {
        let cos_limit = AGREED_ANGLE.cos();
        let mine = self.x_axis_in_body / self.x_axis_in_body.norm().max(1e-12);
        !neighbours.is_empty()
            && neighbours.iter().all(|n| {
                let w = n.in_my_body();
                w.dot(&mine) >= cos_limit * w.norm()
            })
    }

    /// The rotation from the formation frame to my body frame, as (cos, sin); None while
    /// the frame has collapsed to nothing (no direction to agree on).
    pub fn rotation(&self) -> Option<(f64, f64)> {
        let norm = self.x_axis_in_body.norm();
        (norm > 1e-9).then(|| (self.x_axis_in_body.x / norm, self.x_axis_in_body.y / norm))
    }
}

/// Directions within `outlier_angle` of the group's mean direction, once the group (mine
/// and theirs) mostly agrees (mean resultant length of the unit directions above
/// [`COHERENT`]) and at least one of theirs is that close; all of them otherwise. A frame read through a wrong name (a
/// misnamed neighbour gives a wrong relative heading) is then left out instead of
/// turning an agreed team.
fn agreeing(mine: Vector2<f64>, theirs: &[Vector2<f64>], outlier_angle: f64) -> Vec<Vector2<f64>> {
    let unit = |w: &Vector2<f64>| w / w.norm().max(1e-12);
    let resultant = theirs.iter().map(unit).fold(unit(&mine), |s, u| s + u);
    let coherence = resultant.norm() / (theirs.len() + 1) as f64;
    if theirs.len() < 2 || coherence < COHERENT {
        return theirs.to_vec();
    }
    let mean = unit(&resultant);
    let cos_limit = outlier_angle.cos();
    let kept: Vec<Vector2<f64>> = theirs
        .iter()
        .copied()
        .filter(|w| unit(w).dot(&mean) >= cos_limit)
        .collect();
    // Leaving out every one of them is no longer leaving out an outlier: the group is
    // split into camps on either side of its mean (two pairs 40°–74° apart are
    // "coherent" and each camp was farther than the old default outlier angle, 20°,
    // from the mean), and a robot that listened to no one would hold its camp's frame
    // for ever. It listens to all of them instead.
    if kept.is_empty() {
        return theirs.to_vec();
    }
    kept
}

/// The angle within which [`CommonFrame::hold_to_what_i_see`] and
/// [`CommonFrame::pull_to_what_i_see`] count a neighbour, rad (20°; also the old default
/// of [`crate::law::LawParams::frame_outlier_angle`]).
pub const OUTLIER_ANGLE: f64 = 0.35;

/// The default of [`crate::law::LawParams::frame_outlier_angle`] (see [`agreeing`]), rad
/// (60°).
pub const FRAME_OUTLIER_ANGLE: f64 = 1.05;

/// The default of [`crate::law::LawParams::offset_stray_max_rel`] (see [`slot`]), S.
pub const OFFSET_STRAY_MAX_REL: f64 = 8.0;

/// See [`CommonFrame::agrees_with`], rad (10°).
pub const AGREED_ANGLE: f64 = 0.175;

/// See [`agreeing`].
pub const COHERENT: f64 = 0.8;

/// Robot `me`'s goal, in its body frame, in the common frame `(c, s)`: its own vertex of
/// the formation translated by the weighted mean offset of itself and its named
/// neighbours. `own` is where it stands for itself: its body origin (zero) for a law on
/// positions, its last goal for a consensus on goals (then `neighbours` are their
/// goals too). Offsets far from the median are left out as strays while they lie within
/// `stray_max_rel` · S of it (None: at any distance; below). With `part_by_distance`, an
/// offset counted as a part of the team weighs by how far from `own` it stands, not by
/// how far apart the two vertices lie in the shape (see
/// [`crate::law::LawParams::part_weight_by_distance`]).
pub fn slot(
    formation: &Formation,
    me: RobotId,
    neighbours: &[NeighbourView],
    (c, s): (f64, f64),
    own: Vector2<f64>,
    stray_max_rel: Option<f64>,
    part_by_distance: bool,
) -> Option<Vector2<f64>> {
    // Per neighbour, not per robot of the team: a robot's work must not grow with
    // robots it does not see.
    let rotate = |q: Vector2<f64>| Vector2::new(c * q.x - s * q.y, s * q.x + c * q.y);
    let q_i = formation.target_position(me)?;
    let q_me = rotate(q_i);
    // Offsets p_j − R q_j, weighted, mine first (p = 0, weight 1). A neighbour's offset
    // is off by about (frame error) × |q_j − q_i|, so neighbours far apart in the shape
    // weigh less: 1 / max(1, |q_j − q_i| / S)². Weights keep it a consensus on a
    // (weighted) connected graph. A robot named twice counts once (its first view).
    let scale = formation.scale();
    let mut offsets: Vec<(Vector2<f64>, f64)> = vec![(own - q_me, 1.0)];
    // The weight by how far apart the two stand (mine: 1), for a part of the team; kept
    // only when asked for (none is read otherwise).
    let mut by_distance: Vec<f64> = if part_by_distance {
        vec![1.0]
    } else {
        Vec::new()
    };
    for (k, n) in neighbours.iter().enumerate() {
        let repeated = n.id == me || neighbours[..k].iter().any(|m| m.id == n.id);
        let Some(q_j) = formation.target_position(n.id).filter(|_| !repeated) else {
            continue;
        };
        let apart = ((q_j - q_i).norm() / scale).max(1.0);
        offsets.push((n.position_in_body - rotate(q_j), 1.0 / (apart * apart)));
        if part_by_distance {
            let standing_apart = ((n.position_in_body - own).norm() / scale).max(1.0);
            by_distance.push(1.0 / (standing_apart * standing_apart));
        }
    }
    if offsets.len() < 2 {
        // Nobody named: no offset to agree with.
        return None;
    }
    let centre = median(&offsets);
    // A misnamed neighbour's offset is off by the distance between two vertices, and a
    // hull half hidden behind another is often fitted half a hull length off (a tenth of
    // all detections in a converged 16-ring, by ground truth); once the offsets agree,
    // such strays lie far outside their spread and are left out. The floor keeps
    // ordinary lidar noise in when the offsets agree to the centimetre.
    let mut spread: Vec<f64> = offsets.iter().map(|(o, _)| (o - centre).norm()).collect();
    spread.sort_by(f64::total_cmp);
    let limit = (3.0 * spread[spread.len() / 2]).max(OFFSET_FLOOR * scale);
    // But strays are scattered. Offsets far from the median that agree with each other
    // are a part of the team that gathered apart from the rest (the 64-grid of seed 4
    // settled in two parts 2.5 S apart, each side leaving out the other's offsets as
    // strays): they are kept, so that the two parts' consensus joins.
    // And an offset farther than `stray_max_rel` · S is a part of the team by its distance
    // alone (in the 256-grid of seed 0 parts 16 S apart met through one or two robots).
    let stray_max = stray_max_rel.map_or(f64::INFINITY, |r| r * scale);
    let outlying: Vec<bool> = offsets
        .iter()
        .map(|(o, _)| {
            let off = (o - centre).norm();
            off > limit && off <= stray_max
        })
        .collect();
    let kept = |k: usize| {
        !outlying[k]
            || offsets
                .iter()
                .zip(&outlying)
                .filter(|((o, _), far)| **far && (o - offsets[k].0).norm() <= limit)
                .count()
                >= SECOND_PART
    };
    // A part of the team (beyond the bound, or outlying and kept) is seen by its border,
    // where the two parts' vertices lie far apart in the shape although the robots stand
    // near: weighed by the shape, it moves the consensus by about 1/(gap in S)² of what a
    // neighbour does (measured: the 256-grid of seed 2 stood in parts whose consensus lay
    // 13–17.5 S apart, named right across their border, and neither moved more than a few
    // metres in 40 s). A lone wrong name beyond the bound weighs so too.
    let part =
        |k: usize| part_by_distance && (outlying[k] || (offsets[k].0 - centre).norm() > stray_max);
    let (sum, total) = (0..offsets.len())
        .filter(|&k| kept(k))
        .map(|k| {
            (
                offsets[k].0,
                if part(k) {
                    by_distance[k]
                } else {
                    offsets[k].1
                },
            )
        })
        .fold((Vector2::zeros(), 0.0), |(s, t), (o, w)| (s + o * w, t + w));
    (total > 0.0).then(|| q_me + sum / total)
}

/// How far reading the shape's edge `q_j − q_i` in the mean of my frame `mine` and
/// neighbour j's (`theirs`, as I read it) instead of in mine alone moves j's offset:
/// `(R̄ − R_i)(q_j − q_i)`, in my body frame, to subtract from where j stands for the
/// consensus on goals. Both ends then want the same edge, reversed, so the consensus
/// conserves the team's weighted centre. Read in each robot's own frame, frames that
/// disagree want edges that do not close, and the goals slide at the radio's pace with
/// the tanks after them (`damaged_grid16` seed 20: frames 1.5° apart, the held grid slid
/// 1.2 m in 100 s and out of its 2% of S).
pub fn shared_edge_correction(
    mine: (f64, f64),
    theirs: &NeighbourFrame,
    edge_in_shape: Vector2<f64>,
) -> Vector2<f64> {
    let w = theirs.in_my_body();
    let mean = Vector2::new(mine.0, mine.1) + w / w.norm().max(1e-12);
    let norm = mean.norm();
    if norm < 1e-9 || !norm.is_finite() {
        return Vector2::zeros();
    }
    let shared = (mean.x / norm, mean.y / norm);
    super::motion::rotate(shared, edge_in_shape) - super::motion::rotate(mine, edge_in_shape)
}

/// Offsets within this fraction of S of the group's median are always kept (see
/// [`slot`]). At 0.25 S, half-hidden hulls' offsets stayed in and held a converged
/// 16-ring about 2 % of S out of shape; at 0.05 S the same run settles at 0.8 %.
pub const OFFSET_FLOOR: f64 = 0.05;

/// Offsets outlying from the median (itself included) that lie within the outlier limit of
/// each other, at least this many, are a part of the team, not strays (see [`slot`]).
/// Two strays rarely agree; a part of the team that gathered apart is seen by the
/// robots at its edge as several agreeing offsets.
pub const SECOND_PART: usize = 3;

/// How much the constellation of the robots I name turned between two ticks beyond what my
/// odometry says I turned, rad (counter-clockwise): the least-squares rotation, about
/// their centroid, taking where last tick's sightings should appear now (`ego` applied, as
/// for static points) onto where I see them now. Both lists are sorted by id; only robots
/// in both count, and not one that seems to have jumped [`CONSTELLATION_JUMP`] (a name
/// that moved to another hull). With my gyro reading `ω + b` and robots that move as one
/// rigid body turning at `Ω` in the world, this is `(Ω + b) dt`: so `ego.rotation` minus
/// it is my turn relative to the formation, with the gyro's error gone, and a frame
/// carried by that turns with the formation the tanks hold. A robot moving against the
/// rest (catching up with its slot, a wreck not yet known for one) reads as a turn too;
/// the pull to the shape ([`CommonFrame::pull_to_what_i_see`]) keeps what that adds up to
/// bounded. None with fewer than two robots kept, or with their spread about their
/// centroid (the sum of squared distances) under 1 m² (no direction to read).
pub fn constellation_turn(
    before: &[(RobotId, Vector2<f64>)],
    now: &[(RobotId, Vector2<f64>)],
    ego: EgoMotion,
) -> Option<f64> {
    constellation_turn_within(before, now, ego, CONSTELLATION_JUMP, false)
}

/// [`constellation_turn`] with robots that moved farther than `jump` (m) left out, or,
/// with `every_one_settled`, None if any did: a constellation read as one rigid body
/// while some of it drives is read wrong.
pub fn constellation_turn_within(
    before: &[(RobotId, Vector2<f64>)],
    now: &[(RobotId, Vector2<f64>)],
    ego: EgoMotion,
    jump: f64,
    every_one_settled: bool,
) -> Option<f64> {
    let mut pairs = Vec::with_capacity(now.len().min(before.len()));
    let mut old = before.iter().peekable();
    for (id, seen) in now {
        while old.next_if(|(o, _)| o < id).is_some() {}
        if let Some((_, was)) = old.next_if(|(o, _)| o == id) {
            let was = ego.apply(*was);
            if (seen - was).norm() <= jump {
                pairs.push((was, *seen));
            } else if every_one_settled {
                return None;
            }
        }
    }
    if pairs.len() < 2 {
        return None;
    }
    let fit = crate::association::kabsch(&pairs);
    (fit.spread >= 1.0).then_some(fit.angle)
}

/// See [`constellation_turn`], m: farther than a tank drives in a tick, relative to another.
pub const CONSTELLATION_JUMP: f64 = 1.0;

/// Coordinate-wise median of weighted points (weights ignored: a robust centre).
fn median(points: &[(Vector2<f64>, f64)]) -> Vector2<f64> {
    let middle = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    Vector2::new(
        middle(points.iter().map(|(p, _)| p.x).collect()),
        middle(points.iter().map(|(p, _)| p.y).collect()),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Where a world point appears from a robot standing at `at` with heading `heading`.
    fn in_body(at: Vector2<f64>, heading: f64, world: Vector2<f64>) -> Vector2<f64> {
        Rotation2::new(-heading) * (world - at)
    }

    #[test]
    fn constellation_turn_is_the_formations_turn_plus_the_gyros_error() {
        // Four robots around (10, 5) turn 0.01 rad about it and drift 5 cm, while I
        // advance 4 cm and turn 0.03 rad; my gyro reads 0.002 rad too much.
        let centre = Vector2::new(10.0, 5.0);
        let world: Vec<Vector2<f64>> = [(8.0, 0.0), (16.0, 4.0), (12.0, 11.0), (4.0, 7.0)]
            .iter()
            .map(|&(x, y)| Vector2::new(x, y))
            .collect();
        let (turn, drift) = (0.01, Vector2::new(0.03, 0.04));
        let moved: Vec<_> = world
            .iter()
            .map(|w| centre + Rotation2::new(turn) * (w - centre) + drift)
            .collect();
        let (at0, h0) = (Vector2::new(0.0, 0.0), 0.3);
        let (at1, h1) = (Vector2::new(0.04 * 0.3f64.cos(), 0.04 * 0.3f64.sin()), 0.33);
        let bias = 0.002;
        let ego = EgoMotion {
            translation: Rotation2::new(-h0) * (at1 - at0),
            rotation: h1 - h0 + bias,
        };
        let sightings = |at, h, points: &[Vector2<f64>]| -> Vec<(RobotId, Vector2<f64>)> {
            points
                .iter()
                .enumerate()
                .map(|(k, w)| (k as RobotId + 1, in_body(at, h, *w)))
                .collect()
        };
        let before = sightings(at0, h0, &world);
        let mut now = sightings(at1, h1, &moved);
        let read = constellation_turn(&before, &now, ego).unwrap();
        assert!((read - (turn + bias)).abs() < 1e-9, "read {read}");
        // A name that moved to another hull 5 m off is left out, not averaged in.
        now[2].1 += Vector2::new(5.0, 0.0);
        let read = constellation_turn(&before, &now, ego).unwrap();
        assert!(
            (read - (turn + bias)).abs() < 1e-9,
            "read {read} with a jumped name"
        );
        // A robot seen on one tick only counts for nothing; one robot in both is too few.
        assert_eq!(constellation_turn(&before[..1], &now[..1], ego), None);
        assert!(constellation_turn(&before[1..], &now, ego).is_some());
        // Holding still, one robot that moved farther than the limit voids the reading,
        // while leaving it out is what the moving case does.
        now[2].1 -= Vector2::new(5.0, 0.0);
        // (The constellation's own turn and drift move each sighting up to 0.12 m.)
        now[1].1 += Vector2::new(0.5, 0.0);
        assert_eq!(
            constellation_turn_within(&before, &now, ego, 0.3, true),
            None
        );
        let without = constellation_turn_within(&before, &now, ego, 0.3, false).unwrap();
        assert!((without - (turn + bias)).abs() < 1e-9, "read {without}");
        now[1].1 -= Vector2::new(0.5, 0.0);
        let settled = constellation_turn_within(&before, &now, ego, 0.3, true).unwrap();
        assert!((settled - (turn + bias)).abs() < 1e-9, "read {settled}");
    }

    /// Robots with headings `theta`, all seeing each other, run `ticks` of frame
    /// consensus from `frames`; returns each one's frame as a world angle, rad.
    fn world_frames_after(theta: &[f64], mut frames: Vec<CommonFrame>, ticks: usize) -> Vec<f64> {
        let n = theta.len();
        for _ in 0..ticks {
            let before = frames.clone();
            for i in 0..n {
                let others: Vec<NeighbourFrame> = (0..n)
                    .filter(|&j| j != i)
                    .map(|j| NeighbourFrame {
                        relative_heading: theta[j] - theta[i],
                        frame_in_their_body: before[j].x_axis_in_body,
                    })
                    .collect();
                frames[i].update(0.0, &others, OUTLIER_ANGLE);
            }
        }
        (0..n)
            .map(|i| {
                let w = Rotation2::new(theta[i]) * frames[i].x_axis_in_body;
                w.y.atan2(w.x)
            })
            .collect()
    }

    /// Two parts of three robots, each part hearing itself whole, the parts joined by
    /// the one edge 2 – 3; part A's frames at 0° in the world, part B's at 40°. Robot 2
    /// reads two frames at 0° and one at 40°: a coherent group with one 30° off its
    /// mean, which an outlier angle of 20° (the old default) leaves out (and robot 3
    /// likewise), so the parts keep their frames for good; at 60° (the default) they agree.
    #[test]
    fn two_parts_whose_frames_differ_join_only_within_the_outlier_angle() {
        let theta = [0.0, 1.0, 2.0, -1.0, -2.0, 0.5];
        let part = |i: usize| i / 3;
        let hears =
            |i: usize, j: usize| i != j && (part(i) == part(j) || i + j == 5 && i.abs_diff(j) == 1);
        let world_after = |outlier_angle: f64| {
            let mut frames: Vec<CommonFrame> = (0..6)
                .map(|i| CommonFrame {
                    silent_ticks: 0,
                    x_axis_in_body: Rotation2::new(0.7 * part(i) as f64 - theta[i])
                        * Vector2::new(1.0, 0.0),
                })
                .collect();
            for _ in 0..2000 {
                let before = frames.clone();
                for i in 0..6 {
                    let others: Vec<NeighbourFrame> = (0..6)
                        .filter(|&j| hears(i, j))
                        .map(|j| NeighbourFrame {
                            relative_heading: theta[j] - theta[i],
                            frame_in_their_body: before[j].x_axis_in_body,
                        })
                        .collect();
                    frames[i].update(0.0, &others, outlier_angle);
                }
            }
            (0..6)
                .map(|i| {
                    let w = Rotation2::new(theta[i]) * frames[i].x_axis_in_body;
                    w.y.atan2(w.x)
                })
                .collect::<Vec<f64>>()
        };
        let kept_apart = world_after(OUTLIER_ANGLE);
        assert!(
            (kept_apart[5] - kept_apart[0] - 0.7).abs() < 1e-6,
            "{kept_apart:?}"
        );
        let joined = world_after(FRAME_OUTLIER_ANGLE);
        assert!(
            joined.iter().all(|a| (a - joined[0]).abs() < 1e-6),
            "{joined:?}"
        );
    }

    #[test]
    fn frames_of_robots_with_different_headings_agree_in_the_world() {
        // Three robots with headings 0, 2, −2.5 rad, all seeing each other.
        let theta = [0.0, 2.0, -2.5];
        let world = world_frames_after(&theta, vec![CommonFrame::default(); 3], 300);
        assert!(
            (world[0] - world[1]).abs() < 1e-6 && (world[0] - world[2]).abs() < 1e-6,
            "{world:?}"
        );
    }

    /// Two camps 60° apart (coherent: resultant 0.87), each 30° from the mean, farther
    /// than the outlier angle: the outlier filter alone would leave every robot
    /// listening to no one and the camps frozen (the 4-grid's drifting wrong shape).
    #[test]
    fn frames_split_into_two_camps_still_agree() {
        let theta = [0.0, 1.0, 2.0, 3.0];
        let half_split = std::f64::consts::FRAC_PI_6;
        let camp = [half_split, half_split, -half_split, -half_split];
        let frames: Vec<CommonFrame> = (0..4)
            .map(|i| CommonFrame {
                silent_ticks: 0,
                // The frame's x axis at world angle camp[i], in robot i's body frame.
                x_axis_in_body: Rotation2::new(camp[i] - theta[i]) * Vector2::new(1.0, 0.0),
            })
            .collect();
        let world = world_frames_after(&theta, frames, 400);
        assert!(
            world.iter().all(|a| (a - world[0]).abs() < 1e-3),
            "{world:?}"
        );
    }

    /// Robot 3 of a formed 12-ring, its frame right at first, hears no frame for 30 s
    /// while its gyro reads a bias of 0.003 rad/s: left to its gyro its frame drifts
    /// 0.09 rad; held to the neighbours it sees (one of them misnamed, 1 rad off), it
    /// lags them by the gyro's turn per tick over the mixing, 1.35 mrad. With a frame
    /// heard every tick it is not touched.
    #[test]
    fn a_silent_frame_is_held_to_the_formation_the_robot_sees() {
        let f = Formation::ring(12, 8.0).unwrap();
        let q = f.target_positions();
        let truth = 0.7f64;
        let rot = |a: f64, v: Vector2<f64>| Rotation2::new(a) * v;
        let mut seen: Vec<NeighbourView> = [1, 2, 4, 5]
            .iter()
            .map(|&j| NeighbourView {
                id: j,
                position_in_body: rot(truth, q[j] - q[3]),
            })
            .collect();
        seen.push(NeighbourView {
            id: 9,
            position_in_body: rot(truth + 1.0, q[9] - q[3]),
        });
        let error_after = |hold: bool, heard: bool| {
            let mut frame = CommonFrame {
                x_axis_in_body: rot(truth, Vector2::new(1.0, 0.0)),
                silent_ticks: 0,
            };
            for _ in 0..600 {
                // The robot stands still; its gyro says it turned by the bias.
                frame.update(0.003 * 0.05, &[], OUTLIER_ANGLE);
                frame.heard(heard);
                if hold {
                    frame.hold_to_what_i_see(&f, 3, &seen);
                }
            }
            let (c, s) = frame.rotation().unwrap();
            (s.atan2(c) - truth).abs()
        };
        assert!(error_after(false, false) > 0.08);
        assert!(
            error_after(true, false) < 1.5e-3,
            "{}",
            error_after(true, false)
        );
        assert_eq!(error_after(true, true), error_after(false, true));
    }

    #[test]
    fn slot_is_my_vertex_when_the_neighbours_stand_on_theirs() {
        let f = Formation::ring(12, 8.0).unwrap();
        let q = f.target_positions();
        // Robot 3's body frame: the formation frame rotated by 0.7 rad, robot 3 at the origin.
        let (c, s) = (0.7f64.cos(), 0.7f64.sin());
        let rot = |v: Vector2<f64>| Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y);
        let seen: Vec<NeighbourView> = [1, 2, 4, 5]
            .iter()
            .map(|&j| NeighbourView {
                id: j,
                position_in_body: rot(q[j] - q[3]),
            })
            .collect();
        let goal = slot(&f, 3, &seen, (c, s), Vector2::zeros(), None, false).unwrap();
        assert!(goal.norm() < 1e-9, "{goal:?}");
    }

    /// Robot 3 of a 12-ring (formation frame = its body frame) sees `on_vertex` standing
    /// on their vertices and `shifted` standing on theirs moved by `shift`; its goal.
    fn goal_with_shifted(
        on_vertex: &[usize],
        shifted: &[usize],
        shift: Vector2<f64>,
    ) -> Vector2<f64> {
        let f = Formation::ring(12, 8.0).unwrap();
        let q = f.target_positions();
        let seen: Vec<NeighbourView> = on_vertex
            .iter()
            .map(|&j| (j, Vector2::zeros()))
            .chain(shifted.iter().map(|&j| (j, shift)))
            .map(|(j, by)| NeighbourView {
                id: j,
                position_in_body: q[j] - q[3] + by,
            })
            .collect();
        slot(&f, 3, &seen, (1.0, 0.0), Vector2::zeros(), None, false).unwrap()
    }

    #[test]
    fn slot_leaves_out_a_single_stray_offset() {
        // Robot 6 is a wrong name or a misfit hull: its offset is 1 S off the others'.
        let goal = goal_with_shifted(&[1, 2, 4, 5], &[6], Vector2::new(8.0, 0.0));
        assert!(goal.norm() < 1e-9, "{goal:?}");
    }

    #[test]
    fn slot_moves_towards_a_part_of_the_team_that_gathered_apart() {
        // Robots 8, 9 and 10 agree with each other, 3 S away from the robots near me:
        // a part of the team, not strays, so my goal moves towards them.
        let shift = Vector2::new(24.0, 0.0);
        let goal = goal_with_shifted(&[1, 2, 4, 5], &[8, 9, 10], shift);
        assert!(goal.x > 0.1 && goal.y.abs() < 1e-9, "{goal:?}");
        // Two that agree are still strays (SECOND_PART is 3).
        let goal = goal_with_shifted(&[1, 2, 4, 5], &[8, 9], shift);
        assert!(goal.norm() < 1e-9, "{goal:?}");
    }

    #[test]
    fn a_part_of_the_team_weighs_by_distance_when_asked() {
        // Robots 8, 9 and 10 of a 12-ring stand around me (9 where I stand, then 2 S
        // beyond) with their goals a ring's diameter (3.9 S) off mine, or that and 2 S: a
        // part of the team, three that agree. By the shape their vertices lie 3.7–3.9 S
        // from mine and each weighs about 1/14; by distance, 1 / max(1, d / S)².
        let f = Formation::ring(12, 8.0).unwrap();
        let q = f.target_positions();
        let by_shape = |j: usize| 1.0 / ((q[j] - q[3]).norm() / 8.0).max(1.0).powi(2);
        let mine: f64 = 1.0 + [1, 2, 4, 5].iter().map(|&j| by_shape(j)).sum::<f64>();
        for beyond in [Vector2::zeros(), Vector2::new(16.0, 0.0)] {
            let shift = q[3] - q[9] + beyond;
            let seen: Vec<NeighbourView> = [1, 2, 4, 5, 8, 9, 10]
                .iter()
                .map(|&j| NeighbourView {
                    id: j,
                    position_in_body: q[j] - q[3] + if j >= 8 { shift } else { Vector2::zeros() },
                })
                .collect();
            let goal = |by_distance| {
                slot(
                    &f,
                    3,
                    &seen,
                    (1.0, 0.0),
                    Vector2::zeros(),
                    None,
                    by_distance,
                )
                .unwrap()
            };
            let by_sight = |j: usize| {
                let d = seen
                    .iter()
                    .find(|n| n.id == j)
                    .unwrap()
                    .position_in_body
                    .norm();
                1.0 / (d / 8.0).max(1.0).powi(2)
            };
            let expected = |w: &dyn Fn(usize) -> f64| {
                let part: f64 = [8, 9, 10].iter().map(|&j| w(j)).sum();
                shift * part / (mine + part)
            };
            let (shape, sight) = (goal(false), goal(true));
            assert!((shape - expected(&by_shape)).norm() < 1e-9, "{shape:?}");
            assert!((sight - expected(&by_sight)).norm() < 1e-9, "{sight:?}");
            if beyond == Vector2::zeros() {
                // Standing within 1 S of me, the part moves my goal 46% of the way
                // (weights 3 of 6.5); by the shape, 6%.
                assert!(sight.norm() > 0.4 * shift.norm() && shape.norm() < 0.1 * shift.norm());
            } else {
                // 2 S farther, each weighs less than 1: the distance counts.
                assert!((sight - expected(&|_| 1.0)).norm() > 1.0, "{sight:?}");
            }
        }
    }

    #[test]
    fn an_offset_beyond_the_stray_bound_counts_as_a_part_of_the_team() {
        // Robot 10 alone, 3 S off: a stray with no bound, a part of the team beyond 2 S;
        // robot 6, 1 S off, is a stray either way.
        let f = Formation::ring(12, 8.0).unwrap();
        let q = f.target_positions();
        let goal = |shifted: usize, by: f64, bound: Option<f64>| {
            let seen: Vec<NeighbourView> = [1, 2, 4, 5, shifted]
                .iter()
                .map(|&j| NeighbourView {
                    id: j,
                    position_in_body: q[j] - q[3]
                        + Vector2::new(if j == shifted { by } else { 0.0 }, 0.0),
                })
                .collect();
            slot(&f, 3, &seen, (1.0, 0.0), Vector2::zeros(), bound, false).unwrap()
        };
        assert!(goal(10, 24.0, None).norm() < 1e-9);
        let joined = goal(10, 24.0, Some(2.0));
        assert!(joined.x > 0.1 && joined.y.abs() < 1e-9, "{joined:?}");
        assert!(goal(6, 8.0, Some(2.0)).norm() < 1e-9);
    }

    #[test]
    fn with_a_stray_bound_of_zero_a_single_stray_offset_counts() {
        // As in `slot_leaves_out_a_single_stray_offset`, but every offset counts: the
        // goal moves toward robot 6's, by its weight's share.
        let f = Formation::ring(12, 8.0).unwrap();
        let q = f.target_positions();
        let shift = Vector2::new(8.0, 0.0);
        let seen: Vec<NeighbourView> = [1, 2, 4, 5, 6]
            .iter()
            .map(|&j| NeighbourView {
                id: j,
                position_in_body: q[j] - q[3] + if j == 6 { shift } else { Vector2::zeros() },
            })
            .collect();
        let weight = |j: usize| 1.0 / ((q[j] - q[3]).norm() / 8.0).max(1.0).powi(2);
        let total: f64 = 1.0 + [1, 2, 4, 5, 6].iter().map(|&j| weight(j)).sum::<f64>();
        let expected = shift * weight(6) / total;
        let goal = slot(&f, 3, &seen, (1.0, 0.0), Vector2::zeros(), Some(0.0), false).unwrap();
        assert!(
            (goal - expected).norm() < 1e-9 && goal.x > 0.1,
            "{goal:?} against {expected:?}"
        );
    }

    /// The 64-line's strip of 32 robots a rank, standing compressed to half its length
    /// (a gradient of offsets along it, as a team that gathered leaves it) and seeing 40 m.
    /// Each interior robot's offsets balance on either side, so on positions its slot is
    /// where it stands and only the ends move: the correction crosses the strip at the
    /// tanks' pace. A consensus on goals, one exchange per tick, lays the goals out in
    /// the shape within 10 s of ticks while no tank moves.
    #[test]
    fn goals_of_a_compressed_line_reach_its_shape_at_the_radios_pace() {
        let f = Formation::line(64, 8.0).expect("valid");
        let q: Vec<Vector2<f64>> = (0..64).map(|k| f.target_position(k).unwrap()).collect();
        let p: Vec<Vector2<f64>> = q.iter().map(|v| Vector2::new(0.5 * v.x, v.y)).collect();
        let seen_by = |k: usize, at: &[Vector2<f64>]| -> Vec<NeighbourView> {
            (0..64)
                .filter(|&j| j != k && (p[j] - p[k]).norm() <= 40.0)
                .map(|j| NeighbourView {
                    id: j,
                    position_in_body: at[j] - p[k],
                })
                .collect()
        };
        let worst_edge = |at: &[Vector2<f64>]| {
            f.edges()
                .iter()
                .map(|&(i, j)| ((at[i] - at[j]).norm() - f.target_distance(i, j)).abs() / 8.0)
                .fold(0.0, f64::max)
        };
        // On positions: the middle robots' slots are where they stand.
        let middle = slot(
            &f,
            31,
            &seen_by(31, &p),
            (1.0, 0.0),
            Vector2::zeros(),
            None,
            false,
        )
        .unwrap();
        assert!(middle.norm() < 0.05 * 8.0, "{middle:?}");
        let mut goals = p.clone();
        for _ in 0..200 {
            goals = (0..64)
                .map(|k| {
                    let own = goals[k] - p[k];
                    p[k] + slot(&f, k, &seen_by(k, &goals), (1.0, 0.0), own, None, false).unwrap()
                })
                .collect();
        }
        assert!(worst_edge(&p) > 0.4, "the strip starts out of shape");
        assert!(worst_edge(&goals) < 0.02, "goals {}", worst_edge(&goals));
    }

    /// A 16-grid standing on its goals, every robot's frame a little off the others' (0°, −0.75° or
    /// +1.5°, as a damaged grid's frames spread): iterate the consensus on goals while no tank
    /// moves (body frames = world, so every relative heading is 0). Each robot reads its
    /// neighbours' edges in its own frame, and the edges do not close: the goals' centre slides
    /// tick after tick. Read in the mean frame of each edge's two ends, both ends want the same
    /// edge and the centre stays.
    #[test]
    fn goals_read_in_frames_that_disagree_stay_with_the_team_when_edges_share_their_frame() {
        let f = Formation::grid(16, 8.0).expect("valid");
        let q: Vec<Vector2<f64>> = (0..16).map(|k| f.target_position(k).unwrap()).collect();
        let angle = |k: usize| {
            if k % 3 == 0 {
                0.026
            } else {
                -0.013 * (k % 2) as f64
            }
        };
        let frame = |k: usize| (angle(k).cos(), angle(k).sin());
        let centre_slide = |shared: bool| {
            let mut goals = q.clone();
            for _ in 0..400 {
                goals = (0..16)
                    .map(|k| {
                        let seen: Vec<NeighbourView> = (0..16)
                            .filter(|&j| j != k && (q[j] - q[k]).norm() <= 40.0)
                            .map(|j| {
                                let theirs = NeighbourFrame {
                                    relative_heading: 0.0,
                                    frame_in_their_body: Vector2::new(frame(j).0, frame(j).1),
                                };
                                let edge = if shared {
                                    shared_edge_correction(frame(k), &theirs, q[j] - q[k])
                                } else {
                                    Vector2::zeros()
                                };
                                NeighbourView {
                                    id: j,
                                    position_in_body: goals[j] - q[k] - edge,
                                }
                            })
                            .collect();
                        q[k] + slot(&f, k, &seen, frame(k), goals[k] - q[k], None, false).unwrap()
                    })
                    .collect();
            }
            let centre: Vector2<f64> = goals.iter().sum::<Vector2<f64>>() / 16.0;
            let start: Vector2<f64> = q.iter().sum::<Vector2<f64>>() / 16.0;
            (centre - start).norm()
        };
        let own_frames = centre_slide(false);
        let shared = centre_slide(true);
        assert!(
            own_frames > 0.5,
            "read in own frames the goals slide: {own_frames} m"
        );
        assert!(
            shared < 0.05,
            "read in shared frames the goals stay: {shared} m"
        );
    }
}
