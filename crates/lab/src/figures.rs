//! Figures as data, drawn with `plotters` to SVG and PNG.
//!
//! A [`Figure`] is a grid of [`Panel`]s, each a set of labelled [`Series`] with axis labels
//! that carry units. The style (palette, embedded DejaVu Sans, padded axis ranges) is the one
//! every terrastride plot shares ([`terrastride_logs::plot`]), so drawing needs no system
//! fonts.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;
use terrastride_logs::plot::{
    DrawError, PALETTE, PlotFailure, draw_error, padded_range, register_fonts,
};

/// How a series is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SeriesKind {
    /// Points joined by lines.
    Line,
    /// Points only.
    Scatter,
}

/// One labelled data series.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend label.
    pub label: String,
    /// `(x, y)` points; non-finite ones are skipped.
    pub points: Vec<(f64, f64)>,
    /// Line or scatter.
    pub kind: SeriesKind,
    /// Colour index into the palette (terrain order keeps colours stable across figures).
    pub color: usize,
}

/// One chart.
#[derive(Clone, Debug, PartialEq)]
pub struct Panel {
    /// Title above the chart.
    pub title: String,
    /// X axis label with unit.
    pub x_label: String,
    /// Y axis label with unit.
    pub y_label: String,
    /// The data.
    pub series: Vec<Series>,
}

/// A grid of panels.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    /// File stem (`fig3_coxa_torque` → `fig3_coxa_torque.svg` and `.png`).
    pub name: String,
    /// Caption for reports.
    pub caption: String,
    /// Rows × columns of the grid.
    pub grid: (usize, usize),
    /// Panels in row-major order.
    pub panels: Vec<Panel>,
}

/// Why a figure could not be drawn.
#[derive(Debug, thiserror::Error)]
#[error("figure {name}")]
pub struct FigureError {
    /// Figure name.
    pub name: String,
    /// What failed.
    #[source]
    pub source: PlotFailure,
}

/// Axis range of a panel: 5 % padding.
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    padded_range(values, 0.05)
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let pts = || panel.series.iter().flat_map(|s| s.points.iter());
    let (x0, x1) = range(pts().map(|p| p.0));
    let (y0, y1) = range(pts().map(|p| p.1));
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(draw_error)?;
    chart
        .configure_mesh()
        .x_desc(&panel.x_label)
        .y_desc(&panel.y_label)
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 15))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(draw_error)?;
    for s in &panel.series {
        let color = PALETTE[s.color % PALETTE.len()];
        let data: Vec<(f64, f64)> = s
            .points
            .iter()
            .copied()
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .collect();
        let anno = match s.kind {
            SeriesKind::Line => chart
                .draw_series(LineSeries::new(data, color.stroke_width(2)))
                .map_err(draw_error)?,
            SeriesKind::Scatter => chart
                .draw_series(
                    data.into_iter()
                        .map(|p| Circle::new(p, 2, color.mix(0.6).filled())),
                )
                .map_err(draw_error)?,
        };
        anno.label(s.label.clone()).legend(move |(x, y)| {
            PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(3))
        });
    }
    if panel.series.iter().any(|s| !s.label.is_empty()) {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .label_font(("sans-serif", 14))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(draw_error)?;
    }
    Ok(())
}

fn draw_figure<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    fig: &Figure,
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(draw_error)?;
    let areas = root.split_evenly(fig.grid);
    for (area, panel) in areas.iter().zip(&fig.panels) {
        draw_panel(area, panel)?;
    }
    root.present().map_err(draw_error)
}

/// Pixel size of a figure: 640 × 400 per panel.
pub fn size_of(fig: &Figure) -> (u32, u32) {
    (640 * fig.grid.1 as u32, 400 * fig.grid.0 as u32)
}

/// Draw `fig` into `dir` as `NAME.svg` and `NAME.png`; returns both paths.
pub fn write(fig: &Figure, dir: &Path) -> Result<(PathBuf, PathBuf), FigureError> {
    let err = |source: PlotFailure| FigureError {
        name: fig.name.clone(),
        source,
    };
    register_fonts().map_err(err)?;
    let svg = dir.join(format!("{}.svg", fig.name));
    let png = dir.join(format!("{}.png", fig.name));
    let size = size_of(fig);
    draw_figure(SVGBackend::new(&svg, size).into_drawing_area(), fig)
        .map_err(|e| err(PlotFailure::Draw(e)))?;
    draw_figure(BitMapBackend::new(&png, size).into_drawing_area(), fig)
        .map_err(|e| err(PlotFailure::Draw(e)))?;
    Ok((svg, png))
}
