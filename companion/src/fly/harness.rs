//! A flight in memory: the flight core wired to the bundled SITL's pure fleet (with its seeded
//! link faults) on one virtual clock, no sockets and no wall clock in the loop.
//!
//! Datagrams pass between the two at the virtual time they are sent (the fleet's fault pipes
//! add loss, latency, jitter, duplication and reordering in that time), and time jumps to the
//! earlier of the two deadlines. A run is a function of the scenario, the seed and the options:
//! the same bytes every time, as fast as the host computes, whatever else the machine does.

use super::driver::{FlyOptions, FlyReport, ProgressLine, port_map};
use super::flight::{CoreOptions, FlightCore};
use super::outbox::Output;
use super::record::FlightRecord;
use super::spec::VehicleSpec;
use anyhow::{Context, Result, bail};
use proto::autopilot::{network, system_id};
use proto::endpoint::Endpoint;
use sitl_sim::fleet::{Fleet, Route};
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::time::{Duration, Instant};

/// A virtual flight that has not finished after this much flight time is stopped (longer
/// than the longest soak a flag may ask for, a week).
const TIME_LIMIT: Duration = Duration::from_secs(8 * 24 * 3600);
/// Where the in-memory vehicles "listen": addresses that never touch a socket.
const BASE_PORT: u16 = 40_000;

/// Vehicle `i`'s address: its own port, or its network's shared one (on 127.0.1.1, so the
/// two kinds never meet).
fn address(i: usize, shared: bool) -> SocketAddr {
    if shared {
        let port = BASE_PORT + network(i) as u16;
        SocketAddr::new(IpAddr::V4(Ipv4Addr::new(127, 0, 1, 1)), port)
    } else {
        SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), BASE_PORT + 1 + i as u16)
    }
}

/// Which way a datagram goes, for a [`Tap`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    ToVehicle,
    FromVehicle,
}

/// Sees every datagram (flight time, direction, vehicle index, bytes) and returns whether it
/// passes: how tests cut one stream of one vehicle, or forge and corrupt traffic.
pub type Tap<'a> = dyn FnMut(Duration, Direction, usize, &[u8]) -> bool + 'a;

/// What a test does to an in-memory flight besides its options.
pub struct Hooks<'a> {
    /// Sees every datagram; drops those it returns false for.
    pub tap: Box<Tap<'a>>,
    /// The operator's Ctrl-C at this flight time.
    pub interrupt_at: Option<Duration>,
    /// The companion stalls over `[from, to)`: nothing reaches it, and what the vehicles sent
    /// meanwhile arrives at `to` at once (as the kernel hands over a stopped process's queue).
    pub stall: Option<(Duration, Duration)>,
    /// Datagrams that reach the companion from elsewhere: (time, source address, the vehicle
    /// whose link they arrive on, bytes). A forger on the network.
    pub inject: Vec<(Duration, SocketAddr, usize, Vec<u8>)>,
}

impl Default for Hooks<'_> {
    fn default() -> Self {
        Self {
            tap: Box::new(|_, _, _, _| true),
            interrupt_at: None,
            stall: None,
            inject: Vec::new(),
        }
    }
}

/// Flies `opts` (which must name the bundled SITL) in memory.
pub fn fly_in_memory(opts: &FlyOptions) -> Result<FlyReport> {
    fly_in_memory_with(opts, Hooks::default())
}

