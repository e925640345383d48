//! # dlga-plot: PNG figures
//!
//! Stacked panels of line plots, written with plotters' bitmap backend.
//!
//! This is an outer layer (it writes files). It knows nothing of the driveline model: callers hand
//! it plain [`Series`] of `(x, y)` values grouped into [`Panel`]s of a [`Figure`], and
//! [`write_png`] draws them. All text uses a font compiled into the binary (DejaVu Sans, from
//! `assets/`), so plots render on machines without system fonts.
//!
//! Drawing rules: each series in a panel gets its own colour, and a legend is drawn when a panel
//! has more than one series; axis ranges follow the data with a small margin; points that cannot
//! be drawn (NaN, ±inf, or non-positive on a log axis) are skipped and break the line; empty or
//! constant data get a sensible default range; runs longer than a few points per pixel column are
//! decimated (first/min/max/last per column) so that peaks survive and 500 000-point traces draw
//! quickly.

pub mod bars;
mod data;
mod font;
mod ticks;

use std::path::{Path, PathBuf};

use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::Shift;
use plotters::prelude::*;

use data::Scale;

/// One line: `y[i]` against `x[i]`. `x` and `y` must have the same length.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Series {
    /// Legend text (a legend is drawn only when the panel has more than one series).
    pub label: String,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    /// Its isolated points drawn large and outlined: designs marked on a figure, which must
    /// stand out from a cloud of other points.
    pub marked: bool,
}

impl Series {
    pub fn new(label: impl Into<String>, x: Vec<f64>, y: Vec<f64>) -> Self {
        Self {
            label: label.into(),
            x,
            y,
            marked: false,
        }
    }
}

/// One chart: a set of series on shared axes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// log10 y axis (e.g. FRF magnitude); non-positive y values are skipped.
    pub log_y: bool,
    /// log10 x axis (e.g. frequency); non-positive x values are skipped.
    pub log_x: bool,
}

/// A figure: an optional overall title above panels stacked vertically, all `width` pixels wide
/// and `height_per_panel` pixels high (the title takes its room from the total).
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    pub title: String,
    pub panels: Vec<Panel>,
    pub width: u32,
    pub height_per_panel: u32,
}

impl Default for Figure {
    fn default() -> Self {
        Self {
            title: String::new(),
            panels: Vec::new(),
            width: 1200,
            height_per_panel: 450,
        }
    }
}

/// Why a figure could not be written; the message names the file.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The figure description cannot be drawn (nothing was written).
    #[error("cannot plot {}: {reason}", path.display())]
    InvalidFigure { path: PathBuf, reason: FigureError },
    /// Drawing or writing the file failed.
    #[error("cannot write plot {}: {reason}", path.display())]
    Render { path: PathBuf, reason: DrawError },
}

/// What is wrong with a figure or chart description, found before anything is drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FigureError {
    #[error("the file name must end in .png")]
    NotPng,
    #[error("the figure has no panels")]
    NoPanels,
    #[error(
        "the figure is {width} px wide with {height_per_panel} px per panel; at least \
         {min_width} px and {min_height} px are needed",
        min_width = MIN_WIDTH,
        min_height = MIN_PANEL_HEIGHT
    )]
    TooSmall { width: u32, height_per_panel: u32 },
    #[error(
        "{panels} panels of {width} x {height_per_panel} px exceed the limit of {max} pixels",
        max = MAX_PIXELS
    )]
    TooLarge {
        panels: usize,
        width: u32,
        height_per_panel: u32,
    },
    /// Series and panels are numbered from 1, as the user counts them.
    #[error(
        "series {series} ({label:?}) of panel {panel} ({title:?}) has {x} x values but {y} y values"
    )]
    SeriesLengths {
        series: usize,
        label: String,
        panel: usize,
        title: String,
        x: usize,
        y: usize,
    },
    #[error(
        "a bar chart needs one value per label and at least one bar ({labels} labels, {values} values)"
    )]
    BarCounts { labels: usize, values: usize },
}

/// Why drawing failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DrawError {
    #[error("the embedded DejaVu Sans font could not be parsed")]
    Font,
    /// Kept as its message: the backend's error type differs from backend to backend.
    #[error("{0}")]
    Backend(String),
}

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for DrawError {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        DrawError::Backend(e.to_string())
    }
}

/// Smallest accepted figure width and panel height, in pixels (room for axes and labels).
const MIN_WIDTH: u32 = 200;
const MIN_PANEL_HEIGHT: u32 = 120;
/// Largest accepted total pixel count (keeps the RGB buffer below ~300 MB).
const MAX_PIXELS: u64 = 100_000_000;

