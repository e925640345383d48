//! Honest throughput under a flood of made-up evaluator ids (issue 16, point 2).
//!
//! `cargo bench -p dlga-bus --bench flood` (release build). Arguments:
//! `[SECONDS PER PHASE] [ITEM MICROSECONDS] [FLOOD LANES] [FLOODER NICENESS]` (defaults 5, 0,
//! 64, 19).
//!
//! Three processes on loopback, each its own Zenoh session: this one is the coordinator (and
//! measures); a child is the honest evaluator (one thread, default prefetch) and another child
//! the flooder, which is started for one phase and killed after it. The phases, one after the
//! other in one run:
//!
//! 1. undisturbed: back-to-back batches of 400 items for SECONDS;
//! 2. a flood of work requests under 10,000 distinct random ids, none with a token, FLOOD LANES
//!    queries in flight at all times (each lane sends its next as soon as its last is answered);
//! 3. undisturbed again;
//! 4. a flood of liveliness tokens: 10,000 distinct ids under the flooder's own session (so the
//!    coordinator's session check keeps them), all declared as fast as Zenoh takes them (not
//!    measured), then undeclared and declared again one after the other for as long as the
//!    phase lasts (measured);
//! 5. undisturbed again;
//! 6. Zenoh alone: the same request flood against a bare queryable of another run's key on this
//!    process's session that answers every query with the same error reply (no dispatcher);
//! 7. Zenoh alone: the same token flood under another run's key (the coordinator's liveliness
//!    subscriber sees the tokens and skips them);
//! 8. undisturbed again.
//!
//! Phases 6 and 7 are Zenoh's own cost of such a flood, with the honest run going on beside.
//!
//! For each phase: honest items per second, its ratio to the mean of the undisturbed phases, the
//! flood's rate as the coordinator counted it, this process's CPU time per second of the phase,
//! and its resident memory (VmRSS) sampled every 100 ms, with the spread over the last two
//! thirds of each flood. The flooder runs at `nice 19` (it stands for a machine elsewhere; here
//! it shares the two cores), the coordinator and the evaluator at the niceness the bench was
//! started with. A fifth and a sixth argument pin the flooder and the honest evaluator to those
//! CPUs (`taskset`): with the bench itself under `taskset -c` of another CPU, the coordinator
//! has a core of its own, as on a machine of its own. The process runs with `MALLOC_ARENA_MAX=1` (it re-executes itself), as the load
//! test does, so that glibc's per-thread arenas do not pass for growth.

use std::io::Write;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use dlga_bus::wire::{self, Header, Refusal, RefusalReason, WorkRequest};
use dlga_bus::{
    CoordinatorOptions, EvaluatorNode, EvaluatorOptions, ProblemBuilder, SessionOptions,
    ZenohEvaluator,
};
use dlga_ga::evaluate::{BatchEvaluator, EvalRequest};
use dlga_ga::problem::{Problem, Variable};
use zenoh::Wait;

const RUN: &str = "flood";
const SPEC: &str = "[problem]\nkind = \"flood-bench\"\n";
const DIMENSION: usize = 3;
const BATCH: u32 = 400;
const IDS: usize = 10_000;
const ROLE: &str = "DLGA_FLOOD_ROLE";
const ENDPOINT: &str = "DLGA_FLOOD_ENDPOINT";
const ITEM_US: &str = "DLGA_FLOOD_ITEM_US";
const LANES: &str = "DLGA_FLOOD_LANES";
const KEY: &str = "DLGA_FLOOD_KEY";

/// Spins for a fixed time per item (0: a sum only).
struct Spin {
    variables: Vec<Variable>,
    micros: u64,
}

impl Problem for Spin {
    fn variables(&self) -> &[Variable] {
        &self.variables
    }
    fn evaluate(&self, genes: &[f64]) -> f64 {
        if self.micros > 0 {
            let until = Instant::now() + Duration::from_micros(self.micros);
            while Instant::now() < until {
                std::hint::spin_loop();
            }
        }
        genes.iter().sum()
    }
}

fn builder(micros: u64) -> ProblemBuilder {
    let variables = (0..DIMENSION)
        .map(|i| Variable {
            name: format!("x{i}"),
            lower: 0.0,
            upper: 1.0,
            integer: false,
        })
        .collect();
    let problem: Arc<dyn Problem> = Arc::new(Spin { variables, micros });
    Arc::new(move |_: &str| Ok(problem.clone()))
}

