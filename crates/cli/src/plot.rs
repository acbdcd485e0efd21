//! `--plot`: an SVG of a run like the source report's figures: every tank's trajectory
//! from spawn to final pose (hull heading and turret drawn), the target shape aligned on
//! the final positions, the obstacles and the target's path, and panels of max distance
//! error and V over time. plotters' SVG
//! backend writes text as SVG `<text>`, so no system fonts are needed.

use std::path::Path;

use anyhow::Context;
use formation_core::Formation;
use formation_sim::{Observer, TickRecord, obstacles::Footprint, run::Event};
use plotters::prelude::*;

/// Samples of the time series and tracks the recorder keeps at most: when full, every
/// other sample is dropped and the stride doubles, so memory stays bounded whatever the
/// run's length (the SVG is 800 px wide; 2000 points per curve are plenty).
pub const MAX_SAMPLES: usize = 2000;

/// Collects what the plot needs: one tick in `stride`, at most [`MAX_SAMPLES`].
#[derive(Default)]
pub struct PlotRecorder {
    times: Vec<f64>,
    max_error: Vec<f64>,
    lyapunov: Vec<f64>,
    tracks: Vec<Vec<(f64, f64)>>,
    last_poses: Vec<(f64, f64, f64)>,
    last_turrets: Vec<f64>,
    /// The formation of the last scheduled order, if any was sent.
    pub last_formation: Option<Formation>,
    /// The world's static obstacles, drawn as they are (set before the run).
    pub obstacles: Vec<Footprint>,
    /// The target's radius, m (set before the run; None: no target).
    pub target_radius: Option<f64>,
    /// The target's centre at each kept sample.
    target_track: Vec<(f64, f64)>,
    /// The judged robots' centroid to the target's centre at each kept sample, m.
    target_distance: Vec<f64>,
    /// Ticks per kept sample (a power of two; 0 before the first tick).
    stride: u64,
}

impl PlotRecorder {
    /// A recorder for a run of `scenario`, which knows its obstacles and target.
    pub fn for_world(
        scenario: &formation_sim::Scenario,
    ) -> Result<Self, formation_core::FormationError> {
        Ok(Self {
            obstacles: formation_sim::obstacles::obstacles_of(scenario)?
                .iter()
                .map(|o| o.footprint())
                .collect(),
            target_radius: scenario.target.as_ref().map(|t| t.radius),
            ..Self::default()
        })
    }

    /// Keep every other sample and double the stride.
    fn halve(&mut self) {
        fn every_other<T: Copy>(v: &mut Vec<T>) {
            let kept: Vec<T> = v.iter().step_by(2).copied().collect();
            *v = kept;
        }
        every_other(&mut self.times);
        every_other(&mut self.max_error);
        every_other(&mut self.lyapunov);
        every_other(&mut self.target_track);
        every_other(&mut self.target_distance);
        self.tracks.iter_mut().for_each(every_other);
        self.stride *= 2;
    }
}

impl Observer for PlotRecorder {
    fn on_tick(&mut self, r: &TickRecord<'_>) {
        self.last_poses = r.poses.iter().map(|p| (p.x, p.y, p.heading)).collect();
        self.last_turrets = r.turrets.to_vec();
        self.stride = self.stride.max(1);
        if r.tick % self.stride != 0 {
            return;
        }
        if self.times.len() >= MAX_SAMPLES {
            self.halve();
            if r.tick % self.stride != 0 {
                return;
            }
        }
        self.times.push(r.time_ns as f64 * 1e-9);
        self.max_error.push(r.errors.max_error);
        self.lyapunov.push(r.errors.lyapunov);
        if self.tracks.is_empty() {
            self.tracks = vec![Vec::new(); r.poses.len()];
        }
        for (track, p) in self.tracks.iter_mut().zip(r.poses) {
            track.push((p.x, p.y));
        }
        if let Some(t) = r.target {
            self.target_track.push((t.x, t.y));
        }
        if let Some(d) = r.target_distance() {
            self.target_distance.push(d);
        }
    }
    fn on_event(&mut self, event: &Event) {
        if let Event::OrderSent { order, .. } = event {
            self.last_formation = Some(order.formation.clone());
        }
    }
}

