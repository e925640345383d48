//! The dashboard's web side (axum): the page, its script and style, all embedded in the binary,
//! the board as JSON (`/api/state`, and `/api/state.js` so that a page is drawn complete before
//! its load event), its changes as server-sent events (`/api/events`), and a driveline run's time
//! history (`/api/runs/<run>/time-history`).
//!
//! No request path reaches the file system: the routes above are all there is, anything else is
//! 404. Every response forbids inline script and foreign sources (Content-Security-Policy), so
//! that markup that got onto the page could not run either; the page itself only ever sets text.
//! Listening on loopback, requests must name a loopback host (DNS rebinding would otherwise let a
//! web site read the runs through a visitor's browser).

use std::convert::Infallible;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::extract::{Path, Request, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::middleware::{self, Next};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use tokio::sync::{mpsc, Semaphore};
use zenoh::Session;

use super::board::{Cursor, SharedBoard};
use super::trace::{TraceError, Traces};
use crate::bus::keys::check_id;

const INDEX_HTML: &str = include_str!("assets/index.html");
const APP_JS: &str = include_str!("assets/app.js");
const STYLE_CSS: &str = include_str!("assets/style.css");

/// Pages that may follow the board at once (each holds a stream and a task).
const MAX_PAGES: usize = 64;
/// Least time between two updates to a page: a fast run changes the board far more often than a
/// page can draw.
const PACE: Duration = Duration::from_millis(200);

const POLICY: &str = "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self'; \
                      connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'";

/// What the handlers share.
#[derive(Clone)]
pub struct App {
    pub board: Arc<SharedBoard>,
    pub session: Session,
    traces: Arc<Traces>,
    pages: Arc<Semaphore>,
    /// The board version each open page was last sent, by page.
    sent: Arc<Mutex<std::collections::HashMap<u64, u64>>>,
    next_page: Arc<AtomicU64>,
    loopback_only: bool,
}

impl App {
    pub fn new(board: Arc<SharedBoard>, session: Session, loopback_only: bool) -> Self {
        Self {
            board,
            session,
            traces: Arc::new(Traces::default()),
            pages: Arc::new(Semaphore::new(MAX_PAGES)),
            sent: Arc::default(),
            next_page: Arc::default(),
            loopback_only,
        }
    }

    /// True when every open page has been sent the board as it is now.
    pub fn pages_are_current(&self) -> bool {
        let version = self.board.read(|b| b.version());
        lock(&self.sent).values().all(|&v| v >= version)
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// The routes.
pub fn router(app: App) -> Router {
    Router::new()
        .route(
            "/",
            get(|| async { asset(INDEX_HTML, "text/html; charset=utf-8") }),
        )
        .route(
            "/app.js",
            get(|| async { asset(APP_JS, "text/javascript; charset=utf-8") }),
        )
        .route(
            "/style.css",
            get(|| async { asset(STYLE_CSS, "text/css; charset=utf-8") }),
        )
        .route("/api/state", get(state))
        .route("/api/state.js", get(state_js))
        .route("/api/events", get(events))
        .route("/api/runs/{run}/time-history", get(time_history))
        .fallback(|| async { (StatusCode::NOT_FOUND, "not found\n") })
        .layer(middleware::from_fn_with_state(app.clone(), guard))
        .with_state(app)
}

fn asset(body: &'static str, kind: &'static str) -> Response {
    ([(header::CONTENT_TYPE, kind)], body).into_response()
}

fn json_response(status: StatusCode, body: String) -> Response {
    let kind = "application/json; charset=utf-8";
    (status, [(header::CONTENT_TYPE, kind)], body).into_response()
}

/// The whole board, as a page's first update.
fn snapshot(app: &App) -> String {
    app.board
        .read(|b| b.update_since(&mut Cursor::default()))
        .map(|v| v.to_string())
        .unwrap_or_default()
}

async fn state(State(app): State<App>) -> Response {
    json_response(StatusCode::OK, snapshot(&app))
}

/// The board as a script that sets `window.DLGA_STATE` (JSON is a JavaScript expression).
async fn state_js(State(app): State<App>) -> Response {
    let body = format!("window.DLGA_STATE = {};\n", snapshot(&app));
    let kind = "text/javascript; charset=utf-8";
    ([(header::CONTENT_TYPE, kind)], body).into_response()
}

async fn events(State(app): State<App>) -> Response {
    let Ok(permit) = app.pages.clone().try_acquire_owned() else {
        return (
            StatusCode::SERVICE_UNAVAILABLE,
            format!("{MAX_PAGES} pages already follow this dashboard; close one\n"),
        )
            .into_response();
    };
    let (tx, rx) = mpsc::channel::<Event>(2);
    let page = app.next_page.fetch_add(1, Ordering::Relaxed);
    tokio::spawn(async move {
        follow(&app, page, tx).await;
        lock(&app.sent).remove(&page);
        drop(permit);
    });
    let stream = futures_util::stream::unfold(rx, |mut rx| async move {
        rx.recv()
            .await
            .map(|event| (Ok::<_, Infallible>(event), rx))
    });
    Sse::new(stream)
        .keep_alive(KeepAlive::new().interval(Duration::from_secs(10)))
        .into_response()
}

/// Sends a page the board, then what changed, until the page goes.
async fn follow(app: &App, page: u64, tx: mpsc::Sender<Event>) {
    let mut cursor = Cursor::default();
    let mut changes = app.board.subscribe();
    loop {
        let update = app.board.read(|b| {
            let update = b.update_since(&mut cursor);
            (update, b.version())
        });
        if let (Some(update), _) = &update {
            let event = Event::default().event("update").data(update.to_string());
            if tx.send(event).await.is_err() {
                return;
            }
        }
        lock(&app.sent).insert(page, update.1);
        tokio::select! {
            _ = tokio::time::sleep(PACE) => {}
            _ = tx.closed() => return,
        }
        tokio::select! {
            changed = changes.changed() => if changed.is_err() { return },
            _ = tx.closed() => return,
        }
    }
}

async fn time_history(State(app): State<App>, Path(run): Path<String>) -> Response {
    let error = |status: StatusCode, text: String| {
        json_response(status, serde_json::json!({ "error": text }).to_string())
    };
    if let Err(e) = check_id("run id", &run) {
        return error(StatusCode::NOT_FOUND, e.to_string());
    }
    match app.traces.of_run(&app.session, &app.board, &run).await {
        Ok(value) => json_response(StatusCode::OK, value.to_string()),
        Err(e @ TraceError::NotAvailable(_)) => error(StatusCode::NOT_FOUND, e.to_string()),
        Err(e @ TraceError::Refused(_)) => error(StatusCode::UNPROCESSABLE_ENTITY, e.to_string()),
        Err(e @ TraceError::Failed(_)) => error(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()),
    }
}

/// Refuses requests for a non-loopback host on a loopback listener, and adds the security
/// headers to every response.
async fn guard(State(app): State<App>, request: Request, next: Next) -> Response {
    if app.loopback_only && !names_loopback(request.headers()) {
        return (
            StatusCode::FORBIDDEN,
            "this dashboard listens on loopback only: open it as http://127.0.0.1:PORT/ or http://localhost:PORT/\n",
        )
            .into_response();
    }
    let mut response = next.run(request).await;
    let headers = response.headers_mut();
    for (name, value) in [
        (header::CONTENT_SECURITY_POLICY, POLICY),
        (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
        (header::REFERRER_POLICY, "no-referrer"),
        (header::CACHE_CONTROL, "no-store"),
    ] {
        headers.insert(name, HeaderValue::from_static(value));
    }
    response
}

/// True when the request's `Host` is a loopback name or address (with or without a port).
fn names_loopback(headers: &HeaderMap) -> bool {
    let Some(host) = headers.get(header::HOST).and_then(|h| h.to_str().ok()) else {
        return false;
    };
    let name = match host.strip_prefix('[') {
        Some(rest) => rest.split(']').next().unwrap_or_default(),
        None => host.rsplit_once(':').map_or(host, |(name, _)| name),
    };
    name.eq_ignore_ascii_case("localhost")
        || name
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_loopback_hosts_pass_on_a_loopback_listener() {
        let with = |host: &str| {
            let mut h = HeaderMap::new();
            h.insert(header::HOST, HeaderValue::from_str(host).unwrap());
            names_loopback(&h)
        };
        for good in [
            "127.0.0.1:8080",
            "localhost:1",
            "LOCALHOST",
            "[::1]:8080",
            "127.1.2.3",
        ] {
            assert!(with(good), "{good}");
        }
        for bad in [
            "evil.example:8080",
            "192.168.1.2:8080",
            "[::2]:80",
            "localhost.evil:80",
        ] {
            assert!(!with(bad), "{bad}");
        }
        assert!(!names_loopback(&HeaderMap::new()));
    }
}
