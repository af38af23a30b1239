//! The render thread: pairs offered by the labeler loop are drawn with MuJoCo (two clips each)
//! and join the [`PairQueue`] ready to show. `MjRenderer` is not `Send`, so the renderer is
//! built on this thread and never leaves it; a renderer that cannot start is reported back to
//! [`RenderThread::start`], which fails, so a misconfigured labeler stops at once.

use std::sync::mpsc::{Receiver, Sender, SyncSender, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Instant;

use tracing::{info, warn};

use rlhps_render::{ClipRenderer, RenderSize};
use rlhps_shared::envs::Robot;

use super::queue::{Clip, Pair, PairQueue};

/// A pair to draw: both clips with their qpos `[len, nq]`.
pub struct RenderJob {
    /// The pair's id.
    pub id: u64,
    /// Left clip (no strip yet) and its qpos.
    pub left: (Clip, Vec<f32>),
    /// Right clip and its qpos.
    pub right: (Clip, Vec<f32>),
    /// When the newer of its two segments arrived.
    pub offered_at: Instant,
    /// When it was handed to the render thread.
    pub submitted_at: Instant,
}

/// Per pair rendered: milliseconds from the arrival of its newer segment to both clips ready,
/// and from its hand-over to the render thread to both clips ready (for measuring).
pub type ReadyTimes = Arc<Mutex<Vec<(f64, f64)>>>;

/// The render thread's handle; dropping it ends the thread after the job in hand.
pub struct RenderThread {
    jobs: Option<Sender<RenderJob>>,
    handle: Option<JoinHandle<()>>,
    /// Seconds of robot time per environment step, from the loaded model.
    pub dt: f64,
}

impl RenderThread {
    /// Starts the thread and waits until its renderer is built (or has failed to start).
    pub fn start(
        robot: Robot,
        spec: rlhps_shared::envs::RobotSpec,
        size: RenderSize,
        queue: Arc<Mutex<PairQueue>>,
        ready_times: ReadyTimes,
    ) -> anyhow::Result<Self> {
        let (jobs, rx) = std::sync::mpsc::channel::<RenderJob>();
        let (started, started_rx): (SyncSender<Result<f64, String>>, _) = sync_channel(1);
        let handle = std::thread::Builder::new()
            .name("human-render".into())
            .spawn(move || {
                let mut renderer = match ClipRenderer::with_spec(robot, &spec, size) {
                    Ok(r) => {
                        let _ = started.send(Ok(r.dt()));
                        r
                    }
                    Err(e) => {
                        let _ = started.send(Err(e.to_string()));
                        return;
                    }
                };
                render_loop(&mut renderer, &rx, &queue, &ready_times);
            })?;
        match started_rx.recv() {
            Ok(Ok(dt)) => Ok(Self {
                jobs: Some(jobs),
                handle: Some(handle),
                dt,
            }),
            Ok(Err(e)) => {
                let _ = handle.join();
                anyhow::bail!("{e}")
            }
            Err(_) => {
                let _ = handle.join();
                anyhow::bail!("the render thread died while starting the renderer")
            }
        }
    }

    /// Hands a pair to the thread; false if the thread is gone.
    pub fn submit(&self, job: RenderJob) -> bool {
        self.jobs.as_ref().is_some_and(|j| j.send(job).is_ok())
    }
}

impl Drop for RenderThread {
    fn drop(&mut self) {
        self.jobs = None;
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn render_loop(
    renderer: &mut ClipRenderer,
    rx: &Receiver<RenderJob>,
    queue: &Mutex<PairQueue>,
    ready_times: &Mutex<Vec<(f64, f64)>>,
) {
    info!(robot = renderer.robot().name(), "render thread started");
    while let Ok(job) = rx.recv() {
        let started = Instant::now();
        let mut clips = Vec::with_capacity(2);
        for (mut clip, qpos) in [job.left, job.right] {
            match renderer.render_clip(&qpos) {
                Ok(strip) => {
                    clip.jpeg = Arc::new(strip.jpeg);
                    clip.frames = strip.frames;
                    clip.fps = strip.fps;
                    clips.push(clip);
                }
                Err(e) => warn!(segment = clip.segment_id, "rendering a clip: {e}"),
            }
        }
        let Ok(mut q) = queue.lock() else { return };
        if clips.len() != 2 {
            q.rendering_failed();
            continue;
        }
        let right = clips.pop();
        let left = clips.pop();
        let (Some(left), Some(right)) = (left, right) else {
            q.rendering_failed();
            continue;
        };
        let now = Instant::now();
        q.push_ready(Pair {
            id: job.id,
            left,
            right,
            offered_at: job.offered_at,
            ready_at: now,
            repeat_of: None,
            answered_by: None,
        });
        drop(q);
        if let Ok(mut t) = ready_times.lock() {
            t.push((
                now.duration_since(job.offered_at).as_secs_f64() * 1e3,
                now.duration_since(job.submitted_at).as_secs_f64() * 1e3,
            ));
        }
        tracing::debug!(
            pair = job.id,
            ms = started.elapsed().as_secs_f64() * 1e3,
            "pair rendered"
        );
    }
}