const OBSTACLE_COLOUR: RGBColor = RGBColor(150, 150, 150);
const TARGET_COLOUR: RGBColor = RGBColor(200, 0, 0);

const COLOURS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// Write the SVG; the target drawn is the formation commanded last: that of the last
/// order the recorder saw, else `formation`.
pub fn render(
    path: &Path,
    formation: &Formation,
    rec: &PlotRecorder,
    title: &str,
) -> anyhow::Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
    }
    let root = SVGBackend::new(path, (1300, 800)).into_drawing_area();
    let formation = rec.last_formation.as_ref().unwrap_or(formation);
    draw(&root, formation, rec, title)
        .map_err(|e| anyhow::anyhow!("drawing {}: {e}", path.display()))?;
    root.present()
        .map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))?;
    Ok(())
}

type DrawResult = Result<(), Box<dyn std::error::Error>>;

fn draw(
    root: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    formation: &Formation,
    rec: &PlotRecorder,
    title: &str,
) -> DrawResult {
    root.fill(&WHITE)?;
    let (left, right) = root.split_horizontally(800);
    // With a target, a third panel: the distance to it.
    let (top, bottom, target_panel) = if rec.target_distance.is_empty() {
        let (top, bottom) = right.split_vertically(400);
        (top, bottom, None)
    } else {
        let (top, rest) = right.split_vertically(270);
        let (bottom, third) = rest.split_vertically(265);
        (top, bottom, Some(third))
    };
    // The legend gets its own strip under the trajectories: drawn inside the chart, it
    // would cover whichever corner the tracks happen to pass through.
    let mut entries = vec![(
        Swatch::Ring(RGBColor(120, 120, 120)),
        "target shape (aligned)".to_owned(),
    )];
    // A large team shares the colours: one entry per colour then, or the legend would
    // take the trajectories' room.
    let robots = rec.tracks.len();
    let colours = COLOURS.len();
    entries.extend((0..robots.min(colours)).map(|i| {
        let same: Vec<String> = (i..robots)
            .step_by(colours)
            .map(|k| k.to_string())
            .collect();
        let label = match same.len() {
            1 => format!("robot {i}"),
            2 | 3 => format!("robots {}", same.join(", ")),
            _ => format!("robots {}, …", same[..3].join(", ")),
        };
        (Swatch::Line(COLOURS[i % colours]), label)
    }));
    if !rec.obstacles.is_empty() {
        entries.push((Swatch::Block, "obstacle".to_owned()));
    }
    if rec.target_radius.is_some() {
        entries.push((
            Swatch::Ring(TARGET_COLOUR),
            "target (and its path)".to_owned(),
        ));
    }
    entries.push((Swatch::Cross, "start".to_owned()));
    entries.push((Swatch::Triangle, "final pose, hull heading".to_owned()));
    entries.push((Swatch::Turret, "turret".to_owned()));
    let (width, height) = left.dim_in_pixel();
    let legend_height = legend_height(entries.len(), width);
    let (left, legend) = left.split_vertically(height.saturating_sub(legend_height));
    draw_legend(&legend, &entries)?;

    // Trajectories, with equal axis scales.
    let all: Vec<(f64, f64)> = rec
        .tracks
        .iter()
        .flatten()
        .chain(&rec.target_track)
        .copied()
        .collect();
    let (mut x0, mut x1, mut y0, mut y1) = all.iter().fold(
        (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ),
        |b, p| (b.0.min(p.0), b.1.max(p.0), b.2.min(p.1), b.3.max(p.1)),
    );
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    let span = (x1 - x0).max(y1 - y0) + 6.0;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let mut chart = ChartBuilder::on(&left)
        .caption(title, ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(
            cx - span / 2.0..cx + span / 2.0,
            cy - span / 2.0..cy + span / 2.0,
        )?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .draw()?;

    for obstacle in &rec.obstacles {
        let outline: Vec<(f64, f64)> = match *obstacle {
            Footprint::Rectangle { centre, half, yaw } => {
                let (s, c) = yaw.sin_cos();
                [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)]
                    .iter()
                    .map(|(a, b)| {
                        let (x, y) = (a * half[0], b * half[1]);
                        (centre.x + c * x - s * y, centre.y + s * x + c * y)
                    })
                    .collect()
            }
            Footprint::Circle { centre, radius } => (0..24)
                .map(|k| {
                    let a = k as f64 * std::f64::consts::TAU / 24.0;
                    (centre.x + radius * a.cos(), centre.y + radius * a.sin())
                })
                .collect(),
        };
        chart.draw_series([Polygon::new(outline, OBSTACLE_COLOUR.filled())])?;
    }
    if let Some(radius) = rec.target_radius {
        chart.draw_series(LineSeries::new(
            rec.target_track.iter().copied(),
            TARGET_COLOUR.stroke_width(1),
        ))?;
        if let Some(&(x, y)) = rec.target_track.last() {
            let outline: Vec<(f64, f64)> = (0..24)
                .map(|k| {
                    let a = k as f64 * std::f64::consts::TAU / 24.0;
                    (x + radius * a.cos(), y + radius * a.sin())
                })
                .collect();
            chart.draw_series([Polygon::new(outline, TARGET_COLOUR.filled())])?;
        }
    }

    // Target shape, aligned (same labels, best rotation) on the final positions.
    if rec.last_poses.len() == formation.len() {
        let target = formation.target_positions();
        let n = target.len() as f64;
        let (px, py) = rec
            .last_poses
            .iter()
            .fold((0.0, 0.0), |a, p| (a.0 + p.0 / n, a.1 + p.1 / n));
        let (mut dot, mut cross) = (0.0, 0.0);
        for (t, p) in target.iter().zip(&rec.last_poses) {
            let (qx, qy) = (p.0 - px, p.1 - py);
            dot += t.x * qx + t.y * qy;
            cross += t.x * qy - t.y * qx;
        }
        let (s, c) = cross.atan2(dot).sin_cos();
        let placed: Vec<(f64, f64)> = target
            .iter()
            .map(|t| (px + c * t.x - s * t.y, py + s * t.x + c * t.y))
            .collect();
        for &(i, j) in formation.edges() {
            chart.draw_series(LineSeries::new(
                [placed[i], placed[j]],
                RGBColor(170, 170, 170).stroke_width(1),
            ))?;
        }
        chart.draw_series(
            placed
                .iter()
                .map(|&p| Circle::new(p, 6, RGBColor(120, 120, 120).stroke_width(1))),
        )?;
    }
    for (i, track) in rec.tracks.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        chart.draw_series(LineSeries::new(
            track.iter().copied(),
            colour.stroke_width(2),
        ))?;
        if let Some(&start) = track.first() {
            chart.draw_series([Cross::new(start, 5, colour.stroke_width(2))])?;
        }
        if let Some(&(x, y, heading)) = rec.last_poses.get(i) {
            let turret = heading + rec.last_turrets.get(i).copied().unwrap_or(0.0);
            chart.draw_series([TriangleMarker::new((x, y), 6, colour.filled())])?;
            chart.draw_series(LineSeries::new(
                [(x, y), (x + 2.0 * heading.cos(), y + 2.0 * heading.sin())],
                colour.stroke_width(3),
            ))?;
            chart.draw_series(LineSeries::new(
                [(x, y), (x + 3.0 * turret.cos(), y + 3.0 * turret.sin())],
                BLACK.stroke_width(1),
            ))?;
        }
    }

    let t_end = rec.times.last().copied().unwrap_or(1.0).max(1e-9);
    let e_max = rec
        .max_error
        .iter()
        .copied()
        .fold(0.0_f64, f64::max)
        .max(1e-6)
        * 1.05;
    let mut errors = ChartBuilder::on(&top)
        .caption("max distance error (m)", ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..t_end, 0.0..e_max)?;
    errors.configure_mesh().x_desc("time (s)").draw()?;
    errors.draw_series(LineSeries::new(
        rec.times.iter().copied().zip(rec.max_error.iter().copied()),
        RED.stroke_width(2),
    ))?;

    let floor = 1e-4;
    let v_max = rec.lyapunov.iter().copied().fold(floor, f64::max) * 2.0;
    let mut lyap = ChartBuilder::on(&bottom)
        .caption("V = ½ Σ (d − d*)² (m², log)", ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..t_end, (floor..v_max).log_scale())?;
    lyap.configure_mesh().x_desc("time (s)").draw()?;
    lyap.draw_series(LineSeries::new(
        rec.times
            .iter()
            .copied()
            .zip(rec.lyapunov.iter().map(|v| v.max(floor))),
        BLUE.stroke_width(2),
    ))?;

    if let Some(area) = target_panel {
        let d_max = rec.target_distance.iter().copied().fold(1.0_f64, f64::max) * 1.05;
        let mut distance = ChartBuilder::on(&area)
            .caption("distance to target (m)", ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..t_end, 0.0..d_max)?;
        distance.configure_mesh().x_desc("time (s)").draw()?;
        distance.draw_series(LineSeries::new(
            rec.times
                .iter()
                .copied()
                .zip(rec.target_distance.iter().copied()),
            TARGET_COLOUR.stroke_width(2),
        ))?;
    }
    Ok(())
}