/// Text sizes in pixels.
const FIGURE_TITLE_SIZE: f64 = 26.0;
const PANEL_TITLE_SIZE: f64 = 20.0;
const AXIS_LABEL_SIZE: f64 = 16.0;
const TICK_LABEL_SIZE: f64 = 14.0;
const LEGEND_SIZE: f64 = 14.0;

/// Approximate spacing of labelled ticks (upper bounds on their number follow from it).
const PIXELS_PER_X_TICK: u32 = 70;
const PIXELS_PER_Y_TICK: u32 = 30;

/// Fraction of the data span added on each side of the x and y axes.
const X_MARGIN: f64 = 0.02;
const Y_MARGIN: f64 = 0.05;

/// A run is decimated when it has more than this many points per pixel column of the plot.
const DECIMATE_ABOVE_POINTS_PER_COLUMN: usize = 4;

/// Draws `figure` and writes it to `path` as a PNG (`path` must end in `.png`). Nothing is written
/// when the figure is invalid or drawing fails.
pub fn write_png(figure: &Figure, path: &Path) -> Result<(), PlotError> {
    let invalid = |reason: FigureError| PlotError::InvalidFigure {
        path: path.to_path_buf(),
        reason,
    };
    let render = |reason: DrawError| PlotError::Render {
        path: path.to_path_buf(),
        reason,
    };
    let (width, height) = validate(figure, path).map_err(invalid)?;
    font::ensure_registered().map_err(render)?;

    let mut pixels = vec![0u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, (width, height)).into_drawing_area();
        draw_figure(&root, figure).map_err(render)?;
        root.present().map_err(|e| render(e.into()))?;
    }
    let mut file = BitMapBackend::new(path, (width, height));
    file.blit_bitmap((0, 0), (width, height), &pixels)
        .and_then(|()| file.present())
        .map_err(|e| render(DrawError::Backend(e.to_string())))
}

/// Checks what can be checked before drawing; returns the image size.
fn validate(figure: &Figure, path: &Path) -> Result<(u32, u32), FigureError> {
    let is_png = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if !is_png {
        return Err(FigureError::NotPng);
    }
    if figure.panels.is_empty() {
        return Err(FigureError::NoPanels);
    }
    if figure.width < MIN_WIDTH || figure.height_per_panel < MIN_PANEL_HEIGHT {
        return Err(FigureError::TooSmall {
            width: figure.width,
            height_per_panel: figure.height_per_panel,
        });
    }
    let height = u32::try_from(figure.panels.len())
        .ok()
        .and_then(|n| n.checked_mul(figure.height_per_panel))
        .filter(|&h| u64::from(h) * u64::from(figure.width) <= MAX_PIXELS)
        .ok_or(FigureError::TooLarge {
            panels: figure.panels.len(),
            width: figure.width,
            height_per_panel: figure.height_per_panel,
        })?;
    for (p, panel) in figure.panels.iter().enumerate() {
        for (s, series) in panel.series.iter().enumerate() {
            if series.x.len() != series.y.len() {
                return Err(FigureError::SeriesLengths {
                    series: s + 1,
                    label: series.label.clone(),
                    panel: p + 1,
                    title: panel.title.clone(),
                    x: series.x.len(),
                    y: series.y.len(),
                });
            }
        }
    }
    Ok((figure.width, height))
}

fn text(size: f64) -> TextStyle<'static> {
    (font::FAMILY, size).into_font().color(&BLACK)
}

fn draw_figure<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    figure: &Figure,
) -> Result<(), DrawError> {
    root.fill(&WHITE)?;
    let body = if figure.title.is_empty() {
        root.clone()
    } else {
        root.titled(&figure.title, text(FIGURE_TITLE_SIZE))?
    };
    let areas = body.split_evenly((figure.panels.len(), 1));
    for (area, panel) in areas.iter().zip(&figure.panels) {
        draw_panel(area, panel)?;
    }
    Ok(())
}

