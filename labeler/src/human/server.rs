//! The labeling page's HTTP server (axum): the page and its script and style (embedded in the
//! binary: nothing loads from the internet), the pair API, and the answer path, which commits
//! every answer to the outbox before it says "saved".
//!
//! | route | does |
//! |---|---|
//! | `GET /` | the page (`?token=` sets the token cookie) |
//! | `GET /app.js`, `GET /app.css` | its script and style |
//! | `GET /api/pair?session=S` | the pair open on page `S` (or the next ready one) and progress |
//! | `GET /api/clip/{pair}/{left,right}` | a clip's frames as one JPEG strip |
//! | `GET /api/progress?session=S` | progress (labels of budget, agent step, validation accuracy) |
//! | `POST /api/answer` | `{"session", "pair", "z"}`: the answer, saved before the reply |
//! | `POST /api/skip` | `{"session", "pair"}`: "can't tell", the pair goes back |
//!
//! Every refusal is a 4xx with `{"error": "..."}` that the page shows; a refused request
//! changes nothing. In order, every request must:
//! 1. name one of the run's own hosts in `Host` ([`HostNames`]: localhost, 127.0.0.1, [::1]
//!    and the bind address, each with the page's port, and `public_names`), else 403: a
//!    DNS-rebinding page cannot reach the API under its own name;
//! 2. if it changes state (any method but GET, HEAD, OPTIONS), come from no foreign `Origin`
//!    (and not `Sec-Fetch-Site: cross-site`), else 403;
//! 3. with a token (the default: a random one per run), carry it (header
//!    `Authorization: Bearer T`, cookie `rlhps_token_PORT=T` or query `token=T`), compared in
//!    constant time, else 401. `GET /?token=T` sets the cookie (HttpOnly, SameSite=Strict, named
//!    by the port so two labelers on one machine keep theirs), which the page's own requests
//!    then carry.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use axum::Router;
use axum::body::{Body, Bytes};
use axum::extract::{Path, Query, Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use rand::Rng;
use serde::Deserialize;
use serde_json::{Value, json};
use tracing::{info, warn};

use rlhps_shared::wire::{self, LabelerKind, MAGIC, PreferenceHeader, WIRE_VERSION};

use super::guard::{HostNames, clip_text, presented_token, token_matches};
use super::queue::{PairQueue, QueueError, SESSION_TIMEOUT};
use super::{HUMAN_TEACHER, PERSON_PREFIX};
use crate::outbox::{Outbox, Pending};

/// Largest request body accepted (an answer is ~100 bytes).
pub const BODY_LIMIT: usize = 1024;
/// Token cookie name (then `_PORT`).
const COOKIE: &str = "rlhps_token";

const PAGE: &str = include_str!("assets/page.html");
const SCRIPT: &str = include_str!("assets/app.js");
const STYLE: &str = include_str!("assets/app.css");

/// What the handlers share.
pub struct Shared {
    /// The pairs.
    pub queue: Arc<Mutex<PairQueue>>,
    /// This server's own connection to the labeler's outbox (SQLite, WAL): answers are
    /// committed here; the labeler loop sends them on to the predictor and resends until acked.
    pub outbox: Mutex<Outbox>,
    /// Required token, if any.
    pub token: Option<String>,
    /// The hosts requests may name.
    pub names: HostNames,
    /// The run's robot.
    pub robot: rlhps_shared::envs::Robot,
    /// Label budget of the run.
    pub total_labels: u64,
    /// Agent timesteps of the run.
    pub total_timesteps: u64,
    /// Newest agent timestep the labeler has seen.
    pub agent_step: Mutex<u64>,
    /// Segments not shown because they cross an episode reset.
    pub skipped_across_reset: std::sync::atomic::AtomicU64,
    /// `predictor-status.json`.
    pub predictor_status: PathBuf,
    /// The run folder (the agent's pacing file, `agent-pace.json`).
    pub run_dir: PathBuf,
    /// Seconds of robot time per environment step (Gymnasium's dt).
    pub dt: f64,
    /// Frame width and height.
    pub size: (usize, usize),
    /// Share of answered pairs shown again (`[labeler.human] repeat_share`).
    pub repeat_share: f64,
}

/// A refusal: status and the message the page shows.
struct Refusal(StatusCode, String);

impl IntoResponse for Refusal {
    fn into_response(self) -> Response {
        (self.0, axum::Json(json!({ "error": self.1 }))).into_response()
    }
}

impl From<QueueError> for Refusal {
    fn from(e: QueueError) -> Self {
        let status = match e {
            QueueError::Unknown(_) => StatusCode::NOT_FOUND,
            _ => StatusCode::CONFLICT,
        };
        Refusal(status, e.to_string())
    }
}

fn internal(e: impl std::fmt::Display) -> Refusal {
    warn!("human page: {e}");
    Refusal(
        StatusCode::INTERNAL_SERVER_ERROR,
        format!("the labeler could not save: {e}; nothing was recorded, try again"),
    )
}

/// The router (no listener: tests call it with `oneshot`).
pub fn app(state: Arc<Shared>) -> Router {
    Router::new()
        .route("/", get(page))
        .route("/app.js", get(script))
        .route("/app.css", get(style))
        .route("/api/pair", get(pair))
        .route("/api/progress", get(progress))
        .route("/api/clip/{pair}/{side}", get(clip))
        .route("/api/answer", post(answer))
        .route("/api/skip", post(skip))
        .layer(middleware::from_fn_with_state(state.clone(), auth))
        .with_state(state)
}

/// Host, then Origin, then token (see the module's notes).
async fn auth(State(s): State<Arc<Shared>>, req: Request, next: Next) -> Response {
    let host = req
        .headers()
        .get(header::HOST)
        .and_then(|v| v.to_str().ok())
        .map(str::to_string)
        .or_else(|| req.uri().authority().map(|a| a.to_string()));
    if !host.as_deref().is_some_and(|h| s.names.allows(h)) {
        return Refusal(
            StatusCode::FORBIDDEN,
            format!(
                "this page answers only to its own names ({}), not to host '{}': open the URL that deploy/rlhps run prints, or add the name to labeler.human.public_names",
                s.names.describe(),
                clip_text(host.as_deref().unwrap_or(""))
            ),
        )
        .into_response();
    }
    let safe = matches!(
        *req.method(),
        axum::http::Method::GET | axum::http::Method::HEAD | axum::http::Method::OPTIONS
    );
    if !safe {
        let h = req.headers();
        let origin = h.get(header::ORIGIN).map(|v| v.to_str().unwrap_or("?"));
        let cross_site = h
            .get("sec-fetch-site")
            .is_some_and(|v| v.as_bytes().eq_ignore_ascii_case(b"cross-site"));
        if cross_site || origin.is_some_and(|o| !s.names.allows_origin(o)) {
            return Refusal(
                StatusCode::FORBIDDEN,
                format!(
                    "a request from another site (origin '{}') may not change anything here: answer on the labeling page itself",
                    clip_text(origin.unwrap_or("cross-site"))
                ),
            )
            .into_response();
        }
    }
    let Some(required) = &s.token else {
        return next.run(req).await;
    };
    let cookie = format!("{COOKIE}_{}", s.names.port());
    match presented_token(&req, &cookie) {
        Some(t) if token_matches(&t, required) => {
            let from_query = req.uri().path() == "/"
                && req
                    .uri()
                    .query()
                    .is_some_and(|q| q.split('&').any(|kv| kv.starts_with("token=")));
            let mut resp = next.run(req).await;
            if from_query
                && let Ok(v) =
                    HeaderValue::from_str(&format!("{cookie}={t}; HttpOnly; SameSite=Strict; Path=/"))
            {
                resp.headers_mut().insert(header::SET_COOKIE, v);
            }
            resp
        }
        _ => Refusal(
            StatusCode::UNAUTHORIZED,
            "this labeler needs its token: open the URL that deploy/rlhps run and deploy/rlhps status print (it ends in ?token=...)".into(),
        )
        .into_response(),
    }
}

async fn page() -> impl IntoResponse {
    (
        [
            (header::CONTENT_TYPE, "text/html; charset=utf-8"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        PAGE,
    )
}

async fn script() -> impl IntoResponse {
    (
        [(header::CONTENT_TYPE, "text/javascript; charset=utf-8")],
        SCRIPT,
    )
}

async fn style() -> impl IntoResponse {
    ([(header::CONTENT_TYPE, "text/css; charset=utf-8")], STYLE)
}

#[derive(Deserialize)]
struct SessionQuery {
    session: Option<String>,
}

fn check_session(s: Option<&str>) -> Result<String, Refusal> {
    match s {
        Some(s)
            if (8..=64).contains(&s.len())
                && s.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-') =>
        {
            Ok(s.to_string())
        }
        _ => Err(Refusal(
            StatusCode::BAD_REQUEST,
            "session must be 8 to 64 letters, digits or '-' (the page makes one; reload it)".into(),
        )),
    }
}

/// The person's newest labels the page's pace estimate averages over.
const PACE_WINDOW: usize = 10;

/// The mean interval in seconds between labels created at `times_ms` (any order); `None` with
/// fewer than two.
fn secs_per_label(times_ms: &[i64]) -> Option<f64> {
    let (lo, hi) = (times_ms.iter().min()?, times_ms.iter().max()?);
    (times_ms.len() >= 2).then(|| (hi - lo) as f64 / 1000.0 / (times_ms.len() - 1) as f64)
}

fn progress_json(s: &Shared) -> Value {
    let counts = s.queue.lock().map(|q| q.counts()).unwrap_or_default();
    let (made, human) = s
        .outbox
        .lock()
        .ok()
        .and_then(|o| Some((o.made_count().ok()?, o.count_kind("human").ok()?)))
        .unwrap_or((0, 0));
    let predictor: Value = std::fs::read_to_string(&s.predictor_status)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(Value::Null);
    // Whether the agent waits for the person, and the person's own pace: the mean interval
    // between their newest labels (at most PACE_WINDOW), and the time the budget left takes at it.
    let pace = rlhps_shared::dir::read_agent_pace(&s.run_dir);
    let waiting = pace.as_ref().is_some_and(|p| p.waiting);
    let times = s
        .outbox
        .lock()
        .ok()
        .and_then(|o| o.recent_times_ms("human", PACE_WINDOW).ok())
        .unwrap_or_default();
    let secs_per_label = secs_per_label(&times);
    // Labels per person (their teacher records, `human:<name>`) and their agreement on pairs
    // shown again.
    let (people, agreement) = s
        .outbox
        .lock()
        .ok()
        .map(|o| {
            let people: serde_json::Map<String, Value> = o
                .teachers()
                .unwrap_or_default()
                .into_iter()
                .filter(|(t, _)| t == HUMAN_TEACHER || t.starts_with(PERSON_PREFIX))
                .map(|(t, n)| (t, json!(n)))
                .collect();
            let agreement = o
                .answers_of("human")
                .ok()
                .and_then(rlhps_shared::agreement::of);
            (people, agreement)
        })
        .unwrap_or_default();
    let eta_secs = secs_per_label.map(|t| t * s.total_labels.saturating_sub(made) as f64);
    json!({
        "labels": made,
        "human_labels": human,
        "agent_waiting": waiting,
        "due": pace.as_ref().map(|p| p.due),
        "secs_per_label": secs_per_label,
        "eta_secs": eta_secs,
        "people": people,
        "agreement": agreement,
        "budget": s.total_labels,
        "agent_step": s.agent_step.lock().map(|v| *v).unwrap_or(0),
        "total_timesteps": s.total_timesteps,
        "val_accuracy": predictor["val_accuracy"],
        "weights_version": predictor["weights_version"],
        "skipped_across_reset": s.skipped_across_reset.load(std::sync::atomic::Ordering::Relaxed),
        "ready": counts.ready,
        "open": counts.open,
        "rendering": counts.rendering,
    })
}

async fn progress(State(s): State<Arc<Shared>>, Query(q): Query<SessionQuery>) -> Response {
    if let Ok(session) = check_session(q.session.as_deref())
        && let Ok(mut queue) = s.queue.lock()
    {
        queue.touch(&session, Instant::now());
    }
    axum::Json(progress_json(&s)).into_response()
}

async fn pair(
    State(s): State<Arc<Shared>>,
    Query(q): Query<SessionQuery>,
) -> Result<Response, Refusal> {
    let session = check_session(q.session.as_deref())?;
    let now = Instant::now();
    let shown = {
        let mut queue = s.queue.lock().map_err(internal)?;
        queue.expire_sessions(now, SESSION_TIMEOUT);
        queue.open_for(&session, now).map(|p| {
            let clip = |c: &super::queue::Clip| {
                json!({
                    "frames": c.frames,
                    "fps": c.fps,
                    "steps": c.len,
                    "seconds": c.len as f64 * s.dt,
                })
            };
            json!({
                "id": p.id.to_string(),
                "left": clip(&p.left),
                "right": clip(&p.right),
            })
        })
    };
    let (w, h) = s.size;
    Ok(axum::Json(json!({
        "pair": shown,
        "width": w,
        "height": h,
        "robot": s.robot.name(),
        "progress": progress_json(&s),
    }))
    .into_response())
}

fn parse_pair_id(id: &str) -> Result<u64, Refusal> {
    id.parse().map_err(|_| {
        Refusal(
            StatusCode::BAD_REQUEST,
            format!(
                "pair id '{}' is not a pair id",
                id.chars().take(40).collect::<String>()
            ),
        )
    })
}

async fn clip(
    State(s): State<Arc<Shared>>,
    Path((id, side)): Path<(String, String)>,
) -> Result<Response, Refusal> {
    let id = parse_pair_id(&id)?;
    let jpeg = {
        let queue = s.queue.lock().map_err(internal)?;
        let p = queue.get(id).ok_or(QueueError::Unknown(id))?;
        match side.as_str() {
            "left" => p.left.jpeg.clone(),
            "right" => p.right.jpeg.clone(),
            _ => {
                return Err(Refusal(
                    StatusCode::NOT_FOUND,
                    "a clip is 'left' or 'right'".into(),
                ));
            }
        }
    };
    Ok((
        [
            (header::CONTENT_TYPE, "image/jpeg"),
            (header::CACHE_CONTROL, "private, max-age=3600"),
        ],
        Body::from(Bytes::from((*jpeg).clone())),
    )
        .into_response())
}

/// Reads a JSON object body: the right content type, at most [`BODY_LIMIT`] bytes.
async fn json_body(
    headers: &HeaderMap,
    body: Body,
) -> Result<serde_json::Map<String, Value>, Refusal> {
    let ct = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    if ct.split(';').next().map(str::trim) != Some("application/json") {
        return Err(Refusal(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            format!(
                "send the answer as application/json, not '{}'",
                ct.chars().take(60).collect::<String>()
            ),
        ));
    }
    let bytes = axum::body::to_bytes(body, BODY_LIMIT).await.map_err(|_| {
        Refusal(
            StatusCode::PAYLOAD_TOO_LARGE,
            format!("the request body is over {BODY_LIMIT} bytes"),
        )
    })?;
    match serde_json::from_slice::<Value>(&bytes) {
        Ok(Value::Object(m)) => Ok(m),
        _ => Err(Refusal(
            StatusCode::BAD_REQUEST,
            "the body must be a JSON object like {\"session\": ..., \"pair\": ..., \"z\": 0.8}"
                .into(),
        )),
    }
}

fn field_str<'a>(m: &'a serde_json::Map<String, Value>, key: &str) -> Option<&'a str> {
    m.get(key).and_then(Value::as_str)
}

/// Reads a JSON body that names a session and a pair (answer, skip): the body's fields, the
/// checked session and the pair id.
async fn session_and_pair(
    headers: &HeaderMap,
    body: Body,
) -> Result<(serde_json::Map<String, Value>, String, u64), Refusal> {
    let m = json_body(headers, body).await?;
    let session = check_session(field_str(&m, "session"))?;
    let id = parse_pair_id(field_str(&m, "pair").unwrap_or(""))?;
    Ok((m, session, id))
}

async fn answer(
    State(s): State<Arc<Shared>>,
    headers: HeaderMap,
    body: Body,
) -> Result<Response, Refusal> {
    let (m, session, id) = session_and_pair(&headers, body).await?;
    let z = match m.get("z").and_then(Value::as_f64) {
        Some(z) if z.is_finite() && (0.0..=1.0).contains(&z) => z,
        Some(z) => {
            return Err(Refusal(
                StatusCode::BAD_REQUEST,
                format!(
                    "z = {z} is outside [0, 1] (1 = left preferred, 0.5 = no difference, 0 = right preferred)"
                ),
            ));
        }
        None => {
            return Err(Refusal(
                StatusCode::BAD_REQUEST,
                "z must be a number in [0, 1]".into(),
            ));
        }
    };
    let teacher = person_teacher(m.get("name"))?;
    let s2 = Arc::clone(&s);
    let saved = tokio::task::spawn_blocking(move || commit(&s2, id, &session, z, &teacher))
        .await
        .map_err(internal)??;
    Ok(axum::Json(
        json!({ "saved": true, "label": saved.to_string(), "z": z, "progress": progress_json(&s) }),
    )
    .into_response())
}

/// What a label of the person named `name` records as its teacher: `human:<name>`, or `human`
/// when the page sends no name. A name is 1 to 40 ASCII letters, digits, spaces, '.', '-' or '_';
/// a space is kept as '_' (the wire's teacher field holds printable ASCII without spaces).
fn person_teacher(name: Option<&Value>) -> Result<String, Refusal> {
    let bad = || {
        Refusal(
            StatusCode::BAD_REQUEST,
            "your name must be 1 to 40 ASCII letters, digits, spaces, '.', '-' or '_' (it is \
             kept with each of your labels, spaces as '_')"
                .into(),
        )
    };
    match name {
        None | Some(Value::Null) => Ok(HUMAN_TEACHER.to_string()),
        Some(Value::String(n)) => {
            let n = n.trim();
            let fits = (1..=40).contains(&n.len())
                && n.chars()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, ' ' | '.' | '-' | '_'));
            let teacher = format!("{PERSON_PREFIX}{}", n.replace(' ', "_"));
            if fits && wire::teacher_field(&teacher).is_some() {
                Ok(teacher)
            } else {
                Err(bad())
            }
        }
        Some(_) => Err(bad()),
    }
}

