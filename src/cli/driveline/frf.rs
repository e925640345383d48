//! `driveline frf`: the frequency response of the linear chain (lash closed), frf.csv with
//! magnitude and phase per node.

use anyhow::Result;

use super::common::Common;
use crate::cli::output::{file, write_columns};
use crate::model::frf;
use crate::plot::{self, Figure, Panel, Series};

pub(super) fn run(common: &Common, fmin: f64, fmax: f64, points: usize) -> Result<()> {
    let driveline = common.load()?;
    // 0 Hz has no response (springs): start the grid just above it.
    let freqs = frf::linear_frequencies(fmin, fmax, points)?
        .into_iter()
        .map(|f| if f == 0.0 { fmax * 1e-6 } else { f })
        .collect::<Vec<_>>();
    let response = frf::frequency_response(&driveline, &freqs)?;
    let mut header = vec!["freq_hz".to_string()];
    let mut magnitudes = Vec::new();
    let mut phases = Vec::new();
    for (i, node) in response.node_names.iter().enumerate() {
        header.push(format!("{node}_mag"));
        header.push(format!("{node}_phase_deg"));
        magnitudes.push(
            response.response[i]
                .iter()
                .map(|h| h.norm())
                .collect::<Vec<_>>(),
        );
        phases.push(
            response.response[i]
                .iter()
                .map(|h| h.arg().to_degrees())
                .collect::<Vec<_>>(),
        );
    }
    let mut columns: Vec<&[f64]> = vec![&response.freq_hz];
    for i in 0..magnitudes.len() {
        columns.push(&magnitudes[i]);
        columns.push(&phases[i]);
    }
    let path = file(&common.out, "frf.csv");
    write_columns(&path, &header, &columns)?;
    println!(
        "{:<20} {:>14} {:>18}",
        "node", "peak at (Hz)", "peak |H| (rad/s/N m)"
    );
    for (i, node) in response.node_names.iter().enumerate() {
        let (k, peak) = magnitudes[i]
            .iter()
            .enumerate()
            .fold(
                (0, 0.0f64),
                |best, (k, &m)| if m > best.1 { (k, m) } else { best },
            );
        println!("{:<20} {:>14.2} {:>18.6e}", node, response.freq_hz[k], peak);
    }
    println!("wrote {}", path.display());
    if common.plot {
        // Held nodes (the paper's wheels) respond some 1e-12 below the rest: leave them out.
        let largest = magnitudes.iter().flatten().fold(0.0f64, |a, &b| a.max(b));
        let series = response
            .node_names
            .iter()
            .zip(&magnitudes)
            .filter(|(_, m)| m.iter().any(|&v| v > 1e-9 * largest))
            .map(|(node, m)| Series::new(node.clone(), response.freq_hz.clone(), m.clone()))
            .collect();
        let figure = Figure {
            title: "Frequency response (lash closed)".into(),
            panels: vec![Panel {
                title: "speed per unit input torque".into(),
                x_label: "frequency (Hz)".into(),
                y_label: "|H| (rad/s per N m)".into(),
                series,
                log_y: true,
                log_x: false,
            }],
            width: 1200,
            height_per_panel: 500,
        };
        let png = file(&common.out, "frf.png");
        plot::write_png(&figure, &png)?;
        println!("wrote {}", png.display());
    }
    Ok(())
}