/// A series reduced to drawable runs of points.
struct Prepared<'a> {
    label: &'a str,
    runs: Vec<Vec<(f64, f64)>>,
    marked: bool,
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
) -> Result<(), DrawError> {
    let xs = Scale::from_log(panel.log_x);
    let ys = Scale::from_log(panel.log_y);
    let prepared: Vec<Prepared> = panel
        .series
        .iter()
        .map(|s| Prepared {
            label: &s.label,
            runs: data::segments(&s.x, &s.y, xs, ys),
            marked: s.marked,
        })
        .collect();
    let points = || prepared.iter().flat_map(|p| p.runs.iter().flatten());
    let (x0, x1) = data::axis_range(points().map(|p| p.0), xs, X_MARGIN);
    let (y0, y1) = data::axis_range(points().map(|p| p.1), ys, Y_MARGIN);
    let x_fmt: Box<dyn Fn(&f64) -> String> = match xs {
        Scale::Linear => Box::new(ticks::linear(x0, x1)),
        Scale::Log10 => Box::new(ticks::log(x0, x1)),
    };
    let y_fmt: Box<dyn Fn(&f64) -> String> = match ys {
        Scale::Linear => Box::new(ticks::linear(y0, y1)),
        Scale::Log10 => Box::new(ticks::log(y0, y1)),
    };
    let axes = Axes {
        panel,
        prepared: &prepared,
        x_fmt: &*x_fmt,
        y_fmt: &*y_fmt,
    };
    match (xs, ys) {
        (Scale::Linear, Scale::Linear) => axes.draw(area, x0..x1, y0..y1),
        (Scale::Log10, Scale::Linear) => axes.draw(area, (x0..x1).log_scale(), y0..y1),
        (Scale::Linear, Scale::Log10) => axes.draw(area, x0..x1, (y0..y1).log_scale()),
        (Scale::Log10, Scale::Log10) => axes.draw(area, (x0..x1).log_scale(), (y0..y1).log_scale()),
    }
}

/// Everything a panel needs besides its coordinate system (which differs in type between linear
/// and log axes).
struct Axes<'a> {
    panel: &'a Panel,
    prepared: &'a [Prepared<'a>],
    x_fmt: &'a dyn Fn(&f64) -> String,
    y_fmt: &'a dyn Fn(&f64) -> String,
}

impl Axes<'_> {
    /// Legend text of series `i`.
    fn legend_label(&self, i: usize) -> String {
        match self.prepared[i].label {
            "" => format!("series {}", i + 1),
            label => label.to_string(),
        }
    }

    /// Approximate pixel size (width, height) of the legend box plotters will draw (its layout:
    /// 10 px margins, a 30 px sample line, one text line per series).
    fn legend_size<DB: DrawingBackend, CT: CoordTranslate>(
        &self,
        area: &DrawingArea<DB, CT>,
    ) -> (i32, i32) {
        let style = text(LEGEND_SIZE);
        let text_w = (0..self.prepared.len())
            .map(|i| {
                area.estimate_text_size(&self.legend_label(i), &style)
                    .map_or(0, |s| s.0)
            })
            .max()
            .unwrap_or(0);
        let n = self.prepared.len() as f64;
        let w = i32::try_from(text_w).unwrap_or(i32::MAX / 2) + 30 + 20;
        let h = (n * LEGEND_SIZE * 1.3) as i32 + 20;
        (w, h)
    }

    fn draw<DB, X, Y>(&self, area: &DrawingArea<DB, Shift>, x: X, y: Y) -> Result<(), DrawError>
    where
        DB: DrawingBackend,
        X: AsRangedCoord<Value = f64>,
        Y: AsRangedCoord<Value = f64>,
        X::CoordDescType: ValueFormatter<f64>,
        Y::CoordDescType: ValueFormatter<f64>,
    {
        let panel = self.panel;
        let mut builder = ChartBuilder::on(area);
        builder
            .margin(12)
            .x_label_area_size(50)
            .y_label_area_size(90);
        if !panel.title.is_empty() {
            builder.caption(&panel.title, text(PANEL_TITLE_SIZE));
        }
        let mut chart = builder.build_cartesian_2d(x, y)?;
        let (plot_w, plot_h) = chart.plotting_area().dim_in_pixel();
        chart
            .configure_mesh()
            .x_labels((plot_w / PIXELS_PER_X_TICK).clamp(3, 12) as usize)
            .y_labels((plot_h / PIXELS_PER_Y_TICK).clamp(3, 10) as usize)
            .x_desc(panel.x_label.as_str())
            .y_desc(panel.y_label.as_str())
            .x_label_formatter(self.x_fmt)
            .y_label_formatter(self.y_fmt)
            .label_style(text(TICK_LABEL_SIZE))
            .axis_desc_style(text(AXIS_LABEL_SIZE))
            .bold_line_style(BLACK.mix(0.15))
            .light_line_style(BLACK.mix(0.05))
            .draw()?;

        let (columns, rows) = chart.plotting_area().get_pixel_range();
        let width = usize::try_from(columns.end - columns.start)
            .unwrap_or(1)
            .max(1);
        let y_any = chart.y_range().start;
        let column = |x: f64| chart.backend_coord(&(x, y_any)).0;

        let with_legend = self.prepared.len() > 1;
        let mut lines = Vec::new();
        for (i, series) in self.prepared.iter().enumerate() {
            let colour = colour(i);
            let style = colour.stroke_width(2);
            let mut paths = Vec::new();
            let mut dots = Vec::new();
            for run in &series.runs {
                match run.len() {
                    1 => dots.push(run[0]),
                    n if n > DECIMATE_ABOVE_POINTS_PER_COLUMN * width => {
                        paths.push(data::decimate(run, column))
                    }
                    _ => paths.push(run.clone()),
                }
            }
            lines.push((colour, style, paths, dots, series.marked));
        }
        let legend_position = if with_legend {
            let legend_size = self.legend_size(chart.plotting_area());
            let segments = lines.iter().flat_map(|(_, _, paths, dots, _)| {
                let path_segments = paths.iter().flat_map(|p| {
                    p.windows(2)
                        .map(|w| (chart.backend_coord(&w[0]), chart.backend_coord(&w[1])))
                });
                let dot_segments = dots.iter().map(|d| {
                    let c = chart.backend_coord(d);
                    (c, c)
                });
                path_segments.chain(dot_segments)
            });
            emptiest_corner(segments, (columns.clone(), rows.clone()), legend_size)
        } else {
            SeriesLabelPosition::UpperRight
        };
        for (i, (colour, style, paths, dots, marked)) in lines.into_iter().enumerate() {
            let anno = chart
                // Segment by segment: plotters' thick-polyline joins break up at sharp
                // reversals (a one-sample spike, or the min/max pairs of decimated runs).
                .draw_series(paths.iter().flat_map(|p| {
                    p.windows(2)
                        .map(move |w| PathElement::new(vec![w[0], w[1]], style))
                }))?;
            if with_legend {
                anno.label(self.legend_label(i)).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(2))
                });
            }
            let radius = if marked { 6 } else { 2 };
            chart.draw_series(
                dots.iter()
                    .map(|&p| Circle::new(p, radius, colour.filled())),
            )?;
            if marked {
                chart.draw_series(
                    dots.iter()
                        .map(|&p| Circle::new(p, radius, BLACK.stroke_width(1))),
                )?;
            }
        }
        if with_legend {
            chart
                .configure_series_labels()
                .position(legend_position)
                .label_font(text(LEGEND_SIZE))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK.mix(0.4))
                .draw()?;
        }
        Ok(())
    }
}

