//! Real PX4 and ArduPilot SITL instances for tests, started with the autopilots' start scripts
//! and stopped (SIGTERM) when dropped.
//!
//! The scripts are found in `$VSHAPE_PX4_DIR` / `$VSHAPE_ARDUPILOT_DIR` (a directory holding
//! `start-px4` or `start-ardupilot` with the contract of `../shared/autopilots/README.md`:
//! `start-px4 N WORKDIR`, `start-ardupilot N WORKDIR [BASE_PORT] [SPEEDUP]`, one line
//! `index pid workdir` per instance), else in `../shared/autopilots/`. Where neither is there a
//! test says so in one line and skips, unless `VSHAPE_REQUIRE=1` (set by CI, where the
//! autopilots are part of the machine) turns the skip into a failure.

use crate::require;
use crate::scratch::Scratch;
use proto::autopilot::Flavour;
use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Mutex, MutexGuard};
use std::time::Duration;

/// Real autopilots bind fixed ports per instance: only one set runs at a time.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// ArduPilot instance I sends to BASE + 10 I; a base away from 14550 keeps clear of ground
/// stations and of PX4's GCS link.
pub const ARDUPILOT_BASE_PORT: u16 = 14_650;

fn script_name(f: Flavour) -> &'static str {
    match f {
        Flavour::Px4 => "start-px4",
        Flavour::ArduPilot => "start-ardupilot",
    }
}

fn env_name(f: Flavour) -> &'static str {
    match f {
        Flavour::Px4 => "VSHAPE_PX4_DIR",
        Flavour::ArduPilot => "VSHAPE_ARDUPILOT_DIR",
    }
}

/// The start script of `flavour`, if this machine has one.
pub fn start_script(f: Flavour) -> Option<PathBuf> {
    let dir = match std::env::var_os(env_name(f)) {
        Some(d) => PathBuf::from(d),
        None => crate::repo_path("../shared/autopilots"),
    };
    let s = dir.join(script_name(f));
    s.is_file().then_some(s)
}

/// One running instance, as a flight reaches it.
#[derive(Clone, Debug)]
pub struct Instance {
    pub pid: u32,
    pub workdir: PathBuf,
    pub system_id: u8,
    /// Where the companion listens for it (`udpin`): the autopilot sends there.
    pub listen: SocketAddr,
}

impl Instance {
    pub fn url(&self) -> String {
        format!("udpin:{}", self.listen)
    }

    pub fn console(&self) -> String {
        std::fs::read_to_string(self.workdir.join("out.log")).unwrap_or_default()
    }
}

/// How many times a test flies when an autopilot's own simulation fails under it
/// ([`Autopilots::own_fault`]).
pub const ATTEMPTS: usize = 2;

pub struct Autopilots {
    pub flavour: Flavour,
    pub instances: Vec<Instance>,
    /// The shell that ran the start script and stays, as the instances' parent, until they end.
    parent: std::process::Child,
    /// The instances' directories (logs, parameters, storage), removed after they are killed.
    _work: Scratch,
    _turn: MutexGuard<'static, ()>,
}

/// PX4's `bin/px4-*` aliases must be executables (symlinks to `px4`); where a copy turned them
/// into plain files, a directory of real symlinks put first in PATH stands in for them.
fn px4_alias_shim(script: &Path, work: &Path) -> Option<PathBuf> {
    use std::os::unix::fs::PermissionsExt;
    let bin = script.parent()?.join("px4").join("bin");
    let px4 = bin.join("px4");
    let shim = work.join("px4-aliases");
    std::fs::create_dir_all(&shim).ok()?;
    let mut needed = false;
    for e in std::fs::read_dir(&bin).ok()?.flatten() {
        let name = e.file_name();
        let n = name.to_string_lossy();
        if !n.starts_with("px4-") || n.ends_with(".sh") {
            continue;
        }
        let exec = e
            .metadata()
            .map(|m| m.permissions().mode() & 0o111 != 0)
            .unwrap_or(false);
        if !exec {
            needed = true;
            let _ = std::os::unix::fs::symlink(&px4, shim.join(&*name));
        }
    }
    needed.then_some(shim)
}

