//! SVG figures of a reproduce run (plotters): convergence of the task errors for HDDP and
//! weighted iLQR, the Table II weight sweep, the time per iteration against N, the
//! end-effector paths of one Test 2 solution, and the torques of a bounded solve against their
//! limits.

use super::Report;
use hddp::experiments::paper::PaperTest;
use hddp::{Error, Result};
use plotters::prelude::*;
use std::path::Path;

const COLORS: [RGBColor; 4] =
    [RGBColor(214, 150, 0), RGBColor(200, 30, 30), RGBColor(30, 140, 60), RGBColor(40, 80, 200)];

fn plot_error(e: impl std::fmt::Display) -> Error {
    Error::invalid("plot", e.to_string())
}

/// Draws the series' labels of `chart` in a framed box at `position` (every figure's legend).
fn legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
) -> Result<()> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(plot_error)
}

/// The task frames' paths of one solve of a test, with the target offsets of that trial.
pub struct Paths {
    /// One path per reaching frame, priority order: the frame origin at every step, m.
    pub paths: Vec<Vec<[f64; 3]>>,
    /// The test.
    pub test: PaperTest,
    /// The trial's target offsets, m.
    pub offsets: Vec<[f64; 3]>,
}

/// One curve: its label, colour and points.
type Series = (&'static str, RGBColor, Vec<(f64, f64)>);

/// Writes every figure it has data for into `dir`; returns the file names.
pub fn write_all(
    dir: &Path,
    report: &Report,
    hddp_history: Option<&[Vec<f64>]>,
    ilqr_history: Option<&[Vec<f64>]>,
    paths: Option<&Paths>,
) -> Result<Vec<String>> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Io { path: dir.to_path_buf(), source })?;
    let mut written = Vec::new();
    let mut save = |name: &str, svg: String| -> Result<()> {
        crate::output::write_atomic(&dir.join(name), svg.as_bytes())?;
        written.push(name.to_string());
        Ok(())
    };
    if let (Some(h), Some(i)) = (hddp_history, ilqr_history) {
        save("convergence.svg", convergence(h, i)?)?;
    }
    if !report.table2.is_empty() {
        save("table2_weights.svg", weights(report)?)?;
    }
    if !report.scaling.is_empty() {
        save("scaling.svg", scaling(report)?)?;
    }
    if let Some(p) = paths {
        save("paths.svg", end_effector_paths(&p.paths, &p.test, &p.offsets)?)?;
    }
    Ok(written)
}

/// Lowest error drawn in the convergence figure, m^2.
const FLOOR: f64 = 1e-14;

/// Axis labels of log scales: `1e-6` rather than `0.00000099999`.
fn exponent(v: &f64) -> String {
    format!("{v:.0e}")
}

fn log_range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) =
        values.filter(|v| *v > 0.0 && v.is_finite()).fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if lo > hi {
        return 1e-12..1.0;
    }
    (lo / 3.0).max(1e-32)..hi * 3.0
}

/// Per-task squared error against the iteration, HDDP (solid) and weighted iLQR (dashed).
fn convergence(hddp: &[Vec<f64>], ilqr: &[Vec<f64>]) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (800, 500)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let iterations = hddp.len().max(ilqr.len()).max(2);
        // Errors at round-off level (down to 1e-30) are drawn at the floor of 1e-14.
        let y = log_range(hddp.iter().chain(ilqr).flatten().map(|e| e.max(FLOOR)));
        let mut chart = ChartBuilder::on(&root)
            .caption("Test 2: task errors per iteration (HDDP solid, weighted iLQR w = 1e3 dashed)", ("sans-serif", 18))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(1..iterations, y.log_scale())
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .x_desc("iteration")
            .y_desc("squared error [m^2]")
            .y_label_formatter(&exponent)
            .draw()
            .map_err(plot_error)?;
        let tasks = hddp.first().map_or(0, Vec::len);
        for k in 0..tasks {
            let color = COLORS[k % COLORS.len()];
            let series =
                |h: &[Vec<f64>]| h.iter().enumerate().map(move |(i, e)| (i + 1, e[k].max(FLOOR))).collect::<Vec<_>>();
            chart
                .draw_series(LineSeries::new(series(hddp), color.stroke_width(2)))
                .map_err(plot_error)?
                .label(format!("task {} HDDP", k + 1))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
            let dashed = DashedLineSeries::new(series(ilqr), 6, 4, color.stroke_width(1));
            chart
                .draw_series(dashed)
                .map_err(plot_error)?
                .label(format!("task {} iLQR", k + 1))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 8, y)], color.stroke_width(1)));
        }
        legend(&mut chart, SeriesLabelPosition::MiddleRight)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// Table II: final error of each task against the weight, with strict HDDP as reference lines.
