//! Fitting a rectangle of known size to the returns seen on a hull's visible faces.
//!
//! For each candidate orientation θ the rectangle is placed so that the faces facing the
//! sensor pass through the extreme returns (a face the sensor sees broadside is centred
//! on its returns), and scored by the squared distance of every return to the rectangle's
//! boundary. θ is searched coarse to fine over [0, π): 36 + 8 + 8 evaluations.
//!
//! Boundary distance alone cannot tell an end face seen broadside (1.4 m of returns)
//! from part of a side face: both fit perfectly. Free space can: a convex hull's face
//! seen broadside is seen whole, so if the hypothesis says the face is longer than the
//! returns span (by more than the beam spacing at each end), the beams beside the
//! segment would have hit it. That deficit is penalized.

use nalgebra::Vector2;

/// A fitted hull in the sensor frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HullFit {
    /// Centre, m.
    pub centre: Vector2<f64>,
    /// Direction of the length axis, rad in [0, π).
    pub yaw: f64,
    /// Sum of squared distances of the returns to the boundary, m².
    pub cost: f64,
}

/// Fit a `length × width` rectangle to `points` (sensor frame, sensor at the origin).
///
/// `beam_spacing` is the distance between neighbouring beams at the segment's range
/// (range × angle increment), m.
pub fn fit(points: &[Vector2<f64>], length: f64, width: f64, beam_spacing: f64) -> HullFit {
    let pi = std::f64::consts::PI;
    let line_of_sight = {
        let m = points.iter().sum::<Vector2<f64>>();
        m / m.norm().max(1e-12)
    };
    let mut fitter = Fitter {
        points,
        length,
        width,
        beam_spacing,
        line_of_sight,
    };
    // The candidate axes were reached by rotating a unit vector step by step (no sin/cos
    // per candidate); they are the same for every fit, so they are worked out once
    // ([`AXES`]). A candidate stops being scored once its partial cost exceeds the best so
    // far: the result is the same as scoring every candidate in full.
    let axes = &*AXES;
    let mut step = pi / COARSE as f64;
    // The coarse search is an argmin over the candidates, the lowest index winning a
    // tie. Scoring first the two candidates nearest the segment's own direction (a face's
    // direction is the hull's length or width axis) makes the bound tight early, so the
    // others stop being scored sooner; the tie rule keeps the winner the one the search in
    // index order finds.
    let first = first_guess(points, step);
    let extremes = extremes_along(points, &axes.coarse);
    let mut best: Option<(usize, Candidate)> = None;
    let order = [first, (first + COARSE / 2) % COARSE]
        .into_iter()
        .chain((0..COARSE).filter(|&k| k != first && k != (first + COARSE / 2) % COARSE));
    for k in order {
        let (yaw, axis) = (k as f64 * step, axes.coarse[k]);
        let scored = match &best {
            None => fitter.score::<false>(yaw, axis, &extremes[k], f64::INFINITY),
            Some((best_k, b)) if k < *best_k => {
                fitter.score::<true>(yaw, axis, &extremes[k], b.cost)
            }
            Some((_, b)) => fitter.score::<false>(yaw, axis, &extremes[k], b.cost),
        };
        if let Some(candidate) = scored {
            best = Some((k, candidate));
        }
    }
    // Unbounded at first, so only non-finite input (which no scan produces) scores None.
    let mut best = best.map_or_else(
        || Candidate {
            centre: points.iter().sum::<Vector2<f64>>() / points.len().max(1) as f64,
            yaw: 0.0,
            axis: Vector2::new(1.0, 0.0),
            cost: f64::INFINITY,
        },
        |(_, b)| b,
    );
    for fine in axes.fine {
        let (centre, centre_axis) = (best.yaw, best.axis);
        step /= 4.0;
        // ±1…4 fine steps about the best so far, in the order they are scored: +1, −1,
        // +2, −2, …
        let mut candidates = [(0.0, centre_axis); 2 * FINE_STEPS];
        let (mut up, mut down) = (centre_axis, centre_axis);
        for k in 1..=FINE_STEPS {
            up = rotate(fine, up);
            down = rotate((fine.0, -fine.1), down);
            let kf = k as f64 * step;
            candidates[2 * (k - 1)] = (centre + kf, up);
            candidates[2 * (k - 1) + 1] = (centre - kf, down);
        }
        let extremes = extremes_along(points, &candidates.map(|(_, axis)| axis));
        for ((yaw, axis), extremes) in candidates.into_iter().zip(&extremes) {
            if let Some(candidate) = fitter.score::<false>(yaw, axis, extremes, best.cost) {
                best = candidate;
            }
        }
    }
    HullFit {
        centre: best.centre,
        yaw: best.yaw.rem_euclid(pi),
        cost: best.cost,
    }
}