fn batch(generation: u64) -> Vec<EvalRequest> {
    (0..BATCH)
        .map(|i| EvalRequest {
            island: i % 4,
            generation,
            index: i,
            genes: vec![f64::from(i) * 1e-3; DIMENSION],
        })
        .collect()
}

/// 10,000 distinct random ids (xorshift, fixed seed), each with `prefix`.
fn made_up_ids(prefix: &str) -> Vec<String> {
    let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut ids = std::collections::BTreeSet::new();
    while ids.len() < IDS {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        ids.insert(format!("{prefix}{x:016x}"));
    }
    ids.into_iter().collect()
}

fn env(name: &str) -> String {
    std::env::var(name).unwrap_or_else(|_| panic!("{name} not set"))
}

async fn client(endpoint: &str) -> zenoh::Session {
    SessionOptions::loopback(vec![], vec![endpoint.to_string()])
        .open()
        .await
        .expect("open a connecting session")
}

/// The honest evaluator: one thread, default prefetch, until killed.
async fn honest() {
    let session = client(&env(ENDPOINT)).await;
    let micros = env(ITEM_US).parse().unwrap();
    let node = EvaluatorNode::start(session, EvaluatorOptions::new(RUN, 1), builder(micros))
        .await
        .unwrap();
    let reason = node.fatal().await;
    panic!("the honest evaluator gave up: {reason}");
}

/// Work requests under the made-up ids, `LANES` in flight, until killed.
async fn flood_requests() {
    let session = client(&env(ENDPOINT)).await;
    let key = env(KEY);
    let lanes: usize = env(LANES).parse().unwrap();
    let requests: Arc<Vec<Vec<u8>>> = Arc::new(
        made_up_ids("")
            .into_iter()
            .map(|id| {
                wire::encode(&WorkRequest {
                    header: Header::new(RUN),
                    evaluator: format!("{id}-0"),
                    max_items: u32::MAX,
                    threads: 1,
                    capacity: u32::MAX,
                    host: "elsewhere".into(),
                    grain: 1,
                    results: Vec::new(),
                })
                .unwrap()
            })
            .collect(),
    );
    let tasks: Vec<_> = (0..lanes)
        .map(|lane| {
            let (session, key, requests) = (session.clone(), key.clone(), requests.clone());
            tokio::spawn(async move {
                let mut i = lane;
                let mut out = std::io::stdout();
                loop {
                    let replies = session
                        .get(key.as_str())
                        .payload(requests[i % IDS].clone())
                        .consolidation(zenoh::query::ConsolidationMode::None)
                        .timeout(Duration::from_secs(5))
                        .await
                        .unwrap();
                    while let Ok(reply) = replies.recv_async().await {
                        assert!(reply.result().is_err(), "a made-up id was given work");
                    }
                    i += lanes;
                    progress(&mut out, i / lanes);
                }
            })
        })
        .collect();
    for t in tasks {
        t.await.unwrap();
    }
}

/// Liveliness tokens under the made-up ids (with this session's id, so that they pass the
/// coordinator's session check), declared, then undeclared and declared again in turn.
async fn flood_tokens() {
    let session = client(&env(ENDPOINT)).await;
    let prefix = format!("dlga/{}/evaluators/{}-", env(KEY), session.zid());
    let keys = made_up_ids(&prefix);
    let mut tokens = Vec::with_capacity(IDS);
    let mut out = std::io::stdout();
    for key in &keys {
        tokens.push(Some(session.liveliness().declare_token(key).await.unwrap()));
        progress(&mut out, tokens.len());
    }
    for (n, i) in (0..IDS).cycle().enumerate() {
        if let Some(token) = tokens[i].take() {
            token.undeclare().await.unwrap();
        }
        tokens[i] = Some(session.liveliness().declare_token(&keys[i]).await.unwrap());
        progress(&mut out, n + 1);
    }
}

/// Reports every 100th operation of a flooder as one line on its standard output.
fn progress(out: &mut std::io::Stdout, n: usize) {
    if n.is_multiple_of(100) {
        let _ = writeln!(out, "100");
        let _ = out.flush();
    }
}

