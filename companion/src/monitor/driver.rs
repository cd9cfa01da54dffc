//! The tokio driver under the monitor: a socket per link, the wall clock, Ctrl-C, the
//! duration, and the files (timing.jsonl, timing.json, the rotated .tlog).

use super::{MonitorCore, Output};
use crate::fly::driver::Clock;
use crate::fly::sockets::{Outgoing, Sockets};
use crate::fly::tlog::Tlog;
use crate::timing::RunTiming;
use crate::timing::log::{WindowLog, cpu_seconds, rss_kib};
use crate::timing::verdict::Verdict;
use anyhow::{Context, Result};
use proto::endpoint::Endpoint;
use proto::scenario::Soak;
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Clone, Debug)]
pub struct MonitorOptions {
    pub endpoints: Vec<Endpoint>,
    /// Stop after this long (wall time); otherwise at Ctrl-C.
    pub duration: Option<Duration>,
    /// Send a GCS heartbeat to every peer each second.
    pub heartbeat: bool,
    /// Thresholds and windows (a scenario's `[soak]`, or its defaults).
    pub soak: Soak,
    pub out: PathBuf,
}

pub struct MonitorReport {
    pub verdict: Verdict,
    pub run: RunTiming,
    pub wall_s: f64,
    /// CPU time of the whole process over the run (s).
    pub cpu_s: Option<f64>,
}

/// Listens until the duration or Ctrl-C; writes the run directory.
pub async fn monitor(opts: MonitorOptions) -> Result<MonitorReport> {
    crate::fly::driver::as_task(monitor_task(opts)).await
}

async fn monitor_task(opts: MonitorOptions) -> Result<MonitorReport> {
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("cannot create {}", opts.out.display()))?;
    let clock = Clock::Wall {
        start: Instant::now(),
    };
    let cpu0 = cpu_seconds();
    let epoch = proto::clock::unix_us();
    let mut core = MonitorCore::new(
        opts.endpoints.clone(),
        &opts.soak,
        opts.heartbeat,
        Some(epoch),
    );
    let sockets = Sockets::bind(&opts.endpoints, false).await?;
    for (link, ep) in opts.endpoints.iter().enumerate() {
        crate::errln!("listening: {ep} (local {})", sockets.local_addr(link));
    }
    let mut inbox = sockets.inbox(&clock);
    let mut tlog = Tlog::create(
        &opts.out,
        "monitor",
        opts.soak.tlog_max_bytes,
        opts.soak.tlog_keep,
    )?;
    let mut log = WindowLog::create(&opts.out, &opts.soak, Some(true))?;
    let mut progress = crate::fly::driver::ProgressLine::new();
    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);
    let end = opts.duration.unwrap_or(Duration::MAX);
    loop {
        let deadline = loop {
            match core.poll_output() {
                Output::Transmit { link, to, bytes } => {
                    sockets.send(&[Outgoing { link, to, bytes }]).await;
                }
                Output::Window(w) => log.window(*w)?,
                Output::Timeout(d) => break d,
            }
        };
        if let Some(b) = core.tlog_bytes() {
            tlog.write(b)?;
            b.clear();
        }
        progress.show_line(&log.progress.line());
        let now = clock.now();
        if now >= end {
            break;
        }
        // A datagram at a time, each followed by what the core has to say.
        if let Some(d) = inbox.next() {
            core.handle_datagram(d.t, d.link, d.from, d.bytes);
            continue;
        }
        let wake = deadline.min(end);
        tokio::select! {
            _ = inbox.fill() => {}
            _ = tokio::time::sleep_until(clock.wake_at(wake).into()) => {
                core.handle_timeout(clock.now());
            }
            r = &mut ctrl_c => {
                r.context("cannot listen for Ctrl-C")?;
                crate::errln!("Ctrl-C: stopping");
                break;
            }
        }
    }
    progress.done();
    core.handle_timeout(clock.now());
    loop {
        match core.poll_output() {
            Output::Window(w) => log.window(*w)?,
            Output::Transmit { .. } => {}
            Output::Timeout(_) => break,
        }
    }
    let last = core.close_window();
    log.window(last)?;
    tlog.flush()?;
    let run = core.timing().run(core.now());
    let verdict = log.finish(&run)?.expect("the monitor's log always judges");
    let wall_s = clock.now().as_secs_f64();
    let cpu_s = match (cpu0, cpu_seconds()) {
        (Some(a), Some(b)) => Some((b.0 + b.1) - (a.0 + a.1)),
        _ => None,
    };
    let json = serde_json::json!({
        "clock": "wall",
        "wall_s": wall_s,
        "cpu_s": cpu_s,
        "cpu_share": cpu_s.map(|c| c / wall_s.max(1e-9)),
        "rss_kib": rss_kib(),
        "wire": core.wire_stats(),
        "tlog_frames": core.tlog_frames(),
        "tlog_files": tlog.files(),
        "verdict": verdict,
        "run": run,
    });
    let path = opts.out.join("timing.json");
    crate::output::write_json_compact(&path, &json)?;
    Ok(MonitorReport {
        verdict,
        run,
        wall_s,
        cpu_s,
    })
}
