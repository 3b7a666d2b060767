//! The live view's HTTP side: one page with its script and style embedded in the binary
//! (`include_str!`, so no file and no network is needed beyond the GCS machine), the latest
//! state as JSON, the state stream as server-sent events, and, only with `--serve-control`,
//! the "end the mission" action.
//!
//! | route | what |
//! |---|---|
//! | `GET /`, `/view.js`, `/view.css` | the page; a Content-Security-Policy lets it load nothing from anywhere else |
//! | `GET /api/info` | `{"control": bool, "version": ..}` |
//! | `GET /api/state` | the latest frame (JSON, [`super::state::render`]) |
//! | `GET /api/events` | `event: state` with every new frame; ends when the run is over |
//! | `POST /api/end` | with `--serve-control` only (404 otherwise): asks the run to end as Ctrl-C does |
//!
//! Frames are rendered once, in the renderer task here, from the publisher's snapshots, and
//! shared by every client: a browser that reads slowly skips frames (the `watch` channel keeps
//! the latest), it never makes the renderer or the flight wait.

use super::state::{render, MapInfo, Snapshot};
use axum::extract::State;
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::Router;
use std::convert::Infallible;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{watch, Notify};

const INDEX_HTML: &str = include_str!("page/index.html");
const VIEW_JS: &str = include_str!("page/view.js");
const VIEW_CSS: &str = include_str!("page/view.css");

/// The page may load its own script, style and streams, and nothing else.
const CSP: &str = "default-src 'none'; script-src 'self'; style-src 'self'; connect-src 'self'; img-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'";

/// The header the page sets on the end-the-mission request. A page of another site cannot
/// send a custom header here without a CORS preflight, which this server never grants, so a
/// link or a form elsewhere cannot end a mission.
pub const CONFIRM_HEADER: &str = "x-swarmctl-confirm";
pub const CONFIRM_VALUE: &str = "end-mission";

/// The renderer's least time between two frames (wall clock): 10 frames a second at most,
/// whatever the sources publish.
pub const MIN_FRAME_INTERVAL: Duration = Duration::from_millis(100);

/// Why the view could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("--serve {addr}: cannot listen there: {source}{hint}", hint = if source.kind() == std::io::ErrorKind::AddrInUse { " (another program, or another swarmctl, serves on that port: choose another with --serve HOST:PORT, or port 0 for any free one)" } else { "" })]
    Bind { addr: String, source: std::io::Error },
}

#[derive(Clone)]
struct AppState {
    frames: watch::Receiver<Arc<str>>,
    info: Arc<str>,
    /// Set with `--serve-control`: where an accepted end request is signalled.
    end: Option<Arc<Notify>>,
}

/// A running view: its address, and (with control) the signal an end request fires.
pub struct ViewServer {
    pub addr: SocketAddr,
    /// Fired once for an accepted `POST /api/end` (a permit is kept until it is awaited).
    pub end_requested: Arc<Notify>,
    stop: Arc<Notify>,
    task: tokio::task::JoinHandle<()>,
}

impl ViewServer {
    /// Stops accepting, lets open responses finish (the event streams end when the
    /// publisher is dropped) for at most `limit`, then drops what is left.
    pub async fn stop(self, limit: Duration) {
        self.stop.notify_one();
        let mut task = self.task;
        if tokio::time::timeout(limit, &mut task).await.is_err() {
            task.abort();
        }
    }
}

/// Binds `addr` and serves the view of `snapshots` (see [`super::publish::Publisher`]) on
/// `map`; with `control`, `POST /api/end` exists.
pub async fn start(addr: &str, map: MapInfo, snapshots: watch::Receiver<Arc<Snapshot>>, control: bool) -> Result<ViewServer, ServeError> {
    let listener = tokio::net::TcpListener::bind(addr).await.map_err(|source| ServeError::Bind { addr: addr.to_string(), source })?;
    let local = listener.local_addr().map_err(|source| ServeError::Bind { addr: addr.to_string(), source })?;
    let (frames_tx, frames_rx) = watch::channel::<Arc<str>>(render(0, &map, &Snapshot::empty()).into());
    tokio::spawn(render_frames(map, snapshots, frames_tx));
    let end_requested = Arc::new(Notify::new());
    let info = serde_json::json!({"control": control, "version": env!("CARGO_PKG_VERSION")}).to_string();
    let state = AppState { frames: frames_rx, info: info.into(), end: control.then(|| end_requested.clone()) };
    let stop = Arc::new(Notify::new());
    let stopped = stop.clone();
    let app = router(state);
    let task = tokio::spawn(async move {
        let served = axum::serve(listener, app).with_graceful_shutdown(async move { stopped.notified().await });
        if let Err(e) = served.await {
            tracing::warn!("live view server stopped: {e}");
        }
    });
    Ok(ViewServer { addr: local, end_requested, stop, task })
}

