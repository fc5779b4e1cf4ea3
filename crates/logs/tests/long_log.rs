//! A 1-hour log at 1 kHz replays in bounded memory (ignored by default: about a
//! minute; run with `cargo test --release -p terrastride-logs --test long_log --
//! --ignored --nocapture`). The log is generated as it is read (nothing on disk), so the
//! figure is the parser + phase + binner throughput, and the peak resident memory (VmHWM)
//! is compared between a 6-minute and the 1-hour log.

use std::time::Instant;

use terrastride_logs::map::RobotMap;
use terrastride_logs::replay::replay_csv;
use terrastride_logs::synth::{SynthConfig, SynthLog};

fn peak_rss_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse().ok())
        })
        .unwrap_or(0)
}

fn run(duration_s: f64) -> (f64, u64, f64, usize) {
    let cfg = SynthConfig {
        duration_s,
        rate_hz: 1000.0,
        servo_rate_hz: Some(250.0),
        position_noise_rad: 0.003,
        load_noise_nm: 0.05,
        jitter_frac: 0.2,
        drop_prob: 0.01,
        duplicate_prob: 0.001,
        nan_prob: 0.001,
        gap_every_s: 300.0,
        gap_s: 2.0,
        ..SynthConfig::default()
    };
    let start = Instant::now();
    let mut reports = 0usize;
    let (s, _) = replay_csv(
        SynthLog::new(cfg),
        "hour.csv",
        &RobotMap::quadruped(),
        |_| reports += 1,
    )
    .unwrap();
    let wall = start.elapsed().as_secs_f64();
    assert!(s.phased_share > 0.9, "phased {}", s.phased_share);
    assert!(
        s.cycles.len() as f64 > 0.9 * duration_s,
        "{} cycles",
        s.cycles.len()
    );
    (wall, s.reader.rows, s.phased_share, reports)
}

#[test]
#[ignore = "about a minute: one hour of 1 kHz telemetry"]
fn one_hour_1khz_log_replays_in_bounded_memory() {
    let (w1, rows1, _, _) = run(360.0);
    let rss_short = peak_rss_kib();
    let (w2, rows2, share, reports) = run(3600.0);
    let rss_long = peak_rss_kib();
    println!(
        "long log: 6 min {rows1} rows in {w1:.2} s ({:.0} rows/s); 1 h {rows2} rows in {w2:.2} s ({:.0} rows/s, {:.0} signal samples/s at 16 signals per row; generation of the CSV included); phased {share:.3}, {reports} cycle reports; peak RSS after 6 min {rss_short} KiB, after 1 h {rss_long} KiB",
        rows1 as f64 / w1,
        rows2 as f64 / w2,
        rows2 as f64 * 16.0 / w2
    );
    // Bounded: the hour may not need more than 8 MiB beyond the 6 minutes (the only growing
    // state is 24 bytes per detected cycle).
    assert!(
        rss_long < rss_short + 8 * 1024,
        "{rss_short} → {rss_long} KiB"
    );
}