/// Like [`fly_in_memory`], with a test's `hooks`.
pub fn fly_in_memory_with(opts: &FlyOptions, hooks: Hooks<'_>) -> Result<FlyReport> {
    let Hooks {
        mut tap,
        mut interrupt_at,
        stall,
        mut inject,
    } = hooks;
    inject.sort_by_key(|d| d.0);
    let mut inject = std::collections::VecDeque::from(inject);
    let sc = &opts.scenario;
    let Some(rig) = &opts.sitl else {
        bail!("an in-memory flight needs the bundled SITL (--sitl)");
    };
    let wall = Instant::now();
    // One virtual clock for both sides: the fleet's signing time is the companion's.
    let epoch_us = proto::clock::unix_us();
    let cfg =
        sitl_sim::rig::fleet_config(sc, opts.seed, rig, epoch_us).context("the bundled SITL")?;
    let n = cfg.vehicles.len();
    let shared = rig.shared_port;
    let specs: Vec<VehicleSpec> = cfg
        .origins
        .iter()
        .enumerate()
        .map(|(i, &origin)| VehicleSpec {
            system_id: system_id(i),
            origin,
            flavour: opts.flavour,
            endpoint: Endpoint::UdpOut(address(i, shared)),
        })
        .collect();
    let mut fleet = Fleet::new(cfg);
    let mut core = FlightCore::new(
        sc,
        specs.clone(),
        CoreOptions {
            land: opts.land,
            epoch_us,
            tlog: true,
            signing_key: opts.signing_key.clone(),
            quiet_streams: opts.quiet_streams(),
            soak: opts.soak,
        },
    )?;
    let map = port_map(&specs, |_| "memory".into());
    let mut rec = FlightRecord::create(sc, &opts.out, opts.soak.is_some(), false)?;
    let mut progress = opts.soak.is_some().then(ProgressLine::new);
    let route_of = |to: SocketAddr| -> Option<Route> {
        if shared {
            return Some(Route::Shared(usize::from(
                to.port().checked_sub(BASE_PORT)?,
            )));
        }
        let k = usize::from(to.port().checked_sub(BASE_PORT + 1)?);
        (k < n).then_some(Route::Vehicle(k))
    };

    let mut now = Duration::ZERO;
    let mut held: Vec<(usize, Vec<u8>)> = Vec::new();
    loop {
        let deadline = loop {
            match core.poll_output() {
                Output::Transmit(t) => match route_of(t.to) {
                    Some(r) => {
                        if tap(now, Direction::ToVehicle, t.vehicle, &t.bytes) {
                            fleet.on_datagram(r, &t.bytes, |_| {})
                        }
                    }
                    None => tracing::debug!(to = %t.to, "no simulated vehicle there"),
                },
                Output::Event(e) => rec.on_event(e)?,
                Output::Timeout(d) => break d,
            }
        };
        rec.flush_tlog(&mut core)?;
        if rec.outcome().is_some() {
            break;
        }
        if let Some(p) = &mut progress {
            p.show(&rec);
        }
        // What the fleet has for `now` (its answers to what it was just given, too).
        fleet.advance(now);
        let stalled = stall.is_some_and(|(a, b)| now >= a && now < b);
        let mut delivered = false;
        while let Some((i, bytes)) = fleet.poll_transmit() {
            if tap(now, Direction::FromVehicle, i, &bytes) {
                held.push((i, bytes));
            }
        }
        if !stalled {
            for (i, bytes) in held.drain(..) {
                delivered = true;
                let from = address(i, shared);
                core.handle_datagram(now, core.link_of(i), from, &bytes);
            }
        }
        if delivered {
            continue;
        }
        if deadline <= now && !stalled {
            core.handle_timeout(now);
            continue;
        }
        while inject.front().is_some_and(|d| d.0 <= now) {
            let (_, from, v, bytes) = inject.pop_front().expect("checked");
            core.handle_datagram(now, core.link_of(v), from, &bytes);
        }
        if let Some(t) = interrupt_at.filter(|&t| t <= now) {
            core.interrupt(t.max(now));
            interrupt_at = None;
            continue;
        }
        let mut next = fleet.poll_timeout();
        match stall {
            Some((_, b)) if stalled => next = next.min(b),
            _ => next = next.min(deadline),
        }
        if let Some(t) = interrupt_at {
            next = next.min(t);
        }
        if let Some(d) = inject.front() {
            next = next.min(d.0);
        }
        if next > TIME_LIMIT {
            bail!("the in-memory flight did not finish within {TIME_LIMIT:?} of flight time");
        }
        // The fleet may report a deadline it has just served; time still moves on.
        now = next.max(now + Duration::from_nanos(1));
    }
    if let Some(p) = &progress {
        p.done();
    }
    let finished = rec.finish(
        &mut core,
        sc,
        opts.seed,
        "virtual",
        wall.elapsed().as_secs_f64(),
    )?;
    Ok(FlyReport::new(finished, map, Some(fleet.summary())))
}
