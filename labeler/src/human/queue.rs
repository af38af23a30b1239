//! The pairs a person is shown: rendered ahead, handed one at a time to each open page (a page is
//! a session id kept in the tab's `sessionStorage`, so a reload keeps its pair and a second tab
//! gets another), answered once, or skipped back to the end of the queue.
//!
//! ```text
//!  offered --render--> ready --page asks--> open(session) --answer--> committing --> answered
//!                        ^                       |   (refused while committing or answered)
//!                        +------ skip / page gone for SESSION_TIMEOUT ------+
//! ```
//!
//! Pure state, no I/O: the server holds it in a mutex and commits answers to the outbox between
//! [`PairQueue::claim`] and [`PairQueue::finish`].

use std::collections::{HashMap, VecDeque};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A page that has not asked for anything this long gives its open pair back.
pub const SESSION_TIMEOUT: Duration = Duration::from_secs(120);
/// Answered pair ids remembered (to say "already answered" rather than "unknown").
const ANSWERED_MEMORY: usize = 10_000;

/// One side of a pair, as the queue keeps it: what the outbox needs and what the page shows.
#[derive(Debug, Clone)]
pub struct Clip {
    /// The segment's id.
    pub segment_id: u64,
    /// Its true return: kept for the outbox (the scaled oracle's history), never sent to a page.
    pub true_return: f64,
    /// Steps.
    pub len: usize,
    /// Observations `[len, obs_dim]`.
    pub obs: Vec<f32>,
    /// Actions `[len, act_dim]`.
    pub act: Vec<f32>,
    /// The rendered strip (empty until rendered).
    pub jpeg: Arc<Vec<u8>>,
    /// Frames in the strip.
    pub frames: usize,
    /// Frames per second of real time.
    pub fps: f64,
}

/// A pair ready to show.
#[derive(Debug, Clone)]
pub struct Pair {
    /// Random id, also the label id of its answer (so an answer is stored once, by id).
    pub id: u64,
    /// Left clip.
    pub left: Clip,
    /// Right clip.
    pub right: Clip,
    /// When its segments arrived (for the arrival-to-ready measurement).
    pub offered_at: Instant,
    /// When both clips were rendered.
    pub ready_at: Instant,
    /// A pair shown again to measure agreement: the label id of its first answer.
    pub repeat_of: Option<u64>,
    /// The page (session) that gave the first answer: a repeat goes to another page while one
    /// is open.
    pub answered_by: Option<String>,
}

#[derive(Debug)]
enum State {
    Ready,
    Open { session: String },
    Committing,
}

/// Why an answer or skip is refused (each becomes an HTTP 4xx).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum QueueError {
    /// No such pair (never offered, or the labeler restarted).
    #[error("pair {0} is unknown (the labeler may have restarted): load the next pair")]
    Unknown(u64),
    /// Already answered.
    #[error("pair {0} is already answered: each pair takes one answer")]
    Answered(u64),
    /// An answer for it is being saved now.
    #[error("pair {0} is being saved by another request")]
    Busy(u64),
    /// Open on another page.
    #[error("pair {0} is open on another page: answer the pair this page shows")]
    OtherSession(u64),
}

/// Counts for the page and the measurements.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct QueueCounts {
    /// Rendered, not open on any page.
    pub ready: usize,
    /// Open on a page.
    pub open: usize,
    /// Handed to the renderer, not back yet.
    pub rendering: usize,
}

/// The queue (see the module docs).
#[derive(Debug, Default)]
pub struct PairQueue {
    pairs: HashMap<u64, (Pair, State)>,
    /// Ready pair ids, oldest first.
    order: VecDeque<u64>,
    /// session -> (open pair, last seen).
    sessions: HashMap<String, (Option<u64>, Instant)>,
    answered: VecDeque<u64>,
    rendering: usize,
}

impl PairQueue {
    /// An empty queue.
    pub fn new() -> Self {
        Self::default()
    }

    /// Counts of ready, open and rendering pairs.
    pub fn counts(&self) -> QueueCounts {
        QueueCounts {
            ready: self.order.len(),
            open: self
                .pairs
                .values()
                .filter(|(_, s)| !matches!(s, State::Ready))
                .count(),
            rendering: self.rendering,
        }
    }

    /// A pair was handed to the renderer.
    pub fn rendering_started(&mut self) {
        self.rendering += 1;
    }

    /// The renderer gave up on a pair.
    pub fn rendering_failed(&mut self) {
        self.rendering = self.rendering.saturating_sub(1);
    }

    /// A rendered pair joins the end of the queue.
    pub fn push_ready(&mut self, pair: Pair) {
        self.rendering = self.rendering.saturating_sub(1);
        let id = pair.id;
        self.pairs.insert(id, (pair, State::Ready));
        self.order.push_back(id);
    }