fn weights(report: &Report) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (800, 500)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let rows = &report.table2;
        let all = rows
            .iter()
            .flat_map(|r| r.weighted_hddp.errors.iter().chain(&r.weighted_ilqr.errors).copied())
            .chain(report.table2_strict_hddp.iter().flatten().copied());
        let y = log_range(all);
        let (wmin, wmax) = (rows.first().map_or(1.0, |r| r.w), rows.last().map_or(10.0, |r| r.w));
        let mut chart = ChartBuilder::on(&root)
            .caption("Table II: weighted costs on Test 2 (HDDP o, iLQR x, strict HDDP dotted)", ("sans-serif", 18))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d((wmin / 2.0..wmax * 2.0).log_scale(), y.log_scale())
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .x_desc("weight w")
            .y_desc("final squared error [m^2]")
            .x_label_formatter(&exponent)
            .y_label_formatter(&exponent)
            .draw()
            .map_err(plot_error)?;
        for k in 0..3 {
            let color = COLORS[k];
            let pts = |f: fn(&super::WeightResult) -> &Vec<f64>| {
                rows.iter().filter_map(move |r| f(r).get(k).map(|e| (r.w, e.max(1e-32)))).collect::<Vec<_>>()
            };
            let h = pts(|r| &r.weighted_hddp.errors);
            chart
                .draw_series(LineSeries::new(h.clone(), color.stroke_width(2)))
                .map_err(plot_error)?
                .label(format!("task {}", k + 1))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
            chart.draw_series(h.iter().map(|p| Circle::new(*p, 4, color.filled()))).map_err(plot_error)?;
            chart
                .draw_series(pts(|r| &r.weighted_ilqr.errors).iter().map(|p| Cross::new(*p, 5, color.stroke_width(2))))
                .map_err(plot_error)?;
            if let Some(e) = report.table2_strict_hddp.as_ref().and_then(|s| s.get(k)) {
                let line = vec![(wmin / 2.0, e.max(1e-32)), (wmax * 2.0, e.max(1e-32))];
                chart.draw_series(DashedLineSeries::new(line, 2, 4, color.stroke_width(1))).map_err(plot_error)?;
            }
        }
        legend(&mut chart, SeriesLabelPosition::MiddleRight)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// Backward-pass time per iteration against N, log-log: HDDP linear, dense POC cubic.
fn scaling(report: &Report) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (800, 500)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let rows = &report.scaling;
        let y = log_range(rows.iter().flat_map(|r| [Some(r.hddp_backward_s), r.poc_backward_s]).flatten());
        let (nmin, nmax) =
            (rows.first().map_or(10, |r| r.horizon) as f64, rows.last().map_or(100, |r| r.horizon) as f64);
        let mut chart = ChartBuilder::on(&root)
            .caption("Backward pass time per iteration against the horizon (Test 2)", ("sans-serif", 18))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d((nmin / 1.5..nmax * 1.5).log_scale(), y.log_scale())
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .x_desc("horizon N")
            .y_desc("time [s]")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&exponent)
            .draw()
            .map_err(plot_error)?;
        let series: [Series; 2] = [
            ("HDDP", COLORS[3], rows.iter().map(|r| (r.horizon as f64, r.hddp_backward_s)).collect()),
            (
                "dense POC",
                COLORS[1],
                rows.iter().filter_map(|r| r.poc_backward_s.map(|t| (r.horizon as f64, t))).collect(),
            ),
        ];
        for (name, color, pts) in series {
            chart
                .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))
                .map_err(plot_error)?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
            chart.draw_series(pts.iter().map(|p| Circle::new(*p, 4, color.filled()))).map_err(plot_error)?;
        }
        legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// The task frames' paths seen from above (x, y) and from the side (x, z), with the targets.
