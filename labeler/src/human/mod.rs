//! The `human` labeler kind: a person answers in the browser, on a page this process serves.
//!
//! # Layout
//! - [`guard`]: who may call the page (the run's host names, the token).
//! - [`queue`]: the pairs rendered ahead, open on pages, answered or skipped.
//! - [`render`]: the render thread (MuJoCo offscreen, `rlhps_render`).
//! - [`server`]: the HTTP server (axum on a tokio thread), the page and the answer path.
//!
//! The labeler loop offers pairs ([`HumanLabeler::offer`]) whenever fewer than `ready_ahead`
//! are rendered and the budget allows, independent of the label schedule: the person may answer
//! faster than the schedule, up to the budget, and the agent never waits for the person. An
//! answer is committed to the outbox by the HTTP handler before the page hears "saved"; the
//! loop's resend path then delivers it to the predictor, at least once, like every other label.

pub mod guard;
pub mod queue;
pub mod render;
pub mod server;

use std::net::{IpAddr, SocketAddr, TcpListener};
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Instant;

use anyhow::Context as _;
use rand::{Rng, TryRngCore as _};
use tracing::{info, warn};

use rlhps_render::RenderSize;
use rlhps_shared::config::{DEFAULT_HUMAN_PORT, RunConfig};

use crate::error::misconfigured;
use crate::outbox::Outbox;
use crate::status::{LoopFigures, PageFigures, TeacherFigures};
use crate::teacher::{Context, Pair, PoolSegment, Teacher, Verdict};
use queue::{Clip, PairQueue, QueueCounts};

/// The teacher every label of a person records.
pub const HUMAN_TEACHER: &str = "human";
/// A named person's labels record `human:<name>` (the page asks for the name once).
pub const PERSON_PREFIX: &str = "human:";
use render::{ReadyTimes, RenderJob, RenderThread};
use rlhps_shared::wire::LabelerKind;
use server::Shared;

/// A segment as offered to the person: what the outbox needs and the qpos to draw.
pub struct HumanSegment {
    /// Segment id.
    pub id: u64,
    /// True return (kept in the outbox for the scaled oracle's history; never shown).
    pub true_return: f64,
    /// Steps.
    pub len: usize,
    /// Observations.
    pub obs: Vec<f32>,
    /// Actions.
    pub act: Vec<f32>,
    /// `[len, nq]`.
    pub qpos: Vec<f32>,
    /// When it arrived.
    pub arrived: Instant,
}

/// The running human labeler: render thread, HTTP server, shared state.
pub struct HumanLabeler {
    shared: Arc<Shared>,
    render: RenderThread,
    ready_ahead: usize,
    url: String,
    ready_times: ReadyTimes,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    http: Option<JoinHandle<()>>,
}

