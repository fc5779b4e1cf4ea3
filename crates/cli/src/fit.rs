//! `terrastride fit`: fit the terrain models of paper Eq. 1 to characterisation data.
//!
//! Input (JSON; `tests/fixtures/trf_case0.json` is an example):
//!
//! ```text
//! {
//!   "x0": [5 numbers],            optional start θ (default [0.01, 1, 0.01, 1, 0])
//!   "lb": [..], "ub": [..],       optional θ bounds (the models' own, the only ones supported)
//!   "gait_parameters": ["LH", "SL"],   optional: the row columns, in order (mm)
//!   "characteristics": {
//!     "<name>": { "inverse_model": bool, "LH": [mm…], "SL": [mm…], "y": [values…],
//!                 "sigma": [..] optional per-row standard deviation }
//!   },
//!   "gait_canonical": { "weights": [one per characteristic, in file order],
//!                       "x0": [mm…], "lb": [mm…], "ub": [mm…] }   optional
//! }
//! ```
//! Other fields (SciPy's answers, the true θ, …) are ignored. The gait bounds default to the
//! paper's robot's ([`GaitBounds::PAPER`]).

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use indexmap::IndexMap;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use terrastride_core::fit::{FitData, MAX_GAIT_PARAMS, fit_multistart, fit_trf};
use terrastride_core::gait_opt::{GaitSolveOptions, ObjectiveTerm, solve_gait, solve_gait_local};
use terrastride_core::model::{ModelForm, PowerLawModel};
use terrastride_core::trf::{TrfOptions, TrfResult, TrfStatus};
use terrastride_gait::cpg::GaitBounds;

/// The input file (see the module docs).
#[derive(Deserialize)]
struct FitInput {
    /// Start θ of every fit.
    x0: Option<Vec<f64>>,
    /// θ bounds (only the models' own are supported).
    lb: Option<Vec<f64>>,
    /// θ bounds (only the models' own are supported).
    ub: Option<Vec<f64>>,
    /// Names of the gait-parameter columns, in order (default `LH`, `SL`).
    gait_parameters: Option<Vec<String>>,
    /// Per characteristic, in file order (a name given twice is refused).
    #[serde(default, deserialize_with = "unique_names")]
    characteristics: Option<IndexMap<String, CharacteristicInput>>,
    /// The weighted gait problem to solve with the fitted models.
    gait_canonical: Option<CanonicalInput>,
}

/// The characteristics by name, refusing a name given twice (JSON itself allows it, and a
/// plain map would keep the last silently).
fn unique_names<'de, D>(d: D) -> Result<Option<IndexMap<String, CharacteristicInput>>, D::Error>
where
    D: serde::Deserializer<'de>,
{
    struct Names;
    impl<'de> serde::de::Visitor<'de> for Names {
        type Value = IndexMap<String, CharacteristicInput>;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("an object of characteristics by name")
        }
        fn visit_map<A: serde::de::MapAccess<'de>>(
            self,
            mut a: A,
        ) -> Result<Self::Value, A::Error> {
            let mut out = IndexMap::new();
            while let Some((name, c)) = a.next_entry::<String, CharacteristicInput>()? {
                if out.contains_key(&name) {
                    return Err(serde::de::Error::custom(format!(
                        "characteristic \"{name}\" is given twice"
                    )));
                }
                out.insert(name, c);
            }
            Ok(out)
        }
    }
    d.deserialize_map(Names).map(Some)
}

/// One characteristic's data.
#[derive(Deserialize)]
struct CharacteristicInput {
    /// Fit `1/(…)` (slippage).
    #[serde(default)]
    inverse_model: bool,
    /// The measured values.
    y: Option<Vec<f64>>,
    /// Per-row standard deviations.
    sigma: Option<Vec<f64>>,
    /// The gait-parameter columns by name (mm), and any other field (ignored).
    #[serde(flatten)]
    columns: IndexMap<String, Value>,
}

/// The weighted gait problem `min Σ w_k C_k(P)`.
#[derive(Deserialize)]
struct CanonicalInput {
    /// One weight per characteristic, in file order.
    weights: Option<Vec<f64>>,
    /// Start of the local solve, mm.
    x0: Option<Vec<f64>>,
    /// Lower gait bounds, mm.
    lb: Option<Vec<f64>>,
    /// Upper gait bounds, mm.
    ub: Option<Vec<f64>>,
}

/// The most exponent combinations the variable-projection start tries, whatever the number of
/// gait parameters: 25 × 25, the two-parameter grid. With more parameters the points per
/// exponent shrink to keep the search bounded (a full 25ⁿ grid would take hours at n = 5).
const MAX_EXPONENT_STARTS: usize = 625;

/// Points per exponent for `n` gait parameters: the asked `grid`, reduced until `grid^n`
/// is at most [`MAX_EXPONENT_STARTS`] (at least 2).
fn exponent_grid_for(grid: usize, n: usize) -> usize {
    let mut g = grid.max(2);
    while g > 2
        && g.checked_pow(n as u32)
            .is_none_or(|t| t > MAX_EXPONENT_STARTS)
    {
        g -= 1;
    }
    g
}