/// Claims the pair, commits the label to the outbox (durable: SQLite `synchronous = FULL`),
/// then releases the claim; the page hears "saved" only after the commit. A share of saved
/// pairs (`repeat_share`) comes back as a new pair, to score the agreement of two answers.
fn commit(s: &Shared, id: u64, session: &str, z: f64, teacher: &str) -> Result<u64, Refusal> {
    let pair = s.queue.lock().map_err(internal)?.claim(id, session)?;
    let result = (|| {
        let mut outbox = s.outbox.lock().map_err(internal)?;
        let made = outbox.made_count().map_err(internal)?;
        if made >= s.total_labels {
            return Err(Refusal(
                StatusCode::CONFLICT,
                format!(
                    "the label budget of {} is used up: thank you",
                    s.total_labels
                ),
            ));
        }
        // The clips' own sizes (the pool took only segments of the run's dims).
        let steps = pair.left.len.max(1);
        let (obs_dim, act_dim) = (pair.left.obs.len() / steps, pair.left.act.len() / steps);
        let mut payload = Vec::with_capacity(2 * pair.left.len * (obs_dim + act_dim));
        payload.extend_from_slice(&pair.left.obs);
        payload.extend_from_slice(&pair.left.act);
        payload.extend_from_slice(&pair.right.obs);
        payload.extend_from_slice(&pair.right.act);
        let p = Pending {
            header: PreferenceHeader {
                magic: MAGIC,
                version: WIRE_VERSION,
                label_id: pair.id,
                left_segment_id: pair.left.segment_id,
                right_segment_id: pair.right.segment_id,
                created_unix_ms: rlhps_shared::files::unix_ms(),
                z: z as f32,
                kind: LabelerKind::Human.id(),
                robot: wire::robot_id(s.robot),
                len: pair.left.len as u32,
                obs_dim: obs_dim as u32,
                act_dim: act_dim as u32,
                teacher: wire::teacher_field(teacher).unwrap_or([0; wire::TEACHER_LEN]),
            },
            payload,
        };
        outbox
            .add(
                &p,
                "human",
                pair.left.true_return,
                pair.right.true_return,
                None,
            )
            .map_err(internal)
    })();
    if let Ok(mut q) = s.queue.lock() {
        q.finish(id, session, result.is_ok());
        if result.is_ok()
            && pair.repeat_of.is_none()
            && rand::rng().random::<f64>() < s.repeat_share
        {
            let now = Instant::now();
            q.push_repeat(super::queue::Pair {
                id: rand::rng().random(),
                repeat_of: Some(id),
                answered_by: Some(session.to_string()),
                offered_at: now,
                ready_at: now,
                ..pair.clone()
            });
        }
    }
    result?;
    info!(
        pair = id,
        z,
        repeat_of = pair.repeat_of,
        "human label saved"
    );
    Ok(id)
}

