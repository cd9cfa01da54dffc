//! The figures over the run's time axis: a value per window and sender, as step lines.

use super::{Drawn, LIMIT, UNJUDGED, draw_line, legend_of};
use crate::report::plot::*;
use crate::report::timing_data::{POSITION_NAME, TimingData, position};
use crate::timing::{SentWindow, SourceWindow, WindowReport};
use plotters::prelude::*;
use std::ops::Range;

const PANEL_H: u32 = 360;
const SMALL_H: u32 = 230;

/// One chart of a figure over time.
struct Panel {
    y_desc: String,
    y: Range<f64>,
    series: Vec<Series>,
}

/// `0..max` with headroom, from the values drawn and any limit drawn with them.
fn from_zero<'a>(series: impl IntoIterator<Item = &'a Series>) -> Range<f64> {
    let hi = series
        .into_iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max);
    0.0..(hi * 1.08).max(1e-3)
}

/// Per-window values as a step line, each value held over its window; a window without a
/// value breaks the line, so a silence is never drawn as if it were data.
fn steps(
    windows: &[WindowReport],
    value: impl Fn(&WindowReport) -> Option<f64>,
) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    let mut run = Vec::new();
    for w in windows {
        match value(w).filter(|v| v.is_finite()) {
            Some(v) => run.extend([(w.start_s, v), (w.end_s, v)]),
            None if !run.is_empty() => out.push(std::mem::take(&mut run)),
            None => {}
        }
    }
    if !run.is_empty() {
        out.push(run);
    }
    out
}

/// Pieces of one line under one legend entry.
fn pieces(label: &str, color: RGBColor, segments: Vec<Vec<(f64, f64)>>) -> Vec<Series> {
    segments
        .into_iter()
        .enumerate()
        .map(|(j, pts)| Series::line(if j == 0 { label } else { "" }, color, 2, pts))
        .collect()
}

/// One line per sender, in its colour of every figure.
fn per_source(t: &TimingData, value: impl Fn(&SourceWindow) -> Option<f64>) -> Vec<Series> {
    let n = t.sources.len();
    let mut out = Vec::new();
    for (k, (key, name)) in t.sources.iter().enumerate() {
        let of = |w: &WindowReport| w.sources.iter().find(|s| s.key == *key).and_then(&value);
        out.extend(pieces(name, palette(k, n), steps(&t.windows, of)));
    }
    out
}

/// One line per vehicle we sent set-points to, in that vehicle's telemetry colour.
fn per_vehicle(t: &TimingData, value: impl Fn(&SentWindow) -> Option<f64>) -> Vec<Series> {
    let mut systems: Vec<u8> = Vec::new();
    for s in t.windows.iter().flat_map(|w| &w.setpoints) {
        if !systems.contains(&s.system_id) {
            systems.push(s.system_id);
        }
    }
    let n = t.sources.len().max(systems.len());
    let mut out = Vec::new();
    for (j, &id) in systems.iter().enumerate() {
        let color = palette(t.system_index(id).unwrap_or(j), n);
        let of = |w: &WindowReport| {
            let s = w.setpoints.iter().find(|s| s.system_id == id)?;
            value(s)
        };
        let label = format!("set-points to system {id}");
        out.extend(pieces(&label, color, steps(&t.windows, of)));
    }
    out
}

/// Panels stacked over the run's time axis, the windows a soak did not judge shaded, one
/// legend below.
fn time_figure(heading: &str, t: &TimingData, panels: &[Panel], chart_h: u32) -> FigResult<String> {
    let bands = t.unjudged();
    let entries = legend_of(panels.iter().flat_map(|p| &p.series), !bands.is_empty());
    let charts_h = chart_h * panels.len() as u32;
    let height = TITLE_STRIP + charts_h + legend_height(&entries, FIGURE_W) + 6;
    let time = t.time_range();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (FIGURE_W, height)).into_drawing_area();
        root.fill(&WHITE)?;
        let body = title(&root, heading)?;
        let (charts, legend) = body.split_vertically(charts_h);
        for (area, p) in charts.split_evenly((panels.len(), 1)).iter().zip(panels) {
            draw_panel(area, &time, p, &bands)?;
        }
        draw_legend(&legend, &entries)?;
        root.present()?;
    }
    Ok(svg)
}

fn draw_panel(area: &Area, t: &Range<f64>, p: &Panel, bands: &[Range<f64>]) -> FigResult<()> {
    let mut chart = ChartBuilder::on(area)
        .margin_left(12)
        .margin_right(28)
        .margin_top(8)
        .margin_bottom(4)
        .x_label_area_size(52)
        .y_label_area_size(78)
        .build_cartesian_2d(t.clone(), p.y.clone())?;
    chart.plotting_area().fill(&PLOT_BG)?;
    chart.draw_series(bands.iter().map(|b| {
        let (x0, x1) = (b.start.max(t.start), b.end.min(t.end));
        Rectangle::new([(x0, p.y.start), (x1, p.y.end)], UNJUDGED.filled())
    }))?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .y_desc(p.y_desc.as_str())
        .label_style(font(TICK_PX))
        .axis_desc_style(font(LABEL_PX))
        .bold_line_style(GRID.stroke_width(1))
        .light_line_style(TRANSPARENT)
        .x_labels(12)
        .y_labels(8)
        .draw()?;
    for s in &p.series {
        draw_line(&mut chart, s)?;
    }
    Ok(())
}

