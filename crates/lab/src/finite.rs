//! An `f64` that may be infinite or NaN, through JSON: JSON has no such numbers (serde_json
//! writes them as `null`, which does not read back as an `f64`), so a non-finite value is
//! written as the string `"inf"`, `"-inf"` or `"NaN"`, and read back from it (or from
//! `null`, as NaN). Finite values stay JSON numbers, exactly.
//!
//! Used with `#[serde(with = "crate::finite")]` on the fields that carry "undefined" as
//! infinity, such as a window's cost of transport when the robot did not move forward.

use serde::{Deserialize, Deserializer, Serializer};

/// Write `v`: a number if finite, else its name.
pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    if v.is_finite() {
        s.serialize_f64(*v)
    } else if v.is_nan() {
        s.serialize_str("NaN")
    } else if *v > 0.0 {
        s.serialize_str("inf")
    } else {
        s.serialize_str("-inf")
    }
}

#[derive(Deserialize)]
#[serde(untagged)]
enum Repr {
    Number(f64),
    Name(String),
    Null(()),
}

/// Read a number, `"inf"`, `"-inf"`, `"NaN"` or `null`.
pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    match Repr::deserialize(d)? {
        Repr::Number(v) => Ok(v),
        Repr::Name(n) => match n.as_str() {
            "inf" => Ok(f64::INFINITY),
            "-inf" => Ok(f64::NEG_INFINITY),
            "NaN" => Ok(f64::NAN),
            other => Err(serde::de::Error::custom(format!(
                "{other:?} is not a number (expected a number, \"inf\", \"-inf\" or \"NaN\")"
            ))),
        },
        Repr::Null(()) => Ok(f64::NAN),
    }
}

#[cfg(test)]
mod tests {
    #[derive(serde::Serialize, serde::Deserialize, Debug)]
    struct Point {
        #[serde(with = "super")]
        c: f64,
    }

    #[test]
    fn non_finite_values_survive_json_and_finite_ones_stay_exact() {
        for v in [f64::INFINITY, f64::NEG_INFINITY, 0.1 + 0.2, -3.5e-300, 0.0] {
            let text = serde_json::to_string(&Point { c: v }).unwrap();
            let back: Point = serde_json::from_str(&text).unwrap();
            assert_eq!(back.c.to_bits(), v.to_bits(), "{text}");
        }
        let nan = serde_json::to_string(&Point { c: f64::NAN }).unwrap();
        assert_eq!(nan, r#"{"c":"NaN"}"#);
        assert!(serde_json::from_str::<Point>(&nan).unwrap().c.is_nan());
        assert!(
            serde_json::from_str::<Point>(r#"{"c":null}"#)
                .unwrap()
                .c
                .is_nan()
        );
        let e = serde_json::from_str::<Point>(r#"{"c":"fast"}"#).unwrap_err();
        assert!(e.to_string().contains("\"fast\" is not a number"), "{e}");
    }
}
