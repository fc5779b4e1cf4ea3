//! `characterise --shard K/N` and `optimum --shard K/N` write parts that `merge` joins into
//! the report the command prints when run whole, byte for byte.

mod common;

use common::{temp_file, terrastride};

fn ok(args: &[&str]) -> String {
    let o = terrastride(args);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}

#[test]
fn a_characterisation_in_parts_merges_into_the_whole_report() {
    let sweep = [
        "characterise",
        "--terrain",
        "carpet",
        "--leg-heights",
        "20,50",
        "--strides",
        "80,160",
        "--cycles",
        "2",
        "--seed",
        "3",
    ];
    let dir = temp_file("characterise-parts");
    let d = dir.to_str().unwrap();
    for k in ["1/2", "2/2"] {
        let mut args = sweep.to_vec();
        args.extend(["--shard", k, "--out", d]);
        let said = ok(&args);
        assert!(
            said.contains("2 gaits") && said.contains("terrastride merge"),
            "{said}"
        );
    }
    for json in [false, true] {
        let mut whole = sweep.to_vec();
        let mut merge = vec!["merge", d];
        if json {
            whole.push("--json");
            merge.push("--json");
        }
        assert_eq!(ok(&merge), ok(&whole), "json {json}");
    }
}

#[test]
fn a_split_run_refuses_what_cannot_be_split_or_merged() {
    let o = terrastride(&[
        "optimum",
        "--terrain",
        "concrete",
        "--shard",
        "3/2",
        "--out",
        "x",
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("is not K/N"));
    let rec = temp_file("split.mcap");
    let o = terrastride(&[
        "characterise",
        "--terrain",
        "concrete",
        "--shard",
        "1/2",
        "--record",
        rec.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("record or stream the whole run"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(o.stdout.is_empty());
}
