//! The `.msg` files of the `terrastride_msgs` package and the Rust types that go on the
//! wire hold the same fields, in the same order, of the same kinds: a field added, removed,
//! renamed or moved on one side only would change the CDR layout and break every ROS 2 peer.

use std::path::PathBuf;

use serde::Serialize;
use serde_json::Value;
use terrastride_ros2::msgs::{
    Characteristic, GaitParameters, Header, LegCharacteristics, TerrainCharacteristics, Time,
};

/// `(name, type)` of each field of a `.msg` file, comments and constants left out.
fn fields(msg: &str) -> Vec<(String, String)> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../ros2/terrastride_msgs/msg")
        .join(format!("{msg}.msg"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .map(|l| l.split('#').next().unwrap().trim())
        .filter(|l| !l.is_empty() && !l.contains('='))
        .map(|l| {
            let mut parts = l.split_whitespace();
            let ty = parts.next().unwrap().to_string();
            let name = parts
                .next()
                .unwrap_or_else(|| panic!("{msg}: {l:?}"))
                .to_string();
            (name, ty)
        })
        .collect()
}

/// Whether a JSON value is of a `.msg` type's kind.
fn kind_matches(ty: &str, v: &Value) -> bool {
    if let Some(inner) = ty.strip_suffix("[]") {
        return v
            .as_array()
            .is_some_and(|a| a.iter().all(|x| kind_matches(inner, x)));
    }
    match ty {
        "bool" => v.is_boolean(),
        "string" => v.is_string(),
        "float64" | "float32" => v.is_f64() || v.is_i64() || v.is_u64(),
        t if t.starts_with("int") => v.is_i64(),
        t if t.starts_with("uint") => v.is_u64(),
        // A nested message.
        _ => v.is_object(),
    }
}

fn check<T: Serialize>(msg: &str, value: &T) {
    let json = serde_json::to_value(value).unwrap();
    let object = json.as_object().unwrap();
    let rust: Vec<&String> = object.keys().collect();
    let file = fields(msg);
    let names: Vec<&String> = file.iter().map(|(n, _)| n).collect();
    assert_eq!(rust, names, "{msg}: the fields in order, Rust vs .msg");
    for (name, ty) in &file {
        assert!(
            kind_matches(ty, &object[name]),
            "{msg}.{name}: {ty} in the .msg, {} in Rust",
            object[name]
        );
    }
}

fn characteristic() -> Characteristic {
    Characteristic {
        valid: true,
        value: 0.5,
        ci95_low: 0.4,
        ci95_high: 0.6,
        samples: 12,
    }
}

fn leg() -> LegCharacteristics {
    LegCharacteristics {
        leg: "LF".into(),
        slippage: characteristic(),
        sinkage: characteristic(),
        resistance: characteristic(),
    }
}

#[test]
fn msg_files_match_the_types() {
    let header = Header {
        stamp: Time::from_secs_f64(1.5),
        frame_id: "base_link".into(),
    };
    check("Characteristic", &characteristic());
    check("LegCharacteristics", &leg());
    check(
        "TerrainCharacteristics",
        &TerrainCharacteristics {
            header: header.clone(),
            cycle: 3,
            reference_detected: true,
            cycle_start_s: 1.0,
            period_s: 1.0,
            distance_m: 0.2,
            robot: leg(),
            legs: vec![leg(), leg()],
        },
    );
    check(
        "GaitParameters",
        &GaitParameters {
            header,
            cycle: 3,
            objective: "cot".into(),
            leg_height_m: 0.03,
            stride_length_m: 0.1,
            step_frequency_hz: 1.0,
            leg_height_min_m: 0.02,
            leg_height_max_m: 0.05,
            stride_length_min_m: 0.02,
            stride_length_max_m: 0.1955,
            nominal_leg_height_m: 0.03,
            nominal_stride_length_m: 0.1,
            converged: false,
            converged_at_cycle: -1,
            adapting: true,
        },
    );
}

#[test]
fn the_package_builds_every_msg_file() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../ros2/terrastride_msgs");
    let cmake = std::fs::read_to_string(dir.join("CMakeLists.txt")).unwrap();
    let mut files: Vec<String> = std::fs::read_dir(dir.join("msg"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    assert_eq!(files.len(), 4, "{files:?}");
    for f in files {
        assert!(
            cmake.contains(&format!("\"msg/{f}\"")),
            "CMakeLists.txt does not build {f}"
        );
    }
}
