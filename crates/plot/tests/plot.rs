//! Tests of the PNG plot writer: files decode to the requested size and are not blank, degenerate
//! data (empty, NaN-only, constant, non-positive on log axes) does not panic, long series are
//! decimated fast, and errors name the file.

use std::path::Path;
use std::time::Instant;

use dlga_plot::{write_png, Figure, Panel, PlotError, Series};

fn decode(path: &Path) -> image::RgbImage {
    image::open(path)
        .unwrap_or_else(|e| panic!("{} does not decode: {e}", path.display()))
        .to_rgb8()
}

fn dark_pixels(img: &image::RgbImage) -> usize {
    img.pixels()
        .filter(|p| p.0.iter().map(|&c| u32::from(c)).sum::<u32>() < 200)
        .count()
}

fn coloured_pixels(img: &image::RgbImage, rgb: [u8; 3]) -> usize {
    img.pixels()
        .filter(|p| p.0.iter().zip(rgb).all(|(&a, b)| a.abs_diff(b) < 8))
        .count()
}

/// Two panels: a linear time trace with two series, and a log-log FRF magnitude.
fn sample_figure() -> Figure {
    let n = 2000;
    let t: Vec<f64> = (0..n).map(|i| i as f64 * 1e-3).collect();
    let speed: Vec<f64> = t
        .iter()
        .map(|&t| {
            50.0 * (1.0 - (-t / 0.3).exp())
                + 4.0 * (t * 2.0 * std::f64::consts::PI * 6.0).sin() * (-t).exp()
        })
        .collect();
    let torque: Vec<f64> = t
        .iter()
        .map(|&t| 30.0 * (t * 25.0).cos() * (-2.0 * t).exp())
        .collect();
    let f: Vec<f64> = (0..400)
        .map(|i| 10f64.powf(-0.5 + 3.0 * i as f64 / 399.0))
        .collect();
    let frf = |fn_: f64, zeta: f64| -> Vec<f64> {
        f.iter()
            .map(|&f| {
                let r = f / fn_;
                1e-3 / ((1.0 - r * r).powi(2) + (2.0 * zeta * r).powi(2)).sqrt()
            })
            .collect()
    };
    Figure {
        title: "Tip-in clonk: sample figure".into(),
        panels: vec![
            Panel {
                title: "Time response".into(),
                x_label: "time [s]".into(),
                y_label: "speed [rad/s], torque [N m]".into(),
                series: vec![
                    Series::new("wheel speed", t.clone(), speed),
                    Series::new("half-shaft torque", t, torque),
                ],
                ..Panel::default()
            },
            Panel {
                title: "Frequency response".into(),
                x_label: "frequency [Hz]".into(),
                y_label: "|H| [rad/(N m)]".into(),
                series: vec![
                    Series::new("baseline", f.clone(), frf(8.0, 0.05)),
                    Series::new("optimised", f.clone(), frf(12.0, 0.2)),
                ],
                log_x: true,
                log_y: true,
            },
        ],
        width: 1000,
        height_per_panel: 420,
    }
}

#[test]
fn two_panel_figure_decodes_with_requested_size_and_content() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("two_panels.png");
    write_png(&sample_figure(), &path).unwrap();
    assert!(path.exists());
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    let img = decode(&path);
    assert_eq!(img.dimensions(), (1000, 840));
    // Text, axes and ticks are dark; the first two series colours are both present.
    let dark = dark_pixels(&img);
    assert!(dark > 5_000, "only {dark} dark pixels");
    assert!(
        coloured_pixels(&img, [31, 119, 180]) > 500,
        "first series colour missing"
    );
    assert!(
        coloured_pixels(&img, [255, 127, 14]) > 500,
        "second series colour missing"
    );
    // Mostly white background, so the figure is not a filled block either.
    let white = img.pixels().filter(|p| p.0 == [255, 255, 255]).count();
    assert!(white > img.pixels().len() / 2);
}

#[test]
fn figure_title_text_is_rendered_with_embedded_font() {
    // The same figure with and without titles and labels: text must add dark pixels (with no
    // font, plotters' ab_glyph path would draw nothing or fail).
    let dir = tempfile::tempdir().unwrap();
    let with = dir.path().join("with.png");
    let without = dir.path().join("without.png");
    let series = vec![Series::new("a", vec![0.0, 1.0], vec![0.0, 1.0])];
    let mut fig = Figure {
        title: "A title with some words".into(),
        panels: vec![Panel {
            title: "Panel title".into(),
            x_label: "x label".into(),
            y_label: "y label".into(),
            series,
            ..Panel::default()
        }],
        width: 600,
        height_per_panel: 300,
    };
    write_png(&fig, &with).unwrap();
    fig.title.clear();
    fig.panels[0].title.clear();
    fig.panels[0].x_label.clear();
    fig.panels[0].y_label.clear();
    write_png(&fig, &without).unwrap();
    let (a, b) = (dark_pixels(&decode(&with)), dark_pixels(&decode(&without)));
    assert!(
        a > b + 300,
        "titles added only {} dark pixels",
        a as i64 - b as i64
    );
}

