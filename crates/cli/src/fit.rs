//! `terrastride fit`: fit the terrain models of paper Eq. 1 to characterisation data.
//!
//! Input (JSON; `tests/fixtures/trf_case0.json` is an example):
//!
//! ```text
//! {
//!   "x0": [5 numbers],            optional start θ (default [0.01, 1, 0.01, 1, 0])
//!   "lb": [..], "ub": [..],       optional θ bounds (default DESIGN.md §3.3)
//!   "gait_parameters": ["LH", "SL"],   optional: the row columns, in order (mm)
//!   "characteristics": {
//!     "<name>": { "inverse_model": bool, "LH": [mm…], "SL": [mm…], "y": [values…],
//!                 "sigma": [..] optional per-row standard deviation }
//!   },
//!   "gait_canonical": { "weights": [one per characteristic, in file order],
//!                       "x0": [mm…], "lb": [mm…], "ub": [mm…] }   optional
//! }
//! ```
//! Other fields (SciPy's answers, the true θ, …) are ignored.

use anyhow::{Context, Result, bail};
use clap::Args;
use serde::Serialize;
use serde_json::{Map, Value};
use std::path::PathBuf;
use terrastride_core::fit::{FitData, fit_multistart, fit_trf};
use terrastride_core::gait_opt::{GaitSolveOptions, ObjectiveTerm, solve_gait, solve_gait_local};
use terrastride_core::model::{ModelForm, PowerLawModel};
use terrastride_core::trf::{TrfOptions, TrfResult};

/// Paper §4.3 bounds on leg height and stride length, mm, used when the file gives none.
const PAPER_GAIT_LOWER_MM: [f64; 2] = [20.0, 20.0];
const PAPER_GAIT_UPPER_MM: [f64; 2] = [50.0, 500.0];

#[derive(Args, Debug)]
#[command(
    after_long_help = "Example:\n  terrastride fit --input tests/fixtures/trf_case0.json --json\n\n\
Each characteristic is fitted by the bounded trust-region-reflective solver (SciPy's\n\
least_squares(method=\"trf\") algorithm). By default the start given in the file and a\n\
variable-projection grid start are both tried and the lower cost kept; --single-start runs\n\
from the file's start only, which is what SciPy does. cost is ½Σr², SciPy's convention."
)]
pub struct FitArgs {
    /// Characterisation data (JSON; see `terrastride fit --help`).
    #[arg(long, short)]
    pub input: PathBuf,
    /// Print machine-readable JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Fit from the file's start only (as SciPy does), without the variable-projection start.
    #[arg(long)]
    pub single_start: bool,
    /// Grid points per exponent for the variable-projection start.
    #[arg(long, default_value_t = 25, value_parser = clap::value_parser!(u32).range(2..=200))]
    pub exponent_grid: u32,
}

#[derive(Serialize)]
struct CharacteristicFit {
    name: String,
    inverse_model: bool,
    rows: usize,
    x: Vec<f64>,
    cost: f64,
    nfev: usize,
    njev: usize,
    status: String,
}

#[derive(Serialize)]
struct GaitSolution {
    weights: Vec<f64>,
    lower_mm: Vec<f64>,
    upper_mm: Vec<f64>,
    x: Vec<f64>,
    #[serde(rename = "J")]
    j: f64,
    nfev: usize,
    x_local: Vec<f64>,
    #[serde(rename = "J_local")]
    j_local: f64,
    nfev_local: usize,
}

#[derive(Serialize)]
struct FitReport {
    input: String,
    characteristics: Map<String, Value>,
    #[serde(skip_serializing_if = "Option::is_none")]
    gait_canonical: Option<GaitSolution>,
}

struct Dataset {
    name: String,
    form: ModelForm,
    p_mm: Vec<f64>,
    y: Vec<f64>,
    sigma: Option<Vec<f64>>,
}

fn numbers(v: &Value, path: &str) -> Result<Vec<f64>> {
    let arr = v
        .as_array()
        .with_context(|| format!("{path}: expected an array of numbers"))?;
    arr.iter()
        .enumerate()
        .map(|(i, x)| match x.as_f64() {
            Some(f) if f.is_finite() => Ok(f),
            _ => bail!("{path}[{i}]: expected a finite number, found {x}"),
        })
        .collect()
}

fn field<'a>(obj: &'a Map<String, Value>, key: &str, path: &str) -> Result<&'a Value> {
    obj.get(key)
        .with_context(|| format!("{path}: missing field \"{key}\""))
}

