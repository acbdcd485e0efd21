//! `formation scale`: how success and convergence time grow with the team. One sweep per
//! scenario and team size, a table, and an SVG of success rate and convergence time
//! (median and 99th percentile) against the number of robots.

use std::path::Path;

use plotters::prelude::*;
use serde::Serialize;

use crate::sweep::SweepReport;

/// One sweep of one scenario at one team size.
#[derive(Debug, Serialize)]
pub struct ScalePoint {
    /// The scenario as given on the command line.
    pub scenario: String,
    /// Team size.
    pub robots: usize,
    /// Ticks per run (None: read from a report, which does not say).
    pub steps: Option<u64>,
    /// What the sweep found.
    pub report: SweepReport,
}

/// One point from the JSON report of `formation sweep … --json` at `path`: the curve is
/// the formation's family and the team size its count, from the report's formation name
/// (`64-grid`: the grid family, 64 robots).
pub fn read_point(path: &Path) -> anyhow::Result<ScalePoint> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| anyhow::anyhow!("{}: cannot read: {e}", path.display()))?;
    let report: SweepReport = serde_json::from_str(&text).map_err(|e| {
        anyhow::anyhow!(
            "{}: not the report of `formation sweep --json`: {e}",
            path.display()
        )
    })?;
    // Fields an older binary did not write default, so a JSON object that is no sweep's
    // report (a run's summary, `{}`) parses too: its count of runs tells it apart.
    if report.runs == 0 {
        anyhow::bail!(
            "{}: runs = 0: not the report of `formation sweep --json`",
            path.display()
        );
    }
    let (robots, family) = report
        .formation
        .split_once('-')
        .and_then(|(n, family)| Some((n.parse::<usize>().ok()?, family.to_owned())))
        .ok_or_else(|| {
            anyhow::anyhow!(
                "{}: formation = {:?} does not give its team size (a family's name, such as \"64-grid\", does)",
                path.display(),
                report.formation
            )
        })?;
    Ok(ScalePoint {
        scenario: family,
        robots,
        steps: None,
        report,
    })
}

/// [`read_point`] of each file, refusing two of one family at one team size (which the
/// figure would draw as two points at one N: e.g. `grid` and `damaged_grid16` are both
/// `16-grid`).
pub fn read_points(paths: &[std::path::PathBuf]) -> anyhow::Result<Vec<ScalePoint>> {
    let mut points: Vec<ScalePoint> = Vec::with_capacity(paths.len());
    for path in paths {
        let p = read_point(path)?;
        if let Some(j) = points
            .iter()
            .position(|q| q.scenario == p.scenario && q.robots == p.robots)
        {
            anyhow::bail!(
                "{} and {}: both {} robots of {}; give one report per family and size",
                paths[j].display(),
                path.display(),
                p.robots,
                p.scenario
            );
        }
        points.push(p);
    }
    Ok(points)
}

/// Print the table (or the points as JSON) and draw the SVG to `out`, if given.
pub fn report(points: &[ScalePoint], out: Option<&Path>, json: bool) -> anyhow::Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(points)?);
    } else {
        print_header();
        points.iter().for_each(print_row);
    }
    if let Some(out) = out {
        plot(points, out)?;
    }
    Ok(())
}

/// The table's header; [`print_row`] prints each sweep's line as it finishes, so a long
/// `scale` shows its results as they come.
pub fn print_header() {
    println!(
        "{:<12} {:>6} {:>6} {:>8} {:>10} {:>10} {:>6} {:>9} {:>8}",
        "scenario",
        "robots",
        "seeds",
        "success",
        "t50 (s)",
        "t99 (s)",
        "wrong",
        "contacts",
        "wall (s)"
    );
}

/// One sweep's line of the table.
pub fn print_row(p: &ScalePoint) {
    let r = &p.report;
    let t = |s: Option<u64>| s.map_or("-".to_owned(), |s| format!("{:.1}", s as f64 * r.dt));
    println!(
        "{:<12} {:>6} {:>6} {:>7.1}% {:>10} {:>10} {:>6} {:>9} {:>8.1}",
        p.scenario,
        p.robots,
        r.runs,
        100.0 * r.success_rate,
        t(r.converged_step_p50),
        t(r.converged_step_p99),
        r.wrong_shape,
        r.contacts,
        r.wall_s
    );
}