/// What a legend entry's sample looks like.
enum Swatch {
    /// A robot's track.
    Line(RGBColor),
    /// A target vertex.
    Ring(RGBColor),
    /// A spawn point.
    Cross,
    /// A final pose.
    Triangle,
    /// A turret direction.
    Turret,
    /// An obstacle.
    Block,
}

const LEGEND_COLUMN_PX: u32 = 190;
const LEGEND_ROW_PX: u32 = 22;
const LEGEND_INSET_PX: u32 = 60;

fn legend_columns(width: u32) -> u32 {
    (width.saturating_sub(LEGEND_INSET_PX) / LEGEND_COLUMN_PX).max(1)
}

/// Height of the legend strip: as many rows as the entries need at this width.
fn legend_height(entries: usize, width: u32) -> u32 {
    let rows = (entries as u32).div_ceil(legend_columns(width));
    rows * LEGEND_ROW_PX + 12
}

fn draw_legend(
    area: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    entries: &[(Swatch, String)],
) -> DrawResult {
    let columns = legend_columns(area.dim_in_pixel().0);
    for (k, (swatch, label)) in entries.iter().enumerate() {
        let k = k as u32;
        let x = (LEGEND_INSET_PX + (k % columns) * LEGEND_COLUMN_PX) as i32;
        let y = (8 + (k / columns) * LEGEND_ROW_PX + LEGEND_ROW_PX / 2) as i32;
        match swatch {
            Swatch::Line(c) => {
                area.draw(&PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)))?
            }
            Swatch::Ring(c) => area.draw(&Circle::new((x + 10, y), 6, c.stroke_width(1)))?,
            Swatch::Cross => area.draw(&Cross::new((x + 10, y), 5, BLACK.stroke_width(2)))?,
            Swatch::Triangle => area.draw(&TriangleMarker::new((x + 10, y), 6, BLACK.filled()))?,
            Swatch::Turret => area.draw(&PathElement::new(
                [(x, y), (x + 20, y)],
                BLACK.stroke_width(1),
            ))?,
            Swatch::Block => area.draw(&Rectangle::new(
                [(x + 4, y - 6), (x + 16, y + 6)],
                OBSTACLE_COLOUR.filled(),
            ))?,
        }
        area.draw(&Text::new(
            label.clone(),
            (x + 28, y - 8),
            ("sans-serif", 15),
        ))?;
    }
    Ok(())
}
