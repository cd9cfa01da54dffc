//! The report of real runs: every figure is written, is SVG an XML parser and an SVG renderer
//! accept, has one series per UAV (or pair) where it should, keeps metres square on the map,
//! and its axes span the data.

use companion::report::{FIGURES, INDEX_HTML, ReportError, SCENARIO_TOML, write_report};
use companion::simulate::simulate_to_dir;
use integration_tests::repo_path;
use integration_tests::scratch::Scratch;
use proto::Scenario;
use std::collections::BTreeSet;
use std::path::Path;
use std::sync::OnceLock;

/// Pixels of slack for integer pixel coordinates and stroke widths.
const SLACK: f64 = 2.0;

/// A test's own directory (by process and name, removed when the test passes): tests that
/// ran in separate processes (nextest) once shared a directory and rewrote it under each other.
fn fresh_dir(name: &str) -> Scratch {
    Scratch::new("report", name)
}

struct Run {
    dir: Scratch,
    scenario: Scenario,
    /// positions[k][i] as in trajectory.csv.
    positions: Vec<Vec<(f64, f64)>>,
    times: Vec<f64>,
}

fn run_and_report(config: &str, seed: u64, name: &str) -> Run {
    let scenario = Scenario::load(&repo_path(config)).unwrap_or_else(|e| panic!("{e}"));
    let dir = fresh_dir(name);
    simulate_to_dir(&scenario, seed, &dir, || 0.0).unwrap();
    write_report(&dir).unwrap_or_else(|e| panic!("{e}"));
    let text = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    let mut positions: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut times = Vec::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let uav: usize = f[2].parse().unwrap();
        if uav == 0 {
            positions.push(Vec::new());
            times.push(f[1].parse().unwrap());
        }
        positions
            .last_mut()
            .unwrap()
            .push((f[3].parse().unwrap(), f[4].parse().unwrap()));
    }
    Run {
        dir,
        scenario,
        positions,
        times,
    }
}

/// Each test runs its own: a run and its report take a few tens of milliseconds.
fn five_uavs(test: &str) -> Run {
    run_and_report("configs/narrow-passage.toml", 3, &format!("{test}-n5"))
}

fn three_uavs(test: &str) -> Run {
    run_and_report("configs/table/scenario-1.toml", 2, &format!("{test}-n3"))
}

#[derive(Clone, Copy, Debug)]
struct Rect {
    x: f64,
    y: f64,
    w: f64,
    h: f64,
}

impl Rect {
    fn holds(&self, (x, y): (f64, f64)) -> bool {
        x >= self.x - SLACK
            && x <= self.x + self.w + SLACK
            && y >= self.y - SLACK
            && y <= self.y + self.h + SLACK
    }
}

struct Polyline {
    stroke: String,
    points: Vec<(f64, f64)>,
}

/// The parts of a figure the checks need, read with an XML parser.
struct Figure {
    plots: Vec<Rect>,
    polylines: Vec<Polyline>,
    rects: Vec<(Rect, String)>,
    texts: Vec<String>,
}

fn num(n: roxmltree::Node, attr: &str) -> f64 {
    n.attribute(attr)
        .unwrap_or_else(|| panic!("<{}> without {attr}", n.tag_name().name()))
        .parse()
        .unwrap()
}

