//! `rlhps-bench person`: what a whole run costs a person. A real paced run (`deploy/rlhps run
//! --labeler human`, the default pacing: the agent waits while the labels made are behind the
//! schedule) and a scripted person who asks the page's own API for a pair, answers it after
//! `--every` seconds, and asks again, until the agent has finished. Once a second the benchmark
//! records the wall time, the labels made, the labels due, the agent's step and whether it waits;
//! it writes that timeline (`timeline.csv`), a plot of it (`timeline.png`) and the figures
//! (`person.json`) into `--out`.
//!
//! The person's answers are random (z uniform in [0, 1]): the page never shows a clip's return, so
//! a script cannot answer like the oracle; what is measured is the time, not what is learned.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rlhps_shared::dir::RunDir;
use rlhps_shared::envs::Robot;
use serde::Serialize;
use serde_json::{Value, json};

/// One second of the run.
#[derive(Debug, Clone, Serialize)]
pub struct Sample {
    /// Seconds since the run started.
    pub wall_s: f64,
    /// Labels the labeler has made.
    pub labels_made: u64,
    /// Labels the schedule has due (the agent's pacing file; 0 before it first paced).
    pub due: u64,
    /// The agent's environment step.
    pub agent_step: u64,
    /// Whether the agent waits for labels.
    pub waiting: bool,
    /// Pairs rendered and waiting for the page.
    pub ready_pairs: usize,
}

/// What `bench person` measured.
#[derive(Debug, Serialize)]
pub struct PersonReport {
    /// Robot, label budget and agent steps of the run.
    pub robot: String,
    /// Label budget.
    pub labels: u64,
    /// Agent steps.
    pub steps: u64,
    /// Seconds the scripted person takes per answer.
    pub every_s: f64,
    /// Seconds from the start to the agent's last step.
    pub wall_s: f64,
    /// Labels made when the agent finished.
    pub labels_made: u64,
    /// Seconds the agent waited for labels (its own count), and that as a share of `wall_s`.
    pub agent_waited_s: f64,
    /// `agent_waited_s / wall_s`.
    pub agent_waited_share: f64,
    /// Times the agent started waiting.
    pub agent_waits: u64,
    /// Seconds between samples in which the agent's step did not move: its pacing waits and
    /// its wait for the first reward weights (which its own count leaves out).
    pub agent_stalled_s: f64,
    /// Answers given.
    pub answers: usize,
    /// Times the person asked and no pair was ready (after the first pair).
    pub times_no_pair_ready: usize,
    /// Pairs ready behind the one shown, each time the person asked: min, median, max.
    pub ready_ahead_min_median_max: [usize; 3],
    /// Seconds until the first pair was shown.
    pub first_pair_s: f64,
}

