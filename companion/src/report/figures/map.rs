//! The map is a layout problem of its own: one metric scale, close-ups, labels that dodge.

use super::extent;
use crate::report::data::RunData;
use crate::report::moments::Moment;
use crate::report::plot::*;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use proto::vshape::leader_index;
use proto::{Obstacle, Vec2, v2};

const OBSTACLE_FILL: RGBColor = RGBColor(0xC4, 0xC4, 0xC4);
const OBSTACLE_EDGE: RGBColor = RGBColor(0x80, 0x80, 0x80);
const MAP_W: u32 = 1600;
/// The tallest the map's plotting area may get; a tall world narrows the map instead.
const MAP_MAX_PLOT_H: u32 = 700;
/// Trajectories keep at most this many points per UAV (a stride, not an envelope: paths are
/// smooth at this scale).
const MAX_PATH_POINTS: usize = 3000;
/// Close-ups in one row of the map figure (one per key moment).
const PANELS_PER_ROW: usize = 6;
/// Seconds of trail drawn behind each UAV in the close-up panels.
const TRAIL_S: f64 = 2.0;

fn obstacle_outline(o: &Obstacle) -> Vec<Vec2> {
    match o {
        Obstacle::Polygon(p) => p.vertices().to_vec(),
        Obstacle::Circle { center, radius } => (0..72)
            .map(|k| {
                let a = k as f64 / 72.0 * std::f64::consts::TAU;
                center + v2(a.cos(), a.sin()) * *radius
            })
            .collect(),
    }
}

/// Sutherland-Hodgman against an axis-aligned box: the close-ups show only their window.
fn clip_to_box(poly: &[Vec2], lo: Vec2, hi: Vec2) -> Vec<Vec2> {
    let mut out = poly.to_vec();
    let planes: [(usize, f64, bool); 4] = [
        (0, lo.x, true),
        (0, hi.x, false),
        (1, lo.y, true),
        (1, hi.y, false),
    ];
    for (axis, bound, keep_above) in planes {
        if out.is_empty() {
            break;
        }
        let inside = |p: &Vec2| {
            if keep_above {
                p[axis] >= bound
            } else {
                p[axis] <= bound
            }
        };
        let input = std::mem::take(&mut out);
        for k in 0..input.len() {
            let a = input[k];
            let b = input[(k + 1) % input.len()];
            let (ia, ib) = (inside(&a), inside(&b));
            if ia {
                out.push(a);
            }
            if ia != ib {
                let s = (bound - a[axis]) / (b[axis] - a[axis]);
                out.push(a + (b - a) * s);
            }
        }
    }
    out
}

/// The map's view: the scenario's plot area, grown to hold every sample.
fn map_view(run: &RunData) -> (Vec2, Vec2) {
    let sc = &run.scenario;
    let (mut lo, mut hi) = match sc.world.bounds {
        Some(b) => b,
        None => {
            let pts = sc
                .world
                .obstacles
                .iter()
                .flat_map(obstacle_outline)
                .chain([sc.goal, sc.start_center]);
            let (x0, x1) = extent(pts.clone().map(|p| p.x));
            let (y0, y1) = extent(pts.map(|p| p.y));
            (v2(x0 - 1.0, y0 - 1.0), v2(x1 + 1.0, y1 + 1.0))
        }
    };
    for p in (0..run.positions.len())
        .flat_map(|k| run.formation(k))
        .map(|(_, p)| p)
        .filter(|p| p.x.is_finite() && p.y.is_finite())
    {
        if p.x < lo.x || p.y < lo.y || p.x > hi.x || p.y > hi.y {
            lo = v2(lo.x.min(p.x - 0.3), lo.y.min(p.y - 0.3));
            hi = v2(hi.x.max(p.x + 0.3), hi.y.max(p.y + 0.3));
        }
    }
    (lo, hi)
}

type PixelBox = (i32, i32, i32, i32);

fn overlaps(a: PixelBox, b: PixelBox) -> bool {
    a.0 < b.2 && b.0 < a.2 && a.1 < b.3 && b.1 < a.3
}