#[test]
fn degenerate_series_do_not_panic() {
    let dir = tempfile::tempdir().unwrap();
    let nan = vec![f64::NAN; 50];
    let panels = vec![
        Panel {
            title: "empty".into(),
            series: vec![Series::new("empty", vec![], vec![])],
            ..Panel::default()
        },
        Panel {
            title: "NaN only, log axes".into(),
            series: vec![Series::new("nan", nan.clone(), nan.clone())],
            log_x: true,
            log_y: true,
            ..Panel::default()
        },
        Panel {
            title: "constant, infinities, isolated points".into(),
            series: vec![
                Series::new("constant", vec![1.0, 2.0, 3.0], vec![7.0; 3]),
                Series::new(
                    "gappy",
                    vec![0.0, 1.0, 2.0, 3.0, 4.0],
                    vec![f64::INFINITY, 7.5, f64::NAN, 6.5, f64::NEG_INFINITY],
                ),
            ],
            ..Panel::default()
        },
        Panel {
            title: "non-positive on log y".into(),
            series: vec![Series::new(
                "neg",
                vec![0.0, 1.0, 2.0],
                vec![-1.0, 0.0, -3.0],
            )],
            log_y: true,
            ..Panel::default()
        },
        Panel {
            title: "no series".into(),
            ..Panel::default()
        },
    ];
    let fig = Figure {
        title: "degenerate".into(),
        panels,
        width: 500,
        height_per_panel: 200,
    };
    let path = dir.path().join("degenerate.png");
    write_png(&fig, &path).unwrap();
    assert_eq!(decode(&path).dimensions(), (500, 1000));
}

#[test]
fn long_series_is_decimated_keeping_peaks_and_is_fast() {
    let n = 500_000;
    let x: Vec<f64> = (0..n).map(|i| i as f64 * 1e-5).collect();
    let mut y: Vec<f64> = x.iter().map(|&t| (t * 60.0).sin() * 0.1).collect();
    y[250_000] = 10.0; // a single-sample spike must stay visible
    let fig = Figure {
        title: String::new(),
        panels: vec![Panel {
            series: vec![Series::new("long", x, y)],
            ..Panel::default()
        }],
        width: 800,
        height_per_panel: 400,
    };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("long.png");
    let start = Instant::now();
    write_png(&fig, &path).unwrap();
    let elapsed = start.elapsed();
    // Generous for unoptimised test builds on a shared machine; typically far below.
    assert!(elapsed.as_secs_f64() < 2.0, "took {elapsed:?}");
    // The spike reaches near the top of the plot: series-coloured pixels in the top fifth.
    let img = decode(&path);
    let top = (0..80)
        .flat_map(|row| (0..800).map(move |col| (col, row)))
        .filter(|&(c, r)| {
            let p = img.get_pixel(c, r).0;
            p[0].abs_diff(31) < 8 && p[1].abs_diff(119) < 8 && p[2].abs_diff(180) < 8
        })
        .count();
    assert!(top > 0, "the spike was lost");
}

#[test]
fn errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let missing_dir = dir.path().join("no/such/dir/plot.png");
    let fig = Figure {
        panels: vec![Panel::default()],
        ..Figure::default()
    };
    let err = write_png(&fig, &missing_dir).unwrap_err();
    assert!(matches!(err, PlotError::Render { .. }), "{err:?}");
    assert!(err.to_string().contains("plot.png"), "{err}");

    let bad = Figure {
        panels: vec![Panel {
            series: vec![Series::new("s", vec![1.0, 2.0], vec![1.0])],
            ..Panel::default()
        }],
        ..Figure::default()
    };
    let path = dir.path().join("mismatch.png");
    let err = write_png(&bad, &path).unwrap_err();
    assert!(matches!(err, PlotError::InvalidFigure { .. }));
    assert!(
        err.to_string().contains("mismatch.png") && err.to_string().contains("2 x values"),
        "{err}"
    );
    assert!(!path.exists(), "nothing written for an invalid figure");

    let no_panels = Figure::default();
    assert!(write_png(&no_panels, &dir.path().join("x.png")).is_err());
    let not_png = dir.path().join("x.jpg");
    assert!(write_png(&fig, &not_png).is_err());
}

/// Writes the sample figure to /tmp/plot-sample.png for a visual check
/// (`cargo test --test plot -- --ignored`).
#[test]
#[ignore]
fn write_sample_png() {
    write_png(&sample_figure(), Path::new("/tmp/plot-sample.png")).unwrap();
}

#[test]
fn a_marked_point_is_drawn_larger_and_outlined() {
    // One isolated point (between NaNs: a dot) in the first series' colour, marked or not.
    let dir = tempfile::tempdir().unwrap();
    let figure = |marked: bool| {
        let mut point = Series::new("design", vec![0.5], vec![0.5]);
        point.marked = marked;
        Figure {
            title: String::new(),
            panels: vec![Panel {
                // Alone, so that no legend swatch adds pixels of its colour.
                series: vec![point],
                ..Panel::default()
            }],
            width: 600,
            height_per_panel: 300,
        }
    };
    let area = |marked: bool| {
        let path = dir.path().join(format!("{marked}.png"));
        write_png(&figure(marked), &path).unwrap();
        let img = decode(&path);
        (coloured_pixels(&img, [31, 119, 180]), dark_pixels(&img))
    };
    let ((plain, plain_dark), (marked, marked_dark)) = (area(false), area(true));
    // Radius 6 against 2: the disc inside the outline (radius 5) has about six times the area.
    assert!(plain > 0 && marked > 3 * plain, "{plain} against {marked}");
    assert!(
        marked_dark > plain_dark,
        "no outline: {plain_dark} against {marked_dark}"
    );
}
