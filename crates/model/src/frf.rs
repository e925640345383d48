//! Frequency response of the linear chain (every lash closed: its mesh spring and damper): for
//! each frequency, one complex solve of the nodal balance of the groups, giving every node's speed
//! per unit input torque (rad/s per N m).
//!
//! Element admittances at s = i omega: inertia J s + B; spring k / s + c; a shaft between speeds
//! w_a and w_b gives [T_a; T_b] = xi [coth(s tau), -csch(s tau); csch(s tau), -coth(s tau)] [w_a; w_b]
//! (docs/model.md section 3). The paper's closed forms (its eqs. 23-28) are the same system for its
//! chain, once their sign slips are fixed (see tests/model_frf.rs).

use nalgebra::{DMatrix, DVector};
use num_complex::Complex64;

use super::chain::{CouplingKind, Driveline, GroupKind};
use super::error::ModelError;

/// Speeds per unit input torque at a set of frequencies.
#[derive(Debug, Clone)]
pub struct FrequencyResponse {
    pub freq_hz: Vec<f64>,
    pub node_names: Vec<String>,
    /// `response[node][frequency]`, rad/s per N m.
    pub response: Vec<Vec<Complex64>>,
}

/// Most frequencies of one response: a million take about half a second and a CSV of about
/// 100 MB for the paper's chain; a count far beyond that is a slip that would run for minutes
/// and fill the disk.
pub const MAX_POINTS: usize = 1_000_000;

/// `points` evenly spaced frequencies from `fmin` to `fmax` (Hz), as spectra are sampled.
pub fn linear_frequencies(fmin: f64, fmax: f64, points: usize) -> Result<Vec<f64>, ModelError> {
    if !(fmin.is_finite() && fmax.is_finite() && fmin >= 0.0 && fmax > fmin) {
        return Err(ModelError::Request(format!(
            "frequency range {fmin} to {fmax} Hz: need 0 <= fmin < fmax, both finite"
        )));
    }
    if !(2..=MAX_POINTS).contains(&points) {
        return Err(ModelError::Request(format!(
            "--points {points}: need 2 to {MAX_POINTS} frequencies"
        )));
    }
    Ok((0..points)
        .map(|i| fmin + (fmax - fmin) * i as f64 / (points - 1) as f64)
        .collect())
}

/// The nodal matrix M(s) of the non-ground groups (M w = input) and the index of each group in it.
pub fn nodal_matrix(
    driveline: &Driveline,
    s: Complex64,
) -> (DMatrix<Complex64>, Vec<Option<usize>>) {
    let mut index = Vec::with_capacity(driveline.groups.len());
    let mut size = 0;
    for group in &driveline.groups {
        if group.kind == GroupKind::Ground {
            index.push(None);
        } else {
            index.push(Some(size));
            size += 1;
        }
    }
    let mut m = DMatrix::<Complex64>::zeros(size, size);
    for (g, group) in driveline.groups.iter().enumerate() {
        if let Some(i) = index[g] {
            m[(i, i)] += s * group.inertia + group.damping;
        }
    }
    for coupling in &driveline.couplings {
        let left = &driveline.nodes[coupling.left];
        let right = &driveline.nodes[coupling.right];
        let (self_term, cross_term) = match &coupling.kind {
            CouplingKind::Spring { stiffness, damping }
            | CouplingKind::Lash {
                stiffness, damping, ..
            } => {
                let z = *stiffness / s + *damping;
                (z, z)
            }
            CouplingKind::Shaft(shaft) => {
                let xi = shaft.total_impedance();
                let x = s * shaft.delay;
                (xi * x.cosh() / x.sinh(), xi / x.sinh())
            }
        };
        let (gl, gr) = (index[left.group], index[right.group]);
        let (rl, rr) = (left.ratio, right.ratio);
        if let Some(l) = gl {
            m[(l, l)] += self_term * rl * rl;
        }
        if let Some(r) = gr {
            m[(r, r)] += self_term * rr * rr;
        }
        if let (Some(l), Some(r)) = (gl, gr) {
            m[(l, r)] -= cross_term * rl * rr;
            m[(r, l)] -= cross_term * rl * rr;
        }
    }
    (m, index)
}

/// Node speeds per unit input torque at angular frequency `omega` (rad/s), for every node.
pub fn response_at(driveline: &Driveline, omega: f64) -> Result<Vec<Complex64>, ModelError> {
    let s = Complex64::new(0.0, omega);
    let (m, index) = nodal_matrix(driveline, s);
    let input = &driveline.nodes[driveline.input_node];
    let mut rhs = DVector::<Complex64>::zeros(m.nrows());
    if let Some(i) = index[input.group] {
        rhs[i] = Complex64::new(input.ratio, 0.0);
    }
    let w = m.lu().solve(&rhs).ok_or_else(|| {
        ModelError::Request(format!(
            "the chain is singular at {:.6} Hz (an undamped resonance or a shaft's own resonance falls exactly on it): move the frequency slightly",
            omega / (2.0 * std::f64::consts::PI)
        ))
    })?;
    Ok(driveline
        .nodes
        .iter()
        .map(|n| match index[n.group] {
            Some(i) => w[i] * n.ratio,
            None => Complex64::new(0.0, 0.0),
        })
        .collect())
}

/// The response at every output node over the given frequencies (Hz, each > 0).
pub fn frequency_response(
    driveline: &Driveline,
    freq_hz: &[f64],
) -> Result<FrequencyResponse, ModelError> {
    let outputs = driveline.output_nodes();
    let mut response = vec![Vec::with_capacity(freq_hz.len()); outputs.len()];
    for &f in freq_hz {
        if !(f > 0.0 && f.is_finite()) {
            return Err(ModelError::Request(format!(
                "frequency {f} Hz: the response is computed for positive frequencies (springs have no static admittance at 0 Hz)"
            )));
        }
        let all = response_at(driveline, 2.0 * std::f64::consts::PI * f)?;
        for (column, &node) in outputs.iter().enumerate() {
            response[column].push(all[node]);
        }
    }
    Ok(FrequencyResponse {
        freq_hz: freq_hz.to_vec(),
        node_names: outputs
            .iter()
            .map(|&n| driveline.nodes[n].name.clone())
            .collect(),
        response,
    })
}