/// The extremes of the returns' coordinates along a candidate's axes `e1` (length) and
/// `e2` (`e1` turned a quarter turn counter-clockwise).
#[derive(Clone, Copy)]
struct Extremes {
    min1: f64,
    max1: f64,
    min2: f64,
    max2: f64,
}

/// The [`Extremes`] of the returns along each of `axes`, in one pass over the points: the
/// products are those of `p.dot(e1)` and `p.dot(e2)`, laid out so that the axes
/// vectorize. Comparisons rather than f64::min/max: the same values for finite returns
/// (the only kind a segment holds), and cheaper.
fn extremes_along<const N: usize>(
    points: &[Vector2<f64>],
    axes: &[Vector2<f64>; N],
) -> [Extremes; N] {
    let cos: [f64; N] = std::array::from_fn(|k| axes[k].x);
    let sin: [f64; N] = std::array::from_fn(|k| axes[k].y);
    let (mut min1, mut max1) = ([f64::INFINITY; N], [f64::NEG_INFINITY; N]);
    let (mut min2, mut max2) = ([f64::INFINITY; N], [f64::NEG_INFINITY; N]);
    for p in points {
        for k in 0..N {
            // p · e1 and p · e2 with e1 = (cos, sin), e2 = (−sin, cos), as nalgebra's dot.
            let a = p.x * cos[k] + p.y * sin[k];
            let b = p.x * -sin[k] + p.y * cos[k];
            min1[k] = if a < min1[k] { a } else { min1[k] };
            max1[k] = if a > max1[k] { a } else { max1[k] };
            min2[k] = if b < min2[k] { b } else { min2[k] };
            max2[k] = if b > max2[k] { b } else { max2[k] };
        }
    }
    std::array::from_fn(|k| Extremes {
        min1: min1[k],
        max1: max1[k],
        min2: min2[k],
        max2: max2[k],
    })
}

/// The coarse candidate nearest the direction from the first return to the last.
fn first_guess(points: &[Vector2<f64>], step: f64) -> usize {
    let (Some(a), Some(b)) = (points.first(), points.last()) else {
        return 0;
    };
    let d = b - a;
    let yaw = d.y.atan2(d.x).rem_euclid(std::f64::consts::PI);
    let k = (yaw / step).round();
    if k.is_finite() {
        (k as usize) % COARSE
    } else {
        0
    }
}

/// (cos, sin) of an angle.
fn rotation(angle: f64) -> (f64, f64) {
    let (s, c) = angle.sin_cos();
    (c, s)
}