fn read_figure(path: &Path) -> Figure {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let doc = roxmltree::Document::parse(&text)
        .unwrap_or_else(|e| panic!("{} is not XML: {e}", path.display()));
    let root = doc.root_element();
    assert_eq!(root.tag_name().name(), "svg", "{}", path.display());
    assert!(num(root, "width") > 0.0 && num(root, "height") > 0.0);
    let mut fig = Figure {
        plots: Vec::new(),
        polylines: Vec::new(),
        rects: Vec::new(),
        texts: Vec::new(),
    };
    for n in root.descendants().filter(|n| n.is_element()) {
        match n.tag_name().name() {
            "rect" => {
                let r = Rect {
                    x: num(n, "x"),
                    y: num(n, "y"),
                    w: num(n, "width"),
                    h: num(n, "height"),
                };
                let fill = n.attribute("fill").unwrap_or("").to_owned();
                // The plotting areas have their own background colour.
                if fill == "#FAFAFA" {
                    fig.plots.push(r);
                }
                fig.rects.push((r, fill));
            }
            "polyline" => {
                let points = n
                    .attribute("points")
                    .unwrap()
                    .split_whitespace()
                    .map(|p| {
                        let (x, y) = p.split_once(',').unwrap();
                        (x.parse().unwrap(), y.parse().unwrap())
                    })
                    .collect();
                fig.polylines.push(Polyline {
                    stroke: n.attribute("stroke").unwrap_or("").to_owned(),
                    points,
                });
            }
            "text" => fig.texts.push(n.text().unwrap_or("").trim().to_owned()),
            _ => {}
        }
    }
    fig
}

/// Renders the SVG as a viewer would and counts the pixels that are not white.
fn inked_pixels(path: &Path) -> usize {
    use resvg::{tiny_skia, usvg};
    static OPT: OnceLock<usvg::Options> = OnceLock::new();
    let opt = OPT.get_or_init(|| {
        let mut o = usvg::Options::default();
        o.fontdb_mut().load_system_fonts();
        o
    });
    let text = std::fs::read_to_string(path).unwrap();
    let tree =
        usvg::Tree::from_str(&text, opt).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let size = tree.size().to_int_size();
    let mut pixmap = tiny_skia::Pixmap::new(size.width(), size.height()).unwrap();
    pixmap.fill(tiny_skia::Color::WHITE);
    resvg::render(&tree, tiny_skia::Transform::default(), &mut pixmap.as_mut());
    pixmap
        .pixels()
        .iter()
        .filter(|p| (p.red(), p.green(), p.blue()) != (255, 255, 255))
        .count()
}

/// Data series: the long polylines (reference lines are dashed, made of two-point pieces).
fn series(fig: &Figure) -> Vec<&Polyline> {
    fig.polylines
        .iter()
        .filter(|p| p.points.len() >= 20)
        .collect()
}

fn biggest(rects: &[Rect]) -> Rect {
    *rects
        .iter()
        .max_by(|a, b| (a.w * a.h).total_cmp(&(b.w * b.h)))
        .expect("a plotting area")
}

#[test]
fn every_figure_is_written_parses_renders_and_is_listed_in_the_index() {
    for run in &[five_uavs("figures"), three_uavs("figures")] {
        let index = std::fs::read_to_string(run.dir.join(INDEX_HTML)).unwrap();
        for (file, _) in FIGURES {
            let path = run.dir.join(file);
            let fig = read_figure(&path);
            assert!(!fig.plots.is_empty(), "{file} has no plotting area");
            assert!(
                fig.texts.iter().any(|t| t.len() > 10),
                "{file} has no title"
            );
            assert!(
                inked_pixels(&path) > 10_000,
                "{file} renders (nearly) blank"
            );
            assert!(
                index.contains(&format!("src=\"{file}\"")),
                "index.html lacks {file}"
            );
        }
        // The page loads nothing from elsewhere, so it opens offline.
        assert!(!index.contains("http://") && !index.contains("https://"));
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(run.dir.join("summary.json")).unwrap())
                .unwrap();
        // In summary.json's order, which starts with what identifies the run.
        let at = |k: &str| index.find(&format!("<code>{k}</code>")).unwrap();
        assert!(
            at("scenario") < at("seed")
                && at("seed") < at("steps")
                && at("steps") < at("wall_time_s")
        );
        for (k, v) in summary.as_object().unwrap() {
            assert!(
                index.contains(&format!("<code>{k}</code>")),
                "index.html lacks summary key {k}"
            );
            if let Some(steps) = v.as_u64() {
                assert!(
                    index.contains(&steps.to_string()),
                    "index.html lacks {k} = {steps}"
                );
            }
        }
    }
}