pub fn run(args: &FitArgs) -> Result<()> {
    let path = args.input.display().to_string();
    let text =
        std::fs::read_to_string(&args.input).with_context(|| format!("cannot read {path}"))?;
    let root: Value =
        serde_json::from_str(&text).with_context(|| format!("{path}: not valid JSON"))?;
    let root = root
        .as_object()
        .with_context(|| format!("{path}: the top level must be a JSON object"))?;
    let gait_names: Vec<String> = match root.get("gait_parameters") {
        None => vec!["LH".into(), "SL".into()],
        Some(v) => v
            .as_array()
            .and_then(|a| {
                a.iter()
                    .map(|s| s.as_str().map(String::from))
                    .collect::<Option<Vec<_>>>()
            })
            .with_context(|| {
                format!("{path}: gait_parameters: expected an array of column names")
            })?,
    };
    let n_gait = gait_names.len();
    if n_gait == 0 {
        bail!("{path}: gait_parameters: at least one gait parameter is needed");
    }
    let chars = field(root, "characteristics", &path)?
        .as_object()
        .with_context(|| format!("{path}: characteristics: expected an object"))?;
    if chars.is_empty() {
        bail!("{path}: characteristics: no characteristic to fit");
    }
    let model_probe = PowerLawModel::new(ModelForm::Direct, n_gait);
    let x0 = match root.get("x0") {
        Some(v) => numbers(v, &format!("{path}: x0"))?,
        None => model_probe.generic_start(),
    };
    let (default_lb, default_ub) = model_probe.bounds();
    let lb = root
        .get("lb")
        .map(|v| numbers(v, &format!("{path}: lb")))
        .transpose()?
        .unwrap_or(default_lb);
    let ub = root
        .get("ub")
        .map(|v| numbers(v, &format!("{path}: ub")))
        .transpose()?
        .unwrap_or(default_ub);
    for (name, v) in [("x0", &x0), ("lb", &lb), ("ub", &ub)] {
        if v.len() != model_probe.n_params() {
            bail!(
                "{path}: {name}: expected {} entries (2 per gait parameter + offset), found {}",
                model_probe.n_params(),
                v.len()
            );
        }
    }
    if lb != model_probe.bounds().0 || ub != model_probe.bounds().1 {
        bail!(
            "{path}: lb/ub: only the bounds of DESIGN.md §3.3 are supported (a_i1 in [0, 100], a_i2 in [-3, 3], a_0 in [-10, 10])"
        );
    }

    let mut datasets = Vec::new();
    for (name, v) in chars {
        let cpath = format!("{path}: characteristics.{name}");
        let obj = v
            .as_object()
            .with_context(|| format!("{cpath}: expected an object"))?;
        let inverse = match obj.get("inverse_model") {
            None => false,
            Some(b) => b
                .as_bool()
                .with_context(|| format!("{cpath}.inverse_model: expected true or false"))?,
        };
        let y = numbers(field(obj, "y", &cpath)?, &format!("{cpath}.y"))?;
        let cols: Vec<Vec<f64>> = gait_names
            .iter()
            .map(|g| numbers(field(obj, g, &cpath)?, &format!("{cpath}.{g}")))
            .collect::<Result<_>>()?;
        for (g, c) in gait_names.iter().zip(&cols) {
            if c.len() != y.len() {
                bail!("{cpath}: {g} has {} rows but y has {}", c.len(), y.len());
            }
            if let Some(i) = c.iter().position(|v| *v <= 0.0) {
                bail!(
                    "{cpath}.{g}[{i}]: gait parameters must be positive (mm), found {}",
                    c[i]
                );
            }
        }
        let sigma = obj
            .get("sigma")
            .map(|s| numbers(s, &format!("{cpath}.sigma")))
            .transpose()?;
        if let Some(s) = &sigma {
            if s.len() != y.len() {
                bail!("{cpath}: sigma has {} rows but y has {}", s.len(), y.len());
            }
            if let Some(i) = s.iter().position(|v| *v <= 0.0) {
                bail!("{cpath}.sigma[{i}]: must be positive, found {}", s[i]);
            }
        }
        if y.len() < 2 {
            bail!("{cpath}: at least 2 rows are needed, found {}", y.len());
        }
        let mut p_mm = Vec::with_capacity(y.len() * n_gait);
        for j in 0..y.len() {
            p_mm.extend(cols.iter().map(|c| c[j]));
        }
        let form = if inverse {
            ModelForm::Inverse
        } else {
            ModelForm::Direct
        };
        datasets.push(Dataset {
            name: name.clone(),
            form,
            p_mm,
            y,
            sigma,
        });
    }

    let mut fits: Vec<(Dataset, TrfResult)> = Vec::new();
    for d in datasets {
        let model = PowerLawModel::new(d.form, n_gait);
        let data = FitData {
            n_gait,
            p_mm: &d.p_mm,
            z: &d.y,
            sigma: d.sigma.as_deref(),
        };
        let result = if args.single_start {
            fit_trf(model, &data, None, &x0, &TrfOptions::default())
        } else {
            fit_multistart(
                model,
                &data,
                None,
                &x0,
                args.exponent_grid as usize,
                &TrfOptions::default(),
            )
        }
        .with_context(|| format!("{path}: characteristics.{}: fit failed", d.name))?;
        fits.push((d, result));
    }

    let gait = match root.get("gait_canonical") {
        None => None,
        Some(g) => Some(solve_canonical(g, &fits, n_gait, &path)?),
    };

    let mut characteristics = Map::new();
    for (d, r) in &fits {
        let entry = CharacteristicFit {
            name: d.name.clone(),
            inverse_model: d.form == ModelForm::Inverse,
            rows: d.y.len(),
            x: r.x.clone(),
            cost: r.cost,
            nfev: r.nfev,
            njev: r.njev,
            status: format!("{:?}", r.status),
        };
        characteristics.insert(d.name.clone(), serde_json::to_value(entry)?);
    }
    let report = FitReport {
        input: path,
        characteristics,
        gait_canonical: gait,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_table(&report, &gait_names);
    }
    Ok(())
}

