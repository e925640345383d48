//! One-sided amplitude spectra of uniformly sampled signals (rustfft), Hann-windowed by default so
//! that the transient's truncation at the end of the window does not smear the clonk peaks; and
//! a simulation whose acceleration spectra have converged in the step ([`converged_trace`]).

use std::cell::RefCell;

use num_complex::Complex64;
use rustfft::FftPlanner;

use super::chain::{Driveline, GroupKind};
use super::error::ModelError;
use super::simulate::{simulate, SimOptions, Trace};

/// Window applied before the transform.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Window {
    /// No window: the plain discrete Fourier transform (for impulse responses that have decayed).
    Rectangular,
    /// Hann window, amplitude-corrected (coherent gain 0.5).
    Hann,
}

/// Amplitude spectrum: `freq_hz[k]` and `amplitude[k]` for k = 0 ..= n/2.
#[derive(Debug, Clone)]
pub struct Spectrum {
    pub freq_hz: Vec<f64>,
    pub amplitude: Vec<f64>,
}

/// The complex DFT of `signal` times the step, X(f_k) = h sum x_n e^{-2 pi i k n / N}, which
/// approximates the continuous Fourier transform of a signal that starts at t = 0.
pub fn fourier_transform(signal: &[f64], step: f64, window: Window) -> Vec<Complex64> {
    transform(signal, step, window, signal.len())
}

/// [`fourier_transform`] of `signal` windowed over its own length and zero-padded to `length`
/// (at least as long), bins 0 ..= length / 2.
fn transform(signal: &[f64], step: f64, window: Window, length: usize) -> Vec<Complex64> {
    let n = signal.len();
    let mut buffer: Vec<Complex64> = (signal.iter().enumerate())
        .map(|(i, &x)| Complex64::new(x * weight(window, i, n), 0.0))
        .chain(std::iter::repeat(Complex64::new(0.0, 0.0)))
        .take(length)
        .collect();
    if length > 0 {
        // Plans are kept: a length with large prime factors takes longer to plan than to run,
        // and a convergence study transforms a few lengths many times.
        PLANNER.with(|planner| {
            planner
                .borrow_mut()
                .plan_fft_forward(length)
                .process(&mut buffer)
        });
    }
    buffer.truncate(length / 2 + 1);
    buffer.iter_mut().for_each(|x| *x *= step);
    buffer
}

thread_local! {
    static PLANNER: RefCell<FftPlanner<f64>> = RefCell::new(FftPlanner::new());
}

fn weight(window: Window, i: usize, n: usize) -> f64 {
    match window {
        Window::Rectangular => 1.0,
        Window::Hann if n > 1 => {
            let x = std::f64::consts::PI * i as f64 / (n - 1) as f64;
            x.sin().powi(2)
        }
        Window::Hann => 1.0,
    }
}

/// Single-sided amplitude spectrum: a sinusoid of amplitude A shows as a peak of height about A
/// (exactly A on a bin with the rectangular window; within the Hann scalloping loss otherwise).
pub fn amplitude_spectrum(signal: &[f64], step: f64, window: Window) -> Spectrum {
    spectrum_over(signal, step, window, signal.len())
}

/// [`amplitude_spectrum`] of `signal` zero-padded to `length`: the same curve on a grid of
/// length / 2 + 1 bins.
fn spectrum_over(signal: &[f64], step: f64, window: Window, length: usize) -> Spectrum {
    let gain = match window {
        Window::Rectangular => 1.0,
        Window::Hann => 0.5,
    };
    let transform = transform(signal, step, window, length);
    let duration = signal.len() as f64 * step;
    let freq_hz = (0..transform.len())
        .map(|k| k as f64 / (length as f64 * step))
        .collect();
    let amplitude = transform
        .iter()
        .enumerate()
        .map(|(k, x)| {
            let one_sided = if k == 0 || (length.is_multiple_of(2) && k == length / 2) {
                1.0
            } else {
                2.0
            };
            one_sided * x.norm() / (duration * gain)
        })
        .collect();
    Spectrum { freq_hz, amplitude }
}