/// The paper's gait bounds in mm, `(lower, upper)`, for L_H and S_L.
fn paper_bounds_mm() -> ([f64; 2], [f64; 2]) {
    let b = GaitBounds::PAPER;
    (
        [b.leg_height_m[0] * 1e3, b.stride_m[0] * 1e3],
        [b.leg_height_m[1] * 1e3, b.stride_m[1] * 1e3],
    )
}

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
    characteristics: IndexMap<String, CharacteristicFit>,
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

fn required<'a, T>(v: &'a Option<T>, key: &str, path: &str) -> Result<&'a T> {
    v.as_ref()
        .with_context(|| format!("{path}: missing field \"{key}\""))
}

pub fn run(args: &FitArgs) -> Result<()> {
    let path = args.input.display().to_string();
    let text =
        std::fs::read_to_string(&args.input).with_context(|| format!("cannot read {path}"))?;
    let input: FitInput = serde_json::from_str(&text).map_err(|e| {
        if e.is_data() {
            anyhow::anyhow!("{path}: {e}")
        } else {
            anyhow::anyhow!("{path}: not valid JSON: {e}")
        }
    })?;
    let gait_names: Vec<String> = input
        .gait_parameters
        .clone()
        .unwrap_or_else(|| vec!["LH".into(), "SL".into()]);
    let n_gait = gait_names.len();
    if n_gait == 0 {
        bail!("{path}: gait_parameters: at least one gait parameter is needed");
    }
    if n_gait > MAX_GAIT_PARAMS {
        bail!(
            "{path}: gait_parameters: {n_gait} given; the models fit at most {MAX_GAIT_PARAMS} \
             gait parameters"
        );
    }
    if let Some((i, name)) = gait_names
        .iter()
        .enumerate()
        .find(|(i, n)| gait_names[..*i].contains(n))
    {
        bail!("{path}: gait_parameters[{i}]: {name:?} is named twice");
    }
    let chars = required(&input.characteristics, "characteristics", &path)?;
    if chars.is_empty() {
        bail!("{path}: characteristics: no characteristic to fit");
    }
    let model_probe = PowerLawModel::new(ModelForm::Direct, n_gait);
    let (default_lb, default_ub) = model_probe.bounds();
    let x0 = input
        .x0
        .clone()
        .unwrap_or_else(|| model_probe.generic_start());
    let lb = input.lb.clone().unwrap_or(default_lb);
    let ub = input.ub.clone().unwrap_or(default_ub);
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
            "{path}: lb/ub: only the models' own bounds are supported (a_i1 in [0, 100], a_i2 in [-3, 3], a_0 in [-10, 10])"
        );
    }
    if let Some(i) =
        (0..x0.len()).find(|&i| !(x0[i].is_finite() && lb[i] <= x0[i] && x0[i] <= ub[i]))
    {
        bail!(
            "{path}: x0[{i}] = {} is outside its bounds [{}, {}]",
            x0[i],
            lb[i],
            ub[i]
        );
    }
    let exponent_grid = exponent_grid_for(args.exponent_grid as usize, n_gait);
    if exponent_grid < args.exponent_grid as usize && !args.single_start {
        eprintln!(
            "note: {n_gait} gait parameters: the variable-projection start uses {exponent_grid} \
             points per exponent ({} starts; at most {MAX_EXPONENT_STARTS})",
            exponent_grid.pow(n_gait as u32)
        );
    }

    let mut datasets = Vec::new();
    for (name, c) in chars {
        let cpath = format!("{path}: characteristics.{name}");
        let inverse = c.inverse_model;
        let y = required(&c.y, "y", &cpath)?.clone();
        let cols: Vec<Vec<f64>> = gait_names
            .iter()
            .map(|g| {
                let column = c.columns.get(g).cloned();
                numbers(required(&column, g, &cpath)?, &format!("{cpath}.{g}"))
            })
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
        let sigma = c.sigma.clone();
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
        let n_params = 2 * n_gait + 1;
        if y.len() < n_params {
            eprintln!(
                "warning: {cpath}: {} rows for {n_params} model parameters: the fit is \
                 underdetermined, its θ one of many that fit as well",
                y.len()
            );
        }
        for (g, c) in gait_names.iter().zip(&cols) {
            if c.iter().all(|v| *v == c[0]) {
                eprintln!(
                    "warning: {cpath}.{g}: the same value ({} mm) in every row, so its \
                     exponent cannot be told from the data",
                    c[0]
                );
            }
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
                exponent_grid,
                &TrfOptions::default(),
            )
        }
        .with_context(|| format!("{path}: characteristics.{}: fit failed", d.name))?;
        // A fit that failed numerically or has no finite cost is not a result.
        if result.status == TrfStatus::NumericalFailure || !result.cost.is_finite() {
            bail!(
                "{path}: characteristics.{}: the fit failed ({:?}, cost {}): the data cannot \
                 be fitted (values too large or not of the model's form?)",
                d.name,
                result.status,
                result.cost
            );
        }
        fits.push((d, result));
    }

    let gait = input
        .gait_canonical
        .as_ref()
        .map(|g| solve_canonical(g, &fits, n_gait, &path))
        .transpose()?;

    let mut characteristics = IndexMap::new();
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
        characteristics.insert(d.name.clone(), entry);
    }
    let report = FitReport {
        input: path,
        characteristics,
        gait_canonical: gait,
    };
    let mut out = std::io::stdout().lock();
    crate::experiments::print_or_pipe(if args.json {
        serde_json::to_string_pretty(&report)
            .map_err(std::io::Error::other)
            .and_then(|text| writeln!(out, "{text}"))
    } else {
        print_table(&mut out, &report, &gait_names)
    })
}

