//! Rejoining the rest of the team.
//!
//! On a large team the robots gather in parts while the shape forms, and a part that
//! stands beyond the lidar range of every other one is complete in itself: each of its
//! robots is at its slot relative to the robots it sees, the law commands nothing, and
//! nothing ever brings the parts together (measured: the 64-robot grid's seed 11 ends as
//! a part of 61 and a part of 3, some 40 m apart, for good). No robot can know where the
//! rest stands, but one can notice that it is missing and remember where it last saw it.
//!
//! A robot at its slot notices it from the formation alone: a neighbour of its vertex
//! (an edge of the commanded graph) should stand where the fitted formation puts that
//! vertex, well within its lidar, and no hull stands there. After [`REJOIN_AFTER_TICKS`]
//! of that, it drives to where it last saw the hulls it no longer sees: the positions
//! it remembers (carried by its own odometry) of robots it named once, at which no hull
//! stands now. A part whose members do so walks back toward where the rest of the team
//! was; once the parts see each other, the law joins them. It gives up when it gets
//! there, when it names every neighbour again, or after [`REJOIN_MAX_TICKS`].

use std::collections::BTreeMap;

use nalgebra::Vector2;

use crate::association::EgoMotion;
use crate::formation::RobotId;

/// Ticks a missing neighbour's vertex must stay empty before a robot goes looking
/// (20 s at the default 0.05 s tick: longer than any part of the forming that merely
/// hides a neighbour behind another hull for a while).
pub const REJOIN_AFTER_TICKS: u32 = 400;
/// Ticks a robot remembers where it last saw a robot it named (180 s).
pub const MEMORY_TICKS: u32 = 3600;
/// Longest a robot drives toward its memories, ticks (60 s).
pub const REJOIN_MAX_TICKS: u32 = 1200;
/// A robot is at its slot within this fraction of S.
pub const AT_SLOT_REL: f64 = 0.1;
/// A vertex is empty when no hull is within this fraction of S of it.
pub const VACANT_REL: f64 = 0.5;
/// A memory with a hull within this of it, m, is explained (that robot, or another, is
/// still there).
pub const EXPLAINED_M: f64 = 3.0;
/// Within this of its goal, m, a robot has got there.
pub const REACHED_M: f64 = 2.0;

/// Where a robot last saw a robot it named, and how many ticks ago.
#[derive(Debug, Clone, Copy)]
struct Memory {
    at_in_body: Vector2<f64>,
    age: u32,
}

/// One robot's memory of the team and its search for the missing part.
#[derive(Debug, Clone, Default)]
pub struct Rejoin {
    memories: BTreeMap<RobotId, Memory>,
    /// Consecutive ticks at its slot with a neighbour's vertex empty.
    vacant_ticks: u32,
    /// Where it is driving, and for how many ticks it has.
    goal: Option<(Vector2<f64>, u32)>,
}

impl Rejoin {
    /// One tick. `named`: the robots named this tick and where (body frame); `seen`: every
    /// hull seen; `vacant`: at its slot with a neighbour's vertex empty (None: not at a
    /// slot, or no fit this tick); `all_neighbours_named`: every neighbour of its vertex
    /// is named. Returns where to drive (body frame) while it looks for the rest.
    pub fn update(
        &mut self,
        ego: EgoMotion,
        named: &[(RobotId, Vector2<f64>)],
        seen: &[Vector2<f64>],
        vacant: Option<bool>,
        all_neighbours_named: bool,
    ) -> Option<Vector2<f64>> {
        self.remember(ego, named);
        if let Some((goal, ticks)) = self.goal {
            let goal = ego.apply(goal);
            let ticks = ticks + 1;
            if goal.norm() < REACHED_M || all_neighbours_named || ticks > REJOIN_MAX_TICKS {
                self.give_up(seen);
                return None;
            }
            self.goal = Some((goal, ticks));
            return Some(goal);
        }
        if vacant == Some(true) {
            self.vacant_ticks += 1;
        } else {
            self.vacant_ticks = 0;
        }
        if self.vacant_ticks < REJOIN_AFTER_TICKS {
            return None;
        }
        self.vacant_ticks = 0;
        let unexplained = self.unexplained(seen);
        if unexplained.is_empty() {
            return None;
        }
        let goal = unexplained.iter().sum::<Vector2<f64>>() / unexplained.len() as f64;
        if goal.norm() < REACHED_M {
            return None;
        }
        self.goal = Some((goal, 0));
        Some(goal)
    }

