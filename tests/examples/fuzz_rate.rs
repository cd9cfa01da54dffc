//! Datagrams per second that the companion's flight core and the simulated fleet take under
//! fuzz (the mix of the fuzz tests: random, truncated, bit-flipped, CRC-valid wild frames).
//!
//! `cargo run --release -p integration-tests --example fuzz_rate -- [datagrams]` (10^7 by
//! default). Only the handling is timed, not making the datagrams; it prints the median of
//! the per-chunk rates and the whole-run rate for each side.

use companion::fly::outbox::Output;
use integration_tests::flights::narrow_passage;
use integration_tests::fuzz::{ALL, Fuzzer, flight_core, hostile};
use proto::autopilot::Flavour;
use sitl_sim::fleet::{Fleet, Route};
use sitl_sim::rig::{RigOptions, fleet_config};
use std::time::{Duration, Instant};

const CHUNK: usize = 100_000;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Runs `handle` over `total` datagrams made by `make`, chunk by chunk.
fn measure<T>(
    total: usize,
    mut make: impl FnMut(usize) -> (T, Vec<u8>),
    mut handle: impl FnMut(usize, &T, &[u8]),
) -> (f64, f64, usize) {
    let (mut rates, mut busy, mut bytes) = (Vec::new(), Duration::ZERO, 0);
    let mut k = 0;
    while k < total {
        let n = CHUNK.min(total - k);
        let chunk: Vec<(T, Vec<u8>)> = (k..k + n).map(&mut make).collect();
        bytes += chunk.iter().map(|c| c.1.len()).sum::<usize>();
        let t = Instant::now();
        for (j, (v, d)) in chunk.iter().enumerate() {
            handle(k + j, v, d);
        }
        let dt = t.elapsed();
        busy += dt;
        rates.push(n as f64 / dt.as_secs_f64());
        k += n;
    }
    (median(rates), total as f64 / busy.as_secs_f64(), bytes)
}

fn main() {
    let total: usize = std::env::args()
        .nth(1)
        .map(|a| a.parse().expect("datagrams: a whole number"))
        .unwrap_or(10_000_000);
    let mut core = flight_core();
    let mut fz = Fuzzer::new(11, (1..=5).collect());
    let (median_rate, whole, bytes) = measure(
        total,
        |k| {
            let (from, v, d) = hostile(&mut fz, k, 41_000);
            ((from, v), d)
        },
        |k, &(from, v), d| {
            let now = Duration::from_micros(k as u64 * 10);
            core.handle_datagram(now, core.link_of(v), from, d);
            while !matches!(core.poll_output(), Output::Timeout(_)) {}
        },
    );
    println!(
        "companion flight core: {total} datagrams ({:.0} MB), median {:.3e} datagrams/s per chunk of {CHUNK}, whole run {:.3e}/s",
        bytes as f64 / 1e6,
        median_rate,
        whole
    );
    let sc = narrow_passage();
    let cfg = fleet_config(&sc, 1, &RigOptions::new(Flavour::Px4), 0).expect("fleet");
    let mut fleet = Fleet::new(cfg);
    let mut fz = Fuzzer::new(3, vec![255, 0, 1, 2, 3, 4, 5]);
    let (median_rate, whole, bytes) = measure(
        total,
        |k| (k % 5, fz.datagram(&ALL)),
        |k, v, d| {
            if k % 50 == 0 {
                fleet.advance(Duration::from_millis(k as u64 / 5));
                while fleet.poll_transmit().is_some() {}
            }
            fleet.on_datagram(Route::Vehicle(*v), d, |_| {});
        },
    );
    println!(
        "sitl-sim fleet (PX4): {total} datagrams ({:.0} MB), median {:.3e} datagrams/s per chunk of {CHUNK}, whole run {:.3e}/s",
        bytes as f64 / 1e6,
        median_rate,
        whole
    );
}
