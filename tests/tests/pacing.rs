//! An agent paced to its person, on the real binaries (`deploy/rlhps run`): a scripted person
//! answers through the labeling page's own API at about 1 label/s with a small budget; the agent
//! waits (no environment steps) whenever the labels made fall behind the schedule, so every label
//! of the budget is made before the agent ends, and its waits are recorded; a swap to a synthetic
//! kind stops the waiting at once.

use std::time::{Duration, Instant};

use serde_json::Value;

use rlhps_tests::http::call as http;
use rlhps_tests::run::Run;

/// A Hopper run a person labels: 16 updates of 1024 steps, `labels` labels, half up front.
fn config(labels: u64, extra_agent: &str) -> String {
    format!(
        "env = \"hopper\"\nseed = 3\n[agent]\ntotal_timesteps = 16384\ncheckpoint_every = 4\nsegment_len = 25\nsegments_per_rollout = 8\npace_slack = 0\n{extra_agent}\n\
         [agent.ppo]\nnum_steps = 1024\nnum_minibatches = 16\nupdate_epochs = 2\n\
         [labeler]\nkind = \"human\"\ntotal_labels = {labels}\ninitial_fraction = 0.5\nresend_after_ms = 300\n\
         [labeler.human]\nport = 0\n\
         [predictor]\nmin_labels = 2\nepochs_per_round = 1\n"
    )
}

/// The labeling page's address (labeler-status.json), empty before the page is up.
fn url(run: &Run) -> String {
    run.status("labeler-status.json")["url"]
        .as_str()
        .unwrap_or("")
        .to_string()
}

/// The page's progress as the scripted person's page asks for it: (JSON, the body as sent).
fn progress(run: &Run) -> (Value, String) {
    let (_, body) = http(
        &url(run),
        "GET",
        "/api/progress?session=script-person-1",
        None,
    );
    (serde_json::from_str(&body).unwrap_or(Value::Null), body)
}

/// (creation ms, kind) of every label made, from the labeler's outbox.
fn made(run: &Run) -> Vec<(i64, String)> {
    let path = run.dir.join("labeler-outbox.sqlite");
    let Ok(c) =
        rusqlite::Connection::open_with_flags(&path, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
    else {
        return vec![];
    };
    let Ok(mut st) = c.prepare("SELECT created_unix_ms, kind FROM made") else {
        return vec![];
    };
    st.query_map([], |r| Ok((r.get(0)?, r.get(1)?)))
        .map(|rows| rows.filter_map(Result::ok).collect())
        .unwrap_or_default()
}

fn tail(s: &str) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(12)..].join("\n")
}

/// The scripted person: answers the open pair, one label every `every`, until `n` are saved or
/// `stop` says so. Returns the labels it saved.
fn person(run: &Run, n: usize, every: Duration, mut stop: impl FnMut(&Run) -> bool) -> usize {
    let url = url(run);
    let mut saved = 0;
    let start = Instant::now();
    while saved < n && !stop(run) {
        assert!(
            start.elapsed() < Duration::from_secs(400),
            "the person could not answer {n} labels in time ({saved} saved)\nagent:\n{}",
            tail(&run.log("agent"))
        );
        let (st, body) = http(&url, "GET", "/api/pair?session=script-person-1", None);
        let v: Value = serde_json::from_str(&body).unwrap_or(Value::Null);
        let Some(id) = v["pair"]["id"].as_str().filter(|_| st == 200) else {
            std::thread::sleep(Duration::from_millis(100));
            continue;
        };
        std::thread::sleep(every);
        let z = if saved % 2 == 0 { 0.8 } else { 0.3 };
        let (st, body) = http(
            &url,
            "POST",
            "/api/answer",
            Some(&format!(
                "{{\"session\": \"script-person-1\", \"pair\": \"{id}\", \"z\": {z}}}"
            )),
        );
        if st == 200 && body.contains("\"saved\":true") {
            saved += 1;
        }
    }
    saved
}

/// The person's first labels: until the predictor has published its first weights (it trains
/// only once a label falls into its training split, which label ids decide: two labels can both
/// be held out for validation).
fn first_labels(run: &Run) -> usize {
    person(run, 20, Duration::from_millis(50), |r| {
        r.status("predictor-status.json")["weights_version"]
            .as_u64()
            .is_some_and(|v| v >= 1)
    })
}

