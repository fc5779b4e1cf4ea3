//! Per-servo telemetry rate against the emulator on a pseudo-terminal (BENCHMARKS.md,
//! "Dynamixel bus").
//!
//! Polls the 8-byte telemetry block (Present Position … Present Temperature) of 18 emulated
//! AX-12A servos round-robin, with and without a SYNC WRITE of all goals every 20 ms (a 50 Hz
//! control tick), at the factory return delay (500 µs) and at 0, and prints the rates.
//!
//! `cargo run --release -p terrastride-dxl --example telemetry_rate [seconds] [baud]`

use std::time::{Duration, Instant};

use terrastride_dxl::SyncWrite;
use terrastride_dxl::ax12;
use terrastride_dxl::bus::{BusConfig, SerialBus};
use terrastride_dxl::emulator::{Emulator, EmulatorConfig, KinematicBackend};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let seconds: f64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(3.0);
    let baud: u32 = args
        .next()
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(1_000_000);
    let baud_register = ax12::BaudRate::from_bps(baud).ok_or("no AX-12A baud near that")?;
    println!(
        "{:>10} {:>9} {:>10} {:>11} {:>11} {:>11} {:>9}",
        "baud", "delay_us", "sync_write", "min_hz", "mean_hz", "wire_hz", "timeouts"
    );
    for delay_register in [250u8, 0] {
        for sync in [false, true] {
            let em = Emulator::spawn_pty(
                EmulatorConfig {
                    baud_register: baud_register.0,
                    return_delay_register: delay_register,
                    ..EmulatorConfig::default()
                },
                KinematicBackend::new(),
            )?;
            let path = em.port_path().ok_or("pty has no path")?.to_owned();
            let config = BusConfig {
                baud,
                return_delay: Duration::from_micros(u64::from(delay_register) * 2),
                ..BusConfig::default()
            };
            let mut bus = SerialBus::open(&path, config)?;
            let mut goals = SyncWrite::new(ax12::GOAL_POSITION.address, 2)?;
            for id in 1..=18u8 {
                goals.push(id, &512u16.to_le_bytes())?;
            }
            let t0 = Instant::now();
            let mut next_tick = t0;
            'poll: loop {
                for id in 1..=18 {
                    if t0.elapsed().as_secs_f64() > seconds {
                        break 'poll;
                    }
                    if sync && Instant::now() >= next_tick {
                        bus.sync_write(&goals)?;
                        next_tick += Duration::from_millis(20);
                    }
                    let _ = bus.read_telemetry(id);
                }
            }
            let rates: Vec<f64> = (1..=18)
                .filter_map(|id| bus.stats().servo(id).and_then(|s| s.read_rate_hz()))
                .collect();
            let min = rates.iter().copied().fold(f64::INFINITY, f64::min);
            let mean = rates.iter().sum::<f64>() / rates.len().max(1) as f64;
            // What the wire and the return delay alone allow per servo.
            let per_read = config.wire_time(8) + config.return_delay + config.wire_time(14);
            let wire_hz = 1.0 / (18.0 * per_read.as_secs_f64());
            println!(
                "{baud:>10} {:>9} {sync:>10} {min:>11.1} {mean:>11.1} {wire_hz:>11.1} {:>9}",
                u32::from(delay_register) * 2,
                bus.stats().timeouts
            );
        }
    }
    Ok(())
}
