//! What the command line refuses, and how: inputs whose work would grow without bound, fits
//! that failed, logs with nothing in them, out-of-range settings. Each is an error that says
//! what was wrong, in the command line's units, with a non-zero exit status, and never a
//! result printed as if it were one.

mod common;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{temp_file, terrastride, walk};

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `terrastride ARGS` fails, and says `needle` on stderr; its output.
fn fails_with(args: &[&str], needle: &str) -> std::process::Output {
    let o = terrastride(args);
    assert!(!o.status.success(), "{args:?} exits non-zero");
    assert!(stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
    o
}

/// Rows of a synthetic characteristic `y = Σ 0.01·P_i + 1` over `n` gait parameters.
fn fit_input(n: usize, rows: usize, y: impl Fn(&[f64]) -> f64) -> String {
    let names: Vec<String> = (0..n).map(|i| format!("P{i}")).collect();
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); n];
    let mut ys = Vec::new();
    for r in 0..rows {
        let p: Vec<f64> = (0..n)
            .map(|i| 20.0 + ((r * (i + 3) * 7) % 31) as f64 * 5.0)
            .collect();
        for i in 0..n {
            cols[i].push(p[i]);
        }
        ys.push(y(&p));
    }
    let mut fields: Vec<String> = names
        .iter()
        .zip(&cols)
        .map(|(n, c)| format!("{n:?}: {c:?}"))
        .collect();
    fields.push(format!("\"y\": {ys:?}"));
    format!(
        "{{\"gait_parameters\": {names:?}, \"characteristics\": {{\"sinkage\": {{{}}}}}}}",
        fields.join(", ")
    )
}