/// The corner of the plotting area (pixel ranges `columns`, `rows`) where a legend box of
/// `legend` (width, height) pixels covers the fewest drawn line segments (pixel end points; a
/// segment counts when its bounding box meets the box). Ties prefer upper right, upper left,
/// lower right, lower left.
fn emptiest_corner(
    segments: impl Iterator<Item = ((i32, i32), (i32, i32))>,
    (columns, rows): (std::ops::Range<i32>, std::ops::Range<i32>),
    (w, h): (i32, i32),
) -> SeriesLabelPosition {
    // plotters puts the legend 5 px from the corner; leave a few pixels more.
    let (w, h) = (w + 10, h + 10);
    let (left, right, top, bottom) = (columns.start, columns.end, rows.start, rows.end);
    let boxes = [
        (right - w, top, right, top + h),
        (left, top, left + w, top + h),
        (right - w, bottom - h, right, bottom),
        (left, bottom - h, left + w, bottom),
    ];
    let mut counts = [0usize; 4];
    for ((x0, y0), (x1, y1)) in segments {
        let (sx0, sx1) = (x0.min(x1), x0.max(x1));
        let (sy0, sy1) = (y0.min(y1), y0.max(y1));
        for (count, &(bx0, by0, bx1, by1)) in counts.iter_mut().zip(&boxes) {
            *count += usize::from(sx0 <= bx1 && sx1 >= bx0 && sy0 <= by1 && sy1 >= by0);
        }
    }
    let positions = [
        SeriesLabelPosition::UpperRight,
        SeriesLabelPosition::UpperLeft,
        SeriesLabelPosition::LowerRight,
        SeriesLabelPosition::LowerLeft,
    ];
    let best = (0..4).min_by_key(|&i| (counts[i], i)).unwrap_or(0);
    positions[best].clone()
}

/// Colour of the `i`-th series: the ten Tableau colours, then plotters' 99-colour palette.
fn colour(i: usize) -> RGBColor {
    const TABLEAU: [RGBColor; 10] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
    ];
    TABLEAU.get(i).copied().unwrap_or_else(|| {
        let (r, g, b) = Palette99::pick(i).rgb();
        RGBColor(r, g, b)
    })
}
