//! The flags `fly` and `soak` share: which vehicles (the scenario's, or the bundled SITL with
//! its faults), signing, streams, and how the flight ends.

use anyhow::{Context, Result};
use companion::fly::FlyOptions;
use proto::Scenario;
#[cfg(feature = "sitl")]
use proto::flags;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct FlightArgs {
    /// Start the bundled SITL in-process with the scenario's vehicles (real UDP on loopback).
    #[arg(long)]
    pub sitl: bool,
    /// Autopilot the bundled SITL imitates: px4 or ardupilot.
    #[arg(long, default_value = "px4")]
    sitl_flavour: proto::autopilot::Flavour,
    /// Deterministic lock-step with the bundled SITL (it waits for each set-point).
    #[arg(long, requires = "sitl")]
    lockstep: bool,
    /// Sim seconds per wall second for the bundled SITL.
    #[arg(long, default_value_t = 1.0, requires = "sitl")]
    speedup: f64,
    /// Bundled SITL: ideal single-integrator vehicles (the paper's model).
    #[arg(long, requires = "sitl")]
    ideal: bool,
    /// Bundled SITL: probability that a datagram is lost.
    #[arg(long, default_value_t = 0.0, requires = "sitl")]
    loss: f64,
    /// Bundled SITL: added uniform jitter on every datagram (ms).
    #[arg(long, default_value_t = 0.0, requires = "sitl")]
    jitter_ms: f64,
    /// Bundled SITL: every link is down from sim time FROM to TO seconds (FROM:TO).
    #[arg(long, value_name = "FROM:TO", requires = "sitl")]
    link_down: Option<String>,
    /// Bundled SITL: kill vehicle INDEX at sim time SECONDS (INDEX@SECONDS; repeatable).
    #[arg(long, value_name = "INDEX@SECONDS", requires = "sitl")]
    kill: Vec<String>,
    /// Bundled SITL: seconds from boot until the position estimate is ready (arming is
    /// refused before); the autopilot's own default when absent.
    #[arg(long, value_name = "SECONDS", requires = "sitl")]
    sitl_boot_delay: Option<f64>,
    /// Bundled SITL: all vehicles behind one UDP port, told apart by system id.
    #[arg(long, requires = "sitl")]
    sitl_shared_port: bool,
    /// MAVLink 2 signing key file (64 hex digits or 32 raw bytes): everything sent is signed
    /// and only correctly signed, fresh frames are accepted. Overrides the scenario's
    /// `mission.signing_key`; with --sitl the bundled SITL holds the same key.
    #[arg(long, value_name = "FILE")]
    signing_key: Option<PathBuf>,
    /// Turn off, at connect, the streams the companion never reads (ATTITUDE,
    /// GLOBAL_POSITION_INT, SYS_STATUS, HOME_POSITION). Default: true with --sitl, false for
    /// real vehicles, whose link a ground station may share.
    #[arg(long, value_name = "BOOL")]
    quiet_streams: Option<bool>,
    /// Treat every vehicle as this autopilot instead of detecting it from HEARTBEAT.
    #[arg(long)]
    flavour: Option<proto::autopilot::Flavour>,
    /// Land every vehicle at the end.
    #[arg(long)]
    land: bool,
    /// Seed of the start positions (overrides the file's run.seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Do not draw the figures and index.html into the output directory.
    #[arg(long)]
    pub no_plots: bool,
    /// With --sitl: no sockets; the companion and the simulated vehicles in one process on
    /// one virtual clock (deterministic, as fast as the host computes).
    #[arg(long, requires = "sitl")]
    in_memory: bool,
}

#[cfg(feature = "sitl")]
fn parse_kill(s: &str) -> Result<(usize, std::time::Duration)> {
    let (i, t) = s
        .split_once('@')
        .with_context(|| format!("--kill {s}: expected INDEX@SECONDS"))?;
    let i: usize = i
        .parse()
        .with_context(|| format!("--kill {s}: bad vehicle index"))?;
    let t: f64 = t.parse().with_context(|| format!("--kill {s}: bad time"))?;
    Ok((i, flags::seconds("--kill", t, MAX_SIM_SECONDS)?))
}