#[test]
fn the_map_has_one_path_per_uav_square_metres_and_spans_the_data() {
    for run in &[five_uavs("map"), three_uavs("map")] {
        let n = run.scenario.n;
        let fig = read_figure(&run.dir.join("trajectories.svg"));
        let map = biggest(&fig.plots);
        let (lo, hi) = run
            .scenario
            .world
            .bounds
            .expect("the narrow passage has a plot area");
        // Metres are square: the plotting area has the world's aspect ratio.
        let aspect = (map.w / map.h) / ((hi.x - lo.x) / (hi.y - lo.y));
        assert!(
            (aspect - 1.0).abs() < 0.02,
            "map aspect off by {aspect}: {map:?}"
        );

        // The long polylines on the map (the close-ups below it draw short trails).
        let paths: Vec<&Polyline> = series(&fig)
            .into_iter()
            .filter(|p| p.points.iter().all(|&q| map.holds(q)))
            .collect();
        assert_eq!(paths.len(), n, "one trajectory per UAV");
        let colours: BTreeSet<&str> = paths.iter().map(|p| p.stroke.as_str()).collect();
        assert_eq!(colours.len(), n, "one colour per UAV");
        // Each path starts where its UAV started, mapped through the map's axes.
        let to_px = |(x, y): (f64, f64)| {
            (
                map.x + (x - lo.x) / (hi.x - lo.x) * map.w,
                map.y + (hi.y - y) / (hi.y - lo.y) * map.h,
            )
        };
        for (i, start) in run.positions[0].iter().enumerate() {
            let want = to_px(*start);
            let hit = paths.iter().any(|p| {
                let (x, y) = p.points[0];
                (x - want.0).abs() <= SLACK && (y - want.1).abs() <= SLACK
            });
            assert!(
                hit,
                "no path starts at UAV {i}'s start {start:?} = {want:?}"
            );
        }
        for p in &paths {
            assert!(
                p.points.iter().all(|&q| map.holds(q)),
                "a trajectory leaves the map"
            );
        }
        // The formation is drawn at the key moments, each labelled with its step.
        let steps: Vec<&String> = fig
            .texts
            .iter()
            .filter(|t| t.starts_with("step "))
            .collect();
        assert!(steps.len() >= 3, "key moments: {steps:?}");
        let last_step = run.positions.len() - 1;
        assert!(
            steps.iter().any(|t| **t == format!("step {last_step}")),
            "{steps:?}"
        );
        assert!(fig.texts.iter().any(|t| t == "x (m)") && fig.texts.iter().any(|t| t == "y (m)"));
    }
}

/// The time axis is the run's [t0, t_end], the value axis holds every sample, and the data
/// fill a good part of the height (not squashed against an edge).
fn assert_spans(fig: &Figure, file: &str, run: &Run) {
    let plot = biggest(&fig.plots);
    let lines = series(fig);
    assert!(!lines.is_empty(), "{file}: no series");
    let xs = lines.iter().flat_map(|l| l.points.iter().map(|p| p.0));
    let (x0, x1) = xs.fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x), b.max(x)));
    assert!(
        (x0 - plot.x).abs() <= SLACK,
        "{file}: data start at {x0}, axis at {}",
        plot.x
    );
    assert!(
        (x1 - (plot.x + plot.w)).abs() <= SLACK,
        "{file}: data end at {x1}, axis at {}",
        plot.x + plot.w
    );
    for l in &lines {
        assert!(
            l.points.iter().all(|&q| plot.holds(q)),
            "{file}: a series leaves its axes"
        );
    }
    let ys = lines.iter().flat_map(|l| l.points.iter().map(|p| p.1));
    let (y0, y1) = ys.fold((f64::MAX, f64::MIN), |(a, b), y| (a.min(y), b.max(y)));
    assert!(
        y1 - y0 >= 0.3 * plot.h,
        "{file}: the data use {} of {} px",
        y1 - y0,
        plot.h
    );
    assert!(
        fig.texts.iter().any(|t| t == "time (s)"),
        "{file}: time axis without unit"
    );
    assert!(run.times.len() > 100);
}