/// Puts each label next to its anchor (a formation, the goal) where it hits no earlier label
/// and, if it can, no other anchor: rings of candidates above, below and sideways, nearest
/// first.
fn place_labels(
    anchors: &[PixelBox],
    labels: &[String],
    plot: PixelBox,
    px: u32,
) -> Vec<(i32, i32)> {
    let mut taken: Vec<PixelBox> = Vec::new();
    let h = px as i32 + 6;
    let mut out = Vec::new();
    for (k, (f, label)) in anchors.iter().zip(labels).enumerate() {
        let w = text_width(label, px) as i32 + 10;
        let cx = (f.0 + f.2) / 2;
        let cy = (f.1 + f.3) / 2;
        let mut candidates = Vec::new();
        for ring in 0..4 {
            let up = f.1 - 4 - h / 2 - ring * (h + 2);
            let down = f.3 + 4 + h / 2 + ring * (h + 2);
            for dx in [0, -w / 2, w / 2, -w, w] {
                candidates.push((cx + dx, up));
                candidates.push((cx + dx, down));
            }
            candidates.push((f.0 - 4 - w / 2 - ring * w, cy));
            candidates.push((f.2 + 4 + w / 2 + ring * w, cy));
        }
        let boxed = |(x, y): (i32, i32)| (x - w / 2, y - h / 2, x + w / 2, y + h / 2);
        let free = |c: (i32, i32), spare_anchors: bool| {
            let b = boxed(c);
            b.0 >= plot.0
                && b.1 >= plot.1
                && b.2 <= plot.2
                && b.3 <= plot.3
                && !taken.iter().any(|t| overlaps(*t, b))
                && !overlaps(*f, b)
                && (!spare_anchors
                    || !anchors
                        .iter()
                        .enumerate()
                        .any(|(j, g)| j != k && overlaps(*g, b)))
        };
        let pick = candidates
            .iter()
            .copied()
            .find(|&c| free(c, true))
            .or_else(|| candidates.iter().copied().find(|&c| free(c, false)))
            .unwrap_or(candidates[0]);
        taken.push(boxed(pick));
        out.push(pick);
    }
    out
}

/// The UAVs recorded at `sample`: their slots, and positions as chart points.
fn formation_points(run: &RunData, sample: usize) -> (Vec<usize>, Vec<(f64, f64)>) {
    run.formation(sample)
        .into_iter()
        .map(|(i, p)| (i, (p.x, p.y)))
        .unzip()
}

