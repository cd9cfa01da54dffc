//! The timing part of the report: a soak's (or flight's) timing.jsonl and timing.json become
//! figures an XML parser reads with one line per vehicle, one bar per gap and per histogram
//! bucket, and a verdict table in index.html; bad timing files are named; a run without them
//! reports as before. Timing comes from the timing engine fed on a made-up clock, or from a
//! soak flown in memory on a virtual clock: nothing here depends on wall time.

use companion::fly::{FlyOptions, SitlOptions, SoakRun, harness::fly_in_memory};
use companion::report::{
    FIGURES, GAPS_SVG, HISTOGRAM_SVG, INDEX_HTML, INTERARRIVAL_SVG, LATENCY_CDF_SVG, RATE_SVG,
    RSS_SVG, TIMING_JSON, TIMING_JSONL, write_report,
};
use companion::simulate::simulate_to_dir;
use companion::timing::verdict::{Judge, Verdict};
use companion::timing::{RunTiming, SourceKey, Timing, TimingConfig, WindowReport};
use integration_tests::repo_path;
use integration_tests::scratch::Scratch;
use proto::Scenario;
use proto::autopilot::Flavour;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::time::Duration;

const PLOT_BG: &str = "#FAFAFA";
const POSITION: u32 = 32;

/// A test's own directory, made (by process and name, removed when the test passes): tests
/// run in separate processes (nextest) once shared one base run and rewrote it under each
/// other.
fn fresh_dir(name: &str) -> Scratch {
    Scratch::made("report-timing", name)
}

/// A short offline run with the given timing files beside it.
fn run_dir_with(name: &str, jsonl: &str, json: &str) -> Scratch {
    let d = fresh_dir(name);
    let sc = Scenario::load(&repo_path("configs/table/scenario-1.toml")).unwrap();
    simulate_to_dir(&sc, 2, &d, || 0.0).unwrap();
    std::fs::write(d.join(TIMING_JSONL), jsonl).unwrap();
    std::fs::write(d.join(TIMING_JSON), json).unwrap();
    d
}

struct Synthetic {
    windows: Vec<WindowReport>,
    run: RunTiming,
    verdict: Verdict,
}

/// Three vehicles for 60 s on a made-up clock: positions at 50 Hz and heartbeats at 1 Hz, a
/// set-point to each every 20 ms with a latency; system 2 loses every 20th position from 20 s
/// to 40 s, system 1's positions stall for 500 ms at 45 s, system 3 falls silent at 35 s.
fn synthetic() -> Synthetic {
    let sc = Scenario::load(&repo_path("configs/soak.toml")).unwrap();
    let mut t = Timing::new(TimingConfig::from_soak(&sc.soak, 0.02));
    let sent: Vec<usize> = (1..=3).map(|s| t.add_vehicle(s)).collect();
    let mut judge = Judge::new(&sc.soak, true);
    let mut windows = Vec::new();
    let mut seq = [0u8; 3];
    let mut close = |t: &mut Timing, now: Duration, windows: &mut Vec<WindowReport>| {
        let mut w = t.close_window(now);
        w.rss_kib = Some(9000 + 10 * w.index);
        judge.window(&w);
        windows.push(w);
        t.set_checking(now, true);
    };
    for ms in (0..60_000u64).step_by(20) {
        let now = Duration::from_millis(ms);
        if now >= t.deadline() {
            let end = t.deadline();
            close(&mut t, end, &mut windows);
        }
        for v in 0..3 {
            if v == 2 && ms >= 35_000 {
                continue;
            }
            let key = SourceKey {
                link: v,
                system_id: v as u8 + 1,
                component_id: 1,
            };
            seq[v] = seq[v].wrapping_add(1);
            let lost = v == 1 && (20_000..40_000).contains(&ms) && (ms / 20) % 20 == 0;
            let stalled = v == 0 && (45_000..45_500).contains(&ms);
            if !lost && !stalled {
                t.heard(now, key, seq[v], POSITION);
            }
            if ms % 1000 == 0 {
                seq[v] = seq[v].wrapping_add(1);
                t.heard(now, key, seq[v], 0);
            }
            t.sent(now, sent[v]);
            t.latency(sent[v], 400 + 300 * v as u64 + (ms % 140) * 20);
        }
    }
    let end = Duration::from_secs(60);
    close(&mut t, end, &mut windows);
    let run = t.run(end);
    let verdict = judge.finish(&run);
    Synthetic {
        windows,
        run,
        verdict,
    }
}