/// Runs the paced run with its scripted person; writes the timeline, its plot and the report
/// into `out`.
pub fn run(
    repo: &Path,
    bin_dir: &Path,
    robot: Robot,
    labels: u64,
    steps: u64,
    every: f64,
    out: &Path,
) -> anyhow::Result<PersonReport> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let root = std::env::temp_dir().join(format!("rlhps-bench-person-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root)?;
    let cfg = root.join("bench.toml");
    std::fs::write(
        &cfg,
        format!(
            "env = \"{robot}\"\n[agent]\ntotal_timesteps = {steps}\n[labeler]\nkind = \"human\"\ntotal_labels = {labels}\n[labeler.human]\nport = 0\n"
        ),
    )?;
    let run = root.join("run");
    let start = Instant::now();
    crate::detached::start(repo, bin_dir, &run, &cfg)?;
    let dir = RunDir::new(&run);
    let result = person_until_done(&dir, labels, steps, every, start);
    crate::detached::stop(repo, bin_dir, &run);
    let (samples, mut report) = result?;
    report.robot = robot.to_string();
    write_outputs(out, &samples, &report)?;
    let _ = std::fs::remove_dir_all(&root);
    Ok(report)
}

/// One sample of the run folder now.
fn sample(dir: &RunDir, start: Instant) -> Sample {
    let labeler = dir.read_labeler_status();
    let pace = dir.read_agent_pace();
    let metrics_step = rlhps_shared::metrics::last_step(&dir.metrics());
    Sample {
        wall_s: start.elapsed().as_secs_f64(),
        labels_made: labeler.as_ref().map_or(0, |s| s.labels_made),
        due: pace.as_ref().map_or(0, |p| p.due),
        agent_step: pace.as_ref().map_or(0, |p| p.step).max(metrics_step),
        waiting: pace.as_ref().is_some_and(|p| p.waiting),
        ready_pairs: labeler.as_ref().map_or(0, |s| s.ready_pairs),
    }
}

/// The scripted person on one thread, the sampler on this one, until the agent is done.
fn person_until_done(
    dir: &RunDir,
    labels: u64,
    steps: u64,
    every: f64,
    start: Instant,
) -> anyhow::Result<(Vec<Sample>, PersonReport)> {
    // The page's address appears once the labeler is up.
    let url = loop {
        if let Some(u) = dir.read_labeler_status().and_then(|s| s.url) {
            break u;
        }
        if let Some(why) = dir.fatal() {
            bail!("the run stopped: {why}");
        }
        if start.elapsed() > Duration::from_secs(120) {
            bail!("no page address in {} after 120 s", dir.path().display());
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    let done = Arc::new(AtomicBool::new(false));
    let person = {
        let done = Arc::clone(&done);
        std::thread::spawn(move || answer_until(&url, every, labels, &done, start))
    };
    let mut samples = Vec::new();
    let finished = loop {
        let s = sample(dir, start);
        let end = s.agent_step >= steps || dir.read_done().is_some();
        samples.push(s);
        if end {
            break true;
        }
        if dir.fatal().is_some() || person.is_finished() && samples.len() > 1 && !alive(dir) {
            break false;
        }
        std::thread::sleep(Duration::from_secs(1));
    };
    done.store(true, Ordering::Relaxed);
    let last = samples.last().cloned();
    let Answered {
        answers,
        no_pair_ready: zero,
        ready_seen,
        first_pair_s,
    } = person
        .join()
        .map_err(|_| anyhow::anyhow!("the scripted person panicked"))??;
    if !finished {
        bail!(
            "the run ended before its agent finished (fatal: {:?}); see {}/logs",
            dir.fatal(),
            dir.path().display()
        );
    }
    let last = last.context("no sample")?;
    let pace = dir.read_agent_pace();
    let waited = pace.as_ref().map_or(0.0, |p| p.waited_secs);
    let stalled = samples
        .windows(2)
        .filter(|w| w[1].agent_step == w[0].agent_step)
        .map(|w| w[1].wall_s - w[0].wall_s)
        .sum();
    let report = PersonReport {
        robot: String::new(),
        labels,
        steps,
        every_s: every,
        wall_s: last.wall_s,
        labels_made: last.labels_made,
        agent_waited_s: waited,
        agent_waited_share: waited / last.wall_s.max(1e-9),
        agent_waits: pace.as_ref().map_or(0, |p| p.waits),
        agent_stalled_s: stalled,
        answers,
        times_no_pair_ready: zero,
        ready_ahead_min_median_max: min_median_max(ready_seen),
        first_pair_s,
    };
    Ok((samples, report))
}

/// The page's `host:port` and its token, from the URL the labeler prints
/// (`http://HOST:PORT/?token=T`, or without the query when the run has no token).
fn page(url: &str) -> (String, Option<String>) {
    let rest = url.trim_start_matches("http://");
    let (hostport, query) = rest.split_once('/').unwrap_or((rest, ""));
    let token = query
        .trim_start_matches('?')
        .split('&')
        .find_map(|kv| kv.strip_prefix("token="))
        .map(str::to_string);
    (hostport.to_string(), token)
}

fn http(
    (base, token): &(String, Option<String>),
    method: &str,
    path: &str,
    body: Option<&str>,
) -> anyhow::Result<Value> {
    let mut s = TcpStream::connect(base).with_context(|| format!("connecting to {base}"))?;
    s.set_read_timeout(Some(Duration::from_secs(30)))?;
    let body = body.unwrap_or("");
    let auth = token
        .as_ref()
        .map(|t| format!("Authorization: Bearer {t}\r\n"))
        .unwrap_or_default();
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: {base}\r\n{auth}Content-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )?;
    let mut out = String::new();
    s.read_to_string(&mut out)?;
    let json = out.split("\r\n\r\n").nth(1).unwrap_or("");
    Ok(serde_json::from_str(json).unwrap_or(Value::Null))
}

/// What the scripted person did.
pub(crate) struct Answered {
    /// Answers given.
    pub answers: usize,
    /// Times it asked and no pair was ready (after the first pair).
    pub no_pair_ready: usize,
    /// Pairs ready behind the one shown, each time it asked (after the first pair).
    pub ready_seen: Vec<usize>,
    /// Seconds from `start` to the first pair shown (NaN: none).
    pub first_pair_s: f64,
}

/// The scripted person on the page at `url`: asks for a pair, answers it (z uniform in [0, 1])
/// after `every` seconds, and asks again, until `done` or `limit` answers.
pub(crate) fn answer_until(
    url: &str,
    every: f64,
    limit: u64,
    done: &AtomicBool,
    start: Instant,
) -> anyhow::Result<Answered> {
    let base = page(url);
    let session = "benchscriptedperson";
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut a = Answered {
        answers: 0,
        no_pair_ready: 0,
        ready_seen: Vec::new(),
        first_pair_s: f64::NAN,
    };
    while !done.load(Ordering::Relaxed) && (a.answers as u64) < limit {
        let d = http(&base, "GET", &format!("/api/pair?session={session}"), None)?;
        let Some(id) = d["pair"]["id"].as_str().map(str::to_string) else {
            if a.answers > 0 {
                a.no_pair_ready += 1;
            }
            std::thread::sleep(Duration::from_millis(200));
            continue;
        };
        if a.answers == 0 {
            a.first_pair_s = start.elapsed().as_secs_f64();
        } else {
            a.ready_seen
                .push(d["progress"]["ready"].as_u64().unwrap_or(0) as usize);
        }
        std::thread::sleep(Duration::from_secs_f64(every));
        let body = json!({"session": session, "pair": id, "z": rng.random_range(0.0..=1.0)});
        let r = http(&base, "POST", "/api/answer", Some(&body.to_string()))?;
        if r["saved"] != json!(true) {
            bail!("answer refused: {r}");
        }
        a.answers += 1;
    }
    Ok(a)
}

/// The minimum, median and maximum of `v` (zeros when empty).
pub(crate) fn min_median_max(mut v: Vec<usize>) -> [usize; 3] {
    v.sort_unstable();
    let pick = |q: f64| {
        v.get(((v.len() as f64 - 1.0) * q).round() as usize)
            .copied()
            .unwrap_or(0)
    };
    [pick(0.0), pick(0.5), pick(1.0)]
}

/// Whether the run's agent process still lives.
fn alive(dir: &RunDir) -> bool {
    dir.pid_of("agent")
        .is_some_and(|pid| Path::new(&format!("/proc/{pid}")).exists())
}

/// `timeline.csv`, `timeline.png` and `person.json` in `out`.
fn write_outputs(out: &Path, samples: &[Sample], report: &PersonReport) -> anyhow::Result<()> {
    let csv: PathBuf = out.join("timeline.csv");
    let mut f = std::fs::File::create(&csv).with_context(|| format!("{}", csv.display()))?;
    writeln!(f, "wall_s,labels_made,due,agent_step,waiting,ready_pairs")?;
    for s in samples {
        writeln!(
            f,
            "{:.1},{},{},{},{},{}",
            s.wall_s,
            s.labels_made,
            s.due,
            s.agent_step,
            u8::from(s.waiting),
            s.ready_pairs
        )?;
    }
    std::fs::write(
        out.join("person.json"),
        serde_json::to_string_pretty(report)?,
    )?;
    let minutes = |s: &Sample| s.wall_s / 60.0;
    let series = vec![
        (
            format!("labels made (of {})", report.labels),
            samples
                .iter()
                .map(|s| (minutes(s), s.labels_made as f64 / report.labels as f64))
                .collect(),
        ),
        (
            format!("agent steps (of {})", report.steps),
            samples
                .iter()
                .map(|s| (minutes(s), s.agent_step as f64 / report.steps as f64))
                .collect(),
        ),
        (
            "labels the schedule has due".to_string(),
            samples
                .iter()
                .map(|s| (minutes(s), s.due as f64 / report.labels as f64))
                .collect(),
        ),
    ];
    rlhps_experiment::plot_lines(
        &out.join("timeline.png"),
        &format!(
            "{}: a scripted person at {} s a label, paced agent",
            report.robot, report.every_s
        ),
        "wall time (minutes)",
        "share of the budget",
        &series,
    )
}
