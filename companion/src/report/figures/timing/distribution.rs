//! The distributions over the run: the position stream's inter-arrival histogram and the
//! set-point latency's cumulative distribution, on log axes so rare long times show beside
//! the common short ones.

use super::{Drawn, LIMIT, draw_line, legend_of};
use crate::report::plot::*;
use crate::report::timing_data::{POSITION_ID, POSITION_NAME, TimingData};
use crate::timing::RunTiming;
use plotters::coord::combinators::WithKeyPoints;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::ops::Range;

const QUANTILE: RGBColor = RGBColor(0x99, 0x99, 0x99);
const BARS: RGBColor = RGBColor(0x1F, 0x77, 0xB4);
const PANEL_H: u32 = 360;
/// Upper edges of the timing histograms grow by this ratio (`hist::Hist::buckets(1.25)`).
const BUCKET_RATIO: f64 = 1.25;

pub(super) fn total(buckets: &[[f64; 2]]) -> f64 {
    buckets
        .iter()
        .map(|b| b[1])
        .filter(|c| c.is_finite() && *c > 0.0)
        .sum()
}

/// A histogram's non-empty buckets as (lower edge, upper edge, count), edges in ms; the
/// lower edge is the bucket before's upper one. Edges that cannot be drawn on a log axis
/// (not positive, not finite) are left out.
fn bars(buckets: impl Iterator<Item = [f64; 2]>) -> Vec<(f64, f64, f64)> {
    // Keyed by the edge in whole microseconds: every histogram of a run has the same edges.
    let mut by_edge: BTreeMap<u64, (f64, f64)> = BTreeMap::new();
    for [edge, count] in buckets {
        if edge.is_finite() && edge > 0.0 && count.is_finite() && count >= 0.0 {
            by_edge
                .entry((edge * 1e3).round() as u64)
                .or_insert((edge, 0.0))
                .1 += count;
        }
    }
    let mut lower = None;
    let mut out = Vec::new();
    for (edge, count) in by_edge.into_values() {
        if count > 0.0 {
            out.push((lower.unwrap_or(edge / BUCKET_RATIO), edge, count));
        }
        lower = Some(edge);
    }
    out
}

/// The position stream's inter-arrival buckets of every sender, summed.
pub(super) fn summed_buckets(run: &RunTiming) -> Vec<(f64, f64, f64)> {
    let streams = run.sources.iter().flat_map(|s| &s.streams);
    bars(
        streams
            .filter(|st| st.id == POSITION_ID)
            .flat_map(|st| st.inter_buckets.iter().copied()),
    )
}

/// The upper edge of the bucket holding quantile `q`.
fn quantile(bars: &[(f64, f64, f64)], q: f64) -> f64 {
    let all: f64 = bars.iter().map(|b| b.2).sum();
    let mut seen = 0.0;
    for b in bars {
        seen += b.2;
        if seen >= q * all {
            return b.1;
        }
    }
    bars.last().map_or(0.0, |b| b.1)
}

/// Two or three significant digits without trailing zeros (0.009, 0.35, 3.3, 20.1, 300):
/// log axes and quantiles span decades, where a fixed number of decimals reads badly.
fn short(v: &f64) -> String {
    let a = v.abs();
    if a >= 100.0 || a == 0.0 || !a.is_finite() {
        return format!("{v:.0}");
    }
    let decimals = if a >= 10.0 {
        1
    } else if a >= 1.0 {
        2
    } else {
        (-a.log10()).floor() as usize + 2
    };
    let s = format!("{v:.decimals$}");
    s.trim_end_matches('0').trim_end_matches('.').to_owned()
}

/// Ticks of a log axis at 1, 2 and 5 of each decade, or at the powers of ten only over a
/// wide range: plotters' own repeat each power of ten and leave out those below the first.
fn log_ticks(r: &Range<f64>) -> Vec<f64> {
    if !(r.start > 0.0 && r.end.is_finite()) {
        return Vec::new();
    }
    let (lo, hi) = (r.start.log10().floor() as i32, r.end.log10().ceil() as i32);
    let steps: &[f64] = if hi - lo > 4 {
        &[1.0]
    } else {
        &[1.0, 2.0, 5.0]
    };
    (lo..=hi)
        .flat_map(|d| steps.iter().map(move |m| m * 10f64.powi(d)))
        .filter(|v| r.contains(v))
        .collect()
}