/// This process's resident memory in KiB.
fn rss_kib() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    status
        .lines()
        .find_map(|l| {
            l.strip_prefix("VmRSS:")?
                .trim()
                .strip_suffix("kB")?
                .trim()
                .parse()
                .ok()
        })
        .unwrap()
}

/// CPU time of this process so far (user + system), in seconds.
fn cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap();
    // Fields after the command (which is in parentheses and may hold spaces).
    let rest = &stat[stat.rfind(')').unwrap() + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap();
    // USER_HZ is 100 on Linux.
    ticks / 100.0
}

/// A child process of this bench, and the operations it reported (for the flooders).
struct Role {
    child: Child,
    done: Arc<std::sync::atomic::AtomicU64>,
}

/// Where and how a flooder runs: its niceness, and the CPU it is pinned to.
#[derive(Clone, Copy)]
struct Placement {
    nice: u32,
    cpu: Option<u32>,
}

fn spawn_role(role: &str, extra: &[(&str, String)], placement: Placement) -> Role {
    let exe = std::env::current_exe().unwrap();
    let mut words: Vec<String> = Vec::new();
    if let Some(cpu) = placement.cpu {
        words.extend(["taskset".into(), "-c".into(), cpu.to_string()]);
    }
    if placement.nice > 0 {
        words.extend(["nice".into(), "-n".into(), placement.nice.to_string()]);
    }
    let mut command = match words.split_first() {
        Some((program, rest)) => {
            let mut c = Command::new(program);
            c.args(rest).arg(exe);
            c
        }
        None => Command::new(exe),
    };
    command.env(ROLE, role).stdout(Stdio::piped());
    for (k, v) in extra {
        command.env(k, v);
    }
    let mut child = command.spawn().expect("start a child process");
    let done = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let stdout = child.stdout.take().unwrap();
    std::thread::spawn({
        let done = done.clone();
        move || {
            use std::io::BufRead;
            for line in std::io::BufReader::new(stdout).lines() {
                let Ok(line) = line else { return };
                done.fetch_add(line.trim().parse().unwrap_or(0), Ordering::Relaxed);
            }
        }
    });
    Role { child, done }
}

struct Phase {
    name: &'static str,
    items_per_s: f64,
    flood_per_s: f64,
    cpu_per_s: f64,
    rss: Vec<u64>,
}

/// Runs batches for `seconds` on the coordinator; samples RSS meanwhile; returns the phase.
fn measure(
    name: &'static str,
    ev: &Arc<Mutex<ZenohEvaluator>>,
    generation: &mut u64,
    seconds: f64,
    flood_count: &dyn Fn() -> u64,
) -> Phase {
    eprintln!("{name}...");
    let stop = Arc::new(AtomicBool::new(false));
    let sampler = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let mut samples = Vec::new();
            while !stop.load(Ordering::Relaxed) {
                samples.push(rss_kib());
                std::thread::sleep(Duration::from_millis(100));
            }
            samples
        })
    };
    let (flood0, cpu0, t0) = (flood_count(), cpu_s(), Instant::now());
    let mut items = 0u64;
    let mut ev = ev.lock().unwrap();
    while t0.elapsed().as_secs_f64() < seconds {
        *generation += 1;
        let requests = batch(*generation);
        let out = ev.evaluate_batch(&requests);
        let expected: Vec<f64> = requests.iter().map(|r| r.genes.iter().sum()).collect();
        assert_eq!(out, expected, "the honest results");
        items += out.len() as u64;
    }
    let elapsed = t0.elapsed().as_secs_f64();
    let (flood1, cpu1) = (flood_count(), cpu_s());
    stop.store(true, Ordering::Relaxed);
    let phase = Phase {
        name,
        items_per_s: items as f64 / elapsed,
        flood_per_s: (flood1 - flood0) as f64 / elapsed,
        cpu_per_s: (cpu1 - cpu0) / elapsed,
        rss: sampler.join().unwrap(),
    };
    eprintln!(
        "  {:.0} honest items/s over {elapsed:.1} s, flood {:.0}/s, {:.2} CPU s/s, VmRSS {} KiB at the end",
        phase.items_per_s,
        phase.flood_per_s,
        phase.cpu_per_s,
        phase.rss.last().unwrap_or(&0)
    );
    phase
}

