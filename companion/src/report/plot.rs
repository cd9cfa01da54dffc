//! Shared drawing pieces: colours, legends, sizes and the time-series layout every metric
//! figure uses, so all figures read alike.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::ops::Range;

pub type FigResult<T> = Result<T, Box<dyn std::error::Error>>;
pub type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

pub const FONT: &str = "sans-serif";
pub const TITLE_PX: u32 = 24;
pub const LABEL_PX: u32 = 18;
pub const TICK_PX: u32 = 16;
pub const LEGEND_PX: u32 = 16;
/// Height of the title strip above every figure.
pub const TITLE_STRIP: u32 = 40;
/// Plot-area background: also what tests look for to find the plotting area.
pub const PLOT_BG: RGBColor = RGBColor(0xFA, 0xFA, 0xFA);
pub const GRID: RGBColor = RGBColor(0xE2, 0xE2, 0xE2);
pub const INK: RGBColor = RGBColor(0x22, 0x22, 0x22);
/// Time series are reduced to at most this many min/max buckets: far more than the pixels
/// across a plot, so the drawing is unchanged while files stay small for long flights.
pub const MAX_BUCKETS: usize = 1500;

/// Tableau-10: distinct, colour-blind-friendlier than the default rainbow.
const TAB10: [RGBColor; 10] = [
    RGBColor(0x1F, 0x77, 0xB4),
    RGBColor(0xFF, 0x7F, 0x0E),
    RGBColor(0x2C, 0xA0, 0x2C),
    RGBColor(0xD6, 0x27, 0x28),
    RGBColor(0x94, 0x67, 0xBD),
    RGBColor(0x8C, 0x56, 0x4B),
    RGBColor(0xE3, 0x77, 0xC2),
    RGBColor(0x7F, 0x7F, 0x7F),
    RGBColor(0xBC, 0xBD, 0x22),
    RGBColor(0x17, 0xBE, 0xCF),
];

/// Colour `k` of `count` distinct ones: Tableau-10 up to ten, evenly spaced hues beyond.
pub fn palette(k: usize, count: usize) -> RGBColor {
    if count <= TAB10.len() {
        return TAB10[k % TAB10.len()];
    }
    let (r, g, b) = hsl_to_rgb(
        k as f64 / count as f64,
        0.65,
        if k.is_multiple_of(2) { 0.42 } else { 0.58 },
    );
    RGBColor(r, g, b)
}

fn hsl_to_rgb(h: f64, s: f64, l: f64) -> (u8, u8, u8) {
    let c = (1.0 - (2.0 * l - 1.0).abs()) * s;
    let hp = h * 6.0;
    let x = c * (1.0 - (hp % 2.0 - 1.0).abs());
    let (r, g, b) = match hp as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = l - c / 2.0;
    let to = |v: f64| ((v + m) * 255.0).round().clamp(0.0, 255.0) as u8;
    (to(r), to(g), to(b))
}

pub fn uav_color(i: usize, n: usize) -> RGBColor {
    palette(i, n)
}

/// The 1-based name readers know from the paper; the leader is marked.
pub fn uav_name(i: usize, n: usize) -> String {
    if i == proto::vshape::leader_index(n) {
        format!("UAV {} (leader)", i + 1)
    } else {
        format!("UAV {}", i + 1)
    }
}

pub fn font(px: u32) -> TextStyle<'static> {
    (FONT, px).into_font().color(&INK)
}

/// Rough width of `text` at `px` (plotters' size: the SVG font size is px / 1.24), for
/// layout only; SVG viewers measure the real one.
pub fn text_width(text: &str, px: u32) -> u32 {
    (text.chars().count() as f64 * px as f64 / 1.24 * 0.6).ceil() as u32
}

/// How a legend entry shows its series.
#[derive(Clone, Copy, Debug)]
pub enum Swatch {
    Line(RGBColor),
    Dashed(RGBColor),
    Fill(RGBColor),
    Dot(RGBColor),
    Outline(RGBColor),
}

#[derive(Clone, Debug)]
pub struct LegendEntry {
    pub label: String,
    pub swatch: Swatch,
}

impl LegendEntry {
    pub fn new(label: impl Into<String>, swatch: Swatch) -> Self {
        Self {
            label: label.into(),
            swatch,
        }
    }
}

const SWATCH_W: i32 = 26;
const ROW_H: u32 = LEGEND_PX + 10;

/// Legends live in their own strip below the plot: they never hide data, and long ones wrap.
/// Entries share one column width so rows line up.
fn legend_layout(entries: &[LegendEntry], width: u32) -> (u32, u32, u32) {
    let widest = entries
        .iter()
        .map(|e| text_width(&e.label, LEGEND_PX))
        .max()
        .unwrap_or(0);
    let col_w = SWATCH_W as u32 + 8 + widest + 22;
    let cols = ((width.saturating_sub(40)) / col_w)
        .max(1)
        .min(entries.len().max(1) as u32);
    let rows = (entries.len() as u32).div_ceil(cols);
    (col_w, cols, rows)
}

