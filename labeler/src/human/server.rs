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
//! changes nothing. With a token, every request needs it (header `Authorization: Bearer T`,
//! cookie `rlhps_token=T` or query `token=T`), compared in constant time, else 401.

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
use serde::Deserialize;
use serde_json::{Value, json};
use subtle::ConstantTimeEq;
use tracing::{info, warn};

use rlhps_shared::wire::{self, LabelerKind, MAGIC, PreferenceHeader, WIRE_VERSION};

use super::queue::{PairQueue, QueueError, SESSION_TIMEOUT};
use crate::outbox::{Outbox, Pending};

/// Largest request body accepted (an answer is ~100 bytes).
pub const BODY_LIMIT: usize = 1024;
/// Token cookie name.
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
    /// Seconds of robot time per environment step (Gymnasium's dt).
    pub dt: f64,
    /// Frame width and height.
    pub size: (usize, usize),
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

/// Constant-time comparison of a presented token with the required one.
pub fn token_matches(presented: &str, required: &str) -> bool {
    // Equal lengths are compared in constant time; a length mismatch answers at once, which
    // tells only the length.
    presented.len() == required.len() && bool::from(presented.as_bytes().ct_eq(required.as_bytes()))
}

fn presented_token(req: &Request) -> Option<String> {
    let h = req.headers();
    if let Some(v) = h.get(header::AUTHORIZATION).and_then(|v| v.to_str().ok())
        && let Some(t) = v.strip_prefix("Bearer ")
    {
        return Some(t.trim().to_string());
    }
    for c in h
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
    {
        for part in c.split(';') {
            if let Some(t) = part.trim().strip_prefix(&format!("{COOKIE}=")) {
                return Some(t.to_string());
            }
        }
    }
    req.uri().query().and_then(|q| {
        q.split('&')
            .find_map(|kv| kv.strip_prefix("token="))
            .map(str::to_string)
    })
}

async fn auth(State(s): State<Arc<Shared>>, req: Request, next: Next) -> Response {
    let Some(required) = &s.token else {
        return next.run(req).await;
    };
    match presented_token(&req) {
        Some(t) if token_matches(&t, required) => {
            let from_query = req.uri().path() == "/"
                && req
                    .uri()
                    .query()
                    .is_some_and(|q| q.split('&').any(|kv| kv.starts_with("token=")));
            let mut resp = next.run(req).await;
            if from_query
                && let Ok(v) =
                    HeaderValue::from_str(&format!("{COOKIE}={t}; HttpOnly; SameSite=Strict; Path=/"))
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
    json!({
        "labels": made,
        "human_labels": human,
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
    let s2 = Arc::clone(&s);
    let saved = tokio::task::spawn_blocking(move || commit(&s2, id, &session, z))
        .await
        .map_err(internal)??;
    Ok(axum::Json(
        json!({ "saved": true, "label": saved.to_string(), "z": z, "progress": progress_json(&s) }),
    )
    .into_response())
}

/// Claims the pair, commits the label to the outbox (durable: SQLite `synchronous = FULL`),
/// then releases the claim; the page hears "saved" only after the commit.
fn commit(s: &Shared, id: u64, session: &str, z: f64) -> Result<u64, Refusal> {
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
        let (obs_dim, act_dim, _) = s.robot.dims();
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
                teacher: wire::teacher_field(super::HUMAN_TEACHER)
                    .unwrap_or([0; wire::TEACHER_LEN]),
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
    }
    result?;
    info!(pair = id, z, "human label saved");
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
