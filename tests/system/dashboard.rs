//! The dashboard as a process, over real Zenoh sessions on loopback and, where the page matters,
//! in headless Chromium ([`crate::browser`]): a page that follows a run live and a page opened
//! late that has every generation (from a dashboard started late too: the coordinator's history
//! queryable); strings from the bus shown as text; malformed and oversized statuses counted; only
//! its own files served; a split run as one run on a coordinator's own dashboard; a run of several
//! objectives with its front and hypervolume on a coordinator's own dashboard; an unreachable
//! endpoint reported and retried; the ACL example's observer certificate; and its bad input
//! (address in use, listening beyond loopback).

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use serde_json::{json, Value};

use crate::browser::Browser;
use crate::bus_common::{checkpoint_generation, free_endpoint};
use crate::processes::{poll_until, signal, Running};

const COORDINATOR: &str = env!("CARGO_BIN_EXE_coordinator");
const EVALUATOR: &str = env!("CARGO_BIN_EXE_evaluator");
const DASHBOARD: &str = env!("CARGO_BIN_EXE_dashboard");
const T: Duration = Duration::from_secs(120);

/// `127.0.0.1:PORT` with a port that was free a moment ago.
fn free_address() -> String {
    free_endpoint().replacen("tcp/", "", 1)
}

/// A raw HTTP/1.1 GET of `path` exactly as given (no client normalises it): status, headers, body.
fn get(address: &str, method: &str, path: &str) -> (u16, String, String) {
    let mut stream = TcpStream::connect(address).expect("connect to the dashboard");
    write!(
        stream,
        "{method} {path} HTTP/1.1\r\nHost: {address}\r\nConnection: close\r\n\r\n"
    )
    .expect("send a request");
    let mut response = Vec::new();
    stream
        .read_to_end(&mut response)
        .expect("read the response");
    let response = String::from_utf8_lossy(&response).into_owned();
    let (head, body) = response.split_once("\r\n\r\n").unwrap_or((&response, ""));
    let status = head
        .split(' ')
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    (status, head.to_ascii_lowercase(), body.to_string())
}

/// The dashboard's board, as a page's first update.
fn state(address: &str) -> Value {
    let (status, _, body) = get(address, "GET", "/api/state");
    assert_eq!(status, 200, "{body}");
    serde_json::from_str(&body).expect("the state is JSON")
}

/// The run `id` in a state, if listed.
fn run<'a>(state: &'a Value, id: &str) -> Option<&'a Value> {
    state["runs"].as_array()?.iter().find(|r| r["id"] == id)
}

/// True when the run is at `generation` or later and lists an evaluator on `host`.
fn at_with_host(run: &Value, generation: u64, host: &str) -> bool {
    run["generation"].as_u64().is_some_and(|g| g >= generation)
        && run["roster"]
            .as_array()
            .is_some_and(|r| r.iter().any(|e| e["host"] == host))
}