fn write_synthetic(name: &str, s: &Synthetic) -> Scratch {
    let jsonl: String = s
        .windows
        .iter()
        .map(|w| serde_json::to_string(w).unwrap() + "\n")
        .collect();
    let json = serde_json::json!({"clock": "test", "run": s.run, "verdict": s.verdict});
    run_dir_with(name, &jsonl, &json.to_string())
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
        x >= self.x - 2.0
            && x <= self.x + self.w + 2.0
            && y >= self.y - 2.0
            && y <= self.y + self.h + 2.0
    }
}

/// What the checks count in a figure, read with an XML parser.
struct Figure {
    plots: Vec<Rect>,
    /// (stroke, points) of every polyline.
    lines: Vec<(String, Vec<(f64, f64)>)>,
    /// (rectangle, fill) of every rect but the plotting areas.
    rects: Vec<(Rect, String)>,
    texts: Vec<String>,
}

fn num(n: roxmltree::Node, attr: &str) -> f64 {
    n.attribute(attr).unwrap_or("0").parse().unwrap()
}

fn read_figure(path: &Path) -> Figure {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let doc = roxmltree::Document::parse(&text)
        .unwrap_or_else(|e| panic!("{} is not XML: {e}", path.display()));
    assert_eq!(doc.root_element().tag_name().name(), "svg");
    let mut fig = Figure {
        plots: Vec::new(),
        lines: Vec::new(),
        rects: Vec::new(),
        texts: Vec::new(),
    };
    for n in doc.descendants().filter(|n| n.is_element()) {
        match n.tag_name().name() {
            "rect" => {
                let r = Rect {
                    x: num(n, "x"),
                    y: num(n, "y"),
                    w: num(n, "width"),
                    h: num(n, "height"),
                };
                let fill = n.attribute("fill").unwrap_or("").to_owned();
                if fill == PLOT_BG {
                    fig.plots.push(r);
                } else {
                    fig.rects.push((r, fill));
                }
            }
            "polyline" => {
                let pts = n
                    .attribute("points")
                    .unwrap()
                    .split_whitespace()
                    .map(|p| {
                        let (x, y) = p.split_once(',').unwrap();
                        (x.parse().unwrap(), y.parse().unwrap())
                    })
                    .collect();
                let stroke = n.attribute("stroke").unwrap_or("").to_owned();
                fig.lines.push((stroke, pts));
            }
            "text" => fig.texts.push(n.text().unwrap_or("").trim().to_owned()),
            _ => {}
        }
    }
    fig
}

/// The data lines inside `plot`: not black (the limits) and not grey (the quantile mark);
/// dashed references are drawn as many two-point pieces, data lines as one polyline each.
fn data_lines<'f>(fig: &'f Figure, plot: &Rect) -> Vec<&'f (String, Vec<(f64, f64)>)> {
    fig.lines
        .iter()
        .filter(|(stroke, pts)| {
            stroke != "#000000"
                && stroke != "#999999"
                && pts.len() > 2
                && pts.iter().all(|&p| plot.holds(p))
        })
        .collect()
}

fn colours(lines: &[&(String, Vec<(f64, f64)>)]) -> BTreeSet<String> {
    lines.iter().map(|l| l.0.clone()).collect()
}

fn rects_in<'f>(fig: &'f Figure, plot: &Rect, fill: impl Fn(&str) -> bool) -> Vec<&'f Rect> {
    fig.rects
        .iter()
        .filter(|(r, f)| fill(f) && plot.holds((r.x, r.y)) && plot.holds((r.x + r.w, r.y + r.h)))
        .map(|(r, _)| r)
        .collect()
}