/// `v` rotated by the rotation `(cos, sin)`.
fn rotate((c, s): (f64, f64), v: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

/// A scored candidate: [`HullFit`] plus the unit axis it was placed along.
#[derive(Clone, Copy)]
struct Candidate {
    centre: Vector2<f64>,
    yaw: f64,
    axis: Vector2<f64>,
    cost: f64,
}

/// Candidate orientations of the coarse search over [0, π). (18 coarse candidates with
/// one more refinement is 30% faster but misses the basin of hulls seen end-on at short
/// range: p99 centre error 0.36 m instead of 0.31 m at 3–8 m, worst 0.66 m; measured
/// with `cargo run --release -p formation-tests --example perception_accuracy`.)
const COARSE: usize = 36;
/// Refinements after it, each ±[`FINE_STEPS`] steps of a quarter of the previous step.
const REFINEMENTS: usize = 2;
/// See [`REFINEMENTS`].
const FINE_STEPS: usize = 4;

/// The search's fixed directions, the same for every fit.
struct Axes {
    /// Coarse candidate `k`'s unit axis, at `k · π / COARSE`: the x axis rotated `k`
    /// times by one coarse step.
    coarse: [Vector2<f64>; COARSE],
    /// Each refinement's step as a rotation `(cos, sin)`.
    fine: [(f64, f64); REFINEMENTS],
}

/// Worked out on first use (three `sin_cos` and 35 rotations per fit otherwise).
static AXES: std::sync::LazyLock<Axes> = std::sync::LazyLock::new(|| {
    let mut step = std::f64::consts::PI / COARSE as f64;
    let coarse = rotation(step);
    let mut axes = [Vector2::new(1.0, 0.0); COARSE];
    for k in 1..COARSE {
        axes[k] = rotate(coarse, axes[k - 1]);
    }
    let fine = std::array::from_fn(|_| {
        step /= 4.0;
        rotation(step)
    });
    Axes { coarse: axes, fine }
});

/// One fit's fixed inputs and scratch space (this is the robot's hottest loop).
struct Fitter<'a> {
    points: &'a [Vector2<f64>],
    length: f64,
    width: f64,
    beam_spacing: f64,
    /// Unit vector from the sensor towards the returns' centroid.
    line_of_sight: Vector2<f64>,
}

impl Fitter<'_> {
    /// Place the rectangle with its length along `e1` (the unit vector at `yaw`), given the
    /// returns' extremes along it, and score it; None as soon as its cost reaches `bound`
    /// (passes it, with `TIE_WINS`).
    fn score<const TIE_WINS: bool>(
        &mut self,
        yaw: f64,
        e1: Vector2<f64>,
        extremes: &Extremes,
        bound: f64,
    ) -> Option<Candidate> {
        let e2 = Vector2::new(-e1.y, e1.x);
        let Extremes {
            min1,
            max1,
            min2,
            max2,
        } = *extremes;
        let over = |cost: f64| {
            if TIE_WINS {
                cost > bound
            } else {
                cost >= bound
            }
        };
        // The sensor sits at coordinate 0 on both axes: along an axis whose span of
        // returns contains 0 the face is seen broadside and centred on its returns;
        // otherwise the near corner anchors it.
        let centre_on = |min: f64, max: f64, size: f64| {
            if 0.0 < min {
                min + 0.5 * size
            } else if 0.0 > max {
                max - 0.5 * size
            } else {
                0.5 * (min + max)
            }
        };
        let c1 = centre_on(min1, max1, self.length);
        let c2 = centre_on(min2, max2, self.width);
        // Free space: the face running along axis a is visible whole (a convex hull does
        // not hide its own facing faces), so its returns should span its size, short by
        // at most the beam spacing on that face at each end, which grows at grazing
        // incidence.
        let deficit = |span: f64, size: f64, normal: Vector2<f64>| {
            let spacing = self.beam_spacing / self.line_of_sight.dot(&normal).abs().max(0.05);
            let d = (size - span - 2.0 * spacing).max(0.0);
            d * d
        };
        let free = deficit(max1 - min1, self.length, e2) + deficit(max2 - min2, self.width, e1);
        let (ha, hb) = (0.5 * self.length, 0.5 * self.width);
        let mut cost = self.points.len() as f64 * free;
        if over(cost) {
            return None;
        }
        for p in self.points {
            let (a, b) = (p.dot(&e1), p.dot(&e2));
            let dx = (a - c1).abs() - ha;
            let dy = (b - c2).abs() - hb;
            cost += if dx > 0.0 || dy > 0.0 {
                // Squared distance outside the rectangle: no square root needed.
                let (ox, oy) = (dx.max(0.0), dy.max(0.0));
                ox * ox + oy * oy
            } else {
                let inside = dx.max(dy);
                inside * inside
            };
            if over(cost) {
                return None;
            }
        }
        Some(Candidate {
            centre: c1 * e1 + c2 * e2,
            yaw,
            axis: e1,
            cost,
        })
    }
}
