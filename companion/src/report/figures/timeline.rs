//! The figures over time share one time axis and, but for the reconfiguration lanes, one layout.

use super::extent;
use crate::report::data::RunData;
use crate::report::plot::*;
use plotters::prelude::*;
use std::ops::Range;

const REFERENCE: RGBColor = RGBColor(0x00, 0x00, 0x00);

fn time_range(run: &RunData) -> Range<f64> {
    let t0 = run.metrics.first().map(|m| m.t).unwrap_or(0.0);
    let t1 = run.t_end();
    if t1 > t0 { t0..t1 } else { t0..t0 + 1.0 }
}

/// Reconfiguration activity: how many UAVs have it on (the paper's figure) and, below,
/// which ones.
pub fn reconfiguration(run: &RunData) -> FigResult<String> {
    let n = run.n;
    let t = time_range(run);
    let times: Vec<f64> = run.times().collect();
    // A step line: the count holds until the next sample.
    let mut steps = Vec::with_capacity(2 * times.len());
    for (k, m) in run.metrics.iter().enumerate() {
        let c = m.reconfiguration_active as f64;
        steps.push((m.t, c));
        let t_next = times.get(k + 1).copied().unwrap_or(m.t);
        steps.push((t_next, c));
    }
    let count_h = 300u32;
    let lane_h = 26u32;
    let raster_h = lane_h * n as u32 + 70;
    let height = TITLE_STRIP + count_h + raster_h + 8;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (FIGURE_W, height)).into_drawing_area();
        root.fill(&WHITE)?;
        let body = title(
            &root,
            "Number of UAVs activating the reconfiguration behaviour",
        )?;
        let (top, bottom) = body.split_vertically(count_h);
        let mut chart = ChartBuilder::on(&top)
            .margin_left(12)
            .margin_right(28)
            .margin_top(8)
            .margin_bottom(4)
            .x_label_area_size(46)
            .y_label_area_size(96)
            .build_cartesian_2d(t.clone(), 0.0..(n as f64 + 0.5))?;
        chart.plotting_area().fill(&PLOT_BG)?;
        let int_fmt = |v: &f64| {
            if (v - v.round()).abs() < 1e-9 {
                format!("{}", v.round() as i64)
            } else {
                String::new()
            }
        };
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .x_label_formatter(&tick)
            .y_desc("UAVs reconfiguring")
            .label_style(font(TICK_PX))
            .axis_desc_style(font(LABEL_PX))
            .bold_line_style(GRID.stroke_width(1))
            .light_line_style(TRANSPARENT)
            .x_labels(12)
            .y_labels(n + 1)
            .y_label_formatter(&int_fmt)
            .draw()?;
        chart.draw_series(LineSeries::new(decimate(&steps), INK.stroke_width(2)))?;

        // One lane per UAV, UAV 1 on top; a bar wherever its reconfiguration term is on.
        let lane_of = |i: usize| (n - i) as f64;
        let mut lanes = ChartBuilder::on(&bottom)
            .margin_left(12)
            .margin_right(28)
            .margin_top(14)
            .margin_bottom(4)
            .x_label_area_size(46)
            .y_label_area_size(96)
            .build_cartesian_2d(t.clone(), 0.5..(n as f64 + 0.5))?;
        lanes.plotting_area().fill(&PLOT_BG)?;
        let lane_fmt = |v: &f64| {
            let k = v.round();
            if (v - k).abs() < 1e-9 && k >= 1.0 && k <= n as f64 {
                format!("UAV {}", n + 1 - k as usize)
            } else {
                String::new()
            }
        };
        lanes
            .configure_mesh()
            .x_desc("time (s)")
            .x_label_formatter(&tick)
            .label_style(font(TICK_PX))
            .axis_desc_style(font(LABEL_PX))
            .bold_line_style(GRID.stroke_width(1))
            .light_line_style(TRANSPARENT)
            .disable_y_mesh()
            .x_labels(12)
            .y_labels(n)
            .y_label_formatter(&lane_fmt)
            .draw()?;
        for i in 0..n {
            let y = lane_of(i);
            let mut k = 0;
            let mut bars = Vec::new();
            while k < times.len() {
                if run.reconfiguring[k][i] {
                    let from = times[k];
                    while k < times.len() && run.reconfiguring[k][i] {
                        k += 1;
                    }
                    let to = times.get(k).copied().unwrap_or(t.end);
                    bars.push(Rectangle::new(
                        [(from, y - 0.35), (to, y + 0.35)],
                        uav_color(i, n).filled(),
                    ));
                } else {
                    k += 1;
                }
            }
            lanes.draw_series(bars)?;
        }
        root.present()?;
    }
    Ok(svg)
}