/// Largest relative difference |c - r| / r between the amplitudes of two spectra of one signal
/// over the bins of 0 < f <= `fmax` where the reference `r` lies within `range_db` of its largest
/// amplitude there, with the frequency of that bin: (0, 0) when no bin qualifies.
pub fn largest_difference(
    candidate: &Spectrum,
    reference: &Spectrum,
    fmax: f64,
    range_db: f64,
) -> (f64, f64) {
    let bins = (1..reference.amplitude.len().min(candidate.amplitude.len()))
        .take_while(|&k| reference.freq_hz[k] <= fmax);
    let peak = bins
        .clone()
        .map(|k| reference.amplitude[k])
        .fold(0.0, f64::max);
    let floor = peak * 10f64.powf(-range_db / 20.0);
    bins.filter(|&k| reference.amplitude[k] >= floor && reference.amplitude[k] > 0.0)
        .map(|k| {
            let (c, r) = (candidate.amplitude[k], reference.amplitude[k]);
            ((c - r).abs() / r, reference.freq_hz[k])
        })
        .fold(
            (0.0, 0.0),
            |worst, bin| if bin.0 > worst.0 { bin } else { worst },
        )
}

/// How far the acceleration spectra of [`converged_trace`] are known to have settled.
#[derive(Debug, Clone, PartialEq)]
pub struct Convergence {
    /// The step of the trace returned.
    pub step: f64,
    /// The largest change of an amplitude (relative, within [`SPECTRUM_RANGE_DB`] of its node's
    /// peak, up to `fmax`) from the run at twice the step, with its node and frequency.
    pub change: f64,
    pub node: String,
    pub frequency_hz: f64,
    /// Whether `change` is within [`SPECTRUM_TOLERANCE`] (else the halvings ran out).
    pub converged: bool,
}

/// The relative change of the acceleration spectra between two halvings of the step at which
/// [`converged_trace`] stops.
pub const SPECTRUM_TOLERANCE: f64 = 0.01;

/// The amplitudes that count for [`SPECTRUM_TOLERANCE`]: within this many dB of the node's peak.
pub const SPECTRUM_RANGE_DB: f64 = 40.0;

/// The most halvings of the step [`converged_trace`] tries (a step 32 times finer than the
/// first holds a trace 32 times larger).
pub const MAX_HALVINGS: usize = 5;

/// Simulates with `options` and halves the step until the acceleration spectra up to `fmax` of
/// every node with an inertia of its own change by less than [`SPECTRUM_TOLERANCE`] wherever
/// they lie within [`SPECTRUM_RANGE_DB`] of the node's peak; returns the finer run of the last
/// comparison. The solvers' automatic steps are set for the objectives (first peaks, peaks of
/// acceleration), and a spectrum of the clonk above about 1 kHz needs a finer one (the accuracy
/// section of the model's docs). The two runs are compared at the coarser run's instants, so that the
/// change is the solver's and not the sampling's. Massless nodes are left out: their sampled
/// acceleration follows sharp wave fronts and converges slowly in either solver.
pub fn converged_trace(
    driveline: &Driveline,
    options: &SimOptions,
    fmax: f64,
) -> Result<(Trace, Convergence), ModelError> {
    let columns: Vec<(usize, String)> = (driveline.output_nodes().into_iter())
        .enumerate()
        .filter(|&(_, n)| driveline.groups[driveline.nodes[n].group].kind == GroupKind::Inertial)
        .map(|(column, n)| (column, driveline.nodes[n].name.clone()))
        .collect();
    let mut coarse = simulate(driveline, options)?;
    let mut convergence = Convergence {
        step: coarse.step,
        change: f64::INFINITY,
        node: String::new(),
        frequency_hz: 0.0,
        converged: false,
    };
    for _ in 0..MAX_HALVINGS {
        let finer = SimOptions {
            step: Some(coarse.step / 2.0),
            ..options.clone()
        };
        let fine = simulate(driveline, &finer)?;
        convergence = Convergence {
            step: fine.step,
            change: 0.0,
            ..convergence
        };
        for (column, node) in &columns {
            let at_coarse: Vec<f64> = fine.accel[*column].iter().step_by(2).copied().collect();
            let reference = padded_spectrum(&at_coarse, coarse.step);
            let candidate = padded_spectrum(&coarse.accel[*column], coarse.step);
            let (change, frequency_hz) =
                largest_difference(&candidate, &reference, fmax, SPECTRUM_RANGE_DB);
            if change > convergence.change {
                convergence.change = change;
                convergence.node = node.clone();
                convergence.frequency_hz = frequency_hz;
            }
        }
        coarse = fine;
        if convergence.change < SPECTRUM_TOLERANCE {
            convergence.converged = true;
            break;
        }
    }
    Ok((coarse, convergence))
}

