//! `--engine` on the command line: a build without MuJoCo refuses it by name and says how to
//! get it; a build with it walks on MuJoCo and compares the engines with `engines`.

mod common;

use common::{terrastride, walk};

#[cfg(not(feature = "mujoco"))]
#[test]
fn an_engine_this_build_lacks_is_refused_with_how_to_build_it() {
    for args in [
        walk("3", &["--engine", "mujoco", "--json"]),
        vec!["engines", "--no-adapt"],
    ] {
        let o = terrastride(&args);
        assert!(!o.status.success(), "{args:?} exits non-zero");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains("no MuJoCo") && err.contains("--features mujoco"),
            "{args:?}: {err}"
        );
        assert!(o.stdout.is_empty(), "{args:?} printed a result");
    }
}

#[cfg(feature = "mujoco")]
fn json(args: &[&str]) -> serde_json::Value {
    let o = terrastride(args);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap()
}

#[cfg(feature = "mujoco")]
#[test]
fn walk_names_its_engine_and_both_engines_walk_alike() {
    let rapier = json(&walk("4", &["--json"]));
    let mujoco = json(&walk("4", &["--engine", "mujoco", "--json"]));
    assert_eq!(rapier["engine"], "rapier");
    assert_eq!(mujoco["engine"], "mujoco");
    let d = |v: &serde_json::Value| v["distance_m"].as_f64().unwrap();
    assert!(d(&rapier) > 0.3, "{}", d(&rapier));
    assert!(
        (d(&mujoco) - d(&rapier)).abs() < 0.05 * d(&rapier),
        "{} {}",
        d(&mujoco),
        d(&rapier)
    );
}

#[cfg(feature = "mujoco")]
#[test]
fn engines_reports_every_criterion_and_finding_on_both_engines() {
    let r = json(&[
        "engines",
        "--terrains",
        "concrete,carpet,mulch",
        "--duration",
        "5",
        "--no-adapt",
        "--json",
    ]);
    let criteria = r["criteria"].as_array().unwrap();
    let names: Vec<&str> = criteria
        .iter()
        .map(|c| c["quantity"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["distance", "mean bus current"]);
    for c in criteria {
        assert_eq!(c["met"], true, "{c}");
        assert!(c["worst_pct"].as_f64().unwrap() < 10.0, "{c}");
    }
    assert_eq!(r["resistance_order"][0], r["resistance_order"][1]);
    for f in r["findings"].as_array().unwrap() {
        assert_eq!(f["rapier"], true, "{f}");
        assert_eq!(f["mujoco"], true, "{f}");
    }
    assert_eq!(r["terrains"].as_array().unwrap().len(), 3);
}