/// True when every island of the run's history holds every generation from 0 to `generation`.
fn complete(run: &Value, generation: u64) -> bool {
    let islands = run["history"]["islands"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    !islands.is_empty()
        && islands.iter().all(|i| {
            let gens: Vec<u64> = i["g"]
                .as_array()
                .map(|g| g.iter().filter_map(Value::as_u64).collect())
                .unwrap_or_default();
            gens == (0..=generation).collect::<Vec<_>>()
        })
}

/// Starts the dashboard binary connected to `endpoint` (plus `extra`), serving on `address`, and
/// waits until it answers.
fn dashboard(dir: &Path, name: &str, endpoint: &str, address: &str, extra: &[&str]) -> Running {
    let mut command = Command::new(DASHBOARD);
    command
        .args(["--connect", endpoint, "--listen", address])
        .args(extra)
        .env("RUST_LOG", "info,zenoh=warn");
    let running = Running::start(name, &mut command, dir);
    poll_until("the dashboard to answer", T, || {
        TcpStream::connect(address).is_ok()
    });
    running
}

/// The paper's problem made quick: 2 islands of 6, a 0.1 s window, `generations` generations.
fn quick_paper(dir: &Path, run_id: &str, endpoint: &str, generations: &str) -> Running {
    let mut command = Command::new(COORDINATOR);
    command
        .args([
            "--islands",
            "2",
            "--generations",
            generations,
            "--run-id",
            run_id,
        ])
        .args([
            "--set",
            "ga.population=6",
            "--set",
            "simulation.duration=0.1",
        ])
        .args(["--listen", endpoint, "--local-evaluators", "0", "--quiet"])
        .arg("--out")
        .arg(dir.join("out"));
    Running::start("coordinator", &mut command, dir)
}

fn evaluator(dir: &Path, endpoint: &str, run_id: &str, extra: &[&str]) -> Running {
    let mut command = Command::new(EVALUATOR);
    command
        .args(["--connect", endpoint, "--run-id", run_id, "--threads", "1"])
        .args(extra)
        .env("RUST_LOG", "warn");
    Running::start("evaluator", &mut command, dir)
}

/// Zenoh's TLS link now and then kills a process with SIGSEGV (docs/design.md, the dashboard's
/// known limit; zenoh#2557). An evaluator lost that way while the run goes (before it is held
/// still, and after) is replaced, as an operator would replace it, at most twice: its leases are
/// re-issued, and what the test checks of the dashboards does not depend on which evaluator
/// process did the work. (Lost just before it is held, the late dashboard's check still fails:
/// tried with a SIGKILL standing for the crash.)
fn replace_if_crashed(evaluator: &mut Running, start: &dyn Fn(u32) -> Running, replaced: &mut u32) {
    use std::os::unix::process::ExitStatusExt;
    let crashed = evaluator
        .child
        .try_wait()
        .unwrap()
        .is_some_and(|status| status.signal() == Some(libc::SIGSEGV));
    if crashed && *replaced < 2 {
        *replaced += 1;
        eprintln!(
            "the TLS evaluator died of SIGSEGV (Zenoh's TLS link, docs/design.md); starting evaluator-{replaced}"
        );
        *evaluator = start(*replaced);
    }
}

/// No ERROR line in a log.
fn assert_no_errors(process: &Running, what: &str) {
    let log = process.log();
    assert!(!log.contains(" ERROR "), "the {what} logged errors:\n{log}");
}

/// What the page shows of the selected run, read in one go (so that it is one rendering).
const READ_PAGE: &str = r#"(() => {
  const text = (id) => document.getElementById(id).textContent;
  return {
    run: text('run-id'),
    state: text('run-state'),
    generation: text('generation'),
    stop_reason: text('stop-reason'),
    best: document.getElementById('best-fitness').getAttribute('data-value'),
    islands: document.querySelectorAll('#islands tbody tr[data-island]').length,
    evaluators: text('evaluator-count'),
    hosts: Array.from(document.querySelectorAll('#evaluators tbody td.host')).map((td) => td.textContent),
    series: Array.from(document.querySelectorAll('#chart-best path[data-island]')).map((p) => ({
      count: Number(p.getAttribute('data-count')),
      first: p.getAttribute('data-first'),
      last: p.getAttribute('data-last'),
    })),
    table_state: document.querySelector('#runs tbody tr[data-run] td.state').textContent,
  };
})()"#;

/// A number the page wrote as text (JavaScript and Rust write doubles differently, e.g.
/// 0.0000015 and 1.5e-6, but both exactly).
fn number(text: &Value) -> Option<f64> {
    text.as_str()?.parse().ok()
}

/// Every island's best-fitness curve on the page holds generations 0 to the page's generation,
/// each once.
fn assert_every_generation(page: &Value, islands: usize) {
    let generation: u64 = page["generation"].as_str().unwrap().parse().unwrap();
    let series = page["series"].as_array().unwrap();
    assert_eq!(series.len(), islands, "{page}");
    for s in series {
        assert_eq!(s["first"], "0", "{page}");
        assert_eq!(s["last"], generation.to_string(), "{page}");
        assert_eq!(s["count"], generation + 1, "{page}");
    }
}

