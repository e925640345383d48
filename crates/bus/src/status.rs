//! The status a coordinator process publishes, typed: the coordinator command writes it and the
//! dashboard reads it. It stays JSON, so that any Zenoh client can read it too.
//!
//! A status message is the bus part ([`super::coordinator::BusStatus`]) with the GA's part under
//! `ga` ([`GaStatus`]). Readers take it as a [`StatusView`], whose every field has a default, so
//! that a field they do not know or miss costs nothing; a number that is not finite is written as
//! `null` (JSON has no NaN), hence the `Option<f64>` wherever the GA can produce one.

use std::time::{Instant, SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};

use super::dispatcher::Caught;
use dlga_ga::pareto::Solution;
use dlga_ga::{GenerationRecord, ParetoRecord, StopReason};

/// Most designs of a front a status carries ([`GaStatus::front_points`]): enough to draw it, and
/// a status of a few kilobytes whatever `[ga] archive` is.
pub const MAX_FRONT_POINTS: usize = 200;

/// Where a run is.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunState {
    #[default]
    Running,
    Finished,
    Failed,
}

/// One island after its last generation.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct IslandStatus {
    pub island: u32,
    pub best: Option<f64>,
    pub mean: Option<f64>,
    pub diversity: Option<f64>,
    /// Of this generation.
    pub evaluations: u64,
    pub cache_hits: u64,
}

/// One gene of the best design, with its unit (empty where the variable has none).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Gene {
    pub name: String,
    pub value: f64,
    pub unit: String,
}

/// The GA's part of the status (`ga`), for the islands this process hosts.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GaStatus {
    pub state: RunState,
    /// Why the run stopped (`generations`, `target`, ...), once it has.
    pub stop_reason: Option<String>,
    /// Why a failed run failed.
    pub error: Option<String>,
    /// The problem kind and objective, e.g. `driveline: gearbox_out_speed_first_peak`.
    pub problem: String,
    /// When this process started the run (seconds since the Unix epoch; a resumed run's resume).
    pub started_unix_s: f64,
    /// The last generation finished (`None` before generation 0 is).
    pub generation: Option<u64>,
    /// `[ga] generations`: where the run stops unless another criterion stops it first.
    pub generations: u64,
    /// Seconds to the last generation at this process's pace so far (other criteria may stop the
    /// run earlier).
    pub eta_s: Option<f64>,
    pub best_fitness: Option<f64>,
    pub best_island: Option<u32>,
    pub best_genes: Vec<Gene>,
    /// Totals since the start of the run.
    pub evaluations: u64,
    pub cache_hits: u64,
    pub failures: u64,
    pub islands: Vec<IslandStatus>,
    /// The islands this process runs, and the run's number of islands (a split run has several
    /// processes, each with its own status key).
    pub hosted_islands: Vec<u32>,
    pub island_count: u32,
    /// A run of several objectives (NSGA-II): their names, the designs in the run's archive and
    /// its hypervolume against the reference point (`best_*` then stay empty).
    pub objectives: Vec<String>,
    pub front: Option<u64>,
    pub hypervolume: Option<f64>,
    /// The objective vectors of the archive's designs, at most [`MAX_FRONT_POINTS`] of them:
    /// a larger archive is thinned evenly along the first objective (both ends kept), so the
    /// drawn front keeps its extent. A value that is not finite is `null`.
    pub front_points: Vec<Vec<Option<f64>>>,
}

/// What a coordinator process knows of one evaluator, for the status's `roster`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EvaluatorFigures {
    pub id: String,
    /// As the evaluator said ([`EvaluatorInfo`]); the coordinator's own threads name its host.
    pub host: Option<String>,
    pub threads: u32,
    /// The coordinator's own evaluator threads.
    pub local: bool,
    /// Its liveliness token is there.
    pub live: bool,
    /// Results kept per second, over the last second or more.
    pub items_per_s: f64,
    /// Results kept, and results refused (late copies, stale, malformed, wrong run or spec).
    pub results: u64,
    pub refused: u64,
    /// Seconds since its token appeared or it last sent results.
    pub last_seen_s: f64,
}

/// What an evaluator process answers about itself on `dlga/<run>/evaluators/<id>/info`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EvaluatorInfo {
    pub host: String,
    pub threads: u32,
}

/// The bus's counters as a reader takes them (the names of `dispatcher::Counters`).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct CounterView {
    pub results: u64,
    pub failed_fitness: u64,
    pub duplicates: u64,
    pub stale: u64,
    pub foreign: u64,
    pub reissued_expired: u64,
    pub reissued_lost: u64,
    pub rejected: u64,
    pub rejected_dimension: u64,
    pub not_leased: u64,
    pub not_holder: u64,
    pub no_token: u64,
    pub untrusted: u64,
    pub verified: u64,
    pub verify_mismatches: u64,
}

