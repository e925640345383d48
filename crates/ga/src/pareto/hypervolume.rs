//! The hypervolume of a set of points against a reference point: the measure of the region that
//! the points dominate and that dominates the reference point (a length for one objective, an
//! area for two, a volume for three), exact, for minimisation. It grows as a front moves towards
//! the optimum and as it spreads, which is why a run reports it per generation.
//!
//! Algorithms, for N points:
//! - one objective: the reference less the smallest value, O(N);
//! - two: a sweep over the points sorted by the first objective, adding the strip each point
//!   adds below the staircase of those before it, O(N log N);
//! - three: slicing along the third objective (the one-dimension-down step of HSO, While et al.
//!   2006): the points sorted by it, the slab between two consecutive values has as its
//!   cross-section the two-dimensional area of the points at or below it. The points so far are
//!   kept sorted by the first two objectives (an insertion each), so every slab is one linear
//!   sweep: O(N^2) in all, a few hundred thousand steps for a front of a few hundred points.
//!
//! More objectives are refused: the exact algorithms grow too fast with their number for a
//! per-generation figure.

/// Why a hypervolume cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HypervolumeError {
    #[error("the reference point has {0} coordinates: the hypervolume is computed for 1, 2 or 3 objectives")]
    Objectives(usize),
    #[error("coordinate {index} of the reference point is {value}: every coordinate must be a finite number")]
    Reference { index: usize, value: f64 },
    #[error("point {point} has {got} objectives and the reference point {expected} coordinates: give every point one value per objective")]
    Length {
        point: usize,
        got: usize,
        expected: usize,
    },
    #[error("objective {objective} of point {point} is {value}: an objective must be a number, and not minus infinity")]
    Invalid {
        point: usize,
        objective: usize,
        value: f64,
    },
    #[error("objective {objective} of point {point} is {value}, beyond the reference point's {reference}: every point must be at most the reference point in every objective (clipped_hypervolume leaves such points out)")]
    Beyond {
        point: usize,
        objective: usize,
        value: f64,
        reference: f64,
    },
}

/// Checks that `reference` can serve as a reference point: 1 to 3 finite coordinates.
pub fn check_reference(reference: &[f64]) -> Result<(), HypervolumeError> {
    if !(1..=3).contains(&reference.len()) {
        return Err(HypervolumeError::Objectives(reference.len()));
    }
    match reference.iter().position(|r| !r.is_finite()) {
        Some(index) => Err(HypervolumeError::Reference {
            index,
            value: reference[index],
        }),
        None => Ok(()),
    }
}

/// The hypervolume of `points` against `reference`; every point must be at most the reference
/// in every objective (one equal to it in some objective adds nothing).
pub fn hypervolume<P: AsRef<[f64]>>(
    points: &[P],
    reference: &[f64],
) -> Result<f64, HypervolumeError> {
    Ok(volume(inside(points, reference, false)?, reference))
}

/// The hypervolume of `points` inside the box below `reference`: a point beyond the reference in
/// some objective dominates no part of that box and is left out, so that early generations,
/// whose fronts reach past the reference point, still get a figure.
pub fn clipped_hypervolume<P: AsRef<[f64]>>(
    points: &[P],
    reference: &[f64],
) -> Result<f64, HypervolumeError> {
    Ok(volume(inside(points, reference, true)?, reference))
}

/// The points that dominate the reference point, checked; beyond it, one is an error unless
/// `clip`, which leaves it out.
fn inside<'a, P: AsRef<[f64]>>(
    points: &'a [P],
    reference: &[f64],
    clip: bool,
) -> Result<Vec<&'a [f64]>, HypervolumeError> {
    check_reference(reference)?;
    let mut kept = Vec::with_capacity(points.len());
    for (index, p) in points.iter().enumerate() {
        let p = p.as_ref();
        if p.len() != reference.len() {
            return Err(HypervolumeError::Length {
                point: index,
                got: p.len(),
                expected: reference.len(),
            });
        }
        if let Some(k) = p.iter().position(|&v| v.is_nan() || v == f64::NEG_INFINITY) {
            return Err(HypervolumeError::Invalid {
                point: index,
                objective: k,
                value: p[k],
            });
        }
        match p.iter().zip(reference).position(|(v, r)| v > r) {
            None => kept.push(p),
            Some(_) if clip => {}
            Some(k) => {
                return Err(HypervolumeError::Beyond {
                    point: index,
                    objective: k,
                    value: p[k],
                    reference: reference[k],
                })
            }
        }
    }
    Ok(kept)
}

/// The hypervolume of checked points, each at most the reference in every objective.
fn volume(mut points: Vec<&[f64]>, r: &[f64]) -> f64 {
    match r.len() {
        1 => points.iter().map(|p| r[0] - p[0]).fold(0.0, f64::max),
        2 => {
            let mut plane: Vec<[f64; 2]> = points.iter().map(|p| [p[0], p[1]]).collect();
            plane.sort_by(lexicographic);
            area(&plane, [r[0], r[1]])
        }
        _ => {
            points.sort_by(|a, b| a[2].total_cmp(&b[2]));
            let mut below: Vec<[f64; 2]> = Vec::with_capacity(points.len());
            let mut total = 0.0;
            for (i, p) in points.iter().enumerate() {
                let q = [p[0], p[1]];
                let at = below.partition_point(|s| lexicographic(s, &q).is_lt());
                below.insert(at, q);
                let top = points.get(i + 1).map_or(r[2], |next| next[2]);
                if top > p[2] {
                    total += area(&below, [r[0], r[1]]) * (top - p[2]);
                }
            }
            total
        }
    }
}

fn lexicographic(a: &[f64; 2], b: &[f64; 2]) -> std::cmp::Ordering {
    a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1]))
}

/// The area that points sorted by (first, second) objective dominate below `r`: each point that
/// is lower than all before it adds the strip from its second objective up to the lowest so far.
fn area(sorted: &[[f64; 2]], r: [f64; 2]) -> f64 {
    let mut lowest = r[1];
    let mut total = 0.0;
    for p in sorted {
        if p[1] < lowest {
            total += (r[0] - p[0]) * (lowest - p[1]);
            lowest = p[1];
        }
    }
    total
}