#[test]
#[ignore = "system test (browser): .ci/run runs it with --ignored"]
fn a_page_follows_a_run_live_and_a_late_page_of_a_late_dashboard_has_every_generation() {
    let Some(mut browser) = Browser::launch("the live dashboard test") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let endpoint = free_endpoint();
    let address = free_address();
    let mut coordinator = quick_paper(dir.path(), "web", &endpoint, "200");
    let early_address = free_address();
    let early = dashboard(dir.path(), "early", &endpoint, &early_address, &[]);
    let evaluator = evaluator(dir.path(), &endpoint, "web", &[]);

    // Hold the run still at generation 3 or later, once the coordinator knows the evaluator's
    // host (as a dashboard that was there from the start shows it).
    let host = dlga::bus::roster::host_name();
    poll_until("generation 3 and the evaluator's host", T, || {
        run(&state(&early_address), "web").is_some_and(|r| at_with_host(r, 3, &host))
    });
    signal(&evaluator.child, "STOP");

    // A dashboard started now has seen no status: the coordinator's queryable gives it the
    // generations so far and the last status.
    let board = dashboard(dir.path(), "dashboard", &endpoint, &address, &[]);
    let mut frozen = 0;
    poll_until(
        "the late dashboard to hold every generation so far",
        T,
        || {
            let s = state(&address);
            let Some(r) = run(&s, "web") else {
                return false;
            };
            frozen = r["generation"].as_u64().unwrap_or(0);
            frozen >= 3 && complete(r, frozen)
        },
    );

    // A page opened now (late) draws every generation from 0, before any update arrives.
    let page = browser.open(&format!("http://{address}/"));
    browser.wait_for(
        &page,
        "the run on the page",
        T,
        "document.getElementById('run-id').textContent === 'web'",
    );
    let seen = browser.eval(&page, READ_PAGE);
    assert_every_generation(&seen, 2);
    assert!(
        seen["generation"].as_str().unwrap().parse::<u64>().unwrap() >= frozen,
        "{seen}"
    );
    assert_eq!(seen["islands"], 2, "{seen}");
    assert_eq!(seen["evaluators"], "1", "{seen}");
    assert_eq!(seen["hosts"], json!([host]), "{seen}");
    assert_eq!(
        (seen["state"].clone(), seen["table_state"].clone()),
        (json!("running"), json!("running"))
    );
    let best = run(&state(&address), "web").unwrap()["best_fitness"].as_f64();
    assert_eq!(number(&seen["best"]), best, "{seen}");

    // The same page, not reloaded, follows the run as it goes on...
    signal(&evaluator.child, "CONT");
    let moved = format!("Number(document.getElementById('generation').textContent) > {frozen}");
    browser.wait_for(&page, "the generation to move on the open page", T, &moved);
    assert_every_generation(&browser.eval(&page, READ_PAGE), 2);

    // ...to its end, with the stop reason and the final best.
    let exit = coordinator.wait(T);
    assert!(exit.success(), "{}", coordinator.log());
    let result: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("out/result.json")).unwrap())
            .unwrap();
    let ended = "document.getElementById('run-state').textContent === 'finished'";
    browser.wait_for(&page, "the run's end on the open page", T, ended);
    let seen = browser.eval(&page, READ_PAGE);
    assert_eq!(seen["stop_reason"], "generations", "{seen}");
    assert_eq!(seen["generation"], "199", "{seen}");
    assert_eq!(seen["table_state"], "finished", "{seen}");
    assert_eq!(
        number(&seen["best"]),
        result["best_fitness"].as_f64(),
        "{seen}"
    );
    assert_every_generation(&seen, 2);

    // The driveline's time history, simulated by the dashboard for the best design.
    let drawn = "(document.querySelector('#chart-trace path[data-series=optimised]')?.getAttribute('d') || '').length > 200";
    browser.wait_for(&page, "the time history of the best design", T, drawn);

    // A page opened after the end has the whole run too.
    let late = browser.open(&format!("http://{address}/"));
    browser.wait_for(&late, "the ended run on a new page", T, ended);
    assert_every_generation(&browser.eval(&late, READ_PAGE), 2);
    drop(evaluator);
    assert_no_errors(&board, "dashboard");
    assert_no_errors(&early, "early dashboard");
}

/// A status whose strings hold markup and script, as a hostile session could publish it.
fn hostile_status() -> Value {
    json!({
        "elapsed_s": 1.0,
        "roster": [{"id": "<i>e1</i>", "host": "<svg onload=\"window.__pwned=3\">", "threads": 2, "live": true}],
        "untrusted": [{"evaluator": "<b>liar</b>", "host": "<img src=y onerror=\"window.__pwned=7\">"}],
        "ga": {
            "state": "failed",
            "problem": "<img src=x onerror=\"window.__pwned=1\"><script>window.__pwned=2</script>",
            "stop_reason": "<iframe src=\"javascript:window.__pwned=4\"></iframe>",
            "error": "\"><script>window.__pwned=5</script>",
            "generation": 2,
            "best_fitness": 1.5,
            "best_genes": [{"name": "<b onmouseover=\"window.__pwned=6\">x</b>", "value": 1.0, "unit": "</td><td>u"}],
            "islands": [{"island": 0, "best": 1.5}],
        }
    })
}

