//! Runs 18 emulated AX-12A servos on a pseudo-terminal until killed, so the bus can be tried by
//! hand: `cargo run -p terrastride-dxl --example emulator [seconds]`, then
//! `terrastride scan --port <the path it prints>`.

use std::time::Duration;

use terrastride_dxl::emulator::{Emulator, EmulatorConfig, KinematicBackend};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let seconds: u64 = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(u64::MAX / 2);
    let em = Emulator::spawn_pty(EmulatorConfig::default(), KinematicBackend::new())?;
    println!("{}", em.port_path().ok_or("pty has no path")?);
    std::thread::sleep(Duration::from_secs(seconds));
    println!("{:?}", em.stats());
    Ok(())
}
