//! Gaps and losses: a lane per sender over the run's time axis.

use super::Drawn;
use crate::report::plot::*;
use crate::report::timing_data::TimingData;
use plotters::prelude::*;
use std::ops::Range;

const LOSS: RGBColor = RGBColor(0xFA, 0xD9, 0xD5);
/// The narrowest a gap is drawn (px), so a 300 ms gap in a day-long run still shows.
const MIN_GAP_PX: f64 = 3.0;

/// The rows of the gap figure: every sender, then any other gap source (our set-points).
fn gap_rows(t: &TimingData) -> Vec<String> {
    let mut rows: Vec<String> = t.sources.iter().map(|(_, n)| n.clone()).collect();
    for g in &t.run.gaps {
        if !rows.contains(&g.source) {
            rows.push(g.source.clone());
        }
    }
    rows
}

/// The messages that had gaps, in order of their first: one sub-lane and colour each.
fn gap_messages(t: &TimingData) -> Vec<&str> {
    let mut messages: Vec<&str> = Vec::new();
    for g in &t.run.gaps {
        if !messages.contains(&g.message.as_str()) {
            messages.push(&g.message);
        }
    }
    messages
}

fn gap_legend(messages: &[&str], max_loss: Option<f64>) -> Vec<LegendEntry> {
    let mut entries: Vec<LegendEntry> = messages
        .iter()
        .enumerate()
        .map(|(k, m)| LegendEntry::new(*m, Swatch::Fill(palette(k, messages.len()))))
        .collect();
    if let Some(l) = max_loss {
        let label = format!("window with loss > max_loss = {} %", tick(&(l * 100.0)));
        entries.push(LegendEntry::new(label, Swatch::Fill(LOSS)));
    }
    entries
}

/// A lane per sender: a bar per gap (one sub-lane and colour per message), and the windows in
/// which the sender lost more than the soak allows shaded.
pub(super) fn gaps(t: &TimingData) -> FigResult<Drawn> {
    let rows = gap_rows(t);
    let messages = gap_messages(t);
    let max_loss = t.check("max_loss").map(|c| c.limit);
    let entries = gap_legend(&messages, max_loss);
    let lane_h = (8 * messages.len() as u32).clamp(26, 64);
    let plot_h = lane_h * rows.len().max(1) as u32 + 70;
    let height = TITLE_STRIP + plot_h + legend_height(&entries, FIGURE_W) + 6;
    let count = t.gap_count();
    let plural = if count == 1 { "" } else { "s" };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (FIGURE_W, height)).into_drawing_area();
        root.fill(&WHITE)?;
        let body = title(&root, &format!("Gaps per sender: {count} gap{plural}"))?;
        let (top, legend) = body.split_vertically(plot_h);
        draw_lanes(&top, t, &rows, &messages, max_loss)?;
        draw_legend(&legend, &entries)?;
        root.present()?;
    }
    Ok(Drawn {
        svg,
        caption: caption(t, max_loss.is_some()),
    })
}

/// The lanes, their loss shades and gap bars.
fn draw_lanes(
    area: &Area,
    t: &TimingData,
    rows: &[String],
    messages: &[&str],
    max_loss: Option<f64>,
) -> FigResult<()> {
    let n = rows.len().max(1);
    let label_w = rows
        .iter()
        .map(|r| text_width(r, TICK_PX))
        .max()
        .unwrap_or(40)
        + 24;
    let time = t.time_range();
    let mut chart = ChartBuilder::on(area)
        .margin_left(12)
        .margin_right(28)
        .margin_top(8)
        .margin_bottom(4)
        .x_label_area_size(46)
        .y_label_area_size(label_w.max(96))
        .build_cartesian_2d(time.clone(), 0.5..(n as f64 + 0.5))?;
    chart.plotting_area().fill(&PLOT_BG)?;
    // Row 0 on top: lane n.
    let row_fmt = |v: &f64| {
        let k = v.round();
        if (v - k).abs() < 1e-9 && k >= 1.0 && k <= n as f64 {
            rows.get(n - k as usize).cloned().unwrap_or_default()
        } else {
            String::new()
        }
    };
    chart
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
        .y_label_formatter(&row_fmt)
        .draw()?;
    let row_y = |name: &str| rows.iter().position(|r| r == name).map(|r| (n - r) as f64);
    if let Some(limit) = max_loss {
        chart.draw_series(loss_shades(t, limit, &time, &row_y))?;
    }
    let px = chart.plotting_area().dim_in_pixel().0.max(1) as f64;
    let min_w = (time.end - time.start) * MIN_GAP_PX / px;
    let sub = 0.8 / messages.len().max(1) as f64;
    let bars = t.run.gaps.iter().filter_map(|g| {
        let y = row_y(&g.source)?;
        let m = messages.iter().position(|m| *m == g.message)?;
        let top = y + 0.4 - m as f64 * sub;
        let x0 = g.gap.start_s.clamp(time.start, time.end);
        let x1 = (g.gap.start_s + (g.gap.ms / 1e3).max(min_w)).clamp(x0, time.end);
        let color = palette(m, messages.len());
        Some(Rectangle::new([(x0, top), (x1, top - sub)], color.filled()))
    });
    chart.draw_series(bars)?;
    Ok(())
}

fn caption(t: &TimingData, shaded: bool) -> String {
    let not_logged = match t.run.gaps_not_logged {
        0 => String::new(),
        k => format!(", of which {k} past the log's end are not drawn"),
    };
    format!(
        "Each bar is a time without a message longer than its stream's gap threshold (the scenario's max_gap, else gap_factor times the median interval), from the last arrival before it: {} in all{not_logged}.{}",
        t.gap_count(),
        if shaded {
            " Shaded: windows in which the sender lost more of its frames (by sequence number) than the soak's max_loss."
        } else {
            ""
        }
    )
}

/// A lane-high shade over each window in which a sender's loss was over `limit`.
fn loss_shades<'a>(
    t: &'a TimingData,
    limit: f64,
    time: &'a Range<f64>,
    row_y: &'a impl Fn(&str) -> Option<f64>,
) -> impl Iterator<Item = Rectangle<(f64, f64)>> + 'a {
    t.windows.iter().flat_map(move |w| {
        w.sources
            .iter()
            .filter(move |s| s.loss > limit)
            .filter_map(move |s| {
                let name = &t.sources[t.source_index(s.key)?].1;
                let y = row_y(name)?;
                let x0 = w.start_s.clamp(time.start, time.end);
                let x1 = w.end_s.clamp(x0, time.end);
                Some(Rectangle::new(
                    [(x0, y - 0.5), (x1, y + 0.5)],
                    LOSS.filled(),
                ))
            })
    })
}