async fn skip(
    State(s): State<Arc<Shared>>,
    headers: HeaderMap,
    body: Body,
) -> Result<Response, Refusal> {
    let (_, session, id) = session_and_pair(&headers, body).await?;
    s.queue.lock().map_err(internal)?.skip(id, &session)?;
    Ok(axum::Json(json!({ "skipped": true })).into_response())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_persons_pace_is_the_mean_interval_of_their_newest_labels() {
        assert_eq!(secs_per_label(&[]), None);
        assert_eq!(secs_per_label(&[5_000]), None);
        // Any order: 4 labels over 3 s.
        assert_eq!(secs_per_label(&[4_000, 1_000, 3_000, 2_000]), Some(1.0));
        assert_eq!(secs_per_label(&[10_000, 4_000]), Some(6.0));
    }

    #[test]
    fn host_names_are_the_runs_own() {
        let n = HostNames::new(
            "127.0.0.1".parse().unwrap(),
            8751,
            &["Labels.Lab.org".into()],
        );
        for ok in [
            "127.0.0.1:8751",
            "localhost:8751",
            "LOCALHOST:8751",
            "[::1]:8751",
            "labels.lab.org",
            "labels.lab.org:443",
        ] {
            assert!(n.allows(ok), "{ok}");
        }
        for bad in [
            "evil.example",
            "evil.example:8751",
            "127.0.0.1",
            "127.0.0.1:8750",
            "10.0.0.1:8751",
            "127.0.0.1:8751.evil",
            "[::1]8751",
            "::1:8751",
            "",
        ] {
            assert!(!n.allows(bad), "{bad}");
        }
        assert!(n.allows_origin("http://127.0.0.1:8751"));
        assert!(n.allows_origin("https://labels.lab.org"));
        for bad in [
            "http://evil.example",
            "null",
            "http://127.0.0.1:8750",
            "file://",
        ] {
            assert!(!n.allows_origin(bad), "{bad}");
        }
        let any = HostNames::new("0.0.0.0".parse().unwrap(), 8750, &[]);
        assert!(any.allows("192.168.1.7:8750") && any.allows("[fe80::1]:8750"));
        assert!(!any.allows("evil.example:8750") && !any.allows("192.168.1.7:80"));
    }
}