/// Colours of the scenarios, in the order given.
const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// Write the SVG: success rate (left) and convergence time (right, median solid, p99
/// dashed) against team size on a log axis, one colour per scenario.
pub fn plot(points: &[ScalePoint], path: &Path) -> anyhow::Result<()> {
    let root = SVGBackend::new(path, (1100, 450)).into_drawing_area();
    draw(&root, points).map_err(|e| anyhow::anyhow!("drawing {}: {e}", path.display()))?;
    root.present()
        .map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))?;
    Ok(())
}

type DrawResult = Result<(), Box<dyn std::error::Error>>;

fn draw(
    root: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    points: &[ScalePoint],
) -> DrawResult {
    root.fill(&WHITE)?;
    let (left, right) = root.split_horizontally(550);
    let n_min = points.iter().map(|p| p.robots).min().unwrap_or(1) as f64;
    let n_max = points.iter().map(|p| p.robots).max().unwrap_or(2) as f64;
    let x_range = (n_min / 1.3)..(n_max * 1.3);
    let mut sizes: Vec<f64> = points.iter().map(|p| p.robots as f64).collect();
    sizes.sort_by(f64::total_cmp);
    sizes.dedup();
    let mut scenarios: Vec<&str> = Vec::new();
    for p in points {
        if !scenarios.contains(&p.scenario.as_str()) {
            scenarios.push(&p.scenario);
        }
    }
    let series = |name: &str| -> Vec<&ScalePoint> {
        let mut v: Vec<&ScalePoint> = points.iter().filter(|p| p.scenario == name).collect();
        v.sort_by_key(|p| p.robots);
        v
    };

    let mut success = ChartBuilder::on(&left)
        .caption("runs that converge", ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(
            x_range.clone().log_scale().with_key_points(sizes.clone()),
            0.0..105.0,
        )?;
    success
        .configure_mesh()
        .x_desc("robots")
        .y_desc("success (%)")
        .draw()?;
    for (k, name) in scenarios.iter().enumerate() {
        let colour = COLOURS[k % COLOURS.len()];
        let xy: Vec<(f64, f64)> = series(name)
            .iter()
            .map(|p| (p.robots as f64, 100.0 * p.report.success_rate))
            .collect();
        success
            .draw_series(LineSeries::new(xy.clone(), colour.stroke_width(2)))?
            .label(*name)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour.stroke_width(2)));
        success.draw_series(xy.iter().map(|&p| Circle::new(p, 4, colour.filled())))?;
    }
    success
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;

    let seconds = |p: &ScalePoint, step: Option<u64>| step.map(|s| s as f64 * p.report.dt);
    let t_max = points
        .iter()
        .filter_map(|p| seconds(p, p.report.converged_step_p99))
        .fold(1.0, f64::max);
    let mut time = ChartBuilder::on(&right)
        .caption(
            "convergence time (median solid, p99 dashed)",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(x_range.log_scale().with_key_points(sizes), 0.0..t_max * 1.1)?;
    time.configure_mesh()
        .x_desc("robots")
        .y_desc("simulated s")
        .draw()?;
    for (k, name) in scenarios.iter().enumerate() {
        let colour = COLOURS[k % COLOURS.len()];
        let median: Vec<(f64, f64)> = series(name)
            .iter()
            .filter_map(|p| Some((p.robots as f64, seconds(p, p.report.converged_step_p50)?)))
            .collect();
        let p99: Vec<(f64, f64)> = series(name)
            .iter()
            .filter_map(|p| Some((p.robots as f64, seconds(p, p.report.converged_step_p99)?)))
            .collect();
        time.draw_series(LineSeries::new(median.clone(), colour.stroke_width(2)))?;
        time.draw_series(median.iter().map(|&p| Circle::new(p, 4, colour.filled())))?;
        time.draw_series(DashedLineSeries::new(p99, 6, 4, colour.stroke_width(1)))?;
    }
    Ok(())
}