impl HumanLabeler {
    /// Starts the renderer and the server for the run in `run_dir`, its outbox at `outbox_path`;
    /// the person gives at most `limit` labels (the budget, or the base's part of it under the
    /// estimator). Every failure here is a misconfiguration (the error says what to change) and
    /// stops the labeler for good.
    pub fn start(
        run_dir: &Path,
        config: &RunConfig,
        outbox_path: &Path,
        limit: u64,
    ) -> anyhow::Result<Self> {
        let h = &config.labeler.human;
        let ip: IpAddr = h.bind.parse().map_err(|_| {
            misconfigured(format!(
                "labeler.human.bind = '{}' is not an IP address: use 127.0.0.1 (this machine only) or an address of this machine",
                h.bind
            ))
        })?;
        let token = match h.token.as_str() {
            NO_TOKEN if !ip.is_loopback() => {
                return Err(misconfigured(format!(
                    "labeler.human.token = \"none\" is allowed only on loopback, and bind = {ip} is reachable from other machines: drop token = \"none\" (the run gets a random token, in the printed URL), or bind 127.0.0.1"
                )));
            }
            NO_TOKEN => None,
            "" => Some(run_token(run_dir)?),
            t if t.len() < 8
                || !t
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_') =>
            {
                return Err(misconfigured(
                    "labeler.human.token must be at least 8 letters, digits, '-' or '_' (or \"\" for a random one, \"none\" for none on loopback)",
                ));
            }
            t => Some(t.to_string()),
        };
        if let Some(bad) = h
            .public_names
            .iter()
            .find(|n| guard::split_authority(n).is_none())
        {
            return Err(misconfigured(format!(
                "labeler.human.public_names: '{bad}' is not a host name or host:port"
            )));
        }
        if h.ready_ahead == 0 {
            return Err(misconfigured(
                "labeler.human.ready_ahead must be at least 1",
            ));
        }
        let listener = listen(ip, h.port)?;
        listener
            .set_nonblocking(true)
            .context("making the listener non-blocking")?;
        let addr = listener.local_addr()?;

        let queue = Arc::new(Mutex::new(PairQueue::new()));
        let ready_times: ReadyTimes = Arc::default();
        let size = RenderSize {
            width: h.width,
            height: h.height,
        };
        let spec = config.robot_spec().map_err(misconfigured)?;
        let render =
            RenderThread::start(config.env, spec, size, queue.clone(), ready_times.clone())
                .map_err(misconfigured)?;
        let shared = Arc::new(Shared {
            queue,
            outbox: Mutex::new(Outbox::open(outbox_path)?),
            token: token.clone(),
            names: guard::HostNames::new(ip, addr.port(), &h.public_names),
            robot: config.env,
            total_labels: limit,
            total_timesteps: config.agent.total_timesteps,
            agent_step: Mutex::new(0),
            skipped_across_reset: Default::default(),
            predictor_status: run_dir.join(rlhps_shared::dir::PREDICTOR_STATUS),
            run_dir: run_dir.to_path_buf(),
            dt: render.dt,
            size: (h.width, h.height),
            repeat_share: h.repeat_share,
        });
        let host = if ip.is_unspecified() {
            "127.0.0.1".to_string()
        } else {
            match ip {
                IpAddr::V6(v6) => format!("[{v6}]"),
                IpAddr::V4(v4) => v4.to_string(),
            }
        };
        let page = format!("http://{host}:{}/", addr.port());
        let url = match &token {
            Some(t) => format!("{page}?token={t}"),
            None => page.clone(),
        };

        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let app = server::app(shared.clone());
        let http = std::thread::Builder::new()
            .name("human-http".into())
            .spawn(move || {
                let rt = match tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                {
                    Ok(rt) => rt,
                    Err(e) => {
                        warn!("starting the page's runtime: {e}");
                        return;
                    }
                };
                rt.block_on(async move {
                    let listener = match tokio::net::TcpListener::from_std(listener) {
                        Ok(l) => l,
                        Err(e) => {
                            warn!("listening: {e}");
                            return;
                        }
                    };
                    let served = axum::serve(listener, app)
                        .with_graceful_shutdown(async {
                            let _ = rx.await;
                        })
                        .await;
                    if let Err(e) = served {
                        warn!("the labeling page stopped: {e}");
                    }
                });
            })?;
        // The token stays out of the log: the URL with it is in labeler-status.json (private).
        info!(
            %page,
            token = if token.is_some() { "required (the URL deploy/rlhps run and status print carry it)" } else { "none" },
            "labeling page ready"
        );
        Ok(Self {
            shared,
            render,
            ready_ahead: h.ready_ahead,
            url,
            ready_times,
            shutdown: Some(tx),
            http: Some(http),
        })
    }

    /// The page's address (with the token, if any: for the status file, never for the log).
    pub fn url(&self) -> &str {
        &self.url
    }

    /// Ready, open and rendering pairs.
    pub fn counts(&self) -> QueueCounts {
        self.shared
            .queue
            .lock()
            .map(|q| q.counts())
            .unwrap_or_default()
    }