/// A whole status message as a reader takes it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StatusView {
    pub evaluators: usize,
    pub evaluator_threads: u64,
    pub evaluations: u64,
    pub rate: f64,
    /// Seconds since the process started serving the run: a later message has a larger value,
    /// which is how a reader puts messages that crossed back in order.
    pub elapsed_s: f64,
    pub counters: CounterView,
    pub roster: Vec<EvaluatorFigures>,
    /// Evaluators caught returning a wrong fitness (`--verify`).
    pub untrusted: Vec<Caught>,
    /// `None` until the coordinator command wrote its first GA part (or for a bare
    /// `ZenohEvaluator`, which has none).
    pub ga: Option<GaStatus>,
}

/// A finite number, or `None` (written as `null`).
pub fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// Builds the GA's part of the status of one coordinator process from its generation records.
#[derive(Debug, Clone)]
pub struct StatusTracker {
    status: GaStatus,
    /// Variable names and units, in gene order.
    variables: Vec<(String, String)>,
    started: Instant,
    /// The first generation this process finished, for the pace behind the ETA.
    first_generation: Option<u64>,
}

impl StatusTracker {
    /// A run of `problem` over `variables` (name, unit) that stops after `generations`, hosting
    /// `hosted` of `island_count` islands, starting now.
    pub fn new(
        problem: &str,
        variables: Vec<(String, String)>,
        generations: u64,
        hosted: &[u32],
        island_count: u32,
    ) -> Self {
        let started_unix_s = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64());
        Self {
            status: GaStatus {
                problem: problem.to_string(),
                started_unix_s,
                generations,
                hosted_islands: hosted.to_vec(),
                island_count,
                ..GaStatus::default()
            },
            variables,
            started: Instant::now(),
            first_generation: None,
        }
    }

    /// The status as it stands.
    pub fn status(&self) -> &GaStatus {
        &self.status
    }

    /// After a generation.
    pub fn generation(&mut self, record: &GenerationRecord) {
        let s = &mut self.status;
        s.best_fitness = finite(record.best_fitness);
        s.best_island = Some(record.best_island);
        s.best_genes = self
            .variables
            .iter()
            .zip(&record.best_genes)
            .map(|((name, unit), &value)| Gene {
                name: name.clone(),
                value,
                unit: unit.clone(),
            })
            .collect();
        let islands = record
            .islands
            .iter()
            .map(|i| IslandStatus {
                island: i.island,
                best: finite(i.best),
                mean: finite(i.mean),
                diversity: finite(i.diversity),
                evaluations: i.evaluations,
                cache_hits: i.cache_hits,
            })
            .collect();
        let totals = (record.evaluations, record.cache_hits, record.failures);
        self.after(record.generation, totals, islands);
    }

    /// A run of the several objectives `objectives`, named from its start: a page then shows its
    /// layout (front, hypervolume) before generation 0 too.
    pub fn several_objectives(&mut self, objectives: &[String]) {
        self.status.objectives = objectives.to_vec();
    }

    /// After a generation of a run of several objectives ([`StatusTracker::several_objectives`]),
    /// whose archive is now `archive`.
    pub fn pareto_generation(&mut self, record: &ParetoRecord, archive: &[Solution]) {
        let s = &mut self.status;
        s.front = Some(record.front as u64);
        s.hypervolume = finite(record.hypervolume);
        s.front_points = thinned_front(archive, MAX_FRONT_POINTS);
        let islands = record
            .islands
            .iter()
            .map(|i| IslandStatus {
                island: i.island,
                diversity: finite(i.diversity),
                evaluations: i.evaluations,
                cache_hits: i.cache_hits,
                ..IslandStatus::default()
            })
            .collect();
        let totals = (record.evaluations, record.cache_hits, record.failures);
        self.after(record.generation, totals, islands);
    }

    /// What every generation sets: its number, the run's totals (evaluations, cache hits,
    /// failures), the islands, and the ETA at this process's pace.
    fn after(&mut self, generation: u64, totals: (u64, u64, u64), islands: Vec<IslandStatus>) {
        let s = &mut self.status;
        s.generation = Some(generation);
        (s.evaluations, s.cache_hits, s.failures) = totals;
        s.islands = islands;
        let first = *self.first_generation.get_or_insert(generation);
        // Generation numbers count from 0, so `generations` of them end at generations - 1.
        let done = generation + 1 - first;
        let left = s.generations.saturating_sub(generation + 1);
        s.eta_s = Some(self.started.elapsed().as_secs_f64() / done as f64 * left as f64);
    }

    /// The run ended for `reason`.
    pub fn finished(&mut self, reason: StopReason) {
        self.status.state = RunState::Finished;
        self.status.eta_s = Some(0.0);
        self.status.stop_reason = serde_json::to_value(reason)
            .ok()
            .and_then(|v| v.as_str().map(String::from));
    }

    /// The run failed with `error`.
    pub fn failed(&mut self, error: &str) {
        self.status.state = RunState::Failed;
        self.status.eta_s = None;
        self.status.error = Some(error.to_string());
    }
}