fn router(state: AppState) -> Router {
    let mut r = Router::new()
        .route("/", get(|| async { page(INDEX_HTML, "text/html; charset=utf-8") }))
        .route("/view.js", get(|| async { page(VIEW_JS, "text/javascript; charset=utf-8") }))
        .route("/view.css", get(|| async { page(VIEW_CSS, "text/css; charset=utf-8") }))
        .route("/favicon.ico", get(|| async { StatusCode::NO_CONTENT }))
        .route("/api/info", get(|s: State<AppState>| async move { json(s.info.clone()) }))
        .route("/api/state", get(|s: State<AppState>| async move { json(s.frames.borrow().clone()) }))
        .route("/api/events", get(events));
    if state.end.is_some() {
        r = r.route("/api/end", post(end_mission));
    }
    r.with_state(state)
}

fn page(body: &'static str, content_type: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, content_type),
            (header::CONTENT_SECURITY_POLICY, CSP),
            (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
        .into_response()
}

fn json(body: Arc<str>) -> Response {
    ([(header::CONTENT_TYPE, "application/json"), (header::CACHE_CONTROL, "no-store")], body.to_string()).into_response()
}

/// Every new frame as an `event: state`, the current one first; the stream ends when the
/// renderer does (the run is over).
async fn events(State(s): State<AppState>) -> impl IntoResponse {
    let stream = futures_util::stream::unfold((s.frames, true), |(mut rx, first)| async move {
        if !first && rx.changed().await.is_err() {
            return None;
        }
        let frame = rx.borrow_and_update().clone();
        Some((Ok::<_, Infallible>(Event::default().event("state").data(&*frame)), (rx, false)))
    });
    let mut headers = HeaderMap::new();
    headers.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    (headers, Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_secs(10))))
}

/// `POST /api/end`: accepted only with the confirmation header and, when the browser sends an
/// `Origin`, from this server's own page.
async fn end_mission(State(s): State<AppState>, headers: HeaderMap) -> Response {
    let Some(end) = s.end else { return StatusCode::NOT_FOUND.into_response() };
    let confirmed = headers.get(CONFIRM_HEADER).and_then(|v| v.to_str().ok()) == Some(CONFIRM_VALUE);
    if !confirmed {
        let why = format!("refused: the request must carry the header {CONFIRM_HEADER}: {CONFIRM_VALUE} (the page's End mission button sets it)\n");
        return (StatusCode::FORBIDDEN, why).into_response();
    }
    if let Some(origin) = headers.get(header::ORIGIN) {
        let host = headers.get(header::HOST).and_then(|h| h.to_str().ok()).unwrap_or("");
        if origin.to_str().ok() != Some(&format!("http://{host}")) {
            return (StatusCode::FORBIDDEN, "refused: the request comes from another site's page\n").into_response();
        }
    }
    tracing::warn!("the live view asked to end the mission: every agent gets its end action");
    end.notify_one();
    (StatusCode::ACCEPTED, [(header::CONTENT_TYPE, "application/json")], "{\"ending\":true}").into_response()
}

/// Renders each new snapshot once, at most every [`MIN_FRAME_INTERVAL`]; ends (dropping the
/// frames' sender, which ends every event stream) when the publisher is dropped.
async fn render_frames(map: MapInfo, mut snapshots: watch::Receiver<Arc<Snapshot>>, frames: watch::Sender<Arc<str>>) {
    let mut seq = 0u64;
    loop {
        let started = tokio::time::Instant::now();
        let s = snapshots.borrow_and_update().clone();
        seq += 1;
        // Off the runtime's thread, which in `fly` and `sim` is the controller's event loop:
        // a 1000-vehicle frame (graph, paths, JSON) takes milliseconds.
        let m = map.clone();
        let Ok(text) = tokio::task::spawn_blocking(move || render(seq, &m, &s)).await else { break };
        frames.send_replace(text.into());
        tokio::time::sleep_until(started + MIN_FRAME_INTERVAL).await;
        if snapshots.changed().await.is_err() {
            break;
        }
    }
}
