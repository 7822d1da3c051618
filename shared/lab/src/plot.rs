//! Line charts as SVG files, for the evaluation figures.

use std::path::Path;

use plotters::prelude::*;

use crate::LabError;

pub struct Series<'a> {
    pub name: &'a str,
    pub points: Vec<(f64, f64)>,
    /// Draw the points as dots instead of joining them.
    pub dots: bool,
}

/// The folder the plots go to, made if it is not there.
pub fn create_folder(path: &Path) -> Result<(), LabError> {
    std::fs::create_dir_all(path).map_err(|source| LabError::Folder {
        path: path.to_owned(),
        source,
    })
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    let pad = ((hi - lo) * 0.05).max(1e-3);
    (lo - pad, hi + pad)
}

/// Draws `series` into an SVG at `path`. `equal_axes` keeps metres square on a plane plot.
/// Series `i` gets palette colour `first_colour + i`, so one controller keeps its colour
/// across charts.
pub fn line_chart(
    path: &Path,
    title: &str,
    (x_label, y_label): (&str, &str),
    series: &[Series],
    first_colour: usize,
    equal_axes: bool,
) -> Result<(), LabError> {
    let plot_error = |e: &dyn std::fmt::Display| LabError::Plot {
        path: path.to_owned(),
        message: e.to_string(),
    };
    let (mut x0, mut x1) = range(series.iter().flat_map(|s| s.points.iter().map(|p| p.0)));
    let (mut y0, mut y1) = range(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
    let size = if equal_axes { (700, 700) } else { (900, 450) };
    if equal_axes {
        let half = 0.5 * (x1 - x0).max(y1 - y0);
        let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
        (x0, x1, y0, y1) = (cx - half, cx + half, cy - half, cy + half);
    }
    let root = SVGBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_error(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| plot_error(&e))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .draw()
        .map_err(|e| plot_error(&e))?;
    for (i, s) in series.iter().enumerate() {
        let color = Palette99::pick(first_colour + i).to_rgba();
        let drawn = if s.dots {
            chart.draw_series(s.points.iter().map(|&p| Circle::new(p, 3, color.filled())))
        } else {
            chart.draw_series(LineSeries::new(
                s.points.iter().copied(),
                color.stroke_width(2),
            ))
        };
        drawn
            .map_err(|e| plot_error(&e))?
            .label(s.name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| plot_error(&e))?;
    root.present().map_err(|e| plot_error(&e))?;
    Ok(())
}

/// One square of a heat map: its place, its value (none: nothing to show) and a second line.
pub struct HeatCell {
    pub row: usize,
    pub column: usize,
    pub value: Option<f64>,
    pub label: String,
}

/// A grid of labelled squares into an SVG at `path`, rows from the top: green at or below
/// `thresholds.0`, amber up to `thresholds.1`, red above, grey without a value.
pub fn heat_map(
    path: &Path,
    title: &str,
    rows: &[String],
    columns: &[String],
    cells: &[HeatCell],
    thresholds: (f64, f64),
) -> Result<(), LabError> {
    let plot_error = |e: &dyn std::fmt::Display| LabError::Plot {
        path: path.to_owned(),
        message: e.to_string(),
    };
    let (w, h) = (columns.len() as f64, rows.len() as f64);
    let root = SVGBackend::new(
        path,
        (
            110 * columns.len() as u32 + 120,
            70 * rows.len() as u32 + 110,
        ),
    )
    .into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_error(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..w, h..0.0)
        .map_err(|e| plot_error(&e))?;
    let name = |names: &[String], v: f64| {
        let i = v.floor();
        (i >= 0.0 && v - i > 0.25 && v - i < 0.75)
            .then(|| names.get(i as usize).cloned())
            .flatten()
            .unwrap_or_default()
    };
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(4 * columns.len())
        .y_labels(4 * rows.len())
        .x_label_formatter(&|v| name(columns, *v))
        .y_label_formatter(&|v| name(rows, *v))
        .draw()
        .map_err(|e| plot_error(&e))?;
    let colour = |value: Option<f64>| match value {
        None => RGBColor(200, 200, 200),
        Some(v) if v <= thresholds.0 => RGBColor(120, 200, 120),
        Some(v) if v <= thresholds.1 => RGBColor(240, 190, 80),
        Some(_) => RGBColor(220, 90, 80),
    };
    chart
        .draw_series(cells.iter().map(|c| {
            let (x, y) = (c.column as f64, c.row as f64);
            Rectangle::new([(x, y), (x + 1.0, y + 1.0)], colour(c.value).filled())
        }))
        .map_err(|e| plot_error(&e))?;
    let text = |s: String, x: f64, y: f64| Text::new(s, (x, y), ("sans-serif", 14));
    chart
        .draw_series(cells.iter().flat_map(|c| {
            let (x, y) = (c.column as f64 + 0.2, c.row as f64);
            let value = c.value.map_or("-".to_owned(), |v| format!("{v:.2} m"));
            [text(value, x, y + 0.3), text(c.label.clone(), x, y + 0.6)]
        }))
        .map_err(|e| plot_error(&e))?;
    root.present().map_err(|e| plot_error(&e))?;
    Ok(())
}