/// The objective vectors of `archive`, at most `max` of them: when there are more, `max` taken
/// at even steps along the first objective, from its least value to its largest.
fn thinned_front(archive: &[Solution], max: usize) -> Vec<Vec<Option<f64>>> {
    let mut points: Vec<&[f64]> = archive
        .iter()
        .map(|s| s.evaluation.objectives.as_slice())
        .collect();
    if points.len() > max {
        let first = |p: &[f64]| p.first().copied().unwrap_or(f64::NAN);
        points.sort_by(|a, b| first(a).total_cmp(&first(b)));
        let last = points.len() - 1;
        points = match max {
            0 => Vec::new(),
            1 => vec![points[0]],
            _ => (0..max)
                .map(|k| points[(k * last + (max - 1) / 2) / (max - 1)])
                .collect(),
        };
    }
    points
        .iter()
        .map(|p| p.iter().map(|&x| finite(x)).collect())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use dlga_ga::IslandRecord;

    fn record(generation: u64) -> GenerationRecord {
        let island = |i: u32, best: f64| IslandRecord {
            generation,
            island: i,
            best,
            mean: f64::NAN,
            std: 0.0,
            diversity: 0.1,
            evaluations: 8,
            cache_hits: 1,
            failures: 0,
            immigrants: 0,
        };
        GenerationRecord {
            generation,
            islands: vec![island(0, 2.0), island(1, 1.5)],
            best_fitness: 1.5,
            best_genes: vec![0.4, 400.0],
            best_island: 1,
            evaluations: 16 * (generation + 1),
            cache_hits: 2,
            failures: 0,
            migrants: 0,
        }
    }

    #[test]
    fn the_tracker_writes_what_a_reader_takes_back() {
        let variables = vec![
            ("flywheel.inertia".to_string(), "kg m^2".to_string()),
            ("clutch.stiffness".to_string(), "N m/rad".to_string()),
        ];
        let mut t = StatusTracker::new("driveline: x", variables, 10, &[0, 1], 2);
        assert_eq!(t.status().generation, None);
        t.generation(&record(0));
        t.generation(&record(1));
        let s = t.status();
        assert_eq!(s.generation, Some(1));
        assert_eq!(s.best_genes[1].unit, "N m/rad");
        assert!(s.eta_s.unwrap() >= 0.0);
        t.finished(StopReason::Generations);
        let json = serde_json::json!({"evaluators": 1, "ga": t.status()}).to_string();
        // A NaN mean is written as null and read back as None.
        assert!(json.contains("\"mean\":null"), "{json}");
        let view: StatusView = serde_json::from_str(&json).unwrap();
        let ga = view.ga.unwrap();
        assert_eq!(&ga, t.status());
        assert_eq!(ga.state, RunState::Finished);
        assert_eq!(ga.stop_reason.as_deref(), Some("generations"));
    }

    #[test]
    fn a_run_of_several_objectives_reports_its_front_and_hypervolume_and_no_best() {
        use dlga_ga::pareto_archipelago::ParetoIslandRecord;
        let mut t = StatusTracker::new("driveline: a, b", Vec::new(), 10, &[0], 1);
        let record = ParetoRecord {
            generation: 3,
            islands: vec![ParetoIslandRecord {
                generation: 3,
                island: 0,
                front: 12,
                hypervolume: 0.5,
                diversity: 0.2,
                evaluations: 20,
                cache_hits: 1,
                failures: 0,
                immigrants: 0,
            }],
            front: 40,
            hypervolume: f64::NAN,
            evaluations: 80,
            cache_hits: 4,
            failures: 0,
            migrants: 0,
        };
        let archive = [design(&[0.25, 0.5]), design(&[f64::INFINITY, 0.0])];
        t.several_objectives(&["a".into(), "b".into()]);
        t.pareto_generation(&record, &archive);
        let json = serde_json::json!({"ga": t.status()}).to_string();
        let ga = serde_json::from_str::<StatusView>(&json)
            .unwrap()
            .ga
            .unwrap();
        assert_eq!(ga.front, Some(40));
        // Not finite: written as null, read as None.
        assert_eq!(ga.hypervolume, None);
        assert_eq!(ga.objectives, ["a", "b"]);
        assert_eq!(
            ga.front_points,
            [vec![Some(0.25), Some(0.5)], vec![None, Some(0.0)]]
        );
        assert_eq!((ga.generation, ga.evaluations), (Some(3), 80));
        assert_eq!(ga.best_fitness, None);
        assert!(ga.best_genes.is_empty());
        assert_eq!(ga.islands[0].diversity, Some(0.2));
        assert!(ga.eta_s.unwrap() >= 0.0);
    }

    /// A design of the front with objectives `objectives`.
    fn design(objectives: &[f64]) -> Solution {
        Solution {
            member: dlga_ga::island::Member {
                genes: Vec::new(),
                bits: Vec::new(),
                fitness: f64::NAN,
            },
            evaluation: dlga_ga::problem::Evaluation {
                objectives: objectives.to_vec(),
                violation: 0.0,
            },
        }
    }

    #[test]
    fn a_large_front_is_thinned_evenly_along_the_first_objective_with_both_ends() {
        // 1000 designs in reverse order of the first objective.
        let archive: Vec<Solution> = (0..1000)
            .rev()
            .map(|i| design(&[f64::from(i), 1000.0 - f64::from(i)]))
            .collect();
        let points = thinned_front(&archive, MAX_FRONT_POINTS);
        assert_eq!(points.len(), MAX_FRONT_POINTS);
        let firsts: Vec<f64> = points.iter().map(|p| p[0].unwrap()).collect();
        assert_eq!((firsts[0], firsts[MAX_FRONT_POINTS - 1]), (0.0, 999.0));
        // Even steps: 999 / 199 is about 5.02, rounded to 5 or 6.
        assert!(
            firsts.windows(2).all(|w| matches!(w[1] - w[0], 5.0 | 6.0)),
            "{firsts:?}"
        );
        // A front that fits is kept whole, in the archive's order.
        assert_eq!(thinned_front(&archive[..3], MAX_FRONT_POINTS).len(), 3);
        assert_eq!(
            thinned_front(&archive[..3], 1),
            [vec![Some(997.0), Some(3.0)]]
        );
    }

    #[test]
    fn the_bus_part_is_read_with_its_counters_and_roster() {
        use crate::coordinator::BusStatus;
        use crate::dispatcher::Counters;
        let bus = BusStatus {
            run_id: "r".into(),
            evaluators: 2,
            evaluator_threads: 4,
            evaluations: 9,
            rate: 1.5,
            elapsed_s: 2.0,
            counters: Counters {
                results: 9,
                duplicates: 1,
                stale: 2,
                reissued_expired: 3,
                reissued_lost: 4,
                rejected: 5,
                rejected_dimension: 6,
                failed_fitness: 7,
                foreign: 8,
                not_leased: 10,
                not_holder: 11,
                no_token: 12,
                untrusted: 13,
                verified: 14,
                verify_mismatches: 15,
                ..Counters::default()
            },
            untrusted: vec![Caught {
                evaluator: "e9".into(),
                host: "liar".into(),
            }],
            local: None,
            roster: vec![EvaluatorFigures {
                id: "e1".into(),
                results: 9,
                ..EvaluatorFigures::default()
            }],
        };
        let view: StatusView = serde_json::from_value(serde_json::to_value(&bus).unwrap()).unwrap();
        let expected = CounterView {
            results: 9,
            duplicates: 1,
            stale: 2,
            reissued_expired: 3,
            reissued_lost: 4,
            rejected: 5,
            rejected_dimension: 6,
            failed_fitness: 7,
            foreign: 8,
            not_leased: 10,
            not_holder: 11,
            no_token: 12,
            untrusted: 13,
            verified: 14,
            verify_mismatches: 15,
        };
        assert_eq!(
            view.counters, expected,
            "CounterView reads dispatcher::Counters"
        );
        assert_eq!((view.evaluators, view.elapsed_s), (2, 2.0));
        assert_eq!(view.roster, bus.roster);
        assert_eq!(view.untrusted, bus.untrusted);
    }

    #[test]
    fn a_status_without_a_ga_part_or_with_unknown_fields_is_read() {
        let view: StatusView =
            serde_json::from_str(r#"{"ga": null, "later_field": [1, 2], "rate": 3.5}"#).unwrap();
        assert_eq!(view.ga, None);
        assert_eq!(view.rate, 3.5);
    }
}