/// Waits (polling, with a deadline) until `cond` holds.
fn wait_for(what: &str, mut cond: impl FnMut() -> bool) {
    let start = Instant::now();
    while !cond() {
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "timed out waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A bare queryable answering every query with the same error reply: Zenoh's own cost.
async fn bare_queryable(
    session: &zenoh::Session,
    key: &str,
    count: Arc<std::sync::atomic::AtomicU64>,
) {
    let refusal = wire::encode(&Refusal::new(RUN, RefusalReason::NoToken, "no token")).unwrap();
    let q = session
        .declare_queryable(key)
        .callback(move |query| {
            count.fetch_add(1, Ordering::Relaxed);
            let _ = query.reply_err(refusal.clone()).wait();
        })
        .await
        .unwrap();
    // Kept for the process's life.
    std::mem::forget(q);
}

fn coordinator(args: &[String]) {
    let seconds: f64 = args.first().and_then(|a| a.parse().ok()).unwrap_or(5.0);
    let micros: u64 = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(0);
    let lanes: usize = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(64);
    let nice: u32 = args.get(3).and_then(|a| a.parse().ok()).unwrap_or(19);
    let cpu: Option<u32> = args.get(4).and_then(|a| a.parse().ok());
    let honest_cpu: Option<u32> = args.get(5).and_then(|a| a.parse().ok());
    let placement = Placement { nice, cpu };
    let rt = tokio::runtime::Runtime::new().unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let session = rt
        .block_on(SessionOptions::loopback(vec![endpoint.clone()], vec![]).open())
        .unwrap();
    let ev = rt
        .block_on(ZenohEvaluator::start(
            session.clone(),
            CoordinatorOptions::new(RUN, SPEC, DIMENSION),
        ))
        .unwrap();
    let monitor = ev.monitor();
    let ev = Arc::new(Mutex::new(ev));
    let common = |key: &str| {
        vec![
            (ENDPOINT, endpoint.clone()),
            (ITEM_US, micros.to_string()),
            (LANES, lanes.to_string()),
            (KEY, key.to_string()),
        ]
    };
    let work_key = format!("dlga/{RUN}/work");
    let mut honest = spawn_role(
        "honest",
        &common(&work_key),
        Placement {
            nice: 0,
            cpu: honest_cpu,
        },
    );
    wait_for("the honest evaluator", || monitor.evaluators() == 1);
    println!(
        "honest evaluator: 1 thread, items of {micros} us, batches of {BATCH}; flood: {IDS} ids, {lanes} queries in flight, flooder at niceness +{nice}{}; {seconds} s per phase",
        cpu.map_or(String::new(), |c| format!(" on CPU {c}"))
    );
    let mut generation = 0;
    // Warm-up: spec fetch, connections.
    measure("warm-up", &ev, &mut generation, 1.0, &|| 0);
    let no_token = || monitor.counters().no_token;
    let mut phases = Vec::new();

    phases.push(measure(
        "undisturbed",
        &ev,
        &mut generation,
        seconds,
        &no_token,
    ));

    let mut flooder = spawn_role("requests", &common(&work_key), placement);
    wait_for("the request flood", || monitor.counters().no_token > 1000);
    phases.push(measure(
        "work requests, 10,000 ids",
        &ev,
        &mut generation,
        seconds,
        &no_token,
    ));
    kill(&mut flooder);
    phases.push(measure(
        "undisturbed",
        &ev,
        &mut generation,
        seconds,
        &no_token,
    ));

    let mut flooder = spawn_role("tokens", &common(RUN), placement);
    // Measured once all 10,000 are declared: then they are undeclared and declared in turn.
    let declared = flooder.done.clone();
    wait_for("the 10,000 tokens", || {
        declared.load(Ordering::Relaxed) >= IDS as u64
    });
    phases.push(measure(
        "liveliness tokens, 10,000 ids",
        &ev,
        &mut generation,
        seconds,
        &|| declared.load(Ordering::Relaxed),
    ));
    let table = (monitor.evaluators(), monitor.counters().table_full);
    kill(&mut flooder);
    wait_for("the tokens to go", || monitor.evaluators() == 1);
    phases.push(measure(
        "undisturbed",
        &ev,
        &mut generation,
        seconds,
        &no_token,
    ));

    // Zenoh alone: the same floods on keys of another run, which this coordinator does not
    // serve: requests to a bare queryable on the same session, tokens its liveliness
    // subscriber sees and skips; the honest run goes on meanwhile.
    let bare = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let bare_run = format!("{RUN}-other");
    let bare_key = format!("dlga/{bare_run}/work");
    rt.block_on(bare_queryable(&session, &bare_key, bare.clone()));
    let mut flooder = spawn_role("requests", &common(&bare_key), placement);
    wait_for("the bare flood", || bare.load(Ordering::Relaxed) > 1000);
    phases.push(measure(
        "Zenoh alone: requests",
        &ev,
        &mut generation,
        seconds,
        &|| bare.load(Ordering::Relaxed),
    ));
    kill(&mut flooder);
    let mut flooder = spawn_role("tokens", &common(&bare_run), placement);
    let declared = flooder.done.clone();
    wait_for("the 10,000 tokens of another run", || {
        declared.load(Ordering::Relaxed) >= IDS as u64
    });
    phases.push(measure(
        "Zenoh alone: tokens",
        &ev,
        &mut generation,
        seconds,
        &|| declared.load(Ordering::Relaxed),
    ));
    kill(&mut flooder);
    phases.push(measure(
        "undisturbed",
        &ev,
        &mut generation,
        seconds,
        &no_token,
    ));
    kill(&mut honest);

    let undisturbed: Vec<f64> = phases
        .iter()
        .filter(|p| p.name == "undisturbed")
        .map(|p| p.items_per_s)
        .collect();
    let base = undisturbed.iter().sum::<f64>() / undisturbed.len() as f64;
    let c = monitor.counters();
    println!(
        "{:<32} {:>12} {:>7} {:>12} {:>9} {:>30}",
        "phase", "honest it/s", "ratio", "flood /s", "CPU s/s", "VmRSS MiB at 1/3, 2/3, end"
    );
    for p in &phases {
        let n = p.rss.len();
        let at = |f: usize| p.rss[(n * f / 3).min(n - 1)] as f64 / 1024.0;
        println!(
            "{:<32} {:>12.0} {:>7.3} {:>12.0} {:>9.2} {:>10.1} {:>9.1} {:>9.1}",
            p.name,
            p.items_per_s,
            p.items_per_s / base,
            p.flood_per_s,
            p.cpu_per_s,
            at(1),
            at(2),
            at(3)
        );
    }
    for p in phases.iter().filter(|p| p.name != "undisturbed") {
        let tail = &p.rss[p.rss.len() / 3..];
        let (lo, hi) = (tail.iter().min().unwrap(), tail.iter().max().unwrap());
        println!(
            "{}: VmRSS over the last two thirds {:.1} to {:.1} MiB ({} samples, spread {} KiB)",
            p.name,
            *lo as f64 / 1024.0,
            *hi as f64 / 1024.0,
            tail.len(),
            hi - lo
        );
    }
    println!(
        "token table during the token flood: {} evaluators, {} tokens ignored (table full); counters at the end: no_token {}, table_full {}, requests {}, results {}",
        table.0, table.1, c.no_token, c.table_full, c.requests, c.results
    );
    let _ = std::io::stdout().flush();
    let ev = Arc::try_unwrap(ev).ok().unwrap().into_inner().unwrap();
    rt.block_on(ev.close());
}

fn kill(role: &mut Role) {
    let _ = role.child.kill();
    let _ = role.child.wait();
}

impl Drop for Role {
    /// A child never outlives the bench, even when the bench panics.
    fn drop(&mut self) {
        kill(self);
    }
}

fn main() {
    match std::env::var(ROLE).as_deref() {
        Ok("honest") => return tokio::runtime::Runtime::new().unwrap().block_on(honest()),
        Ok("requests") => {
            return tokio::runtime::Runtime::new()
                .unwrap()
                .block_on(flood_requests())
        }
        Ok("tokens") => {
            return tokio::runtime::Runtime::new()
                .unwrap()
                .block_on(flood_tokens())
        }
        _ => {}
    }
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    if std::env::var_os("MALLOC_ARENA_MAX").is_none() {
        let status = Command::new(std::env::current_exe().unwrap())
            .args(&args)
            .env("MALLOC_ARENA_MAX", "1")
            .status()
            .unwrap();
        std::process::exit(status.code().unwrap_or(1));
    }
    coordinator(&args);
}