#[test]
fn a_paced_agent_waits_for_its_person_and_ends_with_every_label() {
    let run = Run::start_with("pacing-person", &config(24, ""));
    run.wait("the labeling page", 60, |r| !url(r).is_empty());
    // A few labels, until the first weights; then nobody answers: the agent waits for the
    // half due up front (12) and takes no steps meanwhile.
    let given = first_labels(&run);
    assert!(
        (1..12).contains(&given),
        "{given} labels before the first weights"
    );
    run.wait("the agent to wait for labels", 120, |r| {
        r.status("agent-pace.json")["waiting"] == Value::Bool(true)
    });
    let steps_waiting = run.update_steps();
    std::thread::sleep(Duration::from_secs(3));
    assert_eq!(
        run.update_steps(),
        steps_waiting,
        "a waiting agent takes no environment steps"
    );
    let st = run.deploy(&["status", run.dir.to_str().unwrap()]);
    let st = String::from_utf8_lossy(&st.stdout).to_string();
    assert!(st.contains("agent waiting for labels:"), "{st}");
    // The page says so too: the agent waits, the labels due.
    let (p, body) = progress(&run);
    assert_eq!(p["agent_waiting"], Value::Bool(true), "{body}");
    assert!(p["due"].as_u64().is_some_and(|d| d >= 12), "{body}");

    // The person answers the rest at about 1 label/s; the agent follows them to its end. After
    // ten of them (the page's pace window: 12 or more are left to give, and the agent needs all
    // 24 before its last rollout, so the page is still up) the page gives their pace, about 0.9 s
    // a label plus its round trips, and the time the labels left take at it.
    let done = |r: &Run| r.dir.join("agent-done.json").exists();
    let slow = person(&run, 10, Duration::from_millis(900), done);
    assert_eq!(slow, 10);
    let (p, body) = progress(&run);
    let pace = p["secs_per_label"].as_f64().unwrap_or(f64::NAN);
    assert!((0.85..10.0).contains(&pace), "{body}");
    let left = 24 - p["labels"].as_u64().unwrap_or(0);
    let eta = p["eta_secs"].as_f64().unwrap_or(f64::NAN);
    assert!(
        left > 0 && (eta - pace * left as f64).abs() < 1e-6,
        "{body}"
    );
    let rest = slow + person(&run, 24 - given - slow, Duration::from_millis(900), done);
    run.wait("the agent to finish its budget", 240, |r| {
        r.dir.join("agent-done.json").exists()
    });
    assert_eq!(
        rest,
        24 - given,
        "the agent ended before its person gave the budget"
    );
    let made = made(&run);
    assert_eq!(made.len(), 24, "{made:?}");
    assert!(made.iter().all(|(_, k)| k == "human"), "{made:?}");
    // Every label was made before the agent's last update.
    let done = run.status("agent-done.json");
    let last_label_s = made.iter().map(|(t, _)| *t).max().unwrap() / 1000;
    assert!(
        last_label_s <= done["finished_unix"].as_i64().unwrap(),
        "last label at {last_label_s}, agent done at {done}"
    );
    let pace = run.status("agent-pace.json");
    assert!(pace["waits"].as_u64().unwrap() >= 1, "{pace}");
    assert!(pace["waited_secs"].as_f64().unwrap() > 3.0, "{pace}");
    assert_eq!(pace["waiting"], Value::Bool(false), "{pace}");
    assert_eq!(run.update_steps().len(), 16);
}

#[test]
fn a_swap_to_a_synthetic_kind_stops_the_waiting() {
    let run = Run::start_with("pacing-swap", &config(40, ""));
    run.wait("the labeling page", 60, |r| !url(r).is_empty());
    assert!(first_labels(&run) < 10);
    run.wait("the agent to wait for labels", 120, |r| {
        r.status("agent-pace.json")["waiting"] == Value::Bool(true)
    });
    let before = run.update_steps().len();
    let agent = std::fs::read_to_string(run.dir.join("pids/agent.pid")).unwrap();
    run.swap_labeler("scaled");
    // Synthetic labels catch the schedule up and the agent goes on: no more waiting under
    // `auto` while no person answers, and the same agent process trains on.
    run.wait("the agent to train on", 120, |r| {
        r.status("agent-pace.json")["waiting"] == Value::Bool(false)
            && r.update_steps().len() > before + 2
    });
    assert_eq!(
        std::fs::read_to_string(run.dir.join("pids/agent.pid")).unwrap(),
        agent,
        "the agent never restarted"
    );
    assert!(made(&run).iter().any(|(_, k)| k == "scaled"));
}

#[test]
fn a_free_agent_never_waits_for_its_person() {
    let run = Run::start_with("pacing-free", &config(40, "pace = \"free\""));
    run.wait("the labeling page", 60, |r| !url(r).is_empty());
    assert!(first_labels(&run) < 10);
    // With a few labels of 40 the free agent trains to its end (the behaviour before pacing).
    run.wait("the agent to finish", 240, |r| {
        r.dir.join("agent-done.json").exists()
    });
    assert!(made(&run).len() < 40);
    assert!(!run.dir.join("agent-pace.json").exists());
}