/// Trajectories over the map, the formation at the key moments with their step, and a row
/// of close-ups of those formations at a common scale.
pub fn trajectories(run: &RunData, moments: &[Moment]) -> FigResult<String> {
    let sc = &run.scenario;
    let n = run.n;
    let reached = run.reached_goal();
    let (lo, hi) = map_view(run);
    let (xr, yr) = (hi.x - lo.x, hi.y - lo.y);
    let (ml, mr, mt, mb, yl, xl) = (12u32, 28u32, 10u32, 4u32, 62u32, 52u32);
    let max_w = (MAP_W - ml - mr - yl) as f64;
    // Metres are square: one scale for both axes.
    let scale = (max_w / xr).min(MAP_MAX_PLOT_H as f64 / yr);
    let plot_w = (xr * scale).round() as u32;
    let plot_h = (yr * scale).round() as u32;
    let side_pad = (MAP_W - ml - mr - yl - plot_w) / 2;
    let map_h = mt + plot_h + xl + mb;

    let mut entries: Vec<LegendEntry> = (0..n)
        .map(|i| LegendEntry::new(uav_name(i, n), Swatch::Line(uav_color(i, n))))
        .collect();
    entries.push(LegendEntry::new("obstacle", Swatch::Fill(OBSTACLE_FILL)));
    entries.push(LegendEntry::new("start area", Swatch::Outline(INK)));
    entries.push(LegendEntry::new("goal", Swatch::Dot(INK)));
    entries.push(LegendEntry::new(
        "formation at a key moment (step)",
        Swatch::Line(INK),
    ));
    entries.push(LegendEntry::new(
        format!("close-ups: one scale, last {TRAIL_S} s of each path"),
        Swatch::Line(RGBColor(0xB0, 0xB0, 0xB0)),
    ));
    let legend_h = legend_height(&entries, MAP_W);

    // Six close-ups fit a row; fewer keep the same size, centred.
    let cols = moments.len().clamp(1, PANELS_PER_ROW) as u32;
    let rows = (moments.len() as u32).div_ceil(cols);
    let panel_w = MAP_W / PANELS_PER_ROW as u32;
    let (p_yl, p_xl, p_ml, p_mr, p_title) = (58u32, 46u32, 8u32, 14u32, 46u32);
    let side = panel_w - p_yl - p_ml - p_mr;
    let panel_h = p_title + side + p_xl + 8;
    let height = TITLE_STRIP + map_h + legend_h + rows * panel_h + 8;

    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (MAP_W, height)).into_drawing_area();
        root.fill(&WHITE)?;
        let body = title(
            &root,
            &format!("Trajectories of the {n} UAVs ({})", sc.name),
        )?;
        let (map_area, rest) = body.split_vertically(map_h);
        let (legend_area, panels_area) = rest.split_vertically(legend_h);
        let map_area = map_area.margin(0, 0, side_pad, side_pad);
        let mut chart = ChartBuilder::on(&map_area)
            .margin_left(ml)
            .margin_right(mr)
            .margin_top(mt)
            .margin_bottom(mb)
            .x_label_area_size(xl)
            .y_label_area_size(yl)
            .build_cartesian_2d(lo.x..hi.x, lo.y..hi.y)?;
        chart.plotting_area().fill(&PLOT_BG)?;
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .label_style(font(TICK_PX))
            .axis_desc_style(font(LABEL_PX))
            .bold_line_style(GRID.stroke_width(1))
            .light_line_style(TRANSPARENT)
            .x_labels(24)
            .y_labels(8)
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .draw()?;
        for o in &sc.world.obstacles {
            let outline: Vec<(f64, f64)> = obstacle_outline(o).iter().map(|p| (p.x, p.y)).collect();
            chart.draw_series(std::iter::once(Polygon::new(
                outline.clone(),
                OBSTACLE_FILL.filled(),
            )))?;
            let mut closed = outline;
            closed.push(closed[0]);
            chart.draw_series(std::iter::once(PathElement::new(
                closed,
                OBSTACLE_EDGE.stroke_width(1),
            )))?;
        }
        // Start area (the square the start positions are drawn from) and goal.
        let (c, s) = (sc.start_center, sc.start_spread);
        chart.draw_series(std::iter::once(Rectangle::new(
            [(c.x - s, c.y - s), (c.x + s, c.y + s)],
            INK.stroke_width(1),
        )))?;
        chart.draw_series(std::iter::once(Circle::new(
            (sc.goal.x, sc.goal.y),
            6,
            INK.filled(),
        )))?;
        let plot_px = {
            let (x0, y0) = chart.backend_coord(&(lo.x, hi.y));
            let (x1, y1) = chart.backend_coord(&(hi.x, lo.y));
            (x0, y0, x1, y1)
        };
        let small = font(15);
        let start_label = chart.backend_coord(&(c.x, c.y - s));
        root.draw_text(
            "start area",
            &small.pos(Pos::new(HPos::Center, VPos::Top)),
            (start_label.0, start_label.1 + 3),
        )?;
        let goal_px = chart.backend_coord(&(sc.goal.x, sc.goal.y));

        let stride = run.positions.len().div_ceil(MAX_PATH_POINTS).max(1);
        for i in 0..n {
            let recorded: Vec<usize> = (0..run.positions.len())
                .filter(|&k| run.present[k][i])
                .collect();
            let mut path: Vec<(f64, f64)> = recorded
                .iter()
                .step_by(stride)
                .map(|&k| (run.positions[k][i].x, run.positions[k][i].y))
                .collect();
            if let Some(&k) = recorded.last() {
                path.push((run.positions[k][i].x, run.positions[k][i].y));
            }
            chart.draw_series(LineSeries::new(path, uav_color(i, n).stroke_width(2)))?;
        }
        let mut boxes = Vec::new();
        let mut labels = Vec::new();
        for m in moments {
            let (ids, pts) = formation_points(run, m.sample);
            chart.draw_series(std::iter::once(PathElement::new(
                pts.clone(),
                INK.stroke_width(1),
            )))?;
            for (&i, p) in ids.iter().zip(&pts) {
                chart.draw_series(std::iter::once(Circle::new(
                    *p,
                    4,
                    uav_color(i, n).filled(),
                )))?;
                chart.draw_series(std::iter::once(Circle::new(*p, 4, INK.stroke_width(1))))?;
            }
            let px: Vec<(i32, i32)> = pts.iter().map(|p| chart.backend_coord(p)).collect();
            let b = px
                .iter()
                .fold((i32::MAX, i32::MAX, i32::MIN, i32::MIN), |b, p| {
                    (
                        b.0.min(p.0 - 5),
                        b.1.min(p.1 - 5),
                        b.2.max(p.0 + 5),
                        b.3.max(p.1 + 5),
                    )
                });
            boxes.push(b);
            labels.push(format!("step {}", m.step));
        }
        boxes.push((goal_px.0 - 7, goal_px.1 - 7, goal_px.0 + 7, goal_px.1 + 7));
        labels.push("goal".to_owned());
        let label_px = 15;
        for (pos, label) in place_labels(&boxes, &labels, plot_px, label_px)
            .into_iter()
            .zip(&labels)
        {
            let w = text_width(label, label_px) as i32 + 10;
            let h = label_px as i32 + 6;
            root.draw(&Rectangle::new(
                [
                    (pos.0 - w / 2, pos.1 - h / 2),
                    (pos.0 + w / 2, pos.1 + h / 2),
                ],
                WHITE.mix(0.85).filled(),
            ))?;
            root.draw_text(
                label,
                &font(label_px).pos(Pos::new(HPos::Center, VPos::Center)),
                pos,
            )?;
        }
        draw_legend(&legend_area, &entries)?;

        // Close-ups, all at one scale so shapes compare.
        let boxes: Vec<(Vec2, Vec2)> = moments
            .iter()
            .map(|m| {
                let p = run.formation(m.sample);
                let (x0, x1) = extent(p.iter().map(|q| q.1.x));
                let (y0, y1) = extent(p.iter().map(|q| q.1.y));
                (v2(x0, y0), v2(x1, y1))
            })
            .collect();
        let span = boxes
            .iter()
            .map(|(a, b)| (b.x - a.x).max(b.y - a.y))
            .fold(0.0, f64::max)
            .max(1.5 * sc.params.d)
            + 1.2;
        let row_pad = (MAP_W - cols * panel_w) / 2;
        let panels_area = panels_area.margin(0, 0, row_pad, row_pad);
        let panels = panels_area.split_evenly((rows as usize, cols as usize));
        for ((m, (a, b)), area) in moments.iter().zip(&boxes).zip(&panels) {
            let centre = (a + b) / 2.0;
            let half = v2(span / 2.0, span / 2.0);
            let (wlo, whi) = (centre - half, centre + half);
            let (head, plot_area) = area.split_vertically(p_title);
            let (hw, _) = head.dim_in_pixel();
            head.draw_text(
                m.kind.label(reached),
                &(FONT, 18)
                    .into_font()
                    .style(FontStyle::Bold)
                    .color(&INK)
                    .pos(Pos::new(HPos::Center, VPos::Bottom)),
                ((hw / 2) as i32, 22),
            )?;
            head.draw_text(
                &format!("step {} · t = {:.2} s", m.step, m.t),
                &font(15).pos(Pos::new(HPos::Center, VPos::Bottom)),
                ((hw / 2) as i32, 42),
            )?;
            let mut c = ChartBuilder::on(&plot_area)
                .margin_left(p_ml)
                .margin_right(p_mr)
                .margin_top(0)
                .margin_bottom(8)
                .x_label_area_size(p_xl)
                .y_label_area_size(p_yl)
                .build_cartesian_2d(wlo.x..whi.x, wlo.y..whi.y)?;
            c.plotting_area().fill(&PLOT_BG)?;
            c.configure_mesh()
                .x_desc("x (m)")
                .y_desc("y (m)")
                .axis_desc_style(font(14))
                .label_style(font(14))
                .bold_line_style(GRID.stroke_width(1))
                .light_line_style(TRANSPARENT)
                .x_labels(4)
                .y_labels(4)
                .x_label_formatter(&|v| format!("{v:.1}"))
                .y_label_formatter(&|v| format!("{v:.1}"))
                .draw()?;
            for o in &sc.world.obstacles {
                let clipped = clip_to_box(&obstacle_outline(o), wlo, whi);
                if clipped.len() >= 3 {
                    let pts: Vec<(f64, f64)> = clipped.iter().map(|p| (p.x, p.y)).collect();
                    c.draw_series(std::iter::once(Polygon::new(pts, OBSTACLE_FILL.filled())))?;
                }
            }
            let trail_from = run
                .metrics
                .partition_point(|r| r.t < m.t - TRAIL_S)
                .min(m.sample);
            for i in 0..n {
                let trail: Vec<(f64, f64)> = (trail_from..=m.sample)
                    .filter_map(|k| run.at(k, i))
                    .filter(|p| p.x >= wlo.x && p.x <= whi.x && p.y >= wlo.y && p.y <= whi.y)
                    .map(|p| (p.x, p.y))
                    .collect();
                if trail.len() >= 2 {
                    c.draw_series(std::iter::once(PathElement::new(
                        trail,
                        uav_color(i, n).mix(0.6).stroke_width(1),
                    )))?;
                }
            }
            let (ids, pts) = formation_points(run, m.sample);
            c.draw_series(std::iter::once(PathElement::new(
                pts.clone(),
                INK.stroke_width(1),
            )))?;
            let l = ids.get(leader_index(ids.len())).copied();
            for (&i, p) in ids.iter().zip(&pts) {
                let r = if Some(i) == l { 7 } else { 6 };
                c.draw_series(std::iter::once(Circle::new(
                    *p,
                    r,
                    uav_color(i, n).filled(),
                )))?;
                c.draw_series(std::iter::once(Circle::new(*p, r, INK.stroke_width(1))))?;
            }
        }
        root.present()?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clipping_keeps_the_part_inside_the_box() {
        let square = [v2(0.0, 0.0), v2(2.0, 0.0), v2(2.0, 2.0), v2(0.0, 2.0)];
        let c = clip_to_box(&square, v2(1.0, 1.0), v2(3.0, 3.0));
        let (x0, x1) = extent(c.iter().map(|p| p.x));
        let (y0, y1) = extent(c.iter().map(|p| p.y));
        assert_eq!((x0, x1, y0, y1), (1.0, 2.0, 1.0, 2.0));
        assert!(clip_to_box(&square, v2(5.0, 5.0), v2(6.0, 6.0)).is_empty());
    }

    #[test]
    fn labels_do_not_overlap_each_other() {
        // Three formations side by side, closer than a label is wide.
        let f = [
            (100, 100, 120, 120),
            (130, 100, 150, 120),
            (160, 100, 180, 120),
        ];
        let labels: Vec<String> = ["step 0", "step 100", "step 200"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let pos = place_labels(&f, &labels, (0, 0, 400, 300), 13);
        let boxes: Vec<PixelBox> = pos
            .iter()
            .zip(&labels)
            .map(|(p, l)| {
                let w = text_width(l, 13) as i32 + 10;
                (p.0 - w / 2, p.1 - 9, p.0 + w / 2, p.1 + 9)
            })
            .collect();
        for a in 0..3 {
            for b in a + 1..3 {
                assert!(!overlaps(boxes[a], boxes[b]), "{a} {b}: {boxes:?}");
            }
            for (j, g) in f.iter().enumerate() {
                assert!(!overlaps(boxes[a], *g), "label {a} on formation {j}");
            }
        }
    }
}