/// A log axis over `lo..hi` with a little room on both sides.
fn log_span(lo: f64, hi: f64) -> Range<f64> {
    let lo = if lo.is_finite() && lo > 0.0 { lo } else { 1e-3 };
    let hi = if hi.is_finite() && hi > lo {
        hi
    } else {
        lo * 10.0
    };
    lo / 1.3..hi * 1.3
}

/// A log axis with [`log_ticks`].
type LogX = WithKeyPoints<LogCoord<f64>>;

fn log_axis(r: Range<f64>) -> LogX {
    let ticks = log_ticks(&r);
    r.log_scale().with_key_points(ticks)
}

/// A vertical dashed line at `x` over `y`.
fn vertical(label: String, color: RGBColor, x: f64, y: &Range<f64>) -> Series {
    let mut s = Series::reference(label, color, x, y);
    s.points = vec![(x, y.start), (x, y.end)];
    s
}

/// A chart with log axes (or a log x only), its mesh drawn; the caller adds the data.
fn log_chart<'a, 'b, Y>(
    area: &'a Area<'b>,
    x: Range<f64>,
    y: Y,
    x_desc: &str,
    y_desc: &str,
) -> FigResult<ChartContext<'a, SVGBackend<'b>, Cartesian2d<LogX, Y::CoordDescType>>>
where
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let mut chart = ChartBuilder::on(area)
        .margin_left(12)
        .margin_right(28)
        .margin_top(8)
        .margin_bottom(4)
        .x_label_area_size(52)
        .y_label_area_size(86)
        .build_cartesian_2d(log_axis(x), y)?;
    chart.plotting_area().fill(&PLOT_BG)?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .x_label_formatter(&short)
        .y_label_formatter(&short)
        .label_style(font(TICK_PX))
        .axis_desc_style(font(LABEL_PX))
        .bold_line_style(GRID.stroke_width(1))
        .light_line_style(TRANSPARENT)
        .x_labels(10)
        .y_labels(8)
        .draw()?;
    Ok(chart)
}

/// A figure of one log chart: title, chart, legend; `draw` puts the data on the chart.
fn log_figure<Y>(
    heading: &str,
    axes: (Range<f64>, Y, &str, &str),
    entries: &[LegendEntry],
    draw: impl FnOnce(
        &mut ChartContext<'_, SVGBackend<'_>, Cartesian2d<LogX, Y::CoordDescType>>,
    ) -> FigResult<()>,
) -> FigResult<String>
where
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let height = TITLE_STRIP + PANEL_H + legend_height(entries, FIGURE_W) + 6;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (FIGURE_W, height)).into_drawing_area();
        root.fill(&WHITE)?;
        let body = title(&root, heading)?;
        let (chart_area, legend) = body.split_vertically(PANEL_H);
        let (x, y, x_desc, y_desc) = axes;
        let mut chart = log_chart(&chart_area, x, y, x_desc, y_desc)?;
        draw(&mut chart)?;
        draw_legend(&legend, entries)?;
        root.present()?;
    }
    Ok(svg)
}

/// The inter-arrival histogram of the position stream, all senders summed, on log axes so
/// the rare long intervals show beside the common ones.
pub(super) fn histogram(t: &TimingData) -> FigResult<Drawn> {
    let bars = summed_buckets(&t.run);
    let count: f64 = bars.iter().map(|b| b.2).sum();
    let y = 0.5..bars.iter().map(|b| b.2).fold(1.0, f64::max) * 2.0;
    let limit = t
        .check(&format!("max_gap {POSITION_NAME}"))
        .map(|c| c.limit);
    let lo = bars.first().map_or(1.0, |b| b.0);
    let hi = bars.last().map_or(10.0, |b| b.1).max(limit.unwrap_or(0.0));
    let mut marks: Vec<Series> = [("p50", 0.5), ("p99", 0.99), ("p99.9", 0.999)]
        .iter()
        .enumerate()
        .map(|(k, (name, q))| {
            let v = quantile(&bars, *q);
            let label = format!("{name} ≤ {} ms", short(&v));
            vertical(label, palette(k + 1, 10), v, &y)
        })
        .collect();
    if let Some(ms) = limit {
        marks.push(vertical(
            format!("max_gap = {} ms", tick(&ms)),
            LIMIT,
            ms,
            &y,
        ));
    }
    let mut entries = vec![LegendEntry::new(
        format!("intervals of every sender, summed ({count:.0})"),
        Swatch::Fill(BARS),
    )];
    entries.extend(legend_of(&marks, false));
    let heading = format!("{POSITION_NAME} inter-arrival times over the run");
    let axes = (
        log_span(lo, hi),
        log_axis(y.clone()),
        "inter-arrival (ms, log scale)",
        "intervals (log scale)",
    );
    let svg = log_figure(&heading, axes, &entries, |chart| {
        chart.draw_series(
            bars.iter()
                .map(|&(a, b, c)| Rectangle::new([(a, y.start), (b, c)], BARS.filled())),
        )?;
        marks.iter().try_for_each(|m| draw_line(chart, m))
    })?;
    let caption = format!(
        "How long {POSITION_NAME} took to come again, every sender's intervals summed in buckets 25 % wide (both axes logarithmic), with the quantiles by bucket{}.",
        if limit.is_some() {
            " and the soak's gap limit"
        } else {
            ""
        }
    );
    Ok(Drawn { svg, caption })
}