#[test]
#[ignore = "system test (browser): .ci/run runs it with --ignored"]
fn strings_from_the_bus_are_text_and_bad_statuses_are_counted_on_the_page() {
    let Some(mut browser) = Browser::launch("the hostile status test") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let endpoint = free_endpoint();
    let address = free_address();
    let rt = tokio::runtime::Runtime::new().unwrap();
    let forger = rt.block_on(crate::bus_common::listener_session(&endpoint));
    let board = dashboard(dir.path(), "dashboard", &endpoint, &address, &[]);
    let put = |key: &str, payload: Vec<u8>| {
        rt.block_on(async { forger.put(key, payload).await })
            .unwrap();
    };
    let hostile = hostile_status().to_string().into_bytes();
    // Until the dashboard has subscribed, puts go nowhere: repeat the good one until it shows.
    poll_until("the hostile status on the dashboard", T, || {
        put("dlga/xss/status/fake1", hostile.clone());
        run(&state(&address), "xss").is_some()
    });
    put("dlga/xss/status/fake2", vec![0xff, 0xfe, b'{']);
    put(
        "dlga/bad/status/p",
        br#"{"ga": {"generation": "five"}}"#.to_vec(),
    );
    put("dlga/big/status/p", vec![b' '; (1 << 20) + 1]);
    poll_until("the bad statuses to be counted", T, || {
        let s = state(&address);
        s["ignored"]["malformed"] == 2 && s["ignored"]["oversized"] == 1
    });

    let page = browser.open(&format!("http://{address}/"));
    browser.wait_for(
        &page,
        "the run on the page",
        T,
        "document.getElementById('run-id').textContent === 'xss'",
    );
    let seen = browser.eval(
        &page,
        r#"(() => {
          const text = (q) => document.querySelector(q).textContent;
          return {
            pwned: typeof window.__pwned,
            injected: document.querySelectorAll('main img, main script, main iframe, main b, main i, main svg:not(.chart), [onerror], [onload], [onmouseover]').length,
            problem: text('#run-problem'),
            stop_reason: text('#stop-reason'),
            error: text('#run-error'),
            gene: text('#genes tbody td'),
            unit: text('#genes tbody td:nth-child(3)'),
            host: text('#evaluators td.host'),
            evaluator: text('#evaluators tbody td'),
            untrusted: text('#untrusted'),
            html: document.getElementById('run').innerHTML,
            malformed: document.getElementById('ignored').getAttribute('data-malformed'),
            oversized: document.getElementById('ignored').getAttribute('data-oversized'),
            runs: Array.from(document.querySelectorAll('#runs tbody tr[data-run]')).map((tr) => tr.getAttribute('data-run')),
          };
        })()"#,
    );
    let status = hostile_status();
    let ga = &status["ga"];
    assert_eq!(seen["pwned"], "undefined", "no script of the bus ran");
    assert_eq!(
        seen["injected"], 0,
        "no element of the bus was made: {}",
        seen["html"]
    );
    assert_eq!(seen["problem"], ga["problem"]);
    assert_eq!(seen["stop_reason"], ga["stop_reason"]);
    assert_eq!(
        seen["error"],
        format!("error: {}", ga["error"].as_str().unwrap())
    );
    assert_eq!(seen["gene"], ga["best_genes"][0]["name"]);
    assert_eq!(seen["unit"], ga["best_genes"][0]["unit"]);
    assert_eq!(seen["host"], status["roster"][0]["host"]);
    assert_eq!(seen["evaluator"], status["roster"][0]["id"]);
    let caught = &status["untrusted"][0];
    assert!(
        seen["untrusted"].as_str().unwrap().ends_with(&format!(
            "{} on {}",
            caught["evaluator"].as_str().unwrap(),
            caught["host"].as_str().unwrap()
        )),
        "{}",
        seen["untrusted"]
    );
    assert!(
        seen["html"]
            .as_str()
            .unwrap()
            .contains("&lt;img src=x onerror="),
        "{}",
        seen["html"]
    );
    assert_eq!(
        (seen["malformed"].clone(), seen["oversized"].clone()),
        (json!("2"), json!("1"))
    );
    assert_eq!(seen["runs"], json!(["xss"]), "the bad statuses made no run");
    assert_no_errors(&board, "dashboard");
}

