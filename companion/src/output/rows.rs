//! The samples of a run directory, spelled out and summed up on a thread of their own.
//!
//! Turning numbers into their shortest round-trip digits is most of what recording a sample
//! costs (in `simulate`, more than the run itself), and the summary's clearances come next;
//! neither feeds back into the run. The run's thread copies each sample's states into a batch
//! and goes on stepping; the writer thread writes the CSV rows and folds every sample into
//! the summary. The files get the same bytes in the same order as when the run's thread
//! wrote them, and every sample handed over is written, even when the run ends in an error
//! or a panic (the writer is joined on drop).

use crate::metrics::{MetricsAccumulator, StepMetrics};
use anyhow::{Context, Result, anyhow};
use proto::World;
use proto::controller::{ActiveSet, UavState};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::ops::Range;
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

/// A batch is handed over at this many UAV states...
const BATCH_STATES: usize = 4096;
/// ... or once it spans this much run time (s), so a slow flight's files keep up with it.
const BATCH_SPAN_S: f64 = 0.25;
/// Batches in flight before the run's thread waits for the writer (a slow disk holds the run
/// back rather than filling memory).
const BATCHES_QUEUED: usize = 4;

/// One UAV in one sample.
#[derive(Clone, Copy, Debug)]
struct Uav {
    /// The vehicle, which stays the same when a formation re-forms and slots change.
    id: usize,
    /// The behaviours of the command that produced the state (none at the start).
    active: Option<ActiveSet>,
}

/// One sample: its rows when `write`, and its part of the summary always.
#[derive(Clone, Debug)]
struct Sample {
    step: u64,
    t: f64,
    m: StepMetrics,
    /// Its UAVs in the batch's `states` and `uavs`.
    uavs: Range<usize>,
    write: bool,
}

#[derive(Debug, Default)]
struct Batch {
    samples: Vec<Sample>,
    states: Vec<UavState>,
    uavs: Vec<Uav>,
}

/// The run's side: collects samples into batches and hands them to the writer thread.
pub struct RowWriter {
    batch: Batch,
    tx: Option<SyncSender<Batch>>,
    thread: Option<JoinHandle<Result<MetricsAccumulator>>>,
}

impl RowWriter {
    /// Starts the writer thread; `trajectory` and `metrics` already hold their header lines,
    /// `acc` folds every sample, with clearances measured in `world`.
    pub fn start(
        trajectory: BufWriter<File>,
        metrics: BufWriter<File>,
        acc: MetricsAccumulator,
        world: World,
    ) -> Result<Self> {
        let (tx, rx) = sync_channel(BATCHES_QUEUED);
        let thread = std::thread::Builder::new()
            .name("csv-writer".into())
            .spawn(move || write_batches(rx, Csv::new(trajectory, metrics), acc, world))
            .context("cannot start the CSV writer thread")?;
        Ok(Self {
            batch: Batch::default(),
            tx: Some(tx),
            thread: Some(thread),
        })
    }

    /// Adds one sample: `uavs` yields `(id, state, active)` for every UAV. Its trajectory rows
    /// and metrics row are written only when `write` (both files decimated alike, so a report
    /// finds every metrics row's positions); the summary sees every sample.
    pub fn sample(
        &mut self,
        write: bool,
        step: u64,
        t: f64,
        uavs: impl Iterator<Item = (usize, UavState, Option<ActiveSet>)>,
        m: &StepMetrics,
    ) -> Result<()> {
        let b = &mut self.batch;
        let first = b.states.len();
        for (id, state, active) in uavs {
            b.states.push(state);
            b.uavs.push(Uav { id, active });
        }
        b.samples.push(Sample {
            step,
            t,
            m: *m,
            uavs: first..b.states.len(),
            write,
        });
        // The batch's span: from its first sample's run time.
        if b.states.len() >= BATCH_STATES || t - b.samples[0].t >= BATCH_SPAN_S {
            self.hand_over()?;
        }
        Ok(())
    }

    fn hand_over(&mut self) -> Result<()> {
        let batch = std::mem::take(&mut self.batch);
        let sent = self.tx.as_ref().is_some_and(|tx| tx.send(batch).is_ok());
        if sent {
            Ok(())
        } else {
            // The writer stopped on an error: its result says which.
            Err(self
                .join()
                .err()
                .unwrap_or_else(|| anyhow!("the CSV writer stopped")))
        }
    }

