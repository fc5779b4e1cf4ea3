//! Gait-phase plots in the style of the paper's Figure 3: the load of chosen joints against
//! time (top: messy, hard to compare) and against the leg's own gait phase (bottom: the
//! sections of the first plotted joint's leg marked — the paper's lift `[0°, 90°)`, lower
//! `[90°, 180°)`, support `[180°, 360°)` unless the map moves them), with the mean load per
//! phase bin as a line over the sampled points.
//!
//! Rendered with `plotters` to SVG and to PNG (RGB, encoded with `png`). Text uses DejaVu
//! Sans embedded in the binary (`dejavu` crate), so no system font or font library is needed.

use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;

use terrastride_core::phase::{LegSections, Section};

use crate::replay::{PLOT_BIN_DEG, PhasePlotData};
use crate::runs::Comparison;

/// Image size, pixels.
pub const PLOT_SIZE: (u32, u32) = (1100, 850);

/// The palette of every terrastride figure (the lab's report uses it too), in the order
/// series are coloured.
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(140, 86, 75),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
    RGBColor(127, 127, 127),
];

/// A plotters drawing error, boxed: its type depends on the backend.
pub type DrawError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Box a plotters drawing error as a [`DrawError`].
pub fn draw_error<E: std::error::Error + Send + Sync + 'static>(
    e: DrawingAreaErrorKind<E>,
) -> DrawError {
    Box::new(e)
}

/// What failed while drawing or writing a plot.
#[derive(Debug, thiserror::Error)]
pub enum PlotFailure {
    /// The embedded font did not register (a build defect).
    #[error("the embedded DejaVu Sans font did not register")]
    Font,
    /// plotters failed to draw.
    #[error("drawing failed")]
    Draw(#[source] DrawError),
    /// The file could not be written.
    #[error("cannot write the file")]
    Io(#[source] std::io::Error),
    /// The PNG encoder failed.
    #[error("PNG encoding failed")]
    Png(#[source] ::png::EncodingError),
}

/// A plot that could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("plot {path}")]
pub struct PlotError {
    /// The output file.
    pub path: String,
    /// What failed.
    #[source]
    pub source: PlotFailure,
}

/// Register DejaVu Sans (regular and bold, embedded in the binary by the `dejavu` crate) as
/// plotters' `sans-serif`, once per process, so drawing needs no system font.
pub fn register_fonts() -> Result<(), PlotFailure> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        let regular = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
        let bold =
            plotters::style::register_font("sans-serif", FontStyle::Bold, dejavu::sans::bold());
        regular.is_ok() && bold.is_ok()
    });
    if ok { Ok(()) } else { Err(PlotFailure::Font) }
}

/// An axis range over the finite `values`, padded by `pad` of its span on each side (by
/// `pad` of the value's size, at least 10⁻³, when the span is zero); `(0, 1)` for none.
pub fn padded_range(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let span = hi - lo;
    let d = if span < 1e-12 * hi.abs().max(1.0) {
        pad * hi.abs().max(1e-3)
    } else {
        pad * span
    };
    (lo - d, hi + d)
}

/// Write the plot as SVG to `svg` and PNG to `png`.
pub fn write_phase_plots(data: &PhasePlotData, svg: &Path, png: &Path) -> Result<(), PlotError> {
    write_figure(PLOT_SIZE, svg, png, |a| draw(a, data), |a| draw(a, data))
}

/// Draw a figure twice, as SVG to `svg` and as PNG (RGB) to `png`, `size` pixels; the two
/// closures draw the same thing on each backend.
pub fn write_figure(
    size: (u32, u32),
    svg: &Path,
    png: &Path,
    draw_svg: impl FnOnce(&DrawingArea<SVGBackend, Shift>) -> Result<(), DrawError>,
    draw_png: impl FnOnce(&DrawingArea<BitMapBackend, Shift>) -> Result<(), DrawError>,
) -> Result<(), PlotError> {
    let err = |p: &Path| {
        let path = p.display().to_string();
        move |source: PlotFailure| PlotError {
            path: path.clone(),
            source,
        }
    };
    register_fonts().map_err(err(svg))?;
    {
        let root = SVGBackend::new(svg, size).into_drawing_area();
        draw_svg(&root)
            .and_then(|()| root.present().map_err(draw_error))
            .map_err(|e| err(svg)(PlotFailure::Draw(e)))?;
    }
    let (w, h) = size;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
        draw_png(&root)
            .and_then(|()| root.present().map_err(draw_error))
            .map_err(|e| err(png)(PlotFailure::Draw(e)))?;
    }
    let file = std::fs::File::create(png).map_err(|e| err(png)(PlotFailure::Io(e)))?;
    let mut enc = ::png::Encoder::new(std::io::BufWriter::new(file), w, h);
    enc.set_color(::png::ColorType::Rgb);
    enc.set_depth(::png::BitDepth::Eight);
    enc.write_header()
        .and_then(|mut wr| wr.write_image_data(&buf))
        .map_err(|e| err(png)(PlotFailure::Png(e)))?;
    Ok(())
}

/// Write the distance matrix of a [`Comparison`] as a heat map (SVG and PNG): a cell per pair
/// of runs, darker for runs farther apart, the distance written in it, and a cross on pairs
/// that differ significantly.
pub fn write_distance_heatmap(cmp: &Comparison, svg: &Path, png: &Path) -> Result<(), PlotError> {
    let n = cmp.runs.len().max(1) as u32;
    let side = (160 + 90 * n).clamp(420, 1400);
    let size = (side + 280, side);
    write_figure(
        size,
        svg,
        png,
        |a| draw_heatmap(a, cmp),
        |a| draw_heatmap(a, cmp),
    )
}