fn write(name: &str, text: &str) -> PathBuf {
    let p = temp_file(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// Run `terrastride ARGS`, killing it if it has not finished within `limit` (a hang is the
/// failure these tests guard against, so they do not wait for it).
fn finishes_within(args: &[&str], limit: Duration) -> std::process::Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_terrastride"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            let _ = child.kill();
            panic!("terrastride {args:?} did not finish within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    child.wait_with_output().unwrap()
}

#[test]
fn fit_bounds_its_start_search_by_the_number_of_gait_parameters() {
    // Five parameters: a full 25⁵ grid would take hours; the bounded search finishes.
    let input = write(
        "five.json",
        &fit_input(5, 40, |p| 0.01 * p.iter().sum::<f64>() + 1.0),
    );
    let o = finishes_within(
        &["fit", "--input", input.to_str().unwrap(), "--json"],
        Duration::from_secs(120),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("points per exponent"), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        v["characteristics"]["sinkage"]["x"]
            .as_array()
            .unwrap()
            .len(),
        11
    );
    // Seven: more than the models fit, refused at once with the limit.
    let input = write("seven.json", &fit_input(7, 40, |_| 1.0));
    let o = finishes_within(
        &["fit", "--input", input.to_str().unwrap()],
        Duration::from_secs(30),
    );
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("at most 6 gait parameters"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn fit_refuses_a_failed_fit_and_inconsistent_input() {
    // Values no model of the family reaches: the fit fails numerically; no θ, no gait.
    let input = write("huge.json", &fit_input(2, 6, |_| 1e308));
    let o = fails_with(
        &["fit", "--input", input.to_str().unwrap(), "--json"],
        "the fit failed",
    );
    assert!(o.stdout.is_empty(), "no result on stdout");

    let dup = write(
        "dup.json",
        r#"{"gait_parameters": ["LH", "LH"], "characteristics": {"s": {"LH": [30, 40], "y": [1, 2]}}}"#,
    );
    fails_with(&["fit", "--input", dup.to_str().unwrap()], "named twice");
    let twice = write(
        "twice.json",
        r#"{"characteristics": {"s": {"LH": [30, 40, 50], "SL": [100, 200, 300], "y": [1, 2, 3]}, "s": {"LH": [30, 40, 50], "SL": [100, 200, 300], "y": [3, 2, 1]}}}"#,
    );
    fails_with(
        &["fit", "--input", twice.to_str().unwrap()],
        "characteristic \"s\" is given twice",
    );

    let outside = write(
        "x0.json",
        r#"{"x0": [0.01, 9, 0.01, 1, 0], "characteristics": {"s": {"LH": [30, 40, 50], "SL": [100, 200, 300], "y": [1, 2, 3]}}}"#,
    );
    fails_with(
        &["fit", "--input", outside.to_str().unwrap()],
        "x0[1] = 9 is outside its bounds",
    );
}

#[test]
fn fit_warns_of_fewer_rows_than_model_parameters() {
    let input = write("few.json", &fit_input(2, 3, |p| 0.01 * p[0] + 1.0));
    let o = terrastride(&["fit", "--input", input.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("3 rows for 5 model parameters"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn fit_into_a_closed_pipe_does_not_panic() {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/trf_case0.json");
    let mut child = Command::new(env!("CARGO_BIN_EXE_terrastride"))
        .args(["fit", "--input", fixture.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Close the read end at once, as `| true` does.
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    assert_ne!(o.status.code(), Some(101), "panicked: {}", stderr(&o));
    assert!(!stderr(&o).contains("panicked"), "{}", stderr(&o));
}

#[test]
fn out_of_range_settings_are_refused_in_the_command_lines_units() {
    let mut too_high = walk("1", &[]);
    too_high[4] = "1000";
    let o = fails_with(&too_high, "L_H 1000 mm is out of bounds");
    assert!(stderr(&o).contains("leg height 20–50 mm"), "{}", stderr(&o));
    fails_with(
        &walk("1", &["--dt-ms", "0.001"]),
        "--dt-ms must be in [0.05, 2] ms",
    );
    fails_with(
        &[
            "adapt",
            "--terrain",
            "concrete",
            "--window-cycles",
            "1000000",
        ],
        "window-cycles",
    );
}

#[test]
fn walk_csv_never_overwrites_a_file() {
    let p = temp_file("exists.csv");
    std::fs::File::create(&p)
        .unwrap()
        .write_all(b"keep me")
        .unwrap();
    fails_with(&walk("1", &["--csv", p.to_str().unwrap()]), "exists");
    assert_eq!(std::fs::read(&p).unwrap(), b"keep me");
}

#[test]
fn replay_of_a_log_with_nothing_usable_is_an_error_and_its_json_still_parses() {
    let mut header = String::from("time_s");
    for leg in ["FL", "FR", "RL", "RR"] {
        header += &format!(",{leg}_abd_load,{leg}_hip_load,{leg}_hip_position,{leg}_knee_load");
    }
    let header_only = write("header.csv", &(header + "\n"));
    let all_nan = write(
        "nan.csv",
        &("time_s,joint,kind,value\n".to_string()
            + &(0..500)
                .map(|i| format!("{:.3},LF_coxa,load,NaN\n", i as f64 * 0.01))
                .collect::<String>()),
    );
    for (log, map) in [
        (header_only, "builtin:quadruped"),
        (all_nan, "builtin:phantomx"),
    ] {
        let o = terrastride(&["replay", log.to_str().unwrap(), "--map", map, "--json"]);
        assert!(!o.status.success(), "{log:?}: exit status");
        assert!(
            stderr(&o).contains("no usable load sample"),
            "{}",
            stderr(&o)
        );
        let v: serde_json::Value = serde_json::from_slice(&o.stdout)
            .unwrap_or_else(|e| panic!("{log:?}: stdout is not JSON ({e})"));
        assert!(
            v["error"]["message"]
                .as_str()
                .unwrap()
                .contains("no usable")
        );
        assert!(
            v.get("summary").is_none(),
            "no summary passed off as a result"
        );
    }
}

mod mangled_fit_input {
    use proptest::prelude::*;

    fn fixture() -> &'static [u8] {
        include_bytes!("../../../tests/fixtures/trf_case0.json")
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        /// A mangled input file never panics `fit`, never hangs, and never prints a result
        /// with a failure status: it either fits or exits 1 with an error naming the file.
        #[test]
        fn a_mangled_fit_input_is_a_fit_or_an_error_naming_the_file(
            cut in 0usize..10_000,
            flips in prop::collection::vec((0usize..10_000, 32u8..127), 0..6),
        ) {
            let mut bytes = fixture().to_vec();
            for (at, b) in flips {
                if let Some(x) = bytes.get_mut(at) {
                    *x = b;
                }
            }
            bytes.truncate(cut.min(bytes.len()));
            let path = super::write(&format!("mangled-{cut}.json"), &String::from_utf8_lossy(&bytes));
            let o = super::finishes_within(
                &["fit", "--input", path.to_str().unwrap(), "--json"],
                std::time::Duration::from_secs(60),
            );
            prop_assert_ne!(o.status.code(), Some(101), "panicked: {}", super::stderr(&o));
            if o.status.success() {
                let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
                for (_, c) in v["characteristics"].as_object().unwrap() {
                    prop_assert!(c["cost"].as_f64().is_some_and(f64::is_finite), "{c}");
                }
            } else {
                prop_assert!(super::stderr(&o).contains(path.to_str().unwrap()), "{}", super::stderr(&o));
                prop_assert!(o.stdout.is_empty());
            }
        }
    }
}

/// Concrete with its ground spring this stiff (N/m).
fn stiff_concrete(stiffness: &str) -> PathBuf {
    let text = include_str!("../../sim/src/terrains/concrete.toml").replacen(
        "stiffness = 3.0e4      # N/m, rubber tip on a hard surface",
        &format!("stiffness = {stiffness}"),
        1,
    );
    write(&format!("stiff-{stiffness}.toml"), &text)
}

#[test]
fn a_terrain_the_step_cannot_integrate_is_refused_by_every_simulating_command() {
    let stiff = stiff_concrete("1.0e6");
    let path = stiff.to_str().unwrap();
    for args in [
        vec![
            "walk",
            "--terrain-file",
            path,
            "--leg-height",
            "30",
            "--stride",
            "150",
            "--duration",
            "5",
        ],
        vec!["optimum", "--terrain-file", path],
        vec!["adapt", "--terrain-file", path],
        vec!["adapt", "--terrain-file", path, "--json"],
        vec!["characterise", "--terrain-file", path],
    ] {
        let o = fails_with(
            &args,
            "ground.stiffness = 1000000 N/m cannot be integrated stably",
        );
        assert!(
            stderr(&o).contains("up to 2.900e5 N/m"),
            "{args:?}: {}",
            stderr(&o)
        );
        let out = String::from_utf8_lossy(&o.stdout);
        assert!(
            !out.contains("best:") && !out.contains("%c_T"),
            "{args:?} printed a result: {out}"
        );
    }
    // A smaller physics step integrates it.
    let o = terrastride(&[
        "walk",
        "--terrain-file",
        path,
        "--leg-height",
        "30",
        "--stride",
        "150",
        "--duration",
        "2",
        "--dt-ms",
        "0.25",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn shards_and_merges_that_make_no_run_are_refused() {
    fails_with(
        &["reproduce", "--shard", "0/3"],
        "is not K/N with 1 <= K <= N",
    );
    fails_with(
        &["reproduce", "--shard", "4/3"],
        "is not K/N with 1 <= K <= N",
    );
    let empty = temp_file("no-shards");
    std::fs::create_dir_all(&empty).unwrap();
    fails_with(
        &["merge", empty.to_str().unwrap()],
        "no shard-K-of-N.json in this directory",
    );
    let junk = write("shard-1-of-1.json", "{\"spec\": 3}");
    fails_with(
        &["merge", junk.to_str().unwrap()],
        "not the results of a reproduce shard",
    );
}

#[test]
fn adapt_once_over_a_course_does_not_report_a_cot_ratio_across_two_grounds() {
    let course = write(
        "three-patches.toml",
        "name = \"three patches\"\n[[patches]]\nstart_x = 0.0\nbuiltin = \"concrete\"\n\
         [[patches]]\nstart_x = 0.8\nbuiltin = \"grass\"\n[[patches]]\nstart_x = 1.6\nbuiltin = \"mulch\"\n",
    );
    for json in [false, true] {
        let mut args = vec![
            "adapt",
            "--terrain-file",
            course.to_str().unwrap(),
            "--no-detect-changes",
        ];
        if json {
            args.push("--json");
        }
        let o = fails_with(
            &args,
            "%c_T would compare different ground, so it is not reported",
        );
        assert!(
            stderr(&o).contains("the adapted window patch 3"),
            "{}",
            stderr(&o)
        );
        let out = String::from_utf8_lossy(&o.stdout);
        assert!(
            !out.contains("percent_cot") && !out.contains("%c_T"),
            "{out}"
        );
    }
}

/// ROS 2 settings that cannot work are refused before any traffic, naming the setting; a
/// build without the `ros2` feature says how to get one.
#[test]
fn ros2_settings_that_cannot_work_are_refused() {
    let node = |env: &[(&str, &str)], args: &[&str]| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_terrastride"));
        c.arg("ros2").args(args).env_remove("ROS_DOMAIN_ID");
        c.env_remove("ROS_AUTOMATIC_DISCOVERY_RANGE");
        for (k, v) in env {
            c.env(k, v);
        }
        // A refusal that regressed would wait for joint states for ever: a bounded wait.
        let mut child = c
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let start = Instant::now();
        while child.try_wait().unwrap().is_none() {
            if start.elapsed() > Duration::from_secs(30) {
                let _ = child.kill();
                panic!("{env:?} {args:?} was not refused within 30 s");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let o = child.wait_with_output().unwrap();
        assert!(!o.status.success(), "{env:?} {args:?} exits non-zero");
        stderr(&o)
    };
    // An initial gait outside the bounds, and cot without its inputs: refused in any build.
    let e = node(&[], &["--adapt", "torque", "--initial-gait", "70:80"]);
    assert!(
        e.contains("--initial-gait 70:80 mm outside the bounds"),
        "{e}"
    );
    let e = node(&[], &["--adapt", "cot", "--battery", "none"]);
    assert!(
        e.contains("--adapt cot needs the odometry and the battery state"),
        "{e}"
    );
    if cfg!(feature = "ros2") {
        let e = node(&[("ROS_DOMAIN_ID", "233")], &["--max-cycles", "1"]);
        assert!(
            e.contains("ROS_DOMAIN_ID=\"233\" is not a domain id"),
            "{e}"
        );
        let e = node(
            &[("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")],
            &["--max-cycles", "1"],
        );
        assert!(e.contains("ROS_AUTOMATIC_DISCOVERY_RANGE=\"OFF\""), "{e}");
    } else {
        let e = node(&[], &[]);
        assert!(e.contains("build with `--features ros2`"), "{e}");
        let o = terrastride(&walk("1", &["--ros2"]));
        assert!(!o.status.success());
        assert!(
            stderr(&o).contains("--ros2: this build has no ROS 2"),
            "{}",
            stderr(&o)
        );
    }
}

/// `adapt` on a course file (two built-ins and a terrain file as patches) detects
/// each change soon after the crossing and re-adapts per patch; each patch's %c_T compares
/// windows on that patch alone, and the file patch carries its file's name.
#[test]
fn adapt_on_a_course_file_detects_each_change_and_reports_each_patch() {
    let dir = temp_file("course-dir");
    std::fs::create_dir_all(&dir).unwrap();
    let mulch = include_str!("../../sim/src/terrains/mulch.toml");
    let loose = mulch.replacen("name = \"mulch\"", "name = \"loose litter\"", 1);
    assert_ne!(loose, mulch, "the mulch file's name line moved");
    std::fs::write(dir.join("loose.toml"), loose).unwrap();
    let course = dir.join("course.toml");
    std::fs::write(
        &course,
        "name = \"three grounds\"\n\
         [[patches]]\nstart_x = 0.0\nbuiltin = \"concrete\"\n\
         [[patches]]\nstart_x = 7.0\nbuiltin = \"grass\"\n\
         [[patches]]\nstart_x = 14.0\nfile = \"loose.toml\"\n",
    )
    .unwrap();
    let o = terrastride(&[
        "adapt",
        "--terrain-file",
        course.to_str().unwrap(),
        "--seed",
        "1",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let patches = r["patches"].as_array().unwrap();
    let names: Vec<&str> = patches
        .iter()
        .map(|p| p["terrain"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["concrete", "grass", "loose litter"]);
    for p in &patches[1..] {
        let entered = p["entered_s"].as_f64().expect("reached the patch");
        let detected = p["detected_s"]
            .as_f64()
            .unwrap_or_else(|| panic!("missed: {p}"));
        assert!(
            detected >= entered && detected - entered <= 5.0,
            "detected {:.1} s after the crossing: {p}",
            detected - entered
        );
    }
    for p in patches {
        assert!(
            p["converged_s"].as_f64().is_some(),
            "no re-convergence: {p}"
        );
    }
    assert_eq!(
        r["detections"].as_array().unwrap().len(),
        2,
        "a false alarm"
    );
    // Each %c_T given is over one patch.
    let given = patches
        .iter()
        .filter(|p| p["windows"]["percent_cot"].as_f64().is_some())
        .count();
    assert!(given >= 2, "{patches:?}");
    for (i, p) in patches.iter().enumerate() {
        let w = &p["windows"];
        if w.is_null() || w["straddles"] == true {
            continue;
        }
        let traj = r["trajectory"].as_array().unwrap();
        for key in ["after_change", "converged"] {
            let [a, b] = [w[key][0].as_u64().unwrap(), w[key][1].as_u64().unwrap()];
            for c in &traj[a as usize..=b as usize] {
                assert_eq!(c["patch"].as_u64(), Some(i as u64), "{key} of patch {i}");
            }
        }
    }
}