/// What index.html adds about the shaded windows, when there are any.
fn band_note(t: &TimingData) -> &'static str {
    if t.unjudged().is_empty() {
        ""
    } else {
        " Shaded: windows the soak did not judge (the start-up, a last partial window)."
    }
}

/// The position stream's rate per window per sender, with the soak's minimum.
pub(super) fn rate(t: &TimingData) -> FigResult<Drawn> {
    let mut series = per_source(t, |s| position(s).map(|p| p.rate_hz));
    let limit = t
        .check(&format!("min_rate {POSITION_NAME}"))
        .map(|c| c.limit);
    if let Some(hz) = limit {
        let label = format!(
            "min_rate = {} Hz ([soak.streams.{POSITION_NAME}])",
            tick(&hz)
        );
        series.push(Series::reference(label, LIMIT, hz, &t.time_range()));
    }
    let panel = Panel {
        y_desc: "rate (Hz)".into(),
        y: from_zero(&series),
        series,
    };
    let svg = time_figure(
        &format!("{POSITION_NAME} rate per window"),
        t,
        &[panel],
        PANEL_H,
    )?;
    let caption = format!(
        "{POSITION_NAME} messages per second from each sender, per {} s window{}.{}",
        tick(&t.run.window_s),
        if limit.is_some() {
            ", with the soak's minimum rate (dashed)"
        } else {
            ""
        },
        band_note(t)
    );
    Ok(Drawn { svg, caption })
}

/// p99 of the position stream's inter-arrival per window and, when the flight clock was wall
/// time, the p99 of the telemetry-to-set-point latency below it.
pub(super) fn interarrival(t: &TimingData) -> FigResult<Drawn> {
    let series = per_source(t, |s| {
        position(s)
            .filter(|p| p.inter_ms.count > 0)
            .map(|p| p.inter_ms.p99)
    });
    let mut panels = vec![Panel {
        y_desc: "p99 inter-arrival (ms)".into(),
        y: from_zero(&series),
        series,
    }];
    let mut heading = format!("{POSITION_NAME} inter-arrival p99 per window");
    if t.has_latency() {
        let mut series = per_vehicle(t, |s| (s.latency_ms.count > 0).then_some(s.latency_ms.p99));
        if let Some(c) = t.check("latency_p99") {
            let label = format!("latency_p99 = {} ms", tick(&c.limit));
            series.push(Series::reference(label, LIMIT, c.limit, &t.time_range()));
        }
        panels.push(Panel {
            y_desc: "p99 latency (ms)".into(),
            y: from_zero(&series),
            series,
        });
        heading.push_str(", and set-point latency p99");
    }
    let svg = time_figure(&heading, t, &panels, PANEL_H)?;
    let caption = format!(
        "99th percentile of the time between two {POSITION_NAME} messages of each sender, per window (a window without two is left out){}.{}",
        if panels.len() > 1 {
            "; below, the 99th percentile of the wall time from the telemetry that completed a control step to its set-point leaving, per vehicle"
        } else {
            ""
        },
        band_note(t)
    );
    Ok(Drawn { svg, caption })
}

/// The companion's resident memory at each window's end: a soak that leaks shows a slope.
pub(super) fn rss(t: &TimingData) -> FigResult<Drawn> {
    let pts: Vec<(f64, f64)> = t
        .windows
        .iter()
        .filter_map(|w| Some((w.end_s, w.rss_kib? as f64 / 1024.0)))
        .collect();
    let series = vec![Series::line("resident set size", palette(0, 10), 2, pts)];
    let panel = Panel {
        y_desc: "memory (MiB)".into(),
        y: from_zero(&series),
        series,
    };
    let svg = time_figure("Resident memory of the companion", t, &[panel], SMALL_H)?;
    let caption = "The companion process's resident memory (from /proc/self/statm) at the end of each window.".to_owned();
    Ok(Drawn { svg, caption })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_window_without_a_value_breaks_the_line() {
        let w = |i: u64, v: Option<u64>| WindowReport {
            index: i,
            start_s: i as f64 * 10.0,
            end_s: (i + 1) as f64 * 10.0,
            checked: true,
            rss_kib: v,
            sources: Vec::new(),
            setpoints: Vec::new(),
        };
        let ws = [w(0, Some(1)), w(1, None), w(2, Some(2)), w(3, Some(3))];
        let segs = steps(&ws, |w| w.rss_kib.map(|v| v as f64));
        assert_eq!(segs.len(), 2);
        assert_eq!(segs[0], vec![(0.0, 1.0), (10.0, 1.0)]);
        assert_eq!(segs[1].len(), 4);
    }
}
