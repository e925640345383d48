//! The frequency response against the paper's closed forms (its eqs. 23-28, sign slips fixed)
//! and against the Fourier transform of the simulated linear impulse response.

mod common;
use common::*;
use dlga_model::spectrum::{fourier_transform, Window};
use dlga_model::{frf, simulate, SimOptions};
use num_complex::Complex64 as C;

/// The paper's chain as its frequency-domain model has it: no lash element (rigid mesh).
fn paper_without_lash() -> String {
    PAPER
        .split("[[component]]")
        .filter(|part| !part.contains("name = \"lash\""))
        .collect::<Vec<_>>()
        .join("[[component]]")
}

/// The paper's matrix coefficients a_ij at angular frequency w, with its one sign slip in a22
/// fixed (the shaft term enters with +xi1 E1 / ng^2, as derived from eqs. 1 and 11).
fn paper_coefficients(w: f64) -> [[C; 5]; 5] {
    let i = C::new(0.0, 1.0);
    let (jf, bf, kc, cc, jg, bg, ng) = (0.3076, 0.2, 527.12, 10.0, 0.003, 2.0, 2.08);
    let (jd, bd, nd, jw, bw) = (0.0265, 1.0, 4.11, 2.0, 1.0e15);
    let (g, rho) = (80.8e9f64, 7810.0f64);
    let c = (g / rho).sqrt();
    let xi = |j: f64| j * (rho * g).sqrt();
    let pi = std::f64::consts::PI;
    let j1 = pi / 32.0 * (0.0507f64.powi(4) - (0.0507f64 - 2.0 * 0.00165).powi(4));
    let (xi1, xi2, xi3) = (xi(j1), xi(1.192e-6), xi(7.952e-8));
    // E_j = coth(s T_j / 2) with T_j the round trip 2 l / c; sqrt(E^2 - 1) = csch.
    let e = |l: f64| {
        let x = i * w * l / c;
        (x.cosh() / x.sinh(), 1.0 / x.sinh())
    };
    let ((e1, s1), (e2, s2), (e3, s3)) = (e(0.435), e(0.958), e(0.877));
    let z = C::new(0.0, 0.0);
    let mut a = [[z; 5]; 5];
    a[0][0] = bf + cc + i * (jf * w - kc / w);
    a[0][1] = -cc + i * kc / w;
    a[1][0] = ng * (cc - i * kc / w);
    a[1][1] = -ng * (cc + bg + xi1 * e1 / (ng * ng) + i * (jg * w - kc / w));
    a[1][2] = xi1 * s1;
    a[2][1] = xi1 * s1 / (ng * xi2 * e2);
    a[2][2] = -xi1 * e1 / (xi2 * e2) - 1.0;
    a[2][3] = s2 / e2;
    a[3][1] = xi1 * s1 * s2 / (ng * e2);
    a[3][2] = -xi1 * e1 * s2 / e2;
    a[3][3] = -(bd + xi3 * e3 / (nd * nd) + xi2 / e2 + i * jd * w);
    a[3][4] = xi3 * s3 / nd;
    a[4][3] = xi3 * s3 / nd;
    a[4][4] = -(bw + xi3 * e3 + i * jw * w);
    a
}

/// The paper's eqs. 24-28 for the unknowns (w0, w1, w3, w4, w6) per unit T0, as printed except
/// for the sign of the last term of eq. 26's numerator, printed `+ a32 a44 a55` (Cramer's rule
/// with the printed denominator, which is minus the determinant, gives `- a32 a44 a55`).
fn paper_closed_forms(a: &[[C; 5]; 5]) -> [C; 5] {
    let g = |r: usize, c: usize| a[r - 1][c - 1];
    let (a11, a12, a21, a22, a23) = (g(1, 1), g(1, 2), g(2, 1), g(2, 2), g(2, 3));
    let (a32, a33, a34, a42, a43, a44, a45) = (
        g(3, 2),
        g(3, 3),
        g(3, 4),
        g(4, 2),
        g(4, 3),
        g(4, 4),
        g(4, 5),
    );
    let (a54, a55) = (g(5, 4), g(5, 5));
    let numerator = -a23 * a34 * a55 * a42 - a33 * a22 * a44 * a55
        + a33 * a54 * a45 * a22
        + a43 * a34 * a22 * a55
        + a23 * a44 * a32 * a55
        - a54 * a45 * a23 * a32;
    let denominator = -a11 * a23 * a34 * a55 * a42 - a11 * a33 * a22 * a55 * a44
        + a11 * a33 * a54 * a45 * a22
        + a11 * a43 * a34 * a22 * a55
        + a11 * a23 * a44 * a32 * a55
        - a11 * a54 * a45 * a23 * a32
        + a33 * a21 * a12 * a44 * a55
        - a33 * a54 * a45 * a21 * a12
        - a43 * a34 * a21 * a12 * a55;
    [
        numerator / denominator,
        -a21 * (a33 * a45 * a54 - a33 * a44 * a55 + a34 * a43 * a55) / denominator,
        a21 * (a34 * a55 * a42 + a32 * a45 * a54 - a32 * a44 * a55) / denominator,
        -a55 * a21 * (a42 * a33 - a32 * a43) / denominator,
        a54 * a21 * (a42 * a33 - a32 * a43) / denominator,
    ]
}

/// Direct solution of the paper's 5x5 system.
fn paper_matrix_solution(a: &[[C; 5]; 5]) -> [C; 5] {
    let m = nalgebra::DMatrix::from_fn(5, 5, |r, c| a[r][c]);
    let mut rhs = nalgebra::DVector::zeros(5);
    rhs[0] = C::new(1.0, 0.0);
    let x = m.lu().solve(&rhs).unwrap();
    [x[0], x[1], x[2], x[3], x[4]]
}