impl Autopilots {
    /// Starts `n` instances of `flavour` (ArduPilot at `speedup`), or `None` after one line
    /// saying why they are not here.
    pub fn start(flavour: Flavour, n: usize, speedup: f64) -> Option<Autopilots> {
        let Some(script) = start_script(flavour) else {
            require(&format!(
                "no {flavour} SITL: set {} or provide ../shared/autopilots/{}",
                env_name(flavour),
                script_name(flavour)
            ));
            return None;
        };
        let turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let work = Scratch::made("vshape", &format!("{flavour}-{}", unique()));
        // ArduPilot's SITL exits when the process that started it dies, and the start script
        // starts each instance as its own child and then returns: instances that look at their
        // parent after the script has gone exit at boot (seen here: one or two of three, at
        // random). So the script runs inside a shell that then waits, as their parent, for as
        // long as they live.
        let mut cmd = Command::new("bash");
        cmd.arg("-c")
            .arg(r#". "$0" "$@"; wait"#)
            .arg(&script)
            .arg(n.to_string())
            .arg(&*work);
        if flavour == Flavour::ArduPilot {
            cmd.arg(ARDUPILOT_BASE_PORT.to_string())
                .arg(speedup.to_string());
        }
        if flavour == Flavour::Px4
            && let Some(shim) = px4_alias_shim(&script, &work)
        {
            let path = std::env::var("PATH").unwrap_or_default();
            cmd.env("PATH", format!("{}:{path}", shim.display()));
        }
        let mut parent = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("run the autopilot start script");
        let stdout = parent.stdout.take().expect("the script's output");
        let instances = BufReader::new(stdout)
            .lines()
            .take(n)
            .map_while(Result::ok)
            .filter_map(|l| {
                let mut f = l.split_whitespace();
                let i: usize = f.next()?.parse().ok()?;
                let pid: u32 = f.next()?.parse().ok()?;
                let workdir = PathBuf::from(f.next()?);
                let port = match flavour {
                    Flavour::Px4 => 14_540 + i as u16,
                    Flavour::ArduPilot => ARDUPILOT_BASE_PORT + 10 * i as u16,
                };
                Some(Instance {
                    pid,
                    workdir,
                    system_id: (i + 1) as u8,
                    listen: SocketAddr::from(([127, 0, 0, 1], port)),
                })
            })
            .collect::<Vec<_>>();
        assert_eq!(instances.len(), n, "one line per instance from the script");
        eprintln!(
            "started {n} real {flavour} SITL instance(s) in {}",
            work.display()
        );
        Some(Autopilots {
            flavour,
            instances,
            parent,
            _work: work,
            _turn: turn,
        })
    }

    /// Kills instance `i` at once (SIGKILL: a vehicle that dies in flight says nothing).
    pub fn kill(&self, i: usize) {
        signal(self.instances[i].pid, "KILL");
    }

    /// The first line where an autopilot reports a fault of its own simulation: a sensor that
    /// stopped delivering (PX4 `[sensors] ... TIMEOUT`), or the position controller's blind
    /// land, which PX4 chooses only when its own velocity estimate is gone (invalid set-points
    /// with a valid estimate make it stop and wait instead). On a loaded 2-core machine PX4's
    /// real-time simulation can starve so; a flight then tests the machine, not the companion.
    pub fn own_fault(&self) -> Option<String> {
        self.instances.iter().find_map(|i| {
            i.console()
                .lines()
                .find(|l| {
                    (l.contains("[sensors]") && l.contains("TIMEOUT"))
                        || l.contains("Failsafe: blind land")
                })
                .map(|l| format!("{}: {}", i.workdir.display(), l.trim()))
        })
    }

    /// The consoles of every instance, for a failure message.
    pub fn consoles(&self) -> String {
        self.instances
            .iter()
            .map(|i| {
                let c = i.console();
                let tail: Vec<&str> = c.lines().rev().take(15).collect();
                format!(
                    "--- {} ---\n{}",
                    i.workdir.display(),
                    tail.into_iter().rev().collect::<Vec<_>>().join("\n")
                )
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
}

/// Sends `sig` to `pid`; quietly, since the KILL after a TERM finds most instances gone.
fn signal(pid: u32, sig: &str) {
    let _ = Command::new("kill")
        .arg(format!("-{sig}"))
        .arg(pid.to_string())
        .stderr(Stdio::null())
        .status();
}

impl Drop for Autopilots {
    fn drop(&mut self) {
        for i in &self.instances {
            signal(i.pid, "TERM");
        }
        std::thread::sleep(Duration::from_millis(500));
        for i in &self.instances {
            signal(i.pid, "KILL");
        }
        let _ = self.parent.kill();
        let _ = self.parent.wait();
        if self.flavour == Flavour::Px4 {
            // PX4 leaves its command socket behind in /tmp, one per instance index.
            for i in &self.instances {
                let index = i.system_id - 1;
                let _ = std::fs::remove_file(format!("/tmp/px4-sock-{index}"));
            }
        }
        // Let the ports go before the next set binds them.
        std::thread::sleep(Duration::from_millis(500));
    }
}

fn unique() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    N.fetch_add(1, Ordering::Relaxed)
}