    /// An answered pair shown again (see [`Pair::repeat_of`]) joins the end of the queue.
    pub fn push_repeat(&mut self, pair: Pair) {
        let id = pair.id;
        self.pairs.insert(id, (pair, State::Ready));
        self.order.push_back(id);
    }

    /// The first ready pair `session` may open: any but a repeat of its own answer while
    /// another page is open (that one gets it; alone, a person sees it again later).
    fn next_for(&mut self, session: &str) -> Option<u64> {
        let others = self.sessions.keys().any(|k| k != session);
        let pos = self.order.iter().position(|id| {
            self.pairs
                .get(id)
                .is_none_or(|(p, _)| !others || p.answered_by.as_deref() != Some(session))
        })?;
        self.order.remove(pos)
    }

    /// Gives back open pairs of pages not seen for `timeout`.
    pub fn expire_sessions(&mut self, now: Instant, timeout: Duration) {
        let gone: Vec<String> = self
            .sessions
            .iter()
            .filter(|(_, (_, seen))| now.duration_since(*seen) > timeout)
            .map(|(s, _)| s.clone())
            .collect();
        for s in gone {
            if let Some((Some(id), _)) = self.sessions.remove(&s) {
                self.back_to_queue(id);
            }
        }
    }

    fn back_to_queue(&mut self, id: u64) {
        if let Some((_, state)) = self.pairs.get_mut(&id)
            && matches!(state, State::Open { .. })
        {
            *state = State::Ready;
            self.order.push_back(id);
        }
    }

    /// Notes that `session` is alive.
    pub fn touch(&mut self, session: &str, now: Instant) {
        if let Some((_, seen)) = self.sessions.get_mut(session) {
            *seen = now;
        }
    }

    /// The pair open on `session`'s page, or the next ready one, opened for it; `None` when
    /// nothing is ready.
    pub fn open_for(&mut self, session: &str, now: Instant) -> Option<&Pair> {
        let current = self.sessions.get(session).and_then(|(p, _)| *p);
        let still_open = current.is_some_and(|id| {
            matches!(self.pairs.get(&id), Some((_, State::Open { session: s })) if s == session)
        });
        let id = if still_open {
            current
        } else {
            let next = self.next_for(session);
            if let Some(id) = next
                && let Some((_, state)) = self.pairs.get_mut(&id)
            {
                *state = State::Open {
                    session: session.to_string(),
                };
            }
            next
        };
        self.sessions.insert(session.to_string(), (id, now));
        id.and_then(|id| self.pairs.get(&id)).map(|(p, _)| p)
    }

    /// A ready, open or committing pair by id.
    pub fn get(&self, id: u64) -> Option<&Pair> {
        self.pairs.get(&id).map(|(p, _)| p)
    }

    fn check_open(&self, id: u64, session: &str) -> Result<(), QueueError> {
        match self.pairs.get(&id) {
            None if self.answered.contains(&id) => Err(QueueError::Answered(id)),
            None => Err(QueueError::Unknown(id)),
            Some((_, State::Committing)) => Err(QueueError::Busy(id)),
            Some((_, State::Open { session: s })) if s == session => Ok(()),
            Some(_) => Err(QueueError::OtherSession(id)),
        }
    }

    /// Starts an answer to pair `id` from `session`: the pair must be open on that page. It
    /// stays claimed (every other answer refused) until [`PairQueue::finish`].
    pub fn claim(&mut self, id: u64, session: &str) -> Result<Pair, QueueError> {
        self.check_open(id, session)?;
        let (pair, state) = self.pairs.get_mut(&id).ok_or(QueueError::Unknown(id))?;
        *state = State::Committing;
        Ok(pair.clone())
    }

    /// Ends a claim: `saved` removes the pair for good (it is in the outbox), otherwise it is
    /// open on `session` again.
    pub fn finish(&mut self, id: u64, session: &str, saved: bool) {
        if saved {
            self.pairs.remove(&id);
            self.answered.push_back(id);
            if self.answered.len() > ANSWERED_MEMORY {
                self.answered.pop_front();
            }
            if let Some((open, _)) = self.sessions.get_mut(session)
                && *open == Some(id)
            {
                *open = None;
            }
        } else if let Some((_, state)) = self.pairs.get_mut(&id) {
            *state = State::Open {
                session: session.to_string(),
            };
        }
    }