/// The distribution of the telemetry-to-set-point latency per vehicle, from the run's
/// histograms.
pub(super) fn latency_cdf(t: &TimingData) -> FigResult<Drawn> {
    let y = 0.0..1.02;
    let n = t.sources.len().max(t.run.setpoints.len());
    let mut lines = Vec::new();
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for (j, s) in t.run.setpoints.iter().enumerate() {
        let b = bars(s.latency_buckets.iter().copied());
        let all: f64 = b.iter().map(|x| x.2).sum();
        let Some(first) = b.first() else { continue };
        let mut pts = vec![(first.0, 0.0)];
        let mut seen = 0.0;
        for &(_, edge, c) in &b {
            seen += c;
            pts.push((edge, seen / all));
        }
        lo = lo.min(first.0);
        hi = hi.max(pts.last().map_or(0.0, |p| p.0));
        let color = palette(t.system_index(s.system_id).unwrap_or(j), n);
        let label = format!(
            "set-points to system {} (p99 {} ms)",
            s.system_id,
            short(&s.latency_ms.p99)
        );
        lines.push(Series::line(label, color, 2, pts));
    }
    let x = log_span(lo, hi.max(t.check("latency_p99").map_or(0.0, |c| c.limit)));
    let mut refs = vec![Series::reference("99 %", QUANTILE, 0.99, &x)];
    if let Some(c) = t.check("latency_p99") {
        let label = format!("latency_p99 = {} ms", tick(&c.limit));
        refs.push(vertical(label, LIMIT, c.limit, &y));
    }
    lines.extend(refs);
    let entries = legend_of(&lines, false);
    let axes = (x, y, "latency (ms, log scale)", "fraction of set-points");
    let svg = log_figure(
        "Telemetry-to-set-point latency, distribution per vehicle",
        axes,
        &entries,
        |chart| lines.iter().try_for_each(|s| draw_line(chart, s)),
    )?;
    let caption = "Fraction of set-points that left within a given wall time of the telemetry that completed their control step, per vehicle over the run.".to_owned();
    Ok(Drawn { svg, caption })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_of_several_streams_sum_by_edge_and_keep_their_widths() {
        let a = [[8.0, 0.0], [10.0, 3.0], [12.5, 1.0]];
        let b = [[8.0, 1.0], [10.0, 2.0]];
        let got = bars(a.iter().chain(&b).copied());
        assert_eq!(
            got,
            vec![(6.4, 8.0, 1.0), (8.0, 10.0, 5.0), (10.0, 12.5, 1.0)]
        );
        assert_eq!(quantile(&got, 0.5), 10.0);
        assert_eq!(quantile(&got, 0.999), 12.5);
        assert!(bars([[0.0, 4.0], [-1.0, 1.0], [f64::NAN, 1.0]].into_iter()).is_empty());
    }

    #[test]
    fn log_ticks_read_as_numbers() {
        assert_eq!(short(&0.01), "0.01");
        assert_eq!(short(&0.009), "0.009");
        assert_eq!(short(&0.5), "0.5");
        assert_eq!(short(&3.3), "3.3");
        assert_eq!(short(&100.0), "100");
        assert_eq!(short(&20.095), "20.1");
        assert_eq!(
            log_ticks(&(0.3..25.0)),
            vec![0.5, 1.0, 2.0, 5.0, 10.0, 20.0]
        );
        assert_eq!(
            log_ticks(&(0.5..2e5)),
            vec![1.0, 10.0, 100.0, 1e3, 1e4, 1e5]
        );
    }
}