#[test]
fn every_timing_figure_is_drawn_with_a_line_per_vehicle_and_a_mark_per_gap() {
    let s = synthetic();
    assert!(!s.verdict.pass, "system 3 fell silent");
    let dir = write_synthetic("synthetic", &s);
    let r = write_report(&dir).unwrap_or_else(|e| panic!("{e}"));
    let timing = [
        RATE_SVG,
        INTERARRIVAL_SVG,
        HISTOGRAM_SVG,
        LATENCY_CDF_SVG,
        GAPS_SVG,
        RSS_SVG,
    ];
    assert_eq!(r.figures.len(), FIGURES.len() + timing.len());
    let index = std::fs::read_to_string(dir.join(INDEX_HTML)).unwrap();
    for f in timing {
        assert!(dir.join(f).is_file(), "{f} is missing");
        assert!(
            index.contains(&format!("src=\"{f}\"")),
            "index.html lacks {f}"
        );
    }

    // Rate: one line per vehicle in its own colour, and the soak's minimum.
    let rate = read_figure(&dir.join(RATE_SVG));
    assert_eq!(rate.plots.len(), 1);
    let lines = data_lines(&rate, &rate.plots[0]);
    assert_eq!(lines.len(), 3, "one rate line per vehicle");
    assert_eq!(colours(&lines).len(), 3);
    assert!(
        rate.texts.iter().any(|t| t.starts_with("min_rate = 40 Hz")),
        "{:?}",
        rate.texts
    );
    // System 3's rate falls to 0 Hz at the bottom of the axis after it fell silent.
    let bottom = rate.plots[0].y + rate.plots[0].h;
    let lowest = lines
        .iter()
        .map(|l| l.1.last().unwrap().1)
        .fold(f64::MIN, f64::max);
    assert!((lowest - bottom).abs() < 3.0, "{lowest} vs {bottom}");

    // Inter-arrival p99 above, set-point latency p99 below: a line per vehicle in each.
    let inter = read_figure(&dir.join(INTERARRIVAL_SVG));
    assert_eq!(inter.plots.len(), 2, "inter-arrival and latency panels");
    for p in &inter.plots {
        let lines = data_lines(&inter, p);
        assert_eq!(lines.len(), 3, "one line per vehicle in each panel");
        assert_eq!(colours(&lines), colours(&data_lines(&rate, &rate.plots[0])));
    }

    // Histogram: one bar per non-empty bucket of the vehicles' summed positions.
    let hist = read_figure(&dir.join(HISTOGRAM_SVG));
    let mut buckets: BTreeMap<u64, f64> = BTreeMap::new();
    for st in s.run.sources.iter().flat_map(|x| &x.streams) {
        if st.id == POSITION {
            for [edge, count] in &st.inter_buckets {
                *buckets.entry((edge * 1e3).round() as u64).or_default() += count;
            }
        }
    }
    let filled = buckets.values().filter(|c| **c > 0.0).count();
    assert!(filled >= 2, "the stall adds a bucket: {buckets:?}");
    let bars = rects_in(&hist, &hist.plots[0], |f| f == "#1F77B4");
    assert_eq!(bars.len(), filled, "one bar per non-empty bucket");

    // Latency CDF: one line per vehicle, rising from 0 to 1 (down the SVG's y).
    let cdf = read_figure(&dir.join(LATENCY_CDF_SVG));
    let lines = data_lines(&cdf, &cdf.plots[0]);
    assert_eq!(lines.len(), 3, "one distribution per vehicle");
    for (_, pts) in &lines {
        assert!(
            pts.windows(2)
                .all(|w| w[1].1 <= w[0].1 + 0.5 && w[1].0 >= w[0].0 - 0.5)
        );
    }

    // Gaps: a bar per logged gap, a shade per lossy window of a sender, the count in the title.
    let gaps = read_figure(&dir.join(GAPS_SVG));
    assert!(s.run.gaps.len() >= 3, "{:?}", s.run.gaps);
    let title = format!("Gaps per sender: {} gaps", s.run.gaps.len());
    assert!(gaps.texts.contains(&title), "{:?}", gaps.texts);
    let limit = s
        .verdict
        .checks
        .iter()
        .find(|c| c.name == "max_loss")
        .unwrap()
        .limit;
    let lossy: usize = s
        .windows
        .iter()
        .map(|w| w.sources.iter().filter(|x| x.loss > limit).count())
        .sum();
    assert!(lossy >= 2, "system 2 lost 5 % for 20 s");
    let plot = gaps.plots[0];
    assert_eq!(rects_in(&gaps, &plot, |f| f == "#FAD9D5").len(), lossy);
    let marks = rects_in(&gaps, &plot, |f| f != "#FAD9D5" && f != "#FFFFFF");
    assert_eq!(marks.len(), s.run.gaps.len(), "one mark per gap");
    for row in ["system 1", "system 2", "system 3"] {
        assert!(gaps.texts.iter().any(|t| t == row), "row {row}");
    }

    // Memory: one line.
    let rss = read_figure(&dir.join(RSS_SVG));
    assert_eq!(data_lines(&rss, &rss.plots[0]).len(), 1);

    // The verdict table: a row per check, pass or FAIL, with its worst offender.
    assert!(index.contains("Soak verdict: <strong>FAIL</strong>"));
    for c in &s.verdict.checks {
        let row = index
            .lines()
            .find(|l| l.starts_with(&format!("<tr><td><code>{}</code>", c.name)))
            .unwrap_or_else(|| panic!("no row for {}", c.name));
        assert_eq!(row.contains("<strong>FAIL</strong>"), !c.pass, "{row}");
        if let Some(w) = &c.worst {
            assert!(row.contains(&w.source), "{row}");
        }
    }
}

