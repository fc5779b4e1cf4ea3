//! Write a synthetic trotting-quadruped log whose feet lift off a quarter cycle before the
//! hip's turning point, with foot-contact columns, and the robot map that reads it: the log
//! of the logs guide's "Where the sections lie".
//!
//! ```sh
//! cargo run -p terrastride-logs --example synthetic_trot -- trot-demo
//! cargo run --release -- replay trot-demo/trot.csv --map trot-demo/map.toml --detect-stance --out trot-demo/out
//! ```

use std::io::{Read, Write};
use std::path::PathBuf;

use terrastride_logs::synth::{SynthConfig, SynthLog, quadruped_map_with_contacts_toml};

fn main() -> std::io::Result<()> {
    let dir = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "trot-demo".into()),
    );
    std::fs::create_dir_all(&dir)?;
    // 3.3 Hz, a logger at 820 rows/s over servos that update at 50 Hz (sample-and-hold),
    // current-like load noise; lift-off at −90° of the leg's phase, 60 % stance.
    let cfg = SynthConfig::fast_trot(1);
    let mut csv = String::new();
    SynthLog::new(cfg).read_to_string(&mut csv)?;
    std::fs::write(dir.join("trot.csv"), csv)?;
    std::fs::write(dir.join("map.toml"), quadruped_map_with_contacts_toml())?;
    // Not println!: a closed pipe (`| head`) is no reason to panic.
    let _ = writeln!(
        std::io::stdout(),
        "wrote {0}/trot.csv and {0}/map.toml; try\n  terrastride replay {0}/trot.csv --map {0}/map.toml --detect-stance",
        dir.display()
    );
    Ok(())
}
