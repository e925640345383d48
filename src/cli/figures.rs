//! The figures that several commands draw: speed and acceleration histories and acceleration
//! spectra at the nodes the paper plots, one series per labelled trace; and a Pareto front with
//! marked designs.

use crate::model::spectrum::{amplitude_spectrum, Window};
use crate::model::Trace;
use crate::plot::{Figure, Panel, Series};

/// Nodes the paper plots: the gearbox output and the differential, as far as the chain has them.
pub fn featured_nodes(trace: &Trace) -> Vec<String> {
    let wanted = ["gearbox_out", "differential_in", "differential_out"];
    let picked: Vec<String> = wanted
        .iter()
        .filter(|n| trace.node_names.iter().any(|m| m == *n))
        .map(|n| n.to_string())
        .collect();
    if picked.is_empty() {
        trace.node_names.iter().take(2).cloned().collect()
    } else {
        picked
    }
}

/// Speed and acceleration histories at the featured nodes, one series per labelled trace.
pub fn time_history_figure(reference: &Trace, traces: &[(&str, &Trace)]) -> Figure {
    let mut panels = Vec::new();
    for node in featured_nodes(reference) {
        for (quantity, unit) in [("speed", "rad/s"), ("accel", "rad/s^2")] {
            let series = traces
                .iter()
                .filter_map(|(label, trace)| {
                    let y = match quantity {
                        "speed" => trace.speed_of(&node)?,
                        _ => trace.accel_of(&node)?,
                    };
                    Some(Series::new(
                        label.to_string(),
                        trace.time.clone(),
                        y.to_vec(),
                    ))
                })
                .collect();
            panels.push(Panel {
                title: format!(
                    "{node} {}",
                    if quantity == "speed" {
                        "speed"
                    } else {
                        "acceleration"
                    }
                ),
                x_label: "time (s)".into(),
                y_label: format!("{quantity} ({unit})"),
                series,
                log_y: false,
                log_x: false,
            });
        }
    }
    Figure {
        title: "Time histories".into(),
        panels,
        width: 1200,
        height_per_panel: 300,
    }
}

/// Frequencies (Hz) and, per node, the amplitude spectrum of its acceleration.
pub type NodeSpectra = (Vec<f64>, Vec<(String, Vec<f64>)>);

/// Amplitude spectra of every node's acceleration up to `fmax`.
pub fn acceleration_spectra(trace: &Trace, fmax: f64) -> NodeSpectra {
    let mut freq = Vec::new();
    let mut out = Vec::new();
    for (i, node) in trace.node_names.iter().enumerate() {
        let spectrum = amplitude_spectrum(&trace.accel[i], trace.step, Window::Hann);
        let keep = spectrum.freq_hz.iter().take_while(|&&f| f <= fmax).count();
        freq = spectrum.freq_hz[..keep].to_vec();
        out.push((node.clone(), spectrum.amplitude[..keep].to_vec()));
    }
    (freq, out)
}

/// Acceleration spectra at the given nodes, one series per labelled trace.
pub fn spectrum_figure(nodes: &[String], traces: &[(&str, &Trace)], fmax: f64) -> Figure {
    let spectra: Vec<(&str, NodeSpectra)> = traces
        .iter()
        .map(|(label, trace)| (*label, acceleration_spectra(trace, fmax)))
        .collect();
    let panels = nodes
        .iter()
        .map(|node| Panel {
            title: format!("{node} acceleration spectrum"),
            x_label: "frequency (Hz)".into(),
            y_label: "amplitude (rad/s^2)".into(),
            series: spectra
                .iter()
                .filter_map(|(label, (freq, by_node))| {
                    let (_, amplitude) = by_node.iter().find(|(n, _)| n == node)?;
                    Some(Series::new(
                        label.to_string(),
                        freq.clone(),
                        amplitude.clone(),
                    ))
                })
                .collect(),
            log_y: false,
            log_x: false,
        })
        .collect();
    Figure {
        title: "Acceleration spectra".into(),
        panels,
        width: 1200,
        height_per_panel: 320,
    }
}

/// Points as dots: the plot crate draws an isolated point (between NaNs) as a dot.
fn dots(label: &str, x: impl Iterator<Item = f64>, y: impl Iterator<Item = f64>) -> Series {
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    for (a, b) in x.zip(y) {
        xs.extend([a, f64::NAN]);
        ys.extend([b, f64::NAN]);
    }
    Series::new(label, xs, ys)
}

/// A front's points (objective values in the order of `names`), objective against objective (one
/// panel for two objectives, every pair for more), with each of `marks` (label, objective values)
/// as a point of its own.
pub fn front_figure(
    title: &str,
    names: &[String],
    points: &[Vec<f64>],
    marks: &[(String, Vec<f64>)],
) -> Figure {
    let mut panels = Vec::new();
    for a in 0..names.len() {
        for b in a + 1..names.len() {
            let mut series = vec![dots(
                &format!("front ({} designs)", points.len()),
                points.iter().map(|p| p[a]),
                points.iter().map(|p| p[b]),
            )];
            for (label, mark) in marks {
                let mut mark = dots(label, [mark[a]].into_iter(), [mark[b]].into_iter());
                mark.marked = true;
                series.push(mark);
            }
            panels.push(Panel {
                title: format!("{} against {}", names[b], names[a]),
                x_label: names[a].clone(),
                y_label: names[b].clone(),
                series,
                log_x: false,
                log_y: false,
            });
        }
    }
    Figure {
        title: title.into(),
        panels,
        width: 1000,
        height_per_panel: 450,
    }
}