fn end_effector_paths(paths: &[Vec<[f64; 3]>], test: &PaperTest, offsets: &[[f64; 3]]) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000, 500)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let (top, side) = root.split_horizontally(500);
        for (area, (a, b), name) in [(top, (0, 1), "top view (x, y)"), (side, (0, 2), "side view (x, z)")] {
            let pts = paths.iter().flatten().chain(test.reaches.iter().map(|r| &r.1));
            let (lo, hi) = pts.fold(([f64::MAX; 2], [f64::MIN; 2]), |(lo, hi), p| {
                ([lo[0].min(p[a]), lo[1].min(p[b])], [hi[0].max(p[a]), hi[1].max(p[b])])
            });
            let pad = 0.05;
            let mut chart = ChartBuilder::on(&area)
                .caption(format!("Test 2 paths, {name}"), ("sans-serif", 16))
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(50)
                .build_cartesian_2d(lo[0] - pad..hi[0] + pad, lo[1] - pad..hi[1] + pad)
                .map_err(plot_error)?;
            chart.configure_mesh().x_desc("m").y_desc("m").draw().map_err(plot_error)?;
            for (k, (path, (frame, target))) in paths.iter().zip(&test.reaches).enumerate() {
                let color = COLORS[k % COLORS.len()];
                chart
                    .draw_series(LineSeries::new(path.iter().map(|p| (p[a], p[b])), color.stroke_width(2)))
                    .map_err(plot_error)?
                    .label(frame.to_string())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
                let off = offsets.get(k).copied().unwrap_or([0.0; 3]);
                let t = [target[0] + off[0], target[1] + off[1], target[2] + off[2]];
                chart
                    .draw_series(std::iter::once(Cross::new((t[a], t[b]), 7, color.stroke_width(3))))
                    .map_err(plot_error)?;
            }
            legend(&mut chart, SeriesLabelPosition::MiddleRight)?;
        }
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// Every joint's torque against time (one line per joint), with its limits dashed: the
/// torques of a bounded solve (`reproduce --limits`), `controls[i][j]` over `dt` steps.
pub fn torques(title: &str, joints: &[String], controls: &[Vec<f64>], limits: &[f64], dt: f64) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 520)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let finite = limits.iter().copied().filter(|l| l.is_finite());
        let largest = controls.iter().flatten().fold(0.0f64, |m, u| m.max(u.abs())).max(finite.fold(0.0, f64::max));
        let y = 1.1 * largest.max(1e-3);
        let end = (controls.len().max(1)) as f64 * dt;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..end, -y..y)
            .map_err(plot_error)?;
        chart.configure_mesh().x_desc("time [s]").y_desc("torque [N m]").draw().map_err(plot_error)?;
        let mut drawn: Vec<f64> = Vec::new();
        for &l in limits.iter().filter(|l| l.is_finite()) {
            if drawn.iter().any(|d| (d - l).abs() <= 1e-12 * l) {
                continue;
            }
            drawn.push(l);
            for sign in [-1.0, 1.0] {
                let line = vec![(0.0, sign * l), (end, sign * l)];
                chart.draw_series(DashedLineSeries::new(line, 6, 4, BLACK.stroke_width(1))).map_err(plot_error)?;
            }
        }
        for (j, name) in joints.iter().enumerate() {
            let color = Palette99::pick(j).to_rgba();
            let series: Vec<(f64, f64)> =
                controls.iter().enumerate().filter_map(|(i, u)| u.get(j).map(|v| (i as f64 * dt, *v))).collect();
            chart
                .draw_series(LineSeries::new(series, color.stroke_width(2)))
                .map_err(plot_error)?
                .label(name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        }
        legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}