#[test]
fn a_soak_flown_in_memory_reports_its_timing() {
    let sc = Scenario::load(&repo_path("configs/soak.toml")).unwrap();
    let out = fresh_dir("soak");
    let mut o = FlyOptions::new(sc, 1, out.to_path_buf());
    let mut sitl = SitlOptions::new(Flavour::Px4);
    sitl.kill = vec![(4, Duration::from_secs(30))];
    sitl.faults.loss = 0.02;
    o.sitl = Some(sitl);
    o.in_memory = true;
    o.soak = Some(SoakRun {
        duration: Duration::from_secs(60),
        laps: 0,
    });
    fly_in_memory(&o).unwrap();
    // A latency figure left by an earlier report of this directory does not outlive its data.
    std::fs::write(out.join(LATENCY_CDF_SVG), "<svg/>").unwrap();
    write_report(&out).unwrap_or_else(|e| panic!("{e}"));
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join(TIMING_JSON)).unwrap()).unwrap();

    let rate = read_figure(&out.join(RATE_SVG));
    let lines = data_lines(&rate, &rate.plots[0]);
    assert_eq!(lines.len(), 5, "one rate line per vehicle");
    assert_eq!(colours(&lines).len(), 5);
    let gaps = read_figure(&out.join(GAPS_SVG));
    let n = timing["run"]["gaps"].as_array().unwrap().len();
    assert!(n >= 1, "the killed vehicle's streams stop");
    assert!(gaps.texts.contains(&format!("Gaps per sender: {n} gaps")));
    // The virtual clock times no latency: no distribution (the stale one removed) and no
    // latency panel.
    assert!(!out.join(LATENCY_CDF_SVG).exists());
    assert_eq!(read_figure(&out.join(INTERARRIVAL_SVG)).plots.len(), 1);
    for f in [HISTOGRAM_SVG, RSS_SVG] {
        read_figure(&out.join(f));
    }
    let index = std::fs::read_to_string(out.join(INDEX_HTML)).unwrap();
    assert!(
        index.contains(
            "<tr><td><code>min_rate LOCAL_POSITION_NED</code></td><td><strong>FAIL</strong>"
        ),
        "the killed vehicle fails the rate"
    );
}

#[test]
fn bad_timing_files_are_named_and_a_run_without_them_reports_as_before() {
    let s = synthetic();
    let good = write_synthetic("good", &s);
    let jsonl = std::fs::read_to_string(good.join(TIMING_JSONL)).unwrap();
    let json = std::fs::read_to_string(good.join(TIMING_JSON)).unwrap();

    // A run cut off mid-line.
    let cut = &jsonl[..jsonl.len() - 40];
    let d = run_dir_with("cut", cut, &json);
    let e = write_report(&d).unwrap_err().to_string();
    let last = jsonl.lines().count();
    assert!(e.contains(&format!("{TIMING_JSONL}:{last}:")), "{e}");
    assert!(!d.join(INDEX_HTML).exists(), "nothing is written");

    let d = run_dir_with("bad-json", &jsonl, r#"{"run": {"windows": "many"}}"#);
    let e = write_report(&d).unwrap_err().to_string();
    assert!(e.contains(TIMING_JSON), "{e}");

    let d = run_dir_with("no-json", &jsonl, "");
    std::fs::remove_file(d.join(TIMING_JSON)).unwrap();
    let e = write_report(&d).unwrap_err().to_string();
    assert!(e.contains(TIMING_JSON), "{e}");

    // An empty timing.jsonl (a flight that closed no window) is no timing at all.
    let d = run_dir_with("empty", "", &json);
    let r = write_report(&d).unwrap();
    assert_eq!(r.figures.len(), FIGURES.len());
    assert!(!d.join(RATE_SVG).exists());
    let index = std::fs::read_to_string(d.join(INDEX_HTML)).unwrap();
    assert!(!index.contains("Message timing"));

    // A flight's timing has no verdict: the figures without limits, no verdict table.
    let mut flight: serde_json::Value = serde_json::from_str(&json).unwrap();
    flight["verdict"] = serde_json::Value::Null;
    let d = run_dir_with("flight", &jsonl, &flight.to_string());
    write_report(&d).unwrap_or_else(|e| panic!("{e}"));
    let index = std::fs::read_to_string(d.join(INDEX_HTML)).unwrap();
    assert!(index.contains("No verdict") && !index.contains("Soak verdict"));
    let rate = read_figure(&d.join(RATE_SVG));
    assert!(!rate.texts.iter().any(|t| t.starts_with("min_rate")));
}