/// The Hann-windowed amplitude spectrum of `signal` zero-padded to a power of two: the same
/// curve as [`amplitude_spectrum`]'s, on a finer grid of bins, at a fraction of the cost for a
/// length with large prime factors (a step's trace has n = window / step + 1 samples). For
/// comparing two runs of one length, not for writing out.
fn padded_spectrum(signal: &[f64], step: f64) -> Spectrum {
    spectrum_over(signal, step, Window::Hann, signal.len().next_power_of_two())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spectrum(amplitude: &[f64]) -> Spectrum {
        Spectrum {
            freq_hz: (0..amplitude.len()).map(|k| 10.0 * k as f64).collect(),
            amplitude: amplitude.to_vec(),
        }
    }

    #[test]
    fn the_largest_difference_counts_only_bins_within_the_range_below_fmax() {
        // Bin 0 (DC) is left out; bin 3 lies 46 dB below the peak; bin 5 lies above fmax.
        let reference = spectrum(&[100.0, 10.0, 2.0, 0.05, 1.0, 9.0]);
        let candidate = spectrum(&[1.0, 10.1, 2.1, 0.5, 1.0, 1.0]);
        let (difference, at) = largest_difference(&candidate, &reference, 45.0, 40.0);
        assert!((difference - 0.05).abs() < 1e-12, "{difference}");
        assert_eq!(at, 20.0);
        // A wider range takes bin 3 in; a range of 0 dB only the peak.
        assert_eq!(
            largest_difference(&candidate, &reference, 45.0, 60.0),
            (9.0, 30.0)
        );
        let (peak_only, at) = largest_difference(&candidate, &reference, 45.0, 0.0);
        assert!((peak_only - 0.01).abs() < 1e-12 && at == 10.0);
        assert_eq!(
            largest_difference(&candidate, &reference, 5.0, 40.0),
            (0.0, 0.0)
        );
    }

    #[test]
    fn a_padded_spectrum_peaks_where_the_plain_one_does() {
        // A 120 Hz sinusoid of amplitude 3 sampled at 1 kHz for 0.999 s (999 samples).
        let signal: Vec<f64> = (0..999)
            .map(|i| 3.0 * (2.0 * std::f64::consts::PI * 120.0 * i as f64 * 1e-3).sin())
            .collect();
        let peak = |s: &Spectrum| {
            let k = (1..s.amplitude.len())
                .max_by(|&a, &b| s.amplitude[a].total_cmp(&s.amplitude[b]))
                .unwrap();
            (s.freq_hz[k], s.amplitude[k])
        };
        let (f_plain, a_plain) = peak(&amplitude_spectrum(&signal, 1e-3, Window::Hann));
        let (f_padded, a_padded) = peak(&padded_spectrum(&signal, 1e-3));
        assert!((f_plain - 120.0).abs() < 1.1 && (f_padded - 120.0).abs() < 1.1);
        assert!((a_plain - 3.0).abs() < 0.05 && (a_padded - 3.0).abs() < 0.05);
    }
}