    /// (arrival to ready, hand-over to ready) in ms of every pair rendered so far.
    pub fn ready_times(&self) -> Vec<(f64, f64)> {
        self.ready_times
            .lock()
            .map(|t| t.clone())
            .unwrap_or_default()
    }

    /// Pairs to offer now: up to `ready_ahead` rendered or rendering, and no more than the
    /// budget left after `made` labels and the pairs already out.
    pub fn wants(&self, made: u64) -> usize {
        let c = self.counts();
        let out = c.ready + c.rendering + c.open;
        let budget_left = self.shared.total_labels.saturating_sub(made) as usize;
        self.ready_ahead
            .saturating_sub(c.ready + c.rendering)
            .min(budget_left.saturating_sub(out))
    }

    /// Newest agent timestep and the segments skipped across a reset, for the page.
    pub fn set_loop_status(&self, agent_step: u64, skipped_across_reset: u64) {
        if let Ok(mut s) = self.shared.agent_step.lock() {
            *s = agent_step;
        }
        self.shared
            .skipped_across_reset
            .store(skipped_across_reset, std::sync::atomic::Ordering::Relaxed);
    }

    /// Offers a pair (both inside one episode, of equal length) for rendering and showing.
    pub fn offer(&self, left: HumanSegment, right: HumanSegment) {
        let offered_at = left.arrived.max(right.arrived);
        let clip = |s: HumanSegment| {
            (
                Clip {
                    segment_id: s.id,
                    true_return: s.true_return,
                    len: s.len,
                    obs: s.obs,
                    act: s.act,
                    jpeg: Arc::default(),
                    frames: 0,
                    fps: 0.0,
                },
                s.qpos,
            )
        };
        let job = RenderJob {
            id: rand::rng().random(),
            left: clip(left),
            right: clip(right),
            offered_at,
            submitted_at: Instant::now(),
        };
        if let Ok(mut q) = self.shared.queue.lock() {
            q.rendering_started();
        }
        if !self.render.submit(job) {
            warn!("the render thread is gone; the pair is dropped");
            if let Ok(mut q) = self.shared.queue.lock() {
                q.rendering_failed();
            }
        }
    }
}

/// `[labeler.human] token` that turns the token off (loopback only).
const NO_TOKEN: &str = "none";
/// The run's random token, kept here (mode 0600) so a restarted or swapped-in labeler keeps
/// the person's page working.
const TOKEN_FILE: &str = "human-token";
/// Ports tried upward from the default when `[labeler.human] port` is unset.
const PORT_TRIES: u16 = 20;

/// The run's random token: the one in `RUN/human-token`, else 128 bits from the OS RNG as hex,
/// written there first.
fn run_token(run_dir: &Path) -> anyhow::Result<String> {
    let path = run_dir.join(TOKEN_FILE);
    if let Ok(t) = std::fs::read_to_string(&path) {
        let t = t.trim();
        if t.len() == 32 && t.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Ok(t.to_string());
        }
    }
    let mut bytes = [0u8; 16];
    rand::rngs::OsRng
        .try_fill_bytes(&mut bytes)
        .context("reading the OS random number generator")?;
    let token: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
    let tmp = path.with_extension("tmp");
    let _ = std::fs::remove_file(&tmp);
    {
        use std::io::Write as _;
        use std::os::unix::fs::OpenOptionsExt as _;
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(&tmp)
            .with_context(|| format!("writing {}", tmp.display()))?;
        f.write_all(token.as_bytes())?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, &path).with_context(|| format!("writing {}", path.display()))?;
    Ok(token)
}