/// Distance of every pair over time, with the alert radius r_a.
pub fn pair_distances(run: &RunData) -> FigResult<String> {
    let n = run.n;
    let t = time_range(run);
    let pairs: Vec<(usize, usize)> = (0..n)
        .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
        .collect();
    let mut series: Vec<Series> = pairs
        .iter()
        .enumerate()
        .map(|(k, &(i, j))| {
            let pts = run
                .metrics
                .iter()
                .enumerate()
                .filter_map(|(k, m)| Some((m.t, (run.at(k, i)? - run.at(k, j)?).norm())))
                .collect();
            Series::line(
                format!("UAVs {}–{}", i + 1, j + 1),
                palette(k, pairs.len()),
                1,
                pts,
            )
        })
        .collect();
    let r_a = run.scenario.params.r_a;
    let (_, hi) = extent(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
    series.push(Series::reference(
        format!("r_a = {r_a:.2} m (alert radius)"),
        REFERENCE,
        r_a,
        &t,
    ));
    TimeFigure {
        title: "Distance between every pair of UAVs",
        y_desc: "distance (m)",
        t: t.clone(),
        y: 0.0..(hi.max(r_a) * 1.04),
        series,
        integer_y: false,
    }
    .render()
}

/// Formation error: the real one (followers' distance to their V slots) and the signed
/// quantity the paper plots, 0.5 (mean consecutive distance - d).
pub fn formation_error(run: &RunData) -> FigResult<String> {
    let t = time_range(run);
    let d = run.scenario.params.d;
    let real: Vec<(f64, f64)> = run
        .metrics
        .iter()
        .map(|m| (m.t, m.formation_error))
        .collect();
    let paper: Vec<(f64, f64)> = run
        .metrics
        .iter()
        .map(|m| (m.t, 0.5 * (m.mean_consecutive_distance - d)))
        .collect();
    let (lo, hi) = extent(real.iter().chain(&paper).map(|p| p.1));
    let series = vec![
        Series::line(
            "mean distance of the followers to their V slots",
            palette(0, 10),
            2,
            real,
        ),
        Series::line(
            "paper's plotted error: 0.5 (mean consecutive distance − d)",
            palette(1, 10),
            2,
            paper,
        ),
        Series::reference("zero", RGBColor(0x99, 0x99, 0x99), 0.0, &t),
    ];
    TimeFigure {
        title: "Formation error",
        y_desc: "error (m)",
        t: t.clone(),
        y: padded(lo.min(0.0), hi, 0.04),
        series,
        integer_y: false,
    }
    .render()
}

/// Mean distance of consecutive UAVs, with the desired d.
pub fn consecutive_distance(run: &RunData) -> FigResult<String> {
    let t = time_range(run);
    let d = run.scenario.params.d;
    let mean: Vec<(f64, f64)> = run
        .metrics
        .iter()
        .map(|m| (m.t, m.mean_consecutive_distance))
        .collect();
    let (lo, hi) = extent(mean.iter().map(|p| p.1));
    let series = vec![
        Series::line(
            "mean of |p_i − p_(i+1)| over consecutive UAVs",
            palette(0, 10),
            2,
            mean,
        ),
        Series::reference(format!("d = {d:.2} m (desired)"), REFERENCE, d, &t),
    ];
    TimeFigure {
        title: "Mean distance between consecutive UAVs",
        y_desc: "distance (m)",
        t: t.clone(),
        y: padded(lo.min(d), hi.max(d), 0.06),
        series,
        integer_y: false,
    }
    .render()
}

/// Order Phi of the headings (eq. 9): 1 when all fly the same way.
pub fn order(run: &RunData) -> FigResult<String> {
    let t = time_range(run);
    let phi: Vec<(f64, f64)> = run.metrics.iter().map(|m| (m.t, m.order)).collect();
    let (lo, _) = extent(phi.iter().map(|p| p.1));
    TimeFigure {
        title: "Order Φ of the UAVs' headings",
        y_desc: "order Φ",
        t: t.clone(),
        y: lo.min(0.0)..1.04,
        series: vec![Series::line(
            "Φ = |Σ (cos ψ_i, sin ψ_i)| / n",
            palette(0, 10),
            2,
            phi,
        )],
        integer_y: false,
    }
    .render()
}
