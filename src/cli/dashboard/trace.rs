//! The best design's time history at the gearbox output against the original, computed on demand
//! by the dashboard with the model, for a driveline run: the run's project document comes from the
//! coordinator's spec queryable (checked against its hash, as an evaluator checks it), the design
//! from the run's status.
//!
//! Both are untrusted, so a simulation is run only when it is bounded ([`MAX_STEPS`] per design),
//! one at a time, and its answer is kept per run until the best design changes.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::{json, Value};
use tokio::sync::Semaphore;
use zenoh::Session;

use super::board::SharedBoard;
use crate::bus::keys::RunKeys;
use crate::bus::wire::{self, spec_hash, SpecReply};
use crate::model::simulate::auto_step;
use crate::model::{Driveline, Trace};
use crate::problem::driveline::DrivelineProblem;
use crate::problem::ProblemSpec;
use crate::project::Project;

/// Most integration steps of one simulation (the paper's window takes about 16,000).
pub const MAX_STEPS: f64 = 2.0e6;
/// Points per curve sent to the page (pairs of the lowest and highest value of each stretch, so
/// that an impact's peak survives the thinning).
const MAX_POINTS: usize = 2000;
/// How long the spec query waits.
const SPEC_TIMEOUT: Duration = Duration::from_secs(5);

/// Why there is no time history; the page shows the text.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    #[error("{0}")]
    NotAvailable(String),
    #[error("{0}")]
    Refused(String),
    #[error("the time history could not be computed: {0}")]
    Failed(String),
}

/// A time history and the bits of the genes it is of.
type Cached = (Vec<u64>, Arc<Value>);

/// The time histories computed so far, per run, with the genes they are of.
pub struct Traces {
    cache: Mutex<HashMap<String, Cached>>,
    specs: Mutex<HashMap<String, Arc<toml::Table>>>,
    /// One simulation at a time, whatever the number of pages asking.
    busy: Semaphore,
}

impl Default for Traces {
    fn default() -> Self {
        Self {
            cache: Mutex::default(),
            specs: Mutex::default(),
            busy: Semaphore::new(1),
        }
    }
}

impl Traces {
    /// The time history of run `run`'s best design so far.
    pub async fn of_run(
        &self,
        session: &Session,
        board: &SharedBoard,
        run: &str,
    ) -> Result<Arc<Value>, TraceError> {
        let (genes, problem) = board
            .read(|b| b.best_of(run))
            .ok_or_else(|| TraceError::NotAvailable(format!("run {run} has no best design yet")))?;
        if !problem.starts_with("driveline") {
            return Err(TraceError::NotAvailable(format!(
                "run {run} is not a driveline run ({problem})"
            )));
        }
        let bits: Vec<u64> = genes.iter().map(|g| g.to_bits()).collect();
        if let Some((cached, value)) = lock(&self.cache).get(run) {
            if *cached == bits {
                return Ok(value.clone());
            }
        }
        let doc = self.spec_of(session, run).await?;
        let _turn = self
            .busy
            .acquire()
            .await
            .map_err(|e| TraceError::Failed(e.to_string()))?;
        let value = tokio::task::spawn_blocking(move || compute(&doc, &genes))
            .await
            .map_err(|e| TraceError::Failed(format!("the simulation panicked: {e}")))??;
        let value = Arc::new(value);
        let mut cache = lock(&self.cache);
        if cache.len() >= super::board::MAX_RUNS {
            cache.clear();
        }
        cache.insert(run.to_string(), (bits, value.clone()));
        Ok(value)
    }