fn draw_heatmap<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    cmp: &Comparison,
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(draw_error)?;
    let n = cmp.runs.len();
    let max = cmp
        .distance
        .iter()
        .flatten()
        .copied()
        .filter(|d| d.is_finite())
        .fold(0.0f64, f64::max)
        .max(1e-12);
    let mut chart = ChartBuilder::on(root)
        .caption(
            "distance between runs (√Σ Cohen's d², robot level)",
            ("sans-serif", 20),
        )
        .margin(16)
        .x_label_area_size(40)
        .y_label_area_size(260)
        .build_cartesian_2d(0.0..n as f64, 0.0..n as f64)
        .map_err(draw_error)?;
    // Rows are named "[i] file", columns by their index only (names would overlap).
    let index_at = |v: f64| {
        let i = v.floor() as usize;
        ((v - i as f64 - 0.5).abs() < 1e-6 && i < n).then_some(i)
    };
    let column = |v: &f64| index_at(*v).map_or(String::new(), |i| format!("[{i}]"));
    let row = |v: &f64| {
        index_at(n as f64 - v).map_or(String::new(), |i| format!("[{i}] {}", short(&cmp.runs[i])))
    };
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(2 * n + 1)
        .y_labels(2 * n + 1)
        .x_label_formatter(&column)
        .y_label_formatter(&row)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(draw_error)?;
    for (a, row) in cmp.distance.iter().enumerate() {
        for (b, &d) in row.iter().enumerate() {
            let (x, y) = (b as f64, (n - 1 - a) as f64);
            let shade = if d.is_finite() { d / max } else { 0.0 };
            let base = PALETTE[2];
            let mix = |c: u8| (255.0 - shade * (255.0 - f64::from(c))) as u8;
            let colour = RGBColor(mix(base.0), mix(base.1), mix(base.2));
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x, y), (x + 1.0, y + 1.0)],
                    colour.filled(),
                )))
                .map_err(draw_error)?;
            let differ = cmp.pair(a, b).is_some_and(|p| p.differ) && a != b;
            let text = if d.is_finite() {
                format!("{d:.2}{}", if differ { " ×" } else { "" })
            } else {
                "—".into()
            };
            chart
                .draw_series(std::iter::once(Text::new(
                    text,
                    (x + 0.3, y + 0.55),
                    ("sans-serif", 15),
                )))
                .map_err(draw_error)?;
        }
    }
    Ok(())
}

/// A file name without its directory, for axis labels.
fn short(run: &str) -> String {
    Path::new(run)
        .file_name()
        .map_or(run.to_string(), |f| f.to_string_lossy().into_owned())
}

/// Axis range of plotted loads: 8 % padding.
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    padded_range(values, 0.08)
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    data: &PhasePlotData,
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let e = draw_error::<DB::ErrorType>;
    root.fill(&WHITE).map_err(e)?;
    let (top, bottom) = root.split_vertically(PLOT_SIZE.1 * 2 / 5);
    let names: Vec<String> = data
        .joints
        .iter()
        .map(|j| format!("{} (leg {})", j.joint, j.leg))
        .collect();

    // Top: load against time.
    let (t0, t1) = range(
        data.joints
            .iter()
            .flat_map(|j| j.time_series.iter().map(|p| p.0)),
    );
    let (y0, y1) = range(
        data.joints
            .iter()
            .flat_map(|j| j.time_series.iter().map(|p| p.1)),
    );
    let mut chart = ChartBuilder::on(&top)
        .caption(
            format!("{}: joint load against time", data.robot),
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(64)
        .build_cartesian_2d(t0..t1, y0..y1)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("load (N·m)")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(e)?;
    for (i, j) in data.joints.iter().enumerate() {
        let c = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(j.time_series.iter().copied(), c))
            .map_err(e)?
            .label(names[i].clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(e)?;

    // Bottom: load against the leg's gait phase.
    let (y0, y1) = range(
        data.joints
            .iter()
            .flat_map(|j| j.points.iter().map(|p| p.1)),
    );
    let mut chart = ChartBuilder::on(&bottom)
        .caption(
            "the same loads against each leg's gait phase",
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(64)
        .build_cartesian_2d(0.0..360.0, y0..y1)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("gait phase of the joint's leg (°)")
        .y_desc("load (N·m)")
        .x_labels(9)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(e)?;
    // The sections of the first plotted joint's leg (the paper's unless the map moves them).
    let sections = data
        .joints
        .first()
        .map_or(LegSections::PAPER, |j| j.sections);
    for sec in Section::ALL {
        let (start, _) = sections.range_deg(sec);
        if start > 0.0 {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(start, y0), (start, y1)],
                    BLACK.mix(0.5),
                )))
                .map_err(e)?;
        }
        // The label just after the boundary, or at the left edge for a section that wraps.
        let at = if start + 40.0 > 360.0 { 0.0 } else { start };
        chart
            .draw_series(std::iter::once(Text::new(
                sec.name(),
                (at + 4.0, y1 - 0.04 * (y1 - y0)),
                ("sans-serif", 15),
            )))
            .map_err(e)?;
    }
    for (i, j) in data.joints.iter().enumerate() {
        let c = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(
                j.points
                    .iter()
                    .map(|&(x, y)| Circle::new((x, y), 2, c.mix(0.25).filled())),
            )
            .map_err(e)?;
        let line: Vec<(f64, f64)> = j
            .mean_by_phase
            .iter()
            .enumerate()
            .filter_map(|(b, m)| m.map(|m| ((b as f64 + 0.5) * PLOT_BIN_DEG, m)))
            .collect();
        chart
            .draw_series(LineSeries::new(line, c.stroke_width(3)))
            .map_err(e)?
            .label(format!("{} mean per {PLOT_BIN_DEG}°", names[i]))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(e)?;
    Ok(())
}