#[test]
fn the_dashboard_serves_only_its_own_files_and_names_an_address_in_use() {
    let dir = tempfile::tempdir().unwrap();
    let address = free_address();
    let nobody = free_endpoint();
    let _board = dashboard(dir.path(), "dashboard", &nobody, &address, &[]);
    for (path, kind) in [
        ("/", "text/html"),
        ("/app.js", "text/javascript"),
        ("/style.css", "text/css"),
        ("/api/state", "application/json"),
        ("/api/state.js", "text/javascript"),
    ] {
        let (status, head, body) = get(&address, "GET", path);
        assert_eq!(status, 200, "{path}: {head}");
        assert!(
            head.contains(&format!("content-type: {kind}")),
            "{path}: {head}"
        );
        assert!(
            head.contains("content-security-policy: default-src 'none'; script-src 'self'"),
            "{head}"
        );
        assert!(!body.is_empty());
    }
    for path in [
        "/../Cargo.toml",
        "/%2e%2e/%2e%2e/etc/passwd",
        "/app.js/../../Cargo.toml",
        "//etc/passwd",
        "/assets/app.js",
        "/src/cli/dashboard/assets/app.js",
        "/api/runs/..%2F..%2FCargo.toml/time-history",
        "/index.html",
    ] {
        let (status, _, body) = get(&address, "GET", path);
        assert_eq!(status, 404, "{path}: {body}");
        assert!(
            !body.contains("[package]") && !body.contains("root:"),
            "{path}: {body}"
        );
    }
    assert_eq!(get(&address, "POST", "/").0, 405);
    // Another host name on a loopback listener is a DNS-rebinding attempt.
    let mut stream = TcpStream::connect(&address).unwrap();
    write!(
        stream,
        "GET /api/state HTTP/1.1\r\nHost: evil.example\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut response = String::new();
    stream.read_to_string(&mut response).unwrap();
    assert!(response.starts_with("HTTP/1.1 403"), "{response}");

    // The same address again: refused with the address named, before any session opens.
    let taken = [
        (
            DASHBOARD,
            "--listen",
            vec!["--connect", &nobody, "--listen", &address],
        ),
        (
            COORDINATOR,
            "--dashboard",
            vec!["--dashboard", &address, "--quiet"],
        ),
    ];
    for (program, flag, args) in taken {
        let out = Command::new(program)
            .args(args)
            .output()
            .expect("run the binary");
        assert!(!out.status.success(), "{program} {flag} {address} started");
        let err = String::from_utf8_lossy(&out.stderr);
        let said = format!("{flag} {address}: the address is already in use");
        assert!(err.contains(&said), "{program}: {err}");
    }
}

#[test]
fn a_dashboard_reachable_from_other_machines_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let nobody = free_endpoint();
    let mut command = Command::new(DASHBOARD);
    command.args(["--connect", &nobody, "--listen", "0.0.0.0:0"]);
    let board = Running::start("dashboard", &mut command, dir.path());
    poll_until("the warning", T, || {
        board
            .log()
            .contains("anyone who can reach it can watch the runs")
    });
    assert!(
        board.log().contains("the bus has no TLS either"),
        "{}",
        board.log()
    );
}

#[test]
#[ignore = "system test (processes): .ci/run runs it with --ignored"]
fn an_unreachable_endpoint_is_reported_and_retried_until_a_coordinator_comes() {
    let dir = tempfile::tempdir().unwrap();
    let endpoint = free_endpoint();
    let address = free_address();
    let board = dashboard(dir.path(), "dashboard", &endpoint, &address, &[]);
    let cannot = format!("cannot reach {endpoint}; retrying");
    poll_until("the unreachable endpoint on the page's state", T, || {
        let s = state(&address);
        s["connection"]["connected"] == false
            && s["connection"]["detail"]
                .as_str()
                .is_some_and(|d| d.contains(&cannot))
    });
    poll_until("the unreachable endpoint in the log", T, || {
        board.log().contains(&cannot)
    });
    if let Some(mut browser) = Browser::launch("the page's part of the unreachable endpoint test") {
        let page = browser.open(&format!("http://{address}/"));
        let shown = format!(
            "document.getElementById('connection').textContent.includes({:?})",
            cannot
        );
        browser.wait_for(&page, "the unreachable endpoint on the page", T, &shown);
    }

    // A coordinator that waits for evaluators (so it stands still, publishing nothing more)
    // comes up there: the dashboard connects, and gets the run from its history queryable.
    let mut command = Command::new(COORDINATOR);
    command
        .args(["--config", "configs/rastrigin.toml", "--run-id", "later"])
        .args(["--listen", &endpoint, "--local-evaluators", "0", "--quiet"])
        .current_dir(env!("CARGO_MANIFEST_DIR"));
    let mut coordinator = Running::start("coordinator", &mut command, dir.path());
    poll_until("the dashboard to connect and list the run", T, || {
        let s = state(&address);
        s["connection"]["connected"] == true
            && run(&s, "later").is_some_and(|r| r["state"] == "running" && r["problem"] != "")
    });
    assert!(
        board.log().contains("connected to the bus"),
        "{}",
        board.log()
    );
    // Killed, its token goes: a run that was going is lost, not finished.
    coordinator.child.kill().unwrap();
    coordinator.wait(T);
    poll_until("the run to be lost", T, || {
        run(&state(&address), "later").is_some_and(|r| r["state"] == "lost")
    });
    assert_no_errors(&board, "dashboard");
}

