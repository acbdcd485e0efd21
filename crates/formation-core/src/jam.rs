//! Leaving a jam.
//!
//! The safety layers (collision filter, braking barrier) never let two tanks close on
//! each other, so tanks whose slots lie through each other can block each other for
//! good: three tanks packed at the safe distance, each one's way out closed by another
//! (measured: 1 run in 1000 of the `offensive` sweep before this existed). A robot
//! notices it from its own odometry and its own slot: far from its slot, yet hardly
//! moved for a while, with hulls close around it. It then backs away from them for a
//! few seconds (the barrier still applies), which opens the pack; the law takes over
//! again afterwards.

use nalgebra::Vector2;

use crate::association::EgoMotion;

/// Ticks over which progress is judged (10 s at the default 0.05 s tick).
pub const WINDOW_TICKS: u32 = 200;
/// Less than this much motion over the window, m, while far from the slot, is a jam.
pub const MIN_PROGRESS_M: f64 = 0.5;
/// How long an escape lasts, ticks.
pub const ESCAPE_TICKS: u32 = 60;
/// Escape speed, m/s.
pub const ESCAPE_SPEED: f64 = 1.0;

/// One robot's jam detector.
#[derive(Debug, Clone, Default)]
pub struct JamWatch {
    /// Where the robot was at the start of the window, in its current body frame.
    anchor_in_body: Vector2<f64>,
    ticks: u32,
    escape_left: u32,
}

impl JamWatch {
    /// Advance one tick. `far_from_slot`: the law's goal is still far; `near_hulls`:
    /// centres of the hulls close around the robot, body frame. Returns the escape
    /// velocity (body frame) while escaping.
    pub fn update(
        &mut self,
        ego: EgoMotion,
        far_from_slot: bool,
        near_hulls: &[Vector2<f64>],
    ) -> Option<Vector2<f64>> {
        self.anchor_in_body = ego.apply(self.anchor_in_body);
        if self.escape_left > 0 {
            self.escape_left -= 1;
            return away_from(near_hulls);
        }
        self.ticks += 1;
        if self.ticks >= WINDOW_TICKS {
            let moved = self.anchor_in_body.norm();
            if far_from_slot && moved < MIN_PROGRESS_M && !near_hulls.is_empty() {
                self.escape_left = ESCAPE_TICKS;
            }
            self.ticks = 0;
            self.anchor_in_body = Vector2::zeros();
        }
        None
    }
}

/// `ESCAPE_SPEED` away from the mean of `hulls` (None if there is no direction).
fn away_from(hulls: &[Vector2<f64>]) -> Option<Vector2<f64>> {
    let mean = hulls.iter().sum::<Vector2<f64>>() / hulls.len().max(1) as f64;
    let n = mean.norm();
    (n > 1e-9).then(|| -ESCAPE_SPEED * mean / n)
}
