//! Horizontal bar charts with a text label per bar (the sensitivity ranking), drawn with the
//! same embedded font as the line plots.

use std::path::Path;

use plotters::prelude::*;

use super::{font, DrawError, FigureError, PlotError};

/// One bar chart: labels and values (drawn top to bottom in the order given).
pub struct BarChart {
    pub title: String,
    pub value_label: String,
    pub labels: Vec<String>,
    pub values: Vec<f64>,
    pub width: u32,
}

/// Draws the chart to `path` (a `.png`); non-finite values are drawn as zero-length bars.
pub fn write_bar_chart(chart: &BarChart, path: &Path) -> Result<(), PlotError> {
    let render = |reason: DrawError| PlotError::Render {
        path: path.to_path_buf(),
        reason,
    };
    if chart.labels.len() != chart.values.len() || chart.labels.is_empty() {
        return Err(PlotError::InvalidFigure {
            path: path.to_path_buf(),
            reason: FigureError::BarCounts {
                labels: chart.labels.len(),
                values: chart.values.len(),
            },
        });
    }
    font::ensure_registered().map_err(render)?;
    let n = chart.labels.len();
    let height = 120 + 24 * n as u32;
    let largest = chart
        .values
        .iter()
        .filter(|v| v.is_finite())
        .fold(0.0f64, |m, v| m.max(v.abs()));
    let top = if largest > 0.0 { largest * 1.05 } else { 1.0 };
    let label_width = chart.labels.iter().map(|l| l.len()).max().unwrap_or(8) as u32 * 8 + 20;
    let root = BitMapBackend::new(path, (chart.width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| render(e.into()))?;
    let mut plot = ChartBuilder::on(&root)
        .caption(&chart.title, (font::FAMILY, 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(label_width)
        .build_cartesian_2d(0.0..top, (0..n).into_segmented())
        .map_err(|e| render(e.into()))?;
    let labels = &chart.labels;
    plot.configure_mesh()
        .disable_y_mesh()
        .y_labels(n)
        .y_label_formatter(&|v| match v {
            SegmentValue::CenterOf(i) if *i < n => labels[n - 1 - *i].clone(),
            _ => String::new(),
        })
        .x_desc(chart.value_label.as_str())
        .label_style((font::FAMILY, 14))
        .axis_desc_style((font::FAMILY, 16))
        .draw()
        .map_err(|e| render(e.into()))?;
    let colour = RGBColor(31, 119, 180);
    plot.draw_series(chart.values.iter().enumerate().map(|(i, v)| {
        let row = n - 1 - i;
        let v = if v.is_finite() { v.abs() } else { 0.0 };
        Rectangle::new(
            [
                (0.0, SegmentValue::Exact(row)),
                (v, SegmentValue::Exact(row + 1)),
            ],
            colour.filled(),
        )
    }))
    .map_err(|e| render(e.into()))?;
    root.present().map_err(|e| render(e.into()))
}
