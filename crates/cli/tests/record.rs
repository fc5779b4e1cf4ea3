//! Issue 4: `--record FILE.mcap` on `walk` and `adapt`, and `replay FILE.mcap` from the CLI.

use std::process::Command;

fn terrastride(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_terrastride"))
        .args(args)
        .output()
        .expect("run terrastride")
}

#[test]
fn issue4_cli_walk_records_mcap_and_replay_explains_what_it_replays() {
    let dir = std::env::temp_dir().join(format!("terrastride-cli-record-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("walk.mcap");
    let _ = std::fs::remove_file(&log);
    let l = log.to_str().unwrap();
    let o = terrastride(&[
        "walk",
        "--terrain",
        "concrete",
        "--leg-height",
        "30",
        "--stride",
        "120",
        "--duration",
        "2",
        "--record",
        l,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (read, damage) = terrastride_lab::record::read_log(&log);
    assert!(damage.is_none(), "{damage:?}");
    assert_eq!(read.header.as_ref().unwrap().kind, "walk");
    assert!(read.ticks.len() >= 190, "{} ticks", read.ticks.len());
    assert!(read.ticks.iter().any(|(_, t)| !t.servo.is_empty()));
    // Recording again onto the same file is refused, not overwritten.
    let o = terrastride(&[
        "walk",
        "--terrain",
        "concrete",
        "--leg-height",
        "30",
        "--stride",
        "120",
        "--duration",
        "1",
        "--record",
        l,
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("exists"));
    // A walk log is for viewing; replay says so.
    let o = terrastride(&["replay", l]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("walk") && e.contains("adapt"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn issue4_cli_adapt_rejects_out_of_bounds_gaits_with_the_bounds() {
    let o = terrastride(&["adapt", "--terrain", "concrete", "--leg-height", "10"]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("leg height 20–50 mm"), "{e}");
    let o = terrastride(&["adapt", "--terrain", "lava"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("concrete"));
}
