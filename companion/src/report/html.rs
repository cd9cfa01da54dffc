//! index.html: the summary table and every figure on one page. Figures are referenced by
//! relative path and the page loads nothing else, so it opens offline wherever the run
//! directory is copied.

use super::FIGURES;
use super::data::RunData;
use super::moments::Moment;
use super::timing_data::{TIMING_JSON, TIMING_JSONL, TimingData};
use crate::timing::verdict::{Offence, Verdict};
use std::fmt::Write;

/// A run's timing and its figures' (file, caption), for the page's timing section.
pub type TimingSection<'a> = (&'a TimingData, &'a [(&'static str, String)]);

/// Meaning and unit of the summary keys a reader may not guess.
fn describe(key: &str) -> &'static str {
    match key {
        "scenario" => "scenario name",
        "seed" => "seed of the start sampling",
        "n" => "number of UAVs",
        "reached_goal" => "the leader came within the goal tolerance",
        "steps" => "control steps run",
        "sim_time_s" => "simulated time (s)",
        "formation_error_mean" => {
            "mean over samples of the followers' distance to their V slots (m)"
        }
        "table_error" => {
            "Table I's \"average error\" statistic, as the published code computed it (m)"
        }
        "min_pair_distance" => "closest two UAVs came, start included (m)",
        "min_pair_distance_after_start" => "closest two UAVs came after the start window (m)",
        "min_obstacle_clearance" => "closest any UAV came to an obstacle; negative inside one (m)",
        "mean_consecutive_distance" => "mean distance of consecutive UAVs over samples (m)",
        "order_final" => "order Phi at the last sample",
        "order_mean" => "mean order Phi over samples",
        "collisions" => {
            "onsets of a pair within r_a or a UAV inside an obstacle, after the start window"
        }
        "reconfiguration_active_max" => "most UAVs reconfiguring at once",
        "wall_time_s" => "wall-clock time of the run (s)",
        _ => "",
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn value(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Number(x) => match x.as_f64() {
            Some(f) if x.is_f64() => format!("{f:.6}"),
            _ => x.to_string(),
        },
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

pub fn index(run: &RunData, moments: &[Moment], timing: Option<TimingSection>) -> String {
    let sc = &run.scenario;
    let f = &sc.file;
    let reached = run.reached_goal();
    let mut h = String::new();
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>Run report: {name}</title>\n<style>\n\
         body {{ font-family: sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }}\n\
         table {{ border-collapse: collapse; margin: 0.5em 0 1.5em; }}\n\
         td, th {{ border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: left; }}\n\
         td.num {{ text-align: right; font-variant-numeric: tabular-nums; }}\n\
         figure {{ margin: 1.5em 0; }} img {{ width: 100%; height: auto; border: 1px solid #eee; }}\n\
         figcaption {{ color: #555; }}\n</style>\n</head>\n<body>\n<h1>Run report: {name}</h1>\n",
        name = escape(&sc.name)
    );
    if let Some(d) = &f.description {
        let _ = writeln!(h, "<p>{}</p>", escape(d));
    }
    let _ = writeln!(
        h,
        "<p>Goal {}. Drawn from the files of <code>{}</code> only.</p>",
        if reached {
            "reached"
        } else {
            "<strong>not reached</strong>"
        },
        escape(&run.dir.display().to_string())
    );

    h.push_str("<h2>Summary</h2>\n<table>\n<tr><th>key</th><th>value</th><th>meaning</th></tr>\n");
    for (k, v) in &run.summary {
        let class = if v.is_number() { " class=\"num\"" } else { "" };
        let _ = writeln!(
            h,
            "<tr><td><code>{}</code></td><td{class}>{}</td><td>{}</td></tr>",
            escape(k),
            escape(&value(v)),
            describe(k)
        );
    }
    h.push_str("</table>\n<p>Data:");
    for file in [
        "trajectory.csv",
        "metrics.csv",
        "summary.json",
        "scenario.toml",
    ] {
        let _ = write!(h, " <a href=\"{file}\">{file}</a>");
    }
    h.push_str(" (see docs/metrics.md).</p>\n");

    h.push_str("<h2>Scenario</h2>\n<table>\n");
    let p = &sc.params;
    let mut rows = vec![
        ("UAVs n", format!("{}", sc.n)),
        ("desired distance d", format!("{} m", f.formation.d)),
        ("wing bearing alpha", format!("{}°", f.formation.alpha_deg)),
        ("alert radius r_a", format!("{} m", p.r_a)),
        ("sensing radius r_s", format!("{} m", p.r_s)),
        ("speed limit v_max", format!("{} m/s", p.v_max)),
        ("control period dt", format!("{} s", sc.run.dt)),
        (
            "start",
            format!(
                "({}, {}) ± {} m",
                sc.start_center.x, sc.start_center.y, sc.start_spread
            ),
        ),
        ("goal", format!("({}, {})", sc.goal.x, sc.goal.y)),
    ];
    if let Some(np) = &f.world.narrow_passage {
        rows.push(("corridor width", format!("{} m", np.width)));
    }
    for (k, v) in rows {
        let _ = writeln!(h, "<tr><td>{k}</td><td>{}</td></tr>", escape(&v));
    }
    h.push_str("</table>\n");

    h.push_str(
        "<h2>Key moments</h2>\n<table>\n<tr><th>moment</th><th>step</th><th>t (s)</th></tr>\n",
    );
    for m in moments {
        let _ = writeln!(
            h,
            "<tr><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{:.2}</td></tr>",
            m.kind.label(reached),
            m.step,
            m.t
        );
    }
    h.push_str("</table>\n<h2>Figures</h2>\n");
    for (file, caption) in FIGURES {
        figure(&mut h, file, caption);
    }
    if let Some((t, figures)) = timing {
        timing_section(&mut h, t);
        for (file, caption) in figures {
            figure(&mut h, file, caption);
        }
    }
    h.push_str("</body>\n</html>\n");
    h
}

fn figure(h: &mut String, file: &str, caption: &str) {
    let _ = writeln!(
        h,
        "<figure><a href=\"{file}\"><img src=\"{file}\" alt=\"{}\"></a><figcaption>{}</figcaption></figure>",
        escape(caption),
        escape(caption)
    );
}

/// Numbers of the verdict with as many digits as they need: fewer where they are large.
fn number(v: f64) -> String {
    let decimals = if v.abs() >= 100.0 {
        0
    } else if v.abs() >= 1.0 {
        2
    } else {
        4
    };
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_owned()
    } else {
        s
    }
}

fn first_failure(o: &Option<Offence>, unit: &str) -> String {
    match o {
        Some(o) => format!(
            "{} {unit} by {} at {:.1} s",
            number(o.value),
            o.source,
            o.at_s
        ),
        None => "–".into(),
    }
}

/// The timing heading, what the run's timing covers, and a soak's verdict table.
fn timing_section(h: &mut String, t: &TimingData) {
    let r = &t.run;
    h.push_str("<h2>Message timing</h2>\n");
    let _ = writeln!(
        h,
        "<p>{} windows of {} s to {:.1} s{}; {} gaps ({} not logged); {} frames of senders or message ids past the tracked ones. Data: <a href=\"{TIMING_JSONL}\">{TIMING_JSONL}</a> (a line per window), <a href=\"{TIMING_JSON}\">{TIMING_JSON}</a> (the run).</p>",
        t.windows.len(),
        number(r.window_s),
        r.end_s,
        t.clock
            .as_ref()
            .map(|c| format!(" on the {} clock", escape(c)))
            .unwrap_or_default(),
        t.gap_count(),
        r.gaps_not_logged,
        r.untracked_frames,
    );
    match &t.verdict {
        Some(v) => verdict_table(h, v),
        None => h.push_str("<p>No verdict: a flight is not judged against <code>[soak]</code>; <code>companion soak</code> is.</p>\n"),
    }
}

fn verdict_table(h: &mut String, v: &Verdict) {
    let _ = writeln!(
        h,
        "<p>Soak verdict: <strong>{}</strong> over {} judged window{}.{}</p>",
        if v.pass { "PASS" } else { "FAIL" },
        v.windows_judged,
        if v.windows_judged == 1 { "" } else { "s" },
        if v.windows_judged == 0 {
            " No full window lay in the judged part of the run."
        } else {
            ""
        }
    );
    h.push_str("<table>\n<tr><th>check</th><th>result</th><th>limit</th><th>judged</th><th>failed</th><th>worst</th><th>by</th><th>at (s)</th><th>first failure</th><th>note</th></tr>\n");
    for c in &v.checks {
        let (worst, by, at) = match &c.worst {
            Some(w) => (
                format!("{} {}", number(w.value), c.unit),
                w.source.clone(),
                format!("{:.1}", w.at_s),
            ),
            None => ("–".into(), "–".into(), "–".into()),
        };
        let _ = writeln!(
            h,
            "<tr><td><code>{}</code></td><td>{}</td><td class=\"num\">{} {}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td>{}</td><td class=\"num\">{at}</td><td>{}</td><td>{}</td></tr>",
            escape(&c.name),
            if c.pass {
                "pass"
            } else {
                "<strong>FAIL</strong>"
            },
            number(c.limit),
            escape(&c.unit),
            c.judged,
            c.failures,
            escape(&worst),
            escape(&by),
            escape(&first_failure(&c.first_failure, &c.unit)),
            escape(c.note.as_deref().unwrap_or("")),
        );
    }
    h.push_str("</table>\n");
}
