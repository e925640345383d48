//! `driveline spectrum`: amplitude spectra (Hann window) of the simulated accelerations,
//! spectrum.csv, at a step halved until they have settled (unless `--step` is given).

use anyhow::Result;

use super::common::{run_simulation, Common};
use crate::cli::figures::{acceleration_spectra, featured_nodes, spectrum_figure};
use crate::cli::output::{file, write_columns};
use crate::model::spectrum::{converged_trace, Convergence, SPECTRUM_RANGE_DB, SPECTRUM_TOLERANCE};
use crate::model::SimOptions;
use crate::plot;

pub(super) fn run(
    common: &Common,
    fmax: f64,
    step: Option<f64>,
    duration: Option<f64>,
) -> Result<()> {
    if !(fmax.is_finite() && fmax > 0.0) {
        anyhow::bail!("--fmax {fmax}: must be a positive frequency in Hz");
    }
    let driveline = common.load()?;
    // A step given is taken as it is; otherwise the step is halved until the spectra settle.
    let trace = match step {
        Some(_) => run_simulation(&driveline, step, duration, None)?,
        None => {
            let options = SimOptions {
                duration,
                ..SimOptions::default()
            };
            let (trace, convergence) = converged_trace(&driveline, &options, fmax)?;
            report_convergence(&convergence);
            trace
        }
    };
    let nyquist = 0.5 / trace.step;
    if fmax > nyquist {
        anyhow::bail!(
            "--fmax {fmax} Hz is above the Nyquist frequency {nyquist:.0} Hz of the step {:.3e} s",
            trace.step
        );
    }
    let (freq, spectra) = acceleration_spectra(&trace, fmax);
    let mut header = vec!["freq_hz".to_string()];
    let mut columns: Vec<&[f64]> = vec![&freq];
    for (node, amplitude) in &spectra {
        header.push(format!("{node}_accel_amp"));
        columns.push(amplitude);
    }
    let path = file(&common.out, "spectrum.csv");
    write_columns(&path, &header, &columns)?;
    println!(
        "Hann-windowed amplitude spectra of the accelerations, 0 to {fmax} Hz, resolution {:.3} Hz",
        freq.get(1).copied().unwrap_or(0.0)
    );
    println!(
        "{:<20} {:>18} {:>20}",
        "node", "largest peak (Hz)", "amplitude (rad/s^2)"
    );
    for (node, amplitude) in &spectra {
        let (k, a) = amplitude
            .iter()
            .enumerate()
            .skip(1)
            .fold(
                (0, 0.0f64),
                |best, (k, &m)| if m > best.1 { (k, m) } else { best },
            );
        println!(
            "{:<20} {:>18.2} {:>20.4}",
            node,
            freq.get(k).copied().unwrap_or(0.0),
            a
        );
    }
    println!("wrote {}", path.display());
    if common.plot {
        let figure = spectrum_figure(&featured_nodes(&trace), &[("original", &trace)], fmax);
        let png = file(&common.out, "spectrum.png");
        plot::write_png(&figure, &png)?;
        println!("wrote {}", png.display());
    }
    Ok(())
}

/// Says at which step the spectra settled, or that they had not when the halvings ran out.
fn report_convergence(convergence: &Convergence) {
    let change = format!(
        "{:.2} % ({} at {:.0} Hz)",
        100.0 * convergence.change,
        convergence.node,
        convergence.frequency_hz
    );
    if convergence.converged {
        println!(
            "step {:.4e} s: within {SPECTRUM_RANGE_DB} dB of each peak the spectra moved by at most {change} from twice the step",
            convergence.step
        );
    } else {
        eprintln!(
            "warning: at step {:.4e} s the spectra still moved by {change} from twice the step (more than {} %); \
             give a smaller --step or a lower --fmax",
            convergence.step,
            100.0 * SPECTRUM_TOLERANCE
        );
    }
}