    /// "Can't tell": no label, the pair goes to the end of the queue and `session` gets the
    /// next one.
    pub fn skip(&mut self, id: u64, session: &str) -> Result<(), QueueError> {
        self.check_open(id, session)?;
        self.back_to_queue(id);
        if let Some((open, _)) = self.sessions.get_mut(session) {
            *open = None;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clip(id: u64) -> Clip {
        Clip {
            segment_id: id,
            true_return: id as f64,
            len: 1,
            obs: vec![0.0],
            act: vec![0.0],
            jpeg: Arc::new(vec![]),
            frames: 1,
            fps: 25.0,
        }
    }

    fn pair(id: u64) -> Pair {
        let now = Instant::now();
        Pair {
            id,
            left: clip(2 * id),
            right: clip(2 * id + 1),
            offered_at: now,
            ready_at: now,
            repeat_of: None,
            answered_by: None,
        }
    }

    #[test]
    fn reload_keeps_the_pair_and_two_pages_get_two() {
        let mut q = PairQueue::new();
        let now = Instant::now();
        q.rendering_started();
        q.rendering_started();
        q.push_ready(pair(1));
        q.push_ready(pair(2));
        assert_eq!(
            q.counts(),
            QueueCounts {
                ready: 2,
                open: 0,
                rendering: 0
            }
        );
        assert_eq!(q.open_for("a", now).unwrap().id, 1);
        assert_eq!(q.open_for("a", now).unwrap().id, 1, "reload: same pair");
        assert_eq!(
            q.open_for("b", now).unwrap().id,
            2,
            "second page: other pair"
        );
        assert!(q.open_for("c", now).is_none(), "nothing left");
        assert_eq!(q.counts().open, 2);
    }

    #[test]
    fn one_answer_per_pair_from_its_own_page() {
        let mut q = PairQueue::new();
        let now = Instant::now();
        q.push_ready(pair(1));
        q.push_ready(pair(2));
        q.open_for("a", now);
        assert_eq!(q.claim(1, "b").unwrap_err(), QueueError::OtherSession(1));
        assert_eq!(q.claim(9, "a").unwrap_err(), QueueError::Unknown(9));
        q.claim(1, "a").unwrap();
        assert_eq!(q.claim(1, "a").unwrap_err(), QueueError::Busy(1));
        q.finish(1, "a", false);
        q.claim(1, "a").expect("a failed save leaves it open");
        q.finish(1, "a", true);
        assert_eq!(q.claim(1, "a").unwrap_err(), QueueError::Answered(1));
        assert_eq!(q.skip(1, "a").unwrap_err(), QueueError::Answered(1));
        assert_eq!(
            q.open_for("a", now).unwrap().id,
            2,
            "next pair after answering"
        );
    }

    #[test]
    fn skip_and_timeout_put_the_pair_back() {
        let mut q = PairQueue::new();
        let now = Instant::now();
        q.push_ready(pair(1));
        q.push_ready(pair(2));
        q.open_for("a", now);
        q.skip(1, "a").unwrap();
        assert_eq!(
            q.open_for("a", now).unwrap().id,
            2,
            "skipped goes to the end"
        );
        assert_eq!(q.open_for("b", now).unwrap().id, 1);
        q.expire_sessions(now + Duration::from_secs(200), SESSION_TIMEOUT);
        assert_eq!(q.counts().ready, 2, "gone pages give their pairs back");
        assert_eq!(q.counts().open, 0);
    }

    #[test]
    fn a_repeat_goes_to_another_page_while_one_is_open_else_back_to_the_same() {
        let now = Instant::now();
        let mut q = PairQueue::new();
        q.push_ready(pair(1));
        q.push_ready(pair(2));
        // Alice answers pair 1; it comes back as pair 11, a repeat of her answer.
        assert_eq!(q.open_for("alice-page", now).map(|p| p.id), Some(1));
        q.claim(1, "alice-page").unwrap();
        q.finish(1, "alice-page", true);
        let mut again = pair(1);
        again.id = 11;
        again.repeat_of = Some(1);
        again.answered_by = Some("alice-page".into());
        q.push_repeat(again);
        // Bob's page is open: Alice gets pair 2, not her own repeat; Bob gets the repeat.
        assert_eq!(q.open_for("bob-page-1", now).map(|p| p.id), Some(2));
        q.skip(2, "bob-page-1").unwrap();
        assert_eq!(q.open_for("alice-page", now).map(|p| p.id), Some(2));
        assert_eq!(q.open_for("bob-page-1", now).map(|p| p.id), Some(11));
        assert_eq!(q.get(11).and_then(|p| p.repeat_of), Some(1));
        // Alone, a person sees their own repeat later.
        let mut alone = PairQueue::new();
        alone.open_for("alice-page", now);
        let mut again = pair(1);
        again.id = 12;
        again.answered_by = Some("alice-page".into());
        alone.push_repeat(again);
        assert_eq!(alone.open_for("alice-page", now).map(|p| p.id), Some(12));
    }
}