fn solve_canonical(
    g: &Value,
    fits: &[(Dataset, TrfResult)],
    n_gait: usize,
    path: &str,
) -> Result<GaitSolution> {
    let gpath = format!("{path}: gait_canonical");
    let obj = g
        .as_object()
        .with_context(|| format!("{gpath}: expected an object"))?;
    let weights = numbers(field(obj, "weights", &gpath)?, &format!("{gpath}.weights"))?;
    if weights.len() != fits.len() {
        bail!(
            "{gpath}.weights: expected one weight per characteristic ({}), found {}",
            fits.len(),
            weights.len()
        );
    }
    if let Some(i) = weights.iter().position(|w| *w < 0.0) {
        bail!("{gpath}.weights[{i}]: weights must be non-negative");
    }
    let default_bounds = |b: [f64; 2]| if n_gait == 2 { Some(b.to_vec()) } else { None };
    let lower = match obj.get("lb") {
        Some(v) => numbers(v, &format!("{gpath}.lb"))?,
        None => default_bounds(PAPER_GAIT_LOWER_MM)
            .with_context(|| format!("{gpath}: lb is required"))?,
    };
    let upper = match obj.get("ub") {
        Some(v) => numbers(v, &format!("{gpath}.ub"))?,
        None => default_bounds(PAPER_GAIT_UPPER_MM)
            .with_context(|| format!("{gpath}: ub is required"))?,
    };
    if lower.len() != n_gait || upper.len() != n_gait {
        bail!("{gpath}: lb and ub need {n_gait} entries each");
    }
    if let Some(i) = (0..n_gait).find(|&i| !(lower[i] > 0.0 && upper[i] > lower[i])) {
        bail!(
            "{gpath}: bound {i} must satisfy 0 < lb < ub, found lb {} ub {}",
            lower[i],
            upper[i]
        );
    }
    let x0 = match obj.get("x0") {
        Some(v) => numbers(v, &format!("{gpath}.x0"))?,
        None => (0..n_gait).map(|i| 0.5 * (lower[i] + upper[i])).collect(),
    };
    if x0.len() != n_gait {
        bail!("{gpath}.x0: expected {n_gait} entries, found {}", x0.len());
    }
    let terms: Vec<ObjectiveTerm<'_>> = fits
        .iter()
        .zip(&weights)
        .map(|((d, r), &w)| ObjectiveTerm {
            model: PowerLawModel::new(d.form, n_gait),
            theta: &r.x,
            weight: w,
        })
        .collect();
    let global = solve_gait(&terms, &lower, &upper, &GaitSolveOptions::default())
        .with_context(|| format!("{gpath}: gait problem could not be solved"))?;
    let local = solve_gait_local(&terms, &x0, &lower, &upper, &TrfOptions::default())
        .with_context(|| format!("{gpath}: local gait solve failed"))?;
    Ok(GaitSolution {
        weights,
        lower_mm: lower,
        upper_mm: upper,
        x: global.p_mm,
        j: global.objective,
        nfev: global.nfev,
        x_local: local.p_mm,
        j_local: local.objective,
        nfev_local: local.nfev,
    })
}

fn print_table(report: &FitReport, gait_names: &[String]) {
    println!("terrain model fits ({}), cost = ½Σr²:", report.input);
    println!(
        "{:<12} {:>5} {:>14} {:>5}  θ = [a_11, a_12, …, a_0]",
        "characteristic", "rows", "cost", "nfev"
    );
    for (name, v) in &report.characteristics {
        let x: Vec<String> = v["x"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|x| format!("{:.6}", x.as_f64().unwrap_or(f64::NAN)))
            .collect();
        println!(
            "{:<14} {:>5} {:>14.9e} {:>5}  [{}]",
            name,
            v["rows"],
            v["cost"].as_f64().unwrap_or(f64::NAN),
            v["nfev"],
            x.join(", ")
        );
    }
    if let Some(g) = &report.gait_canonical {
        let fmt = |p: &[f64]| {
            gait_names
                .iter()
                .zip(p)
                .map(|(n, v)| format!("{n} {v:.3} mm"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        println!(
            "gait problem, weights {:?}, bounds {:?}..{:?} mm:",
            g.weights, g.lower_mm, g.upper_mm
        );
        println!(
            "  grid + refinement: {}  J = {:.9}  ({} evaluations)",
            fmt(&g.x),
            g.j,
            g.nfev
        );
        println!(
            "  local from x0:     {}  J = {:.9}  ({} evaluations)",
            fmt(&g.x_local),
            g.j_local,
            g.nfev_local
        );
    }
}