/// Reads the dashboard's event stream as a page would, applying updates, until `done` holds
/// for the run `id` (its summary and every island's generations received so far).
fn follow_events(address: &str, id: &str, mut done: impl FnMut(&Value, &[Vec<u64>]) -> bool) {
    let mut stream = TcpStream::connect(address).expect("connect to the dashboard");
    stream.set_read_timeout(Some(T)).unwrap();
    write!(
        stream,
        "GET /api/events HTTP/1.1\r\nHost: {address}\r\n\r\n"
    )
    .unwrap();
    let mut islands: std::collections::BTreeMap<u64, Vec<u64>> = Default::default();
    let mut text = String::new();
    let mut buffer = [0u8; 65536];
    loop {
        let n = stream.read(&mut buffer).expect("the event stream");
        assert!(n > 0, "the event stream ended");
        text.push_str(&String::from_utf8_lossy(&buffer[..n]));
        while let Some(end) = text.find("\n\n") {
            let event: String = text.drain(..end + 2).collect();
            // Chunked transfer: the JSON is on the `data:` line.
            let Some(data) = event.lines().find_map(|l| l.strip_prefix("data: ")) else {
                continue;
            };
            let Ok(update) = serde_json::from_str::<Value>(data) else {
                continue;
            };
            let Some(summary) = run(&update, id) else {
                continue;
            };
            if summary["history"]["reset"] == true {
                islands.clear();
            }
            for i in summary["history"]["islands"].as_array().unwrap() {
                let gens = islands.entry(i["island"].as_u64().unwrap()).or_default();
                gens.extend(i["g"].as_array().unwrap().iter().filter_map(Value::as_u64));
            }
            let all: Vec<Vec<u64>> = islands.values().cloned().collect();
            if done(summary, &all) {
                return;
            }
        }
    }
}

#[test]
#[ignore = "system test (split runs): .ci/run runs it with --ignored"]
fn a_split_run_is_one_run_with_all_its_islands_on_the_coordinators_own_dashboard() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("project.toml");
    std::fs::write(
        &config,
        "[problem]\nkind = \"rastrigin\"\ndimension = 4\n\n[ga]\nseed = 5\npopulation = 8\ngenerations = 30\n\n[islands]\ncount = 4\ntopology = \"ring\"\nmigration_interval = 5\n",
    )
    .unwrap();
    let endpoint = free_endpoint();
    let address = free_address();
    let half = |name: &str, islands: &str, bus: [&str; 2], extra: &[&str]| {
        let mut command = Command::new(COORDINATOR);
        command
            .arg("--config")
            .arg(&config)
            .args(["--run-id", "split", "--host-islands", islands, "--quiet"])
            .args(["--local-evaluators", "1"])
            .args(bus)
            .args(extra)
            .arg("--out")
            .arg(dir.path().join(name));
        Running::start(name, &mut command, dir.path())
    };
    let mut first = half(
        "a",
        "0-1",
        ["--listen", &endpoint],
        &["--dashboard", &address],
    );
    poll_until("the first half's dashboard", T, || {
        TcpStream::connect(&address).is_ok()
    });
    // The page-like stream is open before the run can end: the coordinator then waits for it to
    // be sent how the run ended before exiting.
    let follower = std::thread::spawn({
        let address = address.clone();
        move || {
            let mut last = Value::Null;
            follow_events(&address, "split", |run, islands| {
                last = run.clone();
                run["state"] == "finished"
                    && islands.len() == 4
                    && islands.iter().all(|g| *g == (0..30).collect::<Vec<_>>())
            });
            last
        }
    });
    poll_until("the first half to start", T, || {
        checkpoint_generation(&dir.path().join("a")).is_some()
    });
    let mut second = half("b", "2-3", ["--connect", &endpoint], &[]);
    let last = follower
        .join()
        .expect("the event stream reached the run's end");
    assert_eq!(last["islands"].as_array().unwrap().len(), 4, "{last}");
    assert_eq!(last["processes"].as_array().unwrap().len(), 2, "{last}");
    assert_eq!(last["generation"], 29, "{last}");
    assert!(first.wait(T).success(), "{}", first.log());
    assert!(second.wait(T).success(), "{}", second.log());
}