pub fn legend_height(entries: &[LegendEntry], width: u32) -> u32 {
    if entries.is_empty() {
        return 0;
    }
    let (_, _, rows) = legend_layout(entries, width);
    rows * ROW_H + 12
}

pub fn draw_legend(area: &Area, entries: &[LegendEntry]) -> FigResult<()> {
    if entries.is_empty() {
        return Ok(());
    }
    let (w, _) = area.dim_in_pixel();
    let (col_w, cols, _) = legend_layout(entries, w);
    let x0 = ((w - cols * col_w) / 2) as i32;
    for (k, e) in entries.iter().enumerate() {
        let col = (k as u32 % cols) as i32;
        let row = (k as u32 / cols) as i32;
        let x = x0 + col * col_w as i32;
        let y = 6 + row * ROW_H as i32 + ROW_H as i32 / 2;
        match e.swatch {
            Swatch::Line(c) => area.draw(&Rectangle::new(
                [(x, y - 1), (x + SWATCH_W, y + 2)],
                c.filled(),
            ))?,
            Swatch::Dashed(c) => {
                for d in 0..3 {
                    let a = x + d * 10;
                    area.draw(&Rectangle::new([(a, y - 1), (a + 6, y + 1)], c.filled()))?;
                }
            }
            Swatch::Fill(c) => area.draw(&Rectangle::new(
                [(x, y - 6), (x + SWATCH_W, y + 6)],
                c.filled(),
            ))?,
            Swatch::Outline(c) => area.draw(&Rectangle::new(
                [(x + 4, y - 6), (x + SWATCH_W - 4, y + 6)],
                c.stroke_width(1),
            ))?,
            Swatch::Dot(c) => area.draw(&Circle::new((x + SWATCH_W / 2, y), 5, c.filled()))?,
        }
        area.draw_text(
            &e.label,
            &font(LEGEND_PX).pos(Pos::new(HPos::Left, VPos::Center)),
            (x + SWATCH_W + 8, y),
        )?;
    }
    Ok(())
}

/// Draws the figure title centred in the strip and returns the area below it.
pub fn title<'a>(root: &Area<'a>, text: &str) -> FigResult<Area<'a>> {
    let (top, rest) = root.split_vertically(TITLE_STRIP);
    let (w, _) = top.dim_in_pixel();
    top.draw_text(
        text,
        &(FONT, TITLE_PX)
            .into_font()
            .style(FontStyle::Bold)
            .color(&INK)
            .pos(Pos::new(HPos::Center, VPos::Center)),
        ((w / 2) as i32, (TITLE_STRIP / 2) as i32 + 2),
    )?;
    Ok(rest)
}

/// `lo..hi` widened by `frac` of its span on both sides (and made non-empty).
pub fn padded(lo: f64, hi: f64, frac: f64) -> Range<f64> {
    let (lo, hi) = if lo.is_finite() && hi.is_finite() {
        (lo, hi)
    } else {
        (0.0, 1.0)
    };
    let span = (hi - lo).abs().max(1e-6);
    (lo - frac * span)..(hi + frac * span)
}

/// Keeps the first and last point of every bucket and its extremes, in time order: the
/// drawn envelope is the data's, at a fraction of the points.
pub fn decimate(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    if points.len() <= 4 * MAX_BUCKETS {
        return points.to_vec();
    }
    let per = points.len().div_ceil(MAX_BUCKETS);
    let mut out = Vec::with_capacity(4 * MAX_BUCKETS + 1);
    for chunk in points.chunks(per) {
        let (imin, _) = chunk
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.1.total_cmp(&b.1.1))
            .unwrap();
        let (imax, _) = chunk
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.1.total_cmp(&b.1.1))
            .unwrap();
        let mut keep = [0, imin.min(imax), imin.max(imax), chunk.len() - 1];
        keep.sort_unstable();
        let mut last = usize::MAX;
        for k in keep {
            if k != last {
                out.push(chunk[k]);
                last = k;
            }
        }
    }
    out
}

/// Tick labels: whole numbers without a trailing ".0", others with as few decimals as the
/// tick spacing needs (at most three).
pub fn tick(v: &f64) -> String {
    if (v - v.round()).abs() < 1e-9 {
        return format!("{}", v.round() as i64);
    }
    let s = format!("{v:.3}");
    s.trim_end_matches('0').to_owned()
}

/// A line in the chart, dashed for references, decimated for long runs.
pub fn draw_line<X, Y>(
    chart: &mut ChartContext<'_, SVGBackend<'_>, Cartesian2d<X, Y>>,
    s: &Series,
) -> FigResult<()>
where
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    let style = s.color.stroke_width(s.width);
    if s.dashed {
        chart.draw_series(DashedLineSeries::new(
            s.points.iter().copied(),
            10,
            6,
            style,
        ))?;
    } else {
        chart.draw_series(LineSeries::new(decimate(&s.points), style))?;
    }
    Ok(())
}