fn solve_canonical(
    g: &CanonicalInput,
    fits: &[(Dataset, TrfResult)],
    n_gait: usize,
    path: &str,
) -> Result<GaitSolution> {
    let gpath = format!("{path}: gait_canonical");
    let weights = required(&g.weights, "weights", &gpath)?.clone();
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
    // The paper's bounds where the problem is the paper's (L_H and S_L); otherwise required.
    let (paper_lower, paper_upper) = paper_bounds_mm();
    let default_bounds = |b: [f64; 2]| if n_gait == 2 { Some(b.to_vec()) } else { None };
    let lower = match &g.lb {
        Some(v) => v.clone(),
        None => default_bounds(paper_lower).with_context(|| format!("{gpath}: lb is required"))?,
    };
    let upper = match &g.ub {
        Some(v) => v.clone(),
        None => default_bounds(paper_upper).with_context(|| format!("{gpath}: ub is required"))?,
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
    let x0 = match &g.x0 {
        Some(v) => v.clone(),
        None => (0..n_gait).map(|i| 0.5 * (lower[i] + upper[i])).collect(),
    };
    if x0.len() != n_gait {
        bail!("{gpath}.x0: expected {n_gait} entries, found {}", x0.len());
    }
    if let Some(i) =
        (0..n_gait).find(|&i| !(x0[i].is_finite() && lower[i] <= x0[i] && x0[i] <= upper[i]))
    {
        bail!(
            "{gpath}.x0[{i}] = {} mm is outside the gait bounds [{}, {}] mm",
            x0[i],
            lower[i],
            upper[i]
        );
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
    let global = solve_gait(
        &terms,
        &lower,
        &upper,
        &GaitSolveOptions::for_params(n_gait),
    )
    .with_context(|| format!("{gpath}: gait problem could not be solved"))?;
    let local = solve_gait_local(&terms, &x0, &lower, &upper, &TrfOptions::default())
        .with_context(|| format!("{gpath}: local gait solve failed"))?;
    for (what, j) in [
        ("grid + refinement", global.objective),
        ("local", local.objective),
    ] {
        if !j.is_finite() {
            bail!(
                "{gpath}: the {what} solution's objective is not finite (J = {j}): the fitted \
                 models do not predict the characteristics there (a gait column with one value \
                 in every row leaves its exponent undetermined)"
            );
        }
    }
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

/// `x` with 6 decimals where that is readable, in scientific notation where it is not
/// (very large or very small magnitudes).
fn number(x: f64) -> String {
    if x == 0.0 || (1e-3..1e9).contains(&x.abs()) {
        format!("{x:.6}")
    } else {
        format!("{x:.6e}")
    }
}

fn print_table(
    w: &mut impl Write,
    report: &FitReport,
    gait_names: &[String],
) -> std::io::Result<()> {
    writeln!(w, "terrain model fits ({}), cost = ½Σr²:", report.input)?;
    writeln!(
        w,
        "{:<12} {:>5} {:>14} {:>5} {:<9} θ = [a_11, a_12, …, a_0]",
        "characteristic", "rows", "cost", "nfev", "status"
    )?;
    for (name, v) in &report.characteristics {
        let x: Vec<String> = v.x.iter().map(|&x| number(x)).collect();
        writeln!(
            w,
            "{:<14} {:>5} {:>14.9e} {:>5} {:<9} [{}]",
            name,
            v.rows,
            v.cost,
            v.nfev,
            v.status,
            x.join(", ")
        )?;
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
        writeln!(
            w,
            "gait problem, weights {:?}, bounds {:?}..{:?} mm:",
            g.weights, g.lower_mm, g.upper_mm
        )?;
        writeln!(
            w,
            "  grid + refinement: {}  J = {:.9}  ({} evaluations)",
            fmt(&g.x),
            g.j,
            g.nfev
        )?;
        writeln!(
            w,
            "  local from x0:     {}  J = {:.9}  ({} evaluations)",
            fmt(&g.x_local),
            g.j_local,
            g.nfev_local
        )?;
    }
    Ok(())
}