#[test]
fn time_series_span_their_axes_and_draw_every_pair() {
    for run in &[five_uavs("series"), three_uavs("series")] {
        let n = run.scenario.n;
        for file in [
            "pair_distances.svg",
            "formation_error.svg",
            "consecutive_distance.svg",
            "order.svg",
        ] {
            let fig = read_figure(&run.dir.join(file));
            assert_spans(&fig, file, run);
        }
        let pairs = read_figure(&run.dir.join("pair_distances.svg"));
        let lines = series(&pairs);
        assert_eq!(lines.len(), n * (n - 1) / 2, "one series per pair");
        let colours: BTreeSet<&str> = lines.iter().map(|p| p.stroke.as_str()).collect();
        assert_eq!(colours.len(), lines.len(), "one colour per pair");
        assert!(
            pairs.texts.iter().any(|t| t.starts_with("r_a = 0.30 m")),
            "the r_a line is named"
        );
        // Distances are drawn to scale from 0 m at the bottom of the axis: the highest drawn
        // point is the largest pair distance of the run, so the lowest must be the smallest.
        let plot = biggest(&pairs.plots);
        let distances: Vec<f64> = run
            .positions
            .iter()
            .flat_map(|p| {
                (0..n).flat_map(move |i| {
                    (i + 1..n).map(move |j| {
                        ((p[i].0 - p[j].0).powi(2) + (p[i].1 - p[j].1).powi(2)).sqrt()
                    })
                })
            })
            .collect();
        let min_d = distances.iter().copied().fold(f64::MAX, f64::min);
        let max_d = distances.iter().copied().fold(f64::MIN, f64::max);
        let ys = || lines.iter().flat_map(|l| l.points.iter().map(|p| p.1));
        let bottom = plot.y + plot.h;
        let px_per_m = (bottom - ys().fold(f64::MAX, f64::min)) / max_d;
        let lowest_m = (bottom - ys().fold(f64::MIN, f64::max)) / px_per_m;
        assert!(
            (lowest_m - min_d).abs() < 0.02,
            "lowest drawn {lowest_m} m, data {min_d} m"
        );

        let consecutive = read_figure(&run.dir.join("consecutive_distance.svg"));
        assert!(
            consecutive.texts.iter().any(|t| t.starts_with("d = ")),
            "the d line is named"
        );
    }
}

#[test]
fn reconfiguration_has_a_count_and_a_lane_per_uav() {
    for run in &[five_uavs("reconf"), three_uavs("reconf")] {
        let n = run.scenario.n;
        let fig = read_figure(&run.dir.join("reconfiguration.svg"));
        assert_eq!(fig.plots.len(), 2, "count and lanes");
        let count = series(&fig);
        assert_eq!(count.len(), 1, "one count series");
        assert_spans(&fig, "reconfiguration.svg", run);
        // Lanes: bars in UAV colours inside the lower plotting area.
        let lanes = fig
            .plots
            .iter()
            .copied()
            .max_by(|a, b| a.y.total_cmp(&b.y))
            .unwrap();
        let bar_colours: BTreeSet<&str> = fig
            .rects
            .iter()
            .filter(|(r, fill)| {
                fill != "#FAFAFA"
                    && fill != "#FFFFFF"
                    && lanes.holds((r.x, r.y))
                    && r.h < lanes.h / 2.0
            })
            .map(|(_, fill)| fill.as_str())
            .collect();
        let text = std::fs::read_to_string(run.dir.join("trajectory.csv")).unwrap();
        let reconfiguring: BTreeSet<&str> = text
            .lines()
            .skip(1)
            .filter(|l| l.rsplit(',').next().unwrap().contains('r'))
            .map(|l| l.split(',').nth(2).unwrap())
            .collect();
        assert!(!reconfiguring.is_empty());
        assert_eq!(
            bar_colours.len(),
            reconfiguring.len(),
            "one lane colour per reconfiguring UAV"
        );
        for i in 1..=n {
            assert!(
                fig.texts.iter().any(|t| *t == format!("UAV {i}")),
                "lane UAV {i} is labelled"
            );
        }
    }
}