/// A line of a time-series figure.
#[derive(Clone, Debug)]
pub struct Series {
    pub label: String,
    pub color: RGBColor,
    pub width: u32,
    pub dashed: bool,
    pub points: Vec<(f64, f64)>,
}

impl Series {
    pub fn line(
        label: impl Into<String>,
        color: RGBColor,
        width: u32,
        points: Vec<(f64, f64)>,
    ) -> Self {
        Self {
            label: label.into(),
            color,
            width,
            dashed: false,
            points,
        }
    }

    /// A horizontal reference line across `t`.
    pub fn reference(
        label: impl Into<String>,
        color: RGBColor,
        value: f64,
        t: &Range<f64>,
    ) -> Self {
        Self {
            label: label.into(),
            color,
            width: 2,
            dashed: true,
            points: vec![(t.start, value), (t.end, value)],
        }
    }
}

pub const FIGURE_W: u32 = 1000;
const CHART_H: u32 = 400;

/// A time-series figure: title, one chart with the series over `t`, the legend below.
pub struct TimeFigure<'s> {
    pub title: &'s str,
    pub y_desc: &'s str,
    pub t: Range<f64>,
    pub y: Range<f64>,
    pub series: Vec<Series>,
    /// Integer y ticks (counts).
    pub integer_y: bool,
}

impl TimeFigure<'_> {
    pub fn render(&self) -> FigResult<String> {
        let entries: Vec<LegendEntry> = self
            .series
            .iter()
            .filter(|s| !s.label.is_empty())
            .map(|s| {
                LegendEntry::new(
                    s.label.clone(),
                    if s.dashed {
                        Swatch::Dashed(s.color)
                    } else {
                        Swatch::Line(s.color)
                    },
                )
            })
            .collect();
        let legend_h = legend_height(&entries, FIGURE_W);
        let height = TITLE_STRIP + CHART_H + legend_h + 6;
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, (FIGURE_W, height)).into_drawing_area();
            root.fill(&WHITE)?;
            let body = title(&root, self.title)?;
            let (chart_area, legend_area) = body.split_vertically(CHART_H);
            let mut chart = ChartBuilder::on(&chart_area)
                .margin_left(12)
                .margin_right(28)
                .margin_top(8)
                .margin_bottom(4)
                .x_label_area_size(52)
                .y_label_area_size(78)
                .build_cartesian_2d(self.t.clone(), self.y.clone())?;
            chart.plotting_area().fill(&PLOT_BG)?;
            let int_fmt = |v: &f64| {
                if (v - v.round()).abs() < 1e-9 {
                    format!("{}", v.round() as i64)
                } else {
                    String::new()
                }
            };
            let mut mesh = chart.configure_mesh();
            mesh.x_desc("time (s)")
                .x_label_formatter(&tick)
                .y_label_formatter(&tick)
                .y_desc(self.y_desc)
                .label_style(font(TICK_PX))
                .axis_desc_style(font(LABEL_PX))
                .bold_line_style(GRID.stroke_width(1))
                .light_line_style(TRANSPARENT)
                .x_labels(12)
                .y_labels(8);
            if self.integer_y {
                mesh.y_label_formatter(&int_fmt);
            }
            mesh.draw()?;
            for s in &self.series {
                draw_line(&mut chart, s)?;
            }
            draw_legend(&legend_area, &entries)?;
            root.present()?;
        }
        Ok(svg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_the_ends_and_the_extremes() {
        let pts: Vec<(f64, f64)> = (0..20_000)
            .map(|k| (k as f64, ((k * 7919) % 1000) as f64))
            .collect();
        let d = decimate(&pts);
        assert!(d.len() < pts.len() / 2);
        assert_eq!(d.first(), pts.first());
        assert_eq!(d.last(), pts.last());
        let max = |v: &[(f64, f64)]| v.iter().map(|p| p.1).fold(f64::MIN, f64::max);
        let min = |v: &[(f64, f64)]| v.iter().map(|p| p.1).fold(f64::MAX, f64::min);
        assert_eq!(max(&d), max(&pts));
        assert_eq!(min(&d), min(&pts));
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0), "time order is kept");
    }

    #[test]
    fn ticks_drop_noise_and_trailing_zeros() {
        assert_eq!(tick(&20.0), "20");
        assert_eq!(tick(&-4.0), "-4");
        assert_eq!(tick(&0.5), "0.5");
        assert_eq!(tick(&0.25), "0.25");
        assert_eq!(tick(&(0.1 + 0.2)), "0.3");
    }

    #[test]
    fn palettes_are_distinct() {
        for count in [3, 5, 10, 21] {
            let cs: Vec<RGBColor> = (0..count).map(|k| palette(k, count)).collect();
            for a in 0..count {
                for b in a + 1..count {
                    assert_ne!(cs[a], cs[b], "colours {a} and {b} of {count}");
                }
            }
        }
    }
}