    /// The run's project document, from its coordinator (asked once per run).
    async fn spec_of(&self, session: &Session, run: &str) -> Result<Arc<toml::Table>, TraceError> {
        if let Some(doc) = lock(&self.specs).get(run) {
            return Ok(doc.clone());
        }
        let keys = RunKeys::new(run).map_err(|e| TraceError::Refused(e.to_string()))?;
        let unavailable = |why: String| {
            TraceError::NotAvailable(format!("the spec of run {run} is not available: {why}"))
        };
        let replies = session
            .get(keys.spec())
            .timeout(SPEC_TIMEOUT)
            .await
            .map_err(|e| unavailable(e.to_string()))?;
        let mut why = "no coordinator answered".to_string();
        while let Ok(reply) = replies.recv_async().await {
            let Ok(sample) = reply.result() else {
                continue;
            };
            let bytes = sample.payload().to_bytes();
            let reply = match wire::decode::<SpecReply>(&bytes) {
                Ok(reply) => reply,
                Err(e) => {
                    why = e.to_string();
                    continue;
                }
            };
            if let Err(e) = reply.header.check_run(run) {
                why = e.to_string();
                continue;
            }
            if spec_hash(&reply.text) != reply.spec_hash {
                why = "its text does not hash to the hash it was sent with".into();
                continue;
            }
            let project = Project::from_text(&format!("the spec of run {run}"), &reply.text, &[])
                .map_err(|e| TraceError::Refused(e.to_string()))?;
            let doc = Arc::new(project.doc);
            let mut specs = lock(&self.specs);
            if specs.len() >= super::board::MAX_RUNS {
                specs.clear();
            }
            specs.insert(run.to_string(), doc.clone());
            return Ok(doc);
        }
        Err(unavailable(why))
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Integration steps a simulation of `driveline` over its own window takes.
fn steps_of(driveline: &Driveline) -> f64 {
    let window = driveline.spec.simulation.duration;
    let step = driveline
        .spec
        .simulation
        .step
        .unwrap_or_else(|| auto_step(driveline, window));
    window / step
}

/// Simulates the original and the design `genes` of `doc`, if that is bounded.
fn compute(doc: &toml::Table, genes: &[f64]) -> Result<Value, TraceError> {
    let Ok(ProblemSpec::Driveline(spec)) = ProblemSpec::from_document(doc) else {
        return Err(TraceError::NotAvailable(
            "the run's spec is not a driveline problem".into(),
        ));
    };
    if genes.len() != spec.variables.len() {
        return Err(TraceError::Refused(format!(
            "the best design has {} genes, the problem {} variables",
            genes.len(),
            spec.variables.len()
        )));
    }
    let refused = |e: &dyn std::fmt::Display| TraceError::Refused(e.to_string());
    let problem = DrivelineProblem::new(doc, spec.variables, spec.objective);
    let original = Driveline::from_table(doc).map_err(|e| refused(&e))?;
    let optimised = problem.driveline_with(genes).map_err(|e| refused(&e))?;
    for (what, d) in [("original", &original), ("optimised", &optimised)] {
        let steps = steps_of(d);
        // NaN (a step of zero) is refused too.
        if steps.is_nan() || steps > MAX_STEPS {
            return Err(TraceError::Refused(format!(
                "the {what} design takes {steps:.3e} steps to simulate, more than the dashboard's limit of {MAX_STEPS:.0e}"
            )));
        }
    }
    let comparison = crate::problem::comparison::compare(doc, genes)
        .map_err(|e| TraceError::Failed(e.to_string()))?
        .ok_or_else(|| TraceError::NotAvailable("not a driveline problem".into()))?;
    let node = super::super::figures::featured_nodes(&comparison.original)
        .into_iter()
        .next()
        .ok_or_else(|| TraceError::Failed("the driveline has no node".into()))?;
    let curve = |trace: &Trace| -> Value {
        let speed = trace.speed_of(&node).unwrap_or_default();
        let (t, v) = thinned(&trace.time, speed, MAX_POINTS);
        json!({"t": t, "v": v})
    };
    let objectives: serde_json::Map<String, Value> = comparison
        .objectives
        .iter()
        .map(|(name, c)| {
            (
                name.clone(),
                json!({
                    "original": crate::bus::status::finite(c.original),
                    "optimised": crate::bus::status::finite(c.optimised),
                    "reduction_percent": crate::bus::status::finite(c.reduction_percent),
                }),
            )
        })
        .collect();
    Ok(json!({
        "node": node,
        "quantity": "speed",
        "unit": "rad/s",
        "original": curve(&comparison.original),
        "optimised": curve(&comparison.optimised),
        "objectives": objectives,
    }))
}

/// At most about `max` points of (t, v): the lowest and the highest of each stretch, in time
/// order.
fn thinned(t: &[f64], v: &[f64], max: usize) -> (Vec<f64>, Vec<f64>) {
    let n = t.len().min(v.len());
    if n <= max {
        return (t[..n].to_vec(), v[..n].to_vec());
    }
    let stretch = n.div_ceil(max / 2);
    let (mut ts, mut vs) = (Vec::with_capacity(max + 2), Vec::with_capacity(max + 2));
    for start in (0..n).step_by(stretch) {
        let end = (start + stretch).min(n);
        let slice = &v[start..end];
        let (mut lo, mut hi) = (0, 0);
        for (k, x) in slice.iter().enumerate() {
            if *x < slice[lo] {
                lo = k;
            }
            if *x > slice[hi] {
                hi = k;
            }
        }
        let (first, second) = (start + lo.min(hi), start + lo.max(hi));
        ts.push(t[first]);
        vs.push(v[first]);
        if second != first {
            ts.push(t[second]);
            vs.push(v[second]);
        }
    }
    (ts, vs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thinning_keeps_the_peaks_in_time_order() {
        let t: Vec<f64> = (0..10_000).map(f64::from).collect();
        let mut v = vec![0.0; 10_000];
        v[4321] = 9.0;
        v[7000] = -3.0;
        let (ts, vs) = thinned(&t, &v, 200);
        assert!(ts.len() <= 202);
        assert!(ts.windows(2).all(|w| w[0] <= w[1]));
        assert!(vs.contains(&9.0) && vs.contains(&-3.0));
        assert_eq!(thinned(&t[..10], &v[..10], 200).0.len(), 10);
    }

    #[test]
    fn the_paper_run_is_bounded_and_a_runaway_spec_is_refused() {
        let project = Project::load(None, &[]).unwrap();
        let value = compute(&project.doc, &[0.4, 400.0, 0.02]).unwrap();
        assert_eq!(value["node"], "gearbox_out");
        assert!(value["original"]["t"].as_array().unwrap().len() <= MAX_POINTS + 2);
        let slow: crate::model::Override = "simulation.duration=100".parse().unwrap();
        let project = Project::load(None, &[slow]).unwrap();
        let err = compute(&project.doc, &[0.4, 400.0, 0.02]).unwrap_err();
        assert!(matches!(err, TraceError::Refused(_)), "{err}");
    }
}