    /// Hands over what is left and waits until both files are written and flushed; returns
    /// every sample folded in.
    pub fn finish(mut self) -> Result<MetricsAccumulator> {
        self.hand_over()?;
        self.join()
    }

    fn join(&mut self) -> Result<MetricsAccumulator> {
        self.tx = None;
        match self.thread.take() {
            Some(t) => t
                .join()
                .map_err(|_| anyhow!("the CSV writer thread panicked"))?,
            None => Err(anyhow!("the CSV writer was already joined")),
        }
    }
}

impl Drop for RowWriter {
    /// A run that stops on an error (or a panic) still leaves every row it sampled.
    fn drop(&mut self) {
        if self.thread.is_some() {
            if let Some(tx) = &self.tx {
                let _ = tx.send(std::mem::take(&mut self.batch));
            }
            if let Err(e) = self.join() {
                tracing::warn!("{e:#}");
            }
        }
    }
}

fn write_batches(
    rx: Receiver<Batch>,
    mut csv: Csv,
    mut acc: MetricsAccumulator,
    world: World,
) -> Result<MetricsAccumulator> {
    for b in rx {
        for s in &b.samples {
            acc.add(s.t, &b.states[s.uavs.clone()], &s.m, &world);
            if s.write {
                csv.trajectory_rows(s, &b.states[s.uavs.clone()], &b.uavs[s.uavs.clone()])
                    .context("cannot write trajectory.csv")?;
                csv.metrics_row(s).context("cannot write metrics.csv")?;
            }
        }
    }
    csv.trajectory
        .flush()
        .context("cannot write trajectory.csv")?;
    csv.metrics.flush().context("cannot write metrics.csv")?;
    Ok(acc)
}

/// The two files and the text of one line.
struct Csv {
    trajectory: BufWriter<File>,
    metrics: BufWriter<File>,
    line: String,
    /// `step,t,` of the sample whose rows are being written: spelled once for all its UAVs.
    prefix: String,
}

impl Csv {
    fn new(trajectory: BufWriter<File>, metrics: BufWriter<File>) -> Self {
        Self {
            trajectory,
            metrics,
            line: String::with_capacity(256),
            prefix: String::with_capacity(64),
        }
    }

    /// The trajectory rows of one sample.
    fn trajectory_rows(
        &mut self,
        sample: &Sample,
        states: &[UavState],
        uavs: &[Uav],
    ) -> std::io::Result<()> {
        let prefix = &mut self.prefix;
        prefix.clear();
        push_int(prefix, sample.step);
        push_f64(prefix, sample.t);
        for (s, uav) in states.iter().zip(uavs) {
            let line = &mut self.line;
            line.clear();
            line.push_str(prefix);
            push_int(line, uav.id as u64);
            for x in [s.p.x, s.p.y, s.v.x, s.v.y, s.heading()] {
                push_f64(line, x);
            }
            if let Some(a) = uav.active {
                a.push_letters(line);
            }
            line.push('\n');
            self.trajectory.write_all(line.as_bytes())?;
        }
        Ok(())
    }

    fn metrics_row(&mut self, r: &Sample) -> std::io::Result<()> {
        let line = &mut self.line;
        line.clear();
        push_int(line, r.step);
        push_f64(line, r.t);
        let m = &r.m;
        for x in [
            m.formation_error,
            m.min_pair_distance,
            m.mean_consecutive_distance,
            m.order,
        ] {
            push_f64(line, x);
        }
        push_int(line, m.reconfiguration_active as u64);
        line.pop();
        line.push('\n');
        self.metrics.write_all(line.as_bytes())
    }
}

/// `x` and a comma. Shortest round-trip digits (zmij, serde_json's formatter) like `{}` but
/// without its formatting machinery, which was 38 % of a `simulate` run; it may write
/// exponents (`1e-7`), which every CSV reader takes. Non-finite values as `{}` writes them.
fn push_f64(line: &mut String, x: f64) {
    if x.is_finite() {
        let mut b = zmij::Buffer::new();
        let s = b.format_finite(x);
        // `3.0` as `3`, as `{}` writes it.
        line.push_str(s.strip_suffix(".0").unwrap_or(s));
    } else {
        line.push_str(&x.to_string());
    }
    line.push(',');
}

fn push_int(line: &mut String, x: u64) {
    line.push_str(itoa::Buffer::new().format(x));
    line.push(',');
}