#[cfg(feature = "sitl")]
fn parse_link_down(s: &str) -> Result<(std::time::Duration, std::time::Duration)> {
    let (a, b) = s
        .split_once(':')
        .with_context(|| format!("--link-down {s}: expected FROM:TO seconds"))?;
    let n = |v: &str| -> Result<f64> {
        v.parse()
            .with_context(|| format!("--link-down {s}: `{v}` is not a number"))
    };
    let (a, b) = (
        flags::seconds("--link-down", n(a)?, MAX_SIM_SECONDS)?,
        flags::seconds("--link-down", n(b)?, MAX_SIM_SECONDS)?,
    );
    anyhow::ensure!(a < b, "--link-down {s}: FROM must come before TO");
    Ok((a, b))
}

/// Longest sim time a flag may name (a week).
pub const MAX_SIM_SECONDS: f64 = 7.0 * 86_400.0;

#[cfg(feature = "sitl")]
fn sitl_options(a: &FlightArgs) -> Result<Option<companion::fly::SitlOptions>> {
    if !a.sitl {
        return Ok(None);
    }
    let mut o = companion::fly::SitlOptions::new(a.sitl_flavour);
    o.lockstep = a.lockstep;
    o.speedup = flags::positive("--speedup", a.speedup, 10_000.0)?;
    o.ideal = a.ideal;
    o.faults.loss = flags::probability("--loss", a.loss)?;
    o.faults.jitter = flags::millis("--jitter-ms", a.jitter_ms, 10_000.0)?;
    o.faults.link_down = a.link_down.as_deref().map(parse_link_down).transpose()?;
    o.kill = a
        .kill
        .iter()
        .map(|k| parse_kill(k))
        .collect::<Result<_>>()?;
    o.shared_port = a.sitl_shared_port;
    o.boot_delay = a
        .sitl_boot_delay
        .map(|s| flags::seconds("--sitl-boot-delay", s, 3600.0))
        .transpose()?;
    Ok(Some(o))
}

/// The flight's signing key: the flag's file, else the scenario's.
fn signing_key(a: &FlightArgs, sc: &Scenario) -> Result<Option<proto::signing::Key>> {
    use proto::signing::Key;
    if let Some(p) = &a.signing_key {
        return Ok(Some(Key::load(p).context("--signing-key")?));
    }
    match sc.signing_key_file() {
        Some(p) => Ok(Some(Key::load(&p).with_context(|| {
            format!("{}: field `mission.signing_key`", sc.source.display())
        })?)),
        None => Ok(None),
    }
}

impl FlightArgs {
    /// The flight these flags ask for.
    pub fn options(&self, sc: Scenario, out: PathBuf) -> Result<FlyOptions> {
        let seed = self.seed.unwrap_or(sc.run.seed);
        let mut opts = FlyOptions::new(sc, seed, out);
        opts.land = self.land;
        opts.flavour = self.flavour;
        opts.quiet_streams = self.quiet_streams;
        opts.signing_key = signing_key(self, &opts.scenario)?;
        #[cfg(feature = "sitl")]
        {
            opts.sitl = sitl_options(self)?;
            if let Some(s) = &mut opts.sitl {
                s.signing_key = opts.signing_key.clone();
            }
            opts.in_memory = self.in_memory;
        }
        #[cfg(not(feature = "sitl"))]
        anyhow::ensure!(
            !self.sitl,
            "--sitl: this build has no bundled SITL (it was built without the `sitl` feature)"
        );
        Ok(opts)
    }
}

/// Flies `opts` on the runtime its kind of flight wants.
pub fn run_flight(opts: FlyOptions) -> Result<companion::fly::FlyReport> {
    let rt = companion::fly::driver::runtime(&opts).context("cannot start the async runtime")?;
    let r = rt.block_on(companion::fly::fly(opts))?;
    #[cfg(feature = "sitl")]
    if let Some(s) = &r.sitl {
        tracing::info!(
            sim_time_s = s.sim_time_s,
            collisions = s.collisions.len(),
            min_pair_distance_m = s.min_pair_distance_m,
            min_obstacle_clearance_m = s.min_obstacle_clearance_m,
            "bundled SITL finished"
        );
    }
    Ok(r)
}

/// Whether a flight was safe: its telemetry, and with the bundled SITL its own collision
/// report too.
pub fn safe(r: &companion::fly::FlyReport) -> bool {
    #[cfg(feature = "sitl")]
    let safe = r.summary.safe && r.sitl.as_ref().is_none_or(|s| s.collisions.is_empty());
    #[cfg(not(feature = "sitl"))]
    let safe = r.summary.safe;
    safe
}