#[test]
fn frequency_response_matches_the_paper_closed_forms_with_sign_slips_fixed() {
    let dl = driveline(&paper_without_lash());
    let nodes = [
        "flywheel",
        "gearbox_in",
        "joint",
        "differential_in",
        "wheel",
    ]
    .map(|n| dl.node_index(n).unwrap());
    for k in 1..=300 {
        let f = 5.0 * k as f64;
        let w = 2.0 * std::f64::consts::PI * f;
        let a = paper_coefficients(w);
        let closed = paper_closed_forms(&a);
        let direct = paper_matrix_solution(&a);
        let ours = frf::response_at(&dl, w).unwrap();
        for (u, &node) in nodes.iter().enumerate() {
            let scale = closed[u].norm().max(1e-300);
            assert!(
                (closed[u] - direct[u]).norm() < 1e-8 * scale,
                "{f} Hz unknown {u}: closed {} direct {}",
                closed[u],
                direct[u]
            );
            assert!(
                (ours[node] - closed[u]).norm() < 1e-8 * scale,
                "{f} Hz node {node}: ours {} closed {}",
                ours[node],
                closed[u]
            );
        }
    }
}

#[test]
fn printed_a22_sign_is_a_slip() {
    // With a22 as printed (-xi1 E1 / ng^2 inside the bracket) the system no longer matches the
    // element equations: the result differs from ours by far more than rounding.
    let dl = driveline(&paper_without_lash());
    let w = 2.0 * std::f64::consts::PI * 300.0;
    let mut a = paper_coefficients(w);
    let ng = 2.08;
    let i = C::new(0.0, 1.0);
    let j1 = std::f64::consts::PI / 32.0 * (0.0507f64.powi(4) - (0.0507f64 - 0.0033).powi(4));
    let xi1 = j1 * (7810.0f64 * 80.8e9).sqrt();
    let x = i * w * 0.435 / (80.8e9f64 / 7810.0).sqrt();
    let e1 = x.cosh() / x.sinh();
    a[1][1] = -ng * (10.0 + 2.0 - xi1 * e1 / (ng * ng) + i * (0.003 * w - 527.12 / w));
    let printed = paper_matrix_solution(&a);
    let ours = frf::response_at(&dl, w).unwrap()[dl.node_index("gearbox_in").unwrap()];
    assert!(
        (printed[1] - ours).norm() > 1e-3 * ours.norm(),
        "printed {} ours {}",
        printed[1],
        ours
    );
}

#[test]
fn fourier_transform_of_the_impulse_response_equals_the_frequency_response() {
    // The paper chain with the lash closed (gap 0: a plain spring-damper), a 50 us pulse whose
    // spectrum has its first zero at 20 kHz, and a window long enough for the response to decay.
    let (torque, width, window) = (100.0, 5e-5, 6.0);
    let dl = paper_with(&[
        "lash.gap=0",
        "input.torque=100",
        "input.duration=5e-5",
        "clutch.damping=20",
    ]);
    let trace = simulate(
        &dl,
        &SimOptions {
            duration: Some(window),
            step: Some(1e-5),
            ..SimOptions::default()
        },
    )
    .unwrap();
    let h = trace.step;
    let nodes = ["flywheel", "gearbox_out", "joint", "differential_in"];
    for node in nodes {
        let speed = trace.speed_of(node).unwrap();
        let peak = speed.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let tail = speed[speed.len() - 1000..]
            .iter()
            .fold(0.0f64, |m, x| m.max(x.abs()));
        assert!(
            tail < 1e-4 * peak,
            "{node}: response has not decayed ({tail:.3e} of {peak:.3e})"
        );
        let transform = fourier_transform(speed, h, Window::Rectangular);
        let n = speed.len();
        let bins: Vec<(f64, C)> = (1..transform.len())
            .map(|k| (k as f64 / (n as f64 * h), transform[k]))
            .take_while(|(f, _)| *f <= 1500.0)
            .collect();
        let exact: Vec<C> = bins
            .iter()
            .map(|(f, _)| {
                frf::response_at(&dl, 2.0 * std::f64::consts::PI * f).unwrap()
                    [dl.node_index(node).unwrap()]
            })
            .collect();
        let largest = exact.iter().fold(0.0f64, |m, x| m.max(x.norm()));
        let mut checked = 0;
        for ((f, x), hx) in bins.iter().zip(&exact) {
            if hx.norm() < 0.01 * largest {
                continue; // more than 40 dB below the peak
            }
            let omega = 2.0 * std::f64::consts::PI * f;
            let pulse = torque * (C::new(1.0, 0.0) - (C::new(0.0, -omega * width)).exp())
                / C::new(0.0, omega);
            let measured = x / pulse;
            assert!(
                (measured - hx).norm() < 0.01 * hx.norm(),
                "{node} at {f:.3} Hz: FFT {measured:.4e}, FRF {hx:.4e}"
            );
            checked += 1;
        }
        assert!(checked > 100, "{node}: only {checked} bins within 40 dB");
    }
}

#[test]
fn frequency_counts_outside_two_to_a_million_are_refused() {
    for points in [0, 1, frf::MAX_POINTS + 1, 100_000_000] {
        let message = frf::linear_frequencies(1.0, 2000.0, points)
            .expect_err("refused")
            .to_string();
        assert!(
            message.contains(&format!("--points {points}")) && message.contains("2 to 1000000"),
            "{message}"
        );
    }
    let most = frf::linear_frequencies(0.0, 1.0, frf::MAX_POINTS).expect("the bound itself");
    assert_eq!(
        (most.len(), most[0], most[frf::MAX_POINTS - 1]),
        (frf::MAX_POINTS, 0.0, 1.0)
    );
}