    /// Carry every memory by the robot's own motion, age it, forget the old ones, and
    /// set those named now.
    fn remember(&mut self, ego: EgoMotion, named: &[(RobotId, Vector2<f64>)]) {
        for m in self.memories.values_mut() {
            m.at_in_body = ego.apply(m.at_in_body);
            m.age += 1;
        }
        self.memories.retain(|_, m| m.age <= MEMORY_TICKS);
        for &(id, at_in_body) in named {
            self.memories.insert(id, Memory { at_in_body, age: 0 });
        }
    }

    /// Where it remembers robots at which no hull stands now.
    fn unexplained(&self, seen: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
        self.memories
            .values()
            .map(|m| m.at_in_body)
            .filter(|p| seen.iter().all(|s| (s - p).norm() > EXPLAINED_M))
            .collect()
    }

    /// Stop looking, and forget the memories it went to (they led nowhere, or to the
    /// team: either way they are spent).
    fn give_up(&mut self, seen: &[Vector2<f64>]) {
        self.goal = None;
        self.vacant_ticks = 0;
        self.memories.retain(|_, m| {
            seen.iter()
                .any(|s| (s - m.at_in_body).norm() <= EXPLAINED_M)
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn still() -> EgoMotion {
        EgoMotion::default()
    }

    /// A robot that saw a peer 30 m ahead, then lost it, and stands with a vacant
    /// neighbour long enough, drives to where it saw it; not before.
    #[test]
    fn a_robot_with_a_vacant_neighbour_goes_where_it_last_saw_the_team() {
        let mut r = Rejoin::default();
        let ahead = Vector2::new(30.0, 0.0);
        // Tick 1 of the wait: it sees the peer; ticks 2 to REJOIN_AFTER_TICKS − 1: gone.
        assert_eq!(
            r.update(still(), &[(1, ahead)], &[ahead], Some(true), false),
            None
        );
        for _ in 2..REJOIN_AFTER_TICKS {
            assert_eq!(r.update(still(), &[], &[], Some(true), false), None);
        }
        let goal = r.update(still(), &[], &[], Some(true), false);
        assert_eq!(goal, Some(ahead));
    }

    /// No vacant vertex, no search, however long the robot has not seen a peer.
    #[test]
    fn a_robot_whose_neighbours_are_all_there_never_searches() {
        let mut r = Rejoin::default();
        let ahead = Vector2::new(30.0, 0.0);
        r.update(still(), &[(1, ahead)], &[ahead], Some(false), true);
        for _ in 0..2 * REJOIN_AFTER_TICKS {
            assert_eq!(r.update(still(), &[], &[], Some(false), true), None);
        }
    }

    /// A memory where a hull still stands is no reason to move.
    #[test]
    fn a_memory_explained_by_a_hull_in_view_is_no_goal() {
        let mut r = Rejoin::default();
        let ahead = Vector2::new(30.0, 0.0);
        r.update(still(), &[(1, ahead)], &[ahead], Some(true), false);
        let mut goal = None;
        for _ in 0..REJOIN_AFTER_TICKS {
            goal = goal.or(r.update(still(), &[], &[ahead], Some(true), false));
        }
        assert_eq!(goal, None);
    }

    /// The search ends when every neighbour is named again, and its memories are spent.
    #[test]
    fn the_search_ends_once_every_neighbour_is_named() {
        let mut r = Rejoin::default();
        let ahead = Vector2::new(30.0, 0.0);
        r.update(still(), &[(1, ahead)], &[ahead], Some(true), false);
        let mut goal = None;
        for _ in 0..REJOIN_AFTER_TICKS {
            goal = r.update(still(), &[], &[], Some(true), false);
        }
        assert!(goal.is_some());
        assert_eq!(r.update(still(), &[], &[], None, true), None);
        for _ in 0..2 * REJOIN_AFTER_TICKS {
            assert_eq!(r.update(still(), &[], &[], Some(true), false), None);
        }
    }
}
