//! What the labeler reports in `labeler-status.json`: the file's struct
//! ([`rlhps_shared::status::LabelerStatus`], shared with its readers) and the figures a teacher
//! adds to it. A teacher never touches the status: it returns [`TeacherFigures`] from what the
//! loop knows ([`LoopFigures`]), and the loop merges them ([`merge`]).

pub use rlhps_shared::status::LabelerStatus as Status;

/// What the loop knows that a teacher may need for its own figures.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LoopFigures {
    /// Newest agent timestep seen.
    pub agent_step: u64,
    /// Segments the teacher does not take (kind human: clips across an episode reset).
    pub skipped_across_reset: u64,
}

impl LoopFigures {
    /// The loop's figures as they stand in `status`.
    pub fn of(status: &Status) -> Self {
        Self {
            agent_step: status.agent_step,
            skipped_across_reset: status.skipped_across_reset,
        }
    }
}

/// A teacher's own figures (every field None: it has none of that kind).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TeacherFigures {
    /// Pairs a simulated teacher declined since start (its skip threshold).
    pub teacher_skipped: Option<u64>,
    /// The labeling page's figures (kind human).
    pub page: Option<PageFigures>,
}

/// The person's page: where it is and how fast its clips are ready.
#[derive(Debug, Clone, PartialEq)]
pub struct PageFigures {
    /// The page's URL (token included).
    pub url: String,
    /// Pairs rendered and waiting for the person.
    pub ready_pairs: usize,
    /// Pairs rendered since start.
    pub rendered_pairs: usize,
    /// Median and p99 ms from a pair's newer segment arriving to both clips ready.
    pub arrival_to_ready_ms: [f64; 2],
    /// Median and p99 ms from a pair's hand-over to the renderer to both clips ready.
    pub render_ms: [f64; 2],
    /// The agreement of answers to pairs shown again.
    pub agreement: Option<rlhps_shared::agreement::Agreement>,
}

/// Writes a teacher's figures into the status; what it does not report stays as it was.
pub fn merge(status: &mut Status, figures: TeacherFigures) {
    if let Some(n) = figures.teacher_skipped {
        status.teacher_skipped = n;
    }
    if let Some(p) = figures.page {
        status.url = Some(p.url);
        status.ready_pairs = p.ready_pairs;
        status.rendered_pairs = p.rendered_pairs;
        status.arrival_to_ready_ms = p.arrival_to_ready_ms;
        status.render_ms = p.render_ms;
        status.agreement = p.agreement;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merging_sets_what_a_teacher_reports_and_keeps_the_rest() {
        let mut s = Status {
            labels_made: 7,
            teacher_skipped: 3,
            ..Default::default()
        };
        merge(&mut s, TeacherFigures::default());
        assert_eq!(
            (s.labels_made, s.teacher_skipped, s.url.clone()),
            (7, 3, None)
        );
        merge(
            &mut s,
            TeacherFigures {
                teacher_skipped: Some(5),
                page: Some(PageFigures {
                    url: "http://127.0.0.1:8750/?token=t".into(),
                    ready_pairs: 2,
                    rendered_pairs: 9,
                    arrival_to_ready_ms: [10.0, 40.0],
                    render_ms: [8.0, 30.0],
                    agreement: None,
                }),
            },
        );
        assert_eq!((s.labels_made, s.teacher_skipped), (7, 5));
        assert_eq!(s.url.as_deref(), Some("http://127.0.0.1:8750/?token=t"));
        assert_eq!(
            (s.ready_pairs, s.rendered_pairs, s.render_ms),
            (2, 9, [8.0, 30.0])
        );
        let l = LoopFigures::of(&Status {
            agent_step: 4096,
            skipped_across_reset: 2,
            ..Default::default()
        });
        assert_eq!((l.agent_step, l.skipped_across_reset), (4096, 2));
    }
}
