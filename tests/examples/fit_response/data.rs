//! The CSVs that `identify` writes, read back: telemetry samples and set-points on the
//! autopilot's clock.

use std::path::{Path, PathBuf};

/// One LOCAL_POSITION_NED sample (autopilot time, s).
#[derive(Clone, Debug)]
pub struct Sample {
    pub t: f64,
    pub p: [f64; 3],
    pub v: [f64; 3],
}

/// One set-point sent (autopilot time, s); NaN for unused fields.
#[derive(Clone, Debug)]
pub struct SetPt {
    pub t: f64,
    /// Phase of the experiment (`hover`, `step`, ...).
    pub seg: String,
    /// MAVLink type_mask.
    pub mask: u16,
    pub p: [f64; 3],
    pub v: [f64; 3],
}

impl SetPt {
    pub fn uses_pos(&self) -> bool {
        self.mask & 0x7 == 0
    }
    pub fn uses_vel(&self) -> bool {
        self.mask & 0x38 == 0
    }
}

/// One experiment's CSV.
pub struct Run {
    /// File stem, e.g. `px4-a1`.
    pub name: String,
    /// `px4` or `ardupilot`.
    pub flavour: String,
    /// Experiment, e.g. `a1`.
    pub exp: String,
    /// Sorted by time, which starts at the first row's.
    pub samples: Vec<Sample>,
    /// Sorted by time.
    pub sps: Vec<SetPt>,
    /// Mean arrival latency beyond the quickest sample (ms).
    pub latency_ms: f64,
}

/// Reads `<flavour>-<exp>.csv`.
pub fn load(path: &Path) -> Result<Run, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let name = path
        .file_stem()
        .and_then(|s| s.to_str())
        .ok_or("bad file name")?
        .to_owned();
    let (flavour, exp) = name
        .split_once('-')
        .ok_or("file name is not <flavour>-<exp>")?;
    let mut samples = Vec::new();
    let mut sps = Vec::new();
    let mut lat = Vec::new();
    let mut t0 = None;
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 11 {
            return Err(format!("{}:{}: {} fields", path.display(), i + 1, f.len()));
        }
        let num = |s: &str| -> f64 {
            if s.is_empty() {
                f64::NAN
            } else {
                s.parse().unwrap_or(f64::NAN)
            }
        };
        let host: f64 = num(f[2]);
        let boot: f64 = num(f[3]);
        let t0 = *t0.get_or_insert(boot);
        let t = (boot - t0) / 1000.0;
        let p = [num(f[5]), num(f[6]), num(f[7])];
        let v = [num(f[8]), num(f[9]), num(f[10])];
        match f[0] {
            "pos" => {
                lat.push(host - boot);
                samples.push(Sample { t, p, v });
            }
            "sp" => sps.push(SetPt {
                t,
                seg: f[1].to_owned(),
                mask: f[4]
                    .parse()
                    .map_err(|e| format!("{}:{}: {e}", path.display(), i + 1))?,
                p,
                v,
            }),
            k => return Err(format!("{}:{}: kind {k}", path.display(), i + 1)),
        }
    }
    samples.sort_by(|a, b| a.t.total_cmp(&b.t));
    sps.sort_by(|a, b| a.t.total_cmp(&b.t));
    let min = lat.iter().copied().fold(f64::INFINITY, f64::min);
    let latency_ms = lat.iter().map(|l| l - min).sum::<f64>() / lat.len().max(1) as f64;
    if samples.len() < 10 || sps.is_empty() {
        return Err(format!("{}: too few rows", path.display()));
    }
    Ok(Run {
        name: name.clone(),
        flavour: flavour.to_owned(),
        exp: exp.to_owned(),
        samples,
        sps,
        latency_ms,
    })
}

/// The experiment CSVs in `dir` (the `-params.csv` files left out), sorted by name.
pub fn experiment_files(dir: &Path) -> Result<Vec<PathBuf>, String> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().is_some_and(|x| x == "csv")
                && !p.to_string_lossy().ends_with("-params.csv")
        })
        .collect();
    paths.sort();
    Ok(paths)
}