#[test]
#[ignore = "system test (security handshakes): .ci/run runs it with --ignored"]
fn under_the_acl_example_a_dashboard_watches_with_the_observer_certificate() {
    let pki = crate::bus_common::Pki::new();
    let dir = tempfile::tempdir().unwrap();
    let endpoint = free_endpoint().replacen("tcp/", "tls/", 1);
    let address = free_address();
    let coordinator_config = pki.example("zenoh-acl-coordinator.json5", "coordinator.json5", &[]);
    let evaluator_config = pki.example("zenoh-mtls-evaluator.json5", "evaluator.json5", &[]);
    let observer = pki.example(
        "zenoh-mtls-evaluator.json5",
        "observer.json5",
        &[
            ("/evaluator.key", "/observer.key"),
            ("/evaluator.pem", "/observer.pem"),
        ],
    );
    // Little traffic: Zenoh's TLS link is the part of this test that can fail on its own (see
    // docs/design.md#the-dashboard). The run is short (well under a second), so the host must
    // come from the coordinator's first question, at the evaluator's first work request: the
    // evaluator serves its info before it shows its token (one run in seven had ended before a
    // second question, half a second later, when it served it after).
    let mut command = Command::new(COORDINATOR);
    command
        .args(["--islands", "2", "--generations", "12", "--run-id", "acl"])
        .args(["--set", "ga.population=6"])
        .args(["--listen", &endpoint, "--local-evaluators", "0", "--quiet"])
        .arg("--zenoh-config")
        .arg(&coordinator_config)
        .arg("--out")
        .arg(dir.path().join("out"));
    let mut coordinator = Running::start("coordinator", &mut command, dir.path());
    let observer = observer.display().to_string();
    let watching = ["--zenoh-config", observer.as_str()];
    let early = dashboard(dir.path(), "early", &endpoint, &address, &watching);
    // The run waits for its evaluator, started once the observer is connected.
    poll_until("the observer to connect", T, || {
        state(&address)["connection"]["connected"] == true
    });
    let zenoh_config = evaluator_config.display().to_string();
    let start_evaluator = |n: u32| {
        let mut command = Command::new(EVALUATOR);
        command
            .args(["--connect", &endpoint, "--run-id", "acl", "--threads", "1"])
            .args(["--zenoh-config", &zenoh_config])
            .env("RUST_LOG", "warn");
        Running::start(&format!("evaluator-{n}"), &mut command, dir.path())
    };
    let mut evaluator = start_evaluator(0);
    let mut replaced = 0;
    // The evaluator answers the coordinator's question for its host (the ACL lets it), and the
    // observer sees the statuses.
    let host = dlga::bus::roster::host_name();
    poll_until("the run under way with the evaluator's host", T, || {
        replace_if_crashed(&mut evaluator, &start_evaluator, &mut replaced);
        run(&state(&address), "acl").is_some_and(|r| at_with_host(r, 2, &host))
    });
    // Held still (for less than Zenoh's 10 s lease, so that the evaluator stays connected),
    // the run publishes nothing: a dashboard started now needs the history queryable.
    signal(&evaluator.child, "STOP");
    let late_address = free_address();
    let late = dashboard(dir.path(), "late", &endpoint, &late_address, &watching);
    poll_until("the run so far on the late observer's dashboard", T, || {
        run(&state(&late_address), "acl").is_some_and(|r| {
            at_with_host(r, 2, &host) && complete(r, r["generation"].as_u64().unwrap())
        })
    });
    signal(&evaluator.child, "CONT");
    poll_until("the coordinator to finish", T, || {
        replace_if_crashed(&mut evaluator, &start_evaluator, &mut replaced);
        coordinator.child.try_wait().unwrap().is_some()
    });
    assert!(coordinator.wait(T).success(), "{}", coordinator.log());
    for (board, address) in [(&early, &address), (&late, &late_address)] {
        poll_until("the whole run on the observer's dashboards", T, || {
            run(&state(address), "acl").is_some_and(|r| r["state"] == "finished" && complete(r, 11))
        });
        assert_no_errors(board, "dashboard");
    }
    drop(evaluator);
}

/// What the page shows of a run of several objectives, read in one go.
const READ_PARETO_PAGE: &str = r#"(() => {
  const el = (id) => document.getElementById(id);
  return {
    state: el('run-state').textContent,
    front: el('front-size').getAttribute('data-value'),
    hypervolume: el('hypervolume').getAttribute('data-value'),
    objectives: el('objective-names').textContent,
    dots: document.querySelectorAll('#chart-front g.dots circle').length,
    axes: Array.from(document.querySelectorAll('#chart-front text.axis-label')).map((t) => t.textContent),
    curve: Number(document.querySelector('#chart-hypervolume path[data-series=hypervolume]').getAttribute('data-count')),
    shown: ['card-front', 'card-hypervolume', 'figure-front', 'figure-hypervolume', 'figure-front-size'].every((id) => !el(id).hidden),
    single_hidden: ['card-best', 'figure-best', 'figure-mean', 'genes-section', 'trace-section'].every((id) => el(id).hidden),
  };
})()"#;

