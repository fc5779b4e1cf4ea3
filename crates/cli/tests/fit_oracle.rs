//! `terrastride fit` reads the SciPy oracle file as it is and matches SciPy.

use serde_json::Value;
use std::path::PathBuf;
use std::process::Command;

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/trf_case0.json")
}

fn run_fit(extra: &[&str]) -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_terrastride"))
        .args(["fit", "--input"])
        .arg(fixture())
        .arg("--json")
        .args(extra)
        .output()
        .expect("run terrastride");
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON output")
}

fn oracle() -> Value {
    serde_json::from_str(&std::fs::read_to_string(fixture()).unwrap()).unwrap()
}

fn check_fits(ours: &Value) {
    let oracle = oracle();
    for name in ["resistance", "sinkage", "slippage"] {
        let scipy = oracle["characteristics"][name]["scipy_trf_analytic"]["cost"]
            .as_f64()
            .unwrap();
        let cost = ours["characteristics"][name]["cost"].as_f64().unwrap();
        assert!(
            cost <= scipy * (1.0 + 1e-6),
            "{name}: our cost {cost} vs SciPy {scipy}"
        );
        let x = ours["characteristics"][name]["x"].as_array().unwrap();
        assert_eq!(x.len(), 5);
        assert!(ours["characteristics"][name]["nfev"].as_u64().unwrap() > 0);
    }
}

#[test]
fn fit_matches_scipy_costs() {
    check_fits(&run_fit(&[]));
}

#[test]
fn fit_single_start_matches_scipy_costs() {
    check_fits(&run_fit(&["--single-start"]));
}

#[test]
fn fit_solves_canonical_gait_problem() {
    let ours = run_fit(&["--single-start"]);
    let oracle = oracle();
    let j_ref = oracle["gait_canonical"]["J_trf"].as_f64().unwrap();
    let x_ref: Vec<f64> = oracle["gait_canonical"]["x_trf"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    for (jkey, xkey) in [("J", "x"), ("J_local", "x_local")] {
        let j = ours["gait_canonical"][jkey].as_f64().unwrap();
        assert!((j - j_ref).abs() <= 1e-6 * j_ref, "{jkey} {j} vs {j_ref}");
        let x: Vec<f64> = ours["gait_canonical"][xkey]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        // The objective is flat: 1e-6 in J allows ~0.1 mm in P.
        assert!(
            (x[0] - x_ref[0]).abs() < 0.2 && (x[1] - x_ref[1]).abs() < 1.0,
            "{xkey} {x:?} vs {x_ref:?}"
        );
    }
}

#[test]
fn fit_reports_bad_input_with_its_place() {
    let dir = std::env::temp_dir().join(format!("terrastride-fit-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cases = [
        ("{ \"characteristics\": ", "not valid JSON"),
        (
            "{\"characteristics\": {\"sinkage\": {\"LH\": [30, 40], \"SL\": [100], \"y\": [1, 2]}}}",
            "characteristics.sinkage: SL has 1 rows but y has 2",
        ),
        (
            "{\"characteristics\": {\"sinkage\": {\"LH\": [30, \"x\"], \"SL\": [100, 200], \"y\": [1, 2]}}}",
            "characteristics.sinkage.LH[1]: expected a finite number",
        ),
        (
            "{\"characteristics\": {\"sinkage\": {\"LH\": [30, 40], \"SL\": [100, 200]}}}",
            "missing field \"y\"",
        ),
        (
            "{\"characteristics\": {\"sinkage\": {\"LH\": [0, 40], \"SL\": [100, 200], \"y\": [1, 2]}}}",
            "LH[0]: gait parameters must be positive",
        ),
    ];
    for (i, (text, expected)) in cases.iter().enumerate() {
        let path = dir.join(format!("case{i}.json"));
        std::fs::write(&path, text).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_terrastride"))
            .args(["fit", "--input"])
            .arg(&path)
            .output()
            .unwrap();
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(expected), "case {i}: {err}");
        assert!(
            err.contains(&path.display().to_string()),
            "case {i} names the file: {err}"
        );
    }
    let out = Command::new(env!("CARGO_BIN_EXE_terrastride"))
        .args(["fit", "--input", "/nonexistent/x.json"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot read /nonexistent/x.json"));
}