/// The page's listener: exactly `port` when set (0: any free one), else the default port or
/// the next free one above it.
fn listen(ip: IpAddr, port: Option<u16>) -> anyhow::Result<TcpListener> {
    let Some(port) = port else {
        let first = DEFAULT_HUMAN_PORT;
        let last = first + (PORT_TRIES - 1);
        for p in first..=last {
            match TcpListener::bind(SocketAddr::new(ip, p)) {
                Ok(l) => {
                    if p != first {
                        info!("port {first} is taken: the labeling page listens on {p}");
                    }
                    return Ok(l);
                }
                Err(e) if e.kind() == std::io::ErrorKind::AddrInUse => continue,
                Err(e) => {
                    return Err(misconfigured(format!(
                        "cannot listen on {ip}:{p}: {e} (set labeler.human.port to a free port, or 0 for any)"
                    )));
                }
            }
        }
        return Err(misconfigured(format!(
            "cannot listen on {ip}: ports {first} to {last} are all in use (set labeler.human.port to a free port, or 0 for any)"
        )));
    };
    TcpListener::bind(SocketAddr::new(ip, port)).map_err(|e| {
        misconfigured(format!(
            "cannot listen on {ip}:{port}: {e} (labeler.human.port = {port} is set: free it, set another port, 0 for any, or leave it unset to take the next free one above {DEFAULT_HUMAN_PORT})"
        ))
    })
}

fn human_segment(s: &PoolSegment) -> HumanSegment {
    HumanSegment {
        id: s.id,
        true_return: s.true_return,
        len: s.len,
        obs: s.obs.clone(),
        act: s.act.clone(),
        qpos: s.qpos.clone(),
        arrived: s.arrived,
    }
}

/// Median and 99th percentile (nearest rank) of `v`; zeros when empty.
fn median_p99(mut v: Vec<f64>) -> [f64; 2] {
    if v.is_empty() {
        return [0.0, 0.0];
    }
    v.sort_by(f64::total_cmp);
    let rank = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    [rank(0.5), rank(0.99)]
}

/// The person as a [`Teacher`]: pairs go to the page ahead of the label schedule, up to the
/// budget; the server commits the answers to the outbox, whence the loop's resend delivers them.
impl Teacher for HumanLabeler {
    fn kind(&self) -> LabelerKind {
        LabelerKind::Human
    }

    fn answer(&mut self, pair: Pair<'_>, _ctx: &Context<'_>) -> anyhow::Result<Verdict> {
        if !(pair.left.in_one_episode && pair.right.in_one_episode) {
            return Ok(Verdict::Skip);
        }
        self.offer(human_segment(pair.left), human_segment(pair.right));
        Ok(Verdict::Offered)
    }

    fn wanted(&self, _scheduled: u64, ctx: &Context<'_>) -> u64 {
        self.wants(ctx.labels_made) as u64
    }

    fn accepts(&self, segment: &PoolSegment) -> bool {
        segment.in_one_episode
    }

    fn teacher_name(&self) -> &str {
        HUMAN_TEACHER
    }

    fn keeps_qpos(&self) -> bool {
        true
    }

    fn person_answers(&self, _ctx: &Context<'_>) -> bool {
        true
    }

    fn figures(&self, known: LoopFigures) -> TeacherFigures {
        self.set_loop_status(known.agent_step, known.skipped_across_reset);
        let times = self.ready_times();
        TeacherFigures {
            teacher_skipped: None,
            page: Some(PageFigures {
                url: self.url.clone(),
                ready_pairs: self.counts().ready,
                rendered_pairs: times.len(),
                arrival_to_ready_ms: median_p99(times.iter().map(|t| t.0).collect()),
                render_ms: median_p99(times.iter().map(|t| t.1).collect()),
                agreement: self
                    .shared
                    .outbox
                    .lock()
                    .ok()
                    .and_then(|o| o.answers_of("human").ok())
                    .and_then(rlhps_shared::agreement::of),
            }),
        }
    }
}

impl Drop for HumanLabeler {
    fn drop(&mut self) {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        // Graceful: requests in flight finish. A browser's idle keep-alive connection must not
        // hold the labeler up, so wait at most a few seconds, then leave the thread to exit
        // with the process.
        if let Some(h) = self.http.take() {
            let deadline = Instant::now() + std::time::Duration::from_secs(3);
            while !h.is_finished() && Instant::now() < deadline {
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            if h.is_finished() {
                let _ = h.join();
            }
        }
    }
}