#[test]
#[ignore = "system test (browser): .ci/run runs it with --ignored"]
fn a_run_of_several_objectives_shows_its_front_and_hypervolume_on_the_coordinators_own_dashboard() {
    const GENERATIONS: u64 = 12;
    let dir = tempfile::tempdir().unwrap();
    let endpoint = free_endpoint();
    let address = free_address();
    let out = dir.path().join("out");
    // No local evaluators: the run waits for the evaluator, started once the page and the event
    // stream follow the dashboard, so that they have every generation and the coordinator waits,
    // at the end, for them to be sent how the run ended.
    let mut command = Command::new(COORDINATOR);
    command
        .args(["--config", "configs/zdt1.toml", "--run-id", "front"])
        .args(["--generations", &GENERATIONS.to_string()])
        .args(["--listen", &endpoint, "--local-evaluators", "0", "--quiet"])
        .args(["--dashboard", &address])
        .arg("--out")
        .arg(&out)
        .current_dir(env!("CARGO_MANIFEST_DIR"));
    let mut coordinator = Running::start("coordinator", &mut command, dir.path());
    poll_until("the coordinator's dashboard to list the run", T, || {
        TcpStream::connect(&address).is_ok() && run(&state(&address), "front").is_some()
    });
    let (following, followed) = std::sync::mpsc::channel();
    let follower = std::thread::spawn({
        let address = address.clone();
        move || {
            let mut last = Value::Null;
            // (generation, hypervolume, front size) as the stream sent them.
            let mut curve: Vec<(u64, Option<f64>, Option<u64>)> = Vec::new();
            follow_events(&address, "front", |run, _| {
                let _ = following.send(());
                let history = &run["history"];
                if history["reset"] == true {
                    curve.clear();
                }
                let p = &history["pareto"];
                for (k, g) in p["g"].as_array().unwrap().iter().enumerate() {
                    let hypervolume = p["hypervolume"][k].as_f64();
                    curve.push((g.as_u64().unwrap(), hypervolume, p["front"][k].as_u64()));
                }
                last = run.clone();
                run["state"] == "finished"
            });
            (last, curve)
        }
    });
    followed
        .recv_timeout(T)
        .expect("the event stream's first update");
    let mut browser = Browser::launch("the page's part of the several objectives test");
    let page = browser.as_mut().map(|browser| {
        let page = browser.open(&format!("http://{address}/"));
        let following = "document.getElementById('run-id').textContent === 'front' \
                         && document.getElementById('live').textContent === 'live'";
        browser.wait_for(&page, "the page to follow the run", T, following);
        page
    });
    let evaluator = evaluator(dir.path(), &endpoint, "front", &[]);

    let (last, curve) = follower
        .join()
        .expect("the event stream reached the run's end");
    assert!(coordinator.wait(T).success(), "{}", coordinator.log());
    drop(evaluator);
    let result: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("result.json")).unwrap()).unwrap();
    let front = result["front"].as_array().unwrap();
    assert_eq!(last["objectives"], json!(["f1", "f2"]), "{last}");
    assert_eq!(
        (last["problem"].clone(), last["driveline"].clone()),
        (json!("zdt1 (30 variables)"), json!(false))
    );
    assert_eq!(last["front"], front.len(), "{last}");
    assert_eq!(last["hypervolume"], result["hypervolume"], "{last}");
    assert_eq!(last["best_fitness"], Value::Null, "{last}");
    assert_eq!(last["generation"], GENERATIONS - 1, "{last}");
    // The front's points: every design when it is small, else an even choice of them.
    let designs: Vec<Value> = front
        .iter()
        .map(|d| json!([d["objectives"]["f1"], d["objectives"]["f2"]]))
        .collect();
    let points = last["front_points"].as_array().unwrap();
    assert_eq!(points.len(), front.len().min(200), "{last}");
    for p in points {
        assert!(
            designs.contains(p),
            "{p} is not a design of result.json's front"
        );
    }
    // The curve: every generation's hypervolume and front size, as history.csv has them.
    let mut csv = csv::Reader::from_path(out.join("history.csv")).unwrap();
    let mut expected: Vec<(u64, Option<f64>, Option<u64>)> = csv
        .records()
        .map(|r| {
            let r = r.unwrap();
            (r[0].parse().unwrap(), r[10].parse().ok(), r[9].parse().ok())
        })
        .collect();
    expected.dedup_by_key(|row| row.0);
    assert_eq!(expected.len() as u64, GENERATIONS);
    assert_eq!(curve, expected);

    if let (Some(browser), Some(page)) = (browser.as_mut(), &page) {
        let ended = "document.getElementById('run-state').textContent === 'finished'";
        browser.wait_for(page, "the run's end on the page", T, ended);
        let seen = browser.eval(page, READ_PARETO_PAGE);
        assert_eq!(seen["dots"], points.len(), "{seen}");
        assert_eq!(seen["axes"], json!(["f1", "f2"]), "{seen}");
        assert_eq!(seen["objectives"], "f1, f2", "{seen}");
        assert_eq!(seen["front"], front.len().to_string(), "{seen}");
        assert_eq!(number(&seen["hypervolume"]), result["hypervolume"].as_f64());
        assert_eq!(seen["curve"], GENERATIONS, "{seen}");
        assert_eq!(
            (seen["shown"].clone(), seen["single_hidden"].clone()),
            (json!(true), json!(true)),
            "{seen}"
        );
    }
}
