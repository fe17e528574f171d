//! The subject's monitor and the operator's console: two pages served by the session's own
//! process (`--display`), fed by server-sent events from its [`Telemetry`]. The pages are
//! files of this crate (`pages/`), with no framework and no build step.
//!
//! The stream is lossy for the pages and never for the session: publishing hands each event
//! to a bounded broadcast and returns; a page that reads slowly (or not at all) misses ticks,
//! and when it does, it is sent the session's state again (the latest phase, progress, fault,
//! and every trial and file so far) before the stream goes on. Actions need the console's
//! token, which only the operator's page carries (a page of another site cannot post one).

use crate::host::console::Console;
use crate::host::telemetry::{Event, Telemetry, Watcher};
use axum::Router;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use std::convert::Infallible;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use tokio::sync::broadcast;

const SUBJECT: &str = include_str!("pages/subject.html");
const OPERATOR: &str = include_str!("pages/operator.html");
const INDEX: &str = include_str!("pages/index.html");
const SCRIPT: &str = include_str!("pages/console.js");
const STYLE: &str = include_str!("pages/console.css");

/// Events a page may fall behind by before it misses some (about 5 s of ticks).
const BACKLOG: usize = 256;

/// What a page opened late, or one that fell behind, is sent first.
#[derive(Default)]
struct Snapshot {
    session: Option<Arc<str>>,
    phase: Option<Arc<str>>,
    progress: Option<Arc<str>>,
    /// The faults latched and cleared, the trials' states and ends, the files, the actions: in
    /// their order.
    history: Vec<Arc<str>>,
}

impl Snapshot {
    fn record(&mut self, event: &Event, json: &Arc<str>) {
        match event {
            Event::Tick(_) => {}
            Event::Session(_) => self.session = Some(json.clone()),
            Event::Phase(_) => self.phase = Some(json.clone()),
            Event::Progress(_) => self.progress = Some(json.clone()),
            _ => self.history.push(json.clone()),
        }
    }

    /// A "resync" (the page forgets what it was sent), then the state so far.
    fn events(&self) -> Vec<Arc<str>> {
        let head = [&self.session, &self.progress].into_iter().flatten().cloned();
        let state = head.chain(self.history.iter().cloned()).chain(self.phase.iter().cloned());
        std::iter::once(Arc::from(r#"{"type":"resync"}"#)).chain(state).collect()
    }
}

struct Shared {
    tx: broadcast::Sender<Arc<str>>,
    snapshot: Mutex<Snapshot>,
    console: Arc<Console>,
    token: String,
}

/// The running pages.
pub struct Display {
    /// Where they are served.
    pub addr: SocketAddr,
    shared: Arc<Shared>,
}

impl Display {
    /// Serves the pages on `addr` (port 0: a free one) from a thread of its own, fed by
    /// `telemetry`; actions go to `console`.
    pub fn serve(addr: &str, telemetry: &Telemetry, console: Arc<Console>) -> std::io::Result<Self> {
        let listener = std::net::TcpListener::bind(addr)?;
        listener.set_nonblocking(true)?;
        let addr = listener.local_addr()?;
        let (tx, _) = broadcast::channel(BACKLOG);
        let token = format!("{:016x}", rand::random::<u64>());
        let shared = Arc::new(Shared { tx, snapshot: Mutex::default(), console, token });
        telemetry.watch(watcher(shared.clone()));
        let app = Router::new()
            .route("/", get(|| async { Html(INDEX) }))
            .route("/subject", get(|| async { Html(SUBJECT) }))
            .route("/operator", get(operator_page))
            .route("/console.js", get(|| async { ([(header::CONTENT_TYPE, "text/javascript")], SCRIPT) }))
            .route("/console.css", get(|| async { ([(header::CONTENT_TYPE, "text/css")], STYLE) }))
            .route("/events", get(events))
            .route("/action/{name}", post(action))
            .with_state(shared.clone());
        let runtime = tokio::runtime::Builder::new_current_thread().enable_io().enable_time().build()?;
        std::thread::Builder::new().name("display".into()).spawn(move || {
            runtime.block_on(async move {
                match tokio::net::TcpListener::from_std(listener) {
                    Ok(l) => {
                        if let Err(e) = axum::serve(l, app).await {
                            eprintln!("display on {addr}: {e}");
                        }
                    }
                    Err(e) => eprintln!("display on {addr}: {e}"),
                }
            })
        })?;
        Ok(Self { addr, shared })
    }

    /// The subject's page.
    pub fn subject_url(&self) -> String {
        format!("http://{}/subject", self.addr)
    }

    /// The operator's page.
    pub fn operator_url(&self) -> String {
        format!("http://{}/operator", self.addr)
    }

    /// Pages that are watching now.
    pub fn watchers(&self) -> usize {
        self.shared.tx.receiver_count()
    }
}

fn watcher(shared: Arc<Shared>) -> Watcher {
    Box::new(move |event, json| {
        if !matches!(event, Event::Tick(_)) {
            shared.snapshot.lock().unwrap_or_else(|e| e.into_inner()).record(event, json);
        }
        // No page watching is no error; a full backlog drops the oldest for the slow page.
        let _ = shared.tx.send(json.clone());
    })
}

async fn operator_page(State(shared): State<Arc<Shared>>) -> Html<String> {
    Html(OPERATOR.replace("{{TOKEN}}", &shared.token))
}

/// The stream of one page: the state so far, then every event, the state again after it fell
/// behind.
async fn events(
    State(shared): State<Arc<Shared>>,
) -> Sse<impl futures_util::Stream<Item = Result<SseEvent, Infallible>>> {
    let rx = shared.tx.subscribe();
    let first = shared.snapshot.lock().unwrap_or_else(|e| e.into_inner()).events();
    let stream = futures_util::stream::unfold((rx, first, shared), |(mut rx, mut queue, shared)| async move {
        loop {
            if !queue.is_empty() {
                let json = queue.remove(0);
                return Some((Ok(SseEvent::default().data(&*json)), (rx, queue, shared)));
            }
            match rx.recv().await {
                Ok(json) => return Some((Ok(SseEvent::default().data(&*json)), (rx, queue, shared))),
                Err(broadcast::error::RecvError::Lagged(_)) => {
                    queue = shared.snapshot.lock().unwrap_or_else(|e| e.into_inner()).events();
                }
                Err(broadcast::error::RecvError::Closed) => return None,
            }
        }
    });
    Sse::new(stream).keep_alive(KeepAlive::default())
}

/// An operator's action, with the console's token.
async fn action(State(shared): State<Arc<Shared>>, Path(name): Path<String>, headers: HeaderMap) -> Response {
    let token = headers.get("x-console-token").and_then(|v| v.to_str().ok());
    if token != Some(shared.token.as_str()) {
        return (StatusCode::FORBIDDEN, "the console's token is missing or wrong").into_response();
    }
    let (accepted, detail) = shared.console.act(&name);
    let body = serde_json::json!({ "action": name, "accepted": accepted, "detail": detail }).to_string();
    let status = if accepted { StatusCode::OK } else { StatusCode::CONFLICT };
    (status, [(header::CONTENT_TYPE, "application/json")], body).into_response()
}
