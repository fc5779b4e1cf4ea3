//! What the CLI tests share: running the binary, temporary files, a short walk.
#![allow(dead_code)] // each test file uses its own part

use std::path::PathBuf;
use std::process::{Command, Output};

/// The topics of every terrastride log (a sweep's add `/terrastride/trial` and
/// `/terrastride/trial_result`).
pub const TOPICS: [&str; 8] = [
    "/terrastride/header",
    "/telemetry/servo",
    "/telemetry/bus_current",
    "/ground_truth",
    "/gait/goals",
    "/gait/phase",
    "/gait/cycle",
    "/tf",
];

/// Serialises the tests of one test binary that run real-time emulators: each drives a
/// pseudo-terminal bus against the wall clock, so two at once on a small machine starve
/// each other. Hold the guard for the whole test.
pub fn realtime_lock() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    // A test that failed while holding it poisons it; the next test still runs.
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// Run the `terrastride` binary to the end.
pub fn terrastride(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_terrastride"))
        .args(args)
        .output()
        .expect("run terrastride")
}

/// A path `name` that does not exist, in a directory of this test process.
pub fn temp_file(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("terrastride-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    let _ = std::fs::remove_file(&p);
    p
}

/// `walk` on concrete at L_H 30 mm, S_L 120 mm for `duration` s, then `more` arguments.
pub fn walk<'a>(duration: &'a str, more: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec![
        "walk",
        "--terrain",
        "concrete",
        "--leg-height",
        "30",
        "--stride",
        "120",
        "--duration",
        duration,
    ];
    v.extend_from_slice(more);
    v
}
