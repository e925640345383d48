//! One-sided amplitude spectra of uniformly sampled signals (rustfft), Hann-windowed by default so
//! that the transient's truncation at the end of the window does not smear the clonk peaks.

use num_complex::Complex64;
use rustfft::FftPlanner;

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
    let n = signal.len();
    let mut buffer: Vec<Complex64> = signal
        .iter()
        .enumerate()
        .map(|(i, &x)| Complex64::new(x * weight(window, i, n), 0.0))
        .collect();
    if n > 0 {
        FftPlanner::new().plan_fft_forward(n).process(&mut buffer);
    }
    buffer.truncate(n / 2 + 1);
    buffer.iter_mut().for_each(|x| *x *= step);
    buffer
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
    let n = signal.len();
    let gain = match window {
        Window::Rectangular => 1.0,
        Window::Hann => 0.5,
    };
    let transform = fourier_transform(signal, step, window);
    let duration = n as f64 * step;
    let freq_hz = (0..transform.len()).map(|k| k as f64 / duration).collect();
    let amplitude = transform
        .iter()
        .enumerate()
        .map(|(k, x)| {
            let one_sided = if k == 0 || (n.is_multiple_of(2) && k == n / 2) {
                1.0
            } else {
                2.0
            };
            one_sided * x.norm() / (duration * gain)
        })
        .collect();
    Spectrum { freq_hz, amplitude }
}