#[test]
fn the_report_needs_only_the_run_directory() {
    let run = five_uavs("moved");
    // The scenario copy is the scenario.
    let copy = Scenario::load(&run.dir.join(SCENARIO_TOML)).unwrap();
    assert_eq!(copy.file, run.scenario.file);
    // Move the run's four files elsewhere; the report is the same.
    let moved = fresh_dir("moved");
    std::fs::create_dir_all(&moved).unwrap();
    for f in [
        "trajectory.csv",
        "metrics.csv",
        "summary.json",
        SCENARIO_TOML,
    ] {
        std::fs::copy(run.dir.join(f), moved.join(f)).unwrap();
    }
    let r = write_report(&moved).unwrap();
    assert_eq!(r.figures.len(), FIGURES.len());
    for (file, _) in FIGURES {
        assert_eq!(
            std::fs::read_to_string(moved.join(file)).unwrap(),
            std::fs::read_to_string(run.dir.join(file)).unwrap(),
            "{file}"
        );
    }
}

#[test]
fn a_missing_or_incomplete_run_directory_is_named_in_the_error() {
    let missing = fresh_dir("missing");
    let e = write_report(&missing).unwrap_err();
    assert!(matches!(e, ReportError::NoRunDir(_)), "{e}");
    assert!(
        e.to_string().contains(&missing.display().to_string()),
        "{e}"
    );

    let partial = fresh_dir("partial");
    std::fs::create_dir_all(&partial).unwrap();
    let run = five_uavs("partial");
    for f in ["trajectory.csv", "metrics.csv", "summary.json"] {
        std::fs::copy(run.dir.join(f), partial.join(f)).unwrap();
    }
    let e = write_report(&partial).unwrap_err();
    assert!(e.to_string().contains(SCENARIO_TOML), "{e}");
}

#[test]
fn a_vehicle_lost_mid_flight_ends_its_path_and_its_pairs() {
    // A flight stops recording a vehicle it lost: drop UAV 4 from step 800 on.
    let run = five_uavs("lost");
    let lost = fresh_dir("lost");
    std::fs::create_dir_all(&lost).unwrap();
    for f in ["metrics.csv", "summary.json", SCENARIO_TOML] {
        std::fs::copy(run.dir.join(f), lost.join(f)).unwrap();
    }
    let text = std::fs::read_to_string(run.dir.join("trajectory.csv")).unwrap();
    let kept: Vec<&str> = text
        .lines()
        .filter(|l| {
            let f: Vec<&str> = l.split(',').collect();
            !(f[2] == "3" && f[0].parse::<u64>().is_ok_and(|s| s > 800))
        })
        .collect();
    std::fs::write(lost.join("trajectory.csv"), kept.join("\n") + "\n").unwrap();
    write_report(&lost).unwrap_or_else(|e| panic!("{e}"));

    let fig = read_figure(&lost.join("trajectories.svg"));
    let map = biggest(&fig.plots);
    let mut lengths: Vec<usize> = series(&fig)
        .into_iter()
        .filter(|p| p.points.iter().all(|&q| map.holds(q)))
        .map(|p| p.points.len())
        .collect();
    lengths.sort_unstable();
    assert_eq!(lengths.len(), 5, "every UAV keeps its path");
    assert!(
        lengths[0] < lengths[1] * 6 / 10,
        "UAV 4's path ends early: {lengths:?}"
    );

    let pairs = read_figure(&lost.join("pair_distances.svg"));
    let plot = biggest(&pairs.plots);
    let ends: Vec<f64> = series(&pairs)
        .iter()
        .map(|l| l.points.iter().map(|p| p.0).fold(f64::MIN, f64::max))
        .collect();
    assert_eq!(ends.len(), 10);
    let short = ends.iter().filter(|&&x| x < plot.x + 0.6 * plot.w).count();
    assert_eq!(
        short, 4,
        "the four pairs with UAV 4 end when it is lost: {ends:?}"
    );
}
