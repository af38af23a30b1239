//! Several people label one run at once (issue 21), on the real binaries (`deploy/rlhps run`,
//! kind human) through the labeling page's own API: two named people in two pages; each label
//! records its annotator (`human:<name>`, in the outbox and the predictor's database); a share
//! of answered pairs is shown again, to the other person while both pages are open, and the two
//! answers' agreement is in the labeler's status and the page's progress; a name the page cannot
//! keep is refused and saves nothing. The same in real headless Chromium: two people in two
//! browser contexts (two profiles), each typing a name once on the page and answering with the
//! slider and Submit; every answered pair goes once to the other person, and their answers are
//! scored for agreement.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use serde_json::Value;

use fantoccini::{Client, Locator};
use rlhps_tests::http::call as http;
use rlhps_tests::page::{browser, chromedriver, js, shown_pair, wait_js};
use rlhps_tests::run::Run;

/// A short Hopper run two people label: 16 labels, every other answered pair shown again.
fn config() -> String {
    "env = \"hopper\"\nseed = 4\n[agent]\ntotal_timesteps = 16384\ncheckpoint_every = 4\nsegment_len = 25\nsegments_per_rollout = 8\npace_slack = 0\n\
     [agent.ppo]\nnum_steps = 1024\nnum_minibatches = 16\nupdate_epochs = 2\n\
     [labeler]\nkind = \"human\"\ntotal_labels = 16\ninitial_fraction = 0.5\nresend_after_ms = 300\n\
     [labeler.human]\nport = 0\nrepeat_share = 0.5\n\
     [predictor]\nmin_labels = 2\nepochs_per_round = 1\n"
        .to_string()
}

/// (left segment, right segment, z, teacher) of every label made, from the labeler's outbox.
fn made(run: &Run) -> Vec<(i64, i64, f64, String)> {
    let path = run.dir.join("labeler-outbox.sqlite");
    let c =
        rusqlite::Connection::open_with_flags(&path, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
            .expect("the outbox");
    let mut st = c
        .prepare("SELECT left_segment_id, right_segment_id, z, teacher FROM made")
        .unwrap();
    st.query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)))
        .unwrap()
        .filter_map(Result::ok)
        .collect()
}

/// Answers the pair open on `session`'s page as `name` with `z`: whether a label was saved.
fn answer(url: &str, session: &str, name: &str, z: f64) -> bool {
    let (st, body) = http(url, "GET", &format!("/api/pair?session={session}"), None);
    let v: Value = serde_json::from_str(&body).unwrap_or(Value::Null);
    let Some(id) = v["pair"]["id"].as_str().filter(|_| st == 200) else {
        return false;
    };
    let (st, body) = http(
        url,
        "POST",
        "/api/answer",
        Some(&format!(
            "{{\"session\": \"{session}\", \"pair\": \"{id}\", \"z\": {z}, \"name\": \"{name}\"}}"
        )),
    );
    st == 200 && body.contains("\"saved\":true")
}

#[test]
fn two_named_people_label_one_run_and_their_repeated_pairs_are_scored() {
    let run = Run::start_with("people-two", &config());
    run.wait("the labeling page", 60, |r| {
        r.status("labeler-status.json")["url"].is_string()
    });
    let url = run.status("labeler-status.json")["url"]
        .as_str()
        .unwrap()
        .to_string();

    // A name the page cannot keep is refused with the reason, and saves nothing.
    let (st, body) = http(&url, "GET", "/api/pair?session=alice-page-1", None);
    let start = Instant::now();
    let mut first: Value = serde_json::from_str(&body).unwrap_or(Value::Null);
    while !first["pair"]["id"].is_string() {
        assert!(
            start.elapsed() < Duration::from_secs(90),
            "no pair: {st} {first}"
        );
        std::thread::sleep(Duration::from_millis(200));
        let (_, b) = http(&url, "GET", "/api/pair?session=alice-page-1", None);
        first = serde_json::from_str(&b).unwrap_or(Value::Null);
    }
    let id = first["pair"]["id"].as_str().unwrap();
    for bad in [
        "\"\"",
        "\"a;b\"",
        "\"x\\u0001\"",
        "\"Zoë\"",
        "42",
        &format!("\"{}\"", "n".repeat(41)),
    ] {
        let (st, body) = http(
            &url,
            "POST",
            "/api/answer",
            Some(&format!(
                "{{\"session\": \"alice-page-1\", \"pair\": \"{id}\", \"z\": 0.8, \"name\": {bad}}}"
            )),
        );
        assert_eq!(st, 400, "name {bad}: {body}");
        assert!(body.contains("your name must be"), "{body}");
    }
    assert!(made(&run).is_empty(), "a refused answer saved a label");

    // Alice (z = 0.8) and Bob (z = 0.7) answer in turn until the budget is used up.
    let start = Instant::now();
    while made(&run).len() < 16 {
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "{} of 16 labels in 300 s",
            made(&run).len()
        );
        let a = answer(&url, "alice-page-1", "Alice", 0.8);
        let b = answer(&url, "bob-page-1", "Bob", 0.7);
        if !a && !b {
            std::thread::sleep(Duration::from_millis(100));
        }
    }
    let labels = made(&run);
    let mut by_teacher: BTreeMap<&str, usize> = BTreeMap::new();
    for (_, _, _, t) in &labels {
        *by_teacher.entry(t.as_str()).or_default() += 1;
    }
    assert_eq!(
        by_teacher.keys().copied().collect::<Vec<_>>(),
        ["human:Alice", "human:Bob"]
    );
    // Some pair was answered twice, and then by the other person.
    let mut by_pair: BTreeMap<(i64, i64), Vec<&str>> = BTreeMap::new();
    for (l, r, _, t) in &labels {
        by_pair.entry((*l, *r)).or_default().push(t);
    }
    let repeated: Vec<_> = by_pair.values().filter(|t| t.len() > 1).collect();
    assert!(
        !repeated.is_empty(),
        "no pair was shown again in 16 labels: {by_pair:?}"
    );
    for t in &repeated {
        assert!(
            t.contains(&"human:Alice") && t.contains(&"human:Bob"),
            "{t:?}"
        );
    }
    // The agreement: every comparison Alice 0.8 against Bob 0.7, on the same side, |dz| 0.1.
    // (The status is rewritten every 200 ms: it may lag the outbox read above.)
    run.wait("the agreement in the labeler's status", 30, |r| {
        r.status("labeler-status.json")["agreement"]["pairs"].as_u64()
            == Some(repeated.len() as u64)
    });
    let a = &run.status("labeler-status.json")["agreement"];
    assert_eq!(a["pairs"].as_u64(), Some(repeated.len() as u64), "{a}");
    assert_eq!(a["same_side"].as_f64(), Some(1.0), "{a}");
    assert!(
        (a["mean_abs_dz"].as_f64().unwrap() - 0.1).abs() < 1e-6,
        "{a}"
    );
    let (_, body) = http(&url, "GET", "/api/progress?session=alice-page-1", None);
    let p: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(
        p["people"]["human:Alice"].as_u64(),
        Some(by_teacher["human:Alice"] as u64)
    );
    assert_eq!(
        p["people"]["human:Bob"].as_u64(),
        Some(by_teacher["human:Bob"] as u64)
    );
    assert_eq!(p["agreement"]["pairs"], a["pairs"], "{body}");
    // The predictor's database records each label's annotator too.
    run.wait("every label in the predictor's database", 60, |r| {
        r.predictor("labels") >= 16
    });
    let by = &run.status("predictor-status.json")["by_teacher"];
    assert_eq!(
        by["human:Alice"].as_u64(),
        Some(by_teacher["human:Alice"] as u64),
        "{by}"
    );
    assert_eq!(
        by["human:Bob"].as_u64(),
        Some(by_teacher["human:Bob"] as u64),
        "{by}"
    );
}

/// Answers the pair `c`'s page shows with the slider at `z` and Submit; waits for "saved".
async fn answer_on_page(c: &Client, z: &str) -> String {
    let pair = shown_pair(c).await;
    js(
        c,
        &format!(
            "const z = document.getElementById('z'); z.value = '{z}'; z.dispatchEvent(new Event('input')); return true;"
        ),
    )
    .await;
    c.find(Locator::Id("submit"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    wait_js(
        c,
        "'saved' on the page",
        30,
        &format!(
            "return document.getElementById('saved').textContent.startsWith('saved: z = {z}');"
        ),
    )
    .await;
    pair
}

#[tokio::test(flavor = "current_thread")]
async fn two_people_in_two_browser_contexts_label_with_their_names() {
    // Half the answered pairs are shown again (repeat_share 0.5, the most the config allows): to
    // the other person, whose page is open too. No repeat in 12 labels: p = 0.5^12.
    let run = Run::start_with(
        "people-chromium",
        &config().replace("total_labels = 16", "total_labels = 12"),
    );
    run.wait("the labeling page", 60, |r| {
        r.status("labeler-status.json")["url"].is_string()
    });
    let url = run.status("labeler-status.json")["url"]
        .as_str()
        .unwrap()
        .to_string();
    // Two browser contexts: two chromedrivers, two profiles (own cookies, own localStorage).
    let (alice_driver, bob_driver) = (chromedriver(), chromedriver());
    let alice = browser(&alice_driver).await;
    let bob = browser(&bob_driver).await;
    for (c, name) in [(&alice, "Alice"), (&bob, "Bob")] {
        c.goto(&url).await.unwrap();
        shown_pair(c).await;
        c.find(Locator::Id("name"))
            .await
            .unwrap()
            .send_keys(name)
            .await
            .unwrap();
        let kept = js(
            c,
            "const n = document.getElementById('name'); n.blur(); return localStorage.getItem('rlhps-name');",
        )
        .await;
        assert_eq!(
            kept,
            serde_json::json!(name),
            "each context keeps its own name"
        );
    }
    // Alice answers 0.80, Bob 0.70, in turn, until the budget is used up.
    let start = Instant::now();
    let mut shown: BTreeMap<&str, Vec<String>> = BTreeMap::new();
    while made(&run).len() < 12 {
        assert!(
            start.elapsed() < Duration::from_secs(240),
            "{} of 12 labels in 240 s",
            made(&run).len()
        );
        for (c, name, z) in [(&alice, "Alice", "0.80"), (&bob, "Bob", "0.70")] {
            if made(&run).len() < 12 {
                shown
                    .entry(name)
                    .or_default()
                    .push(answer_on_page(c, z).await);
            }
        }
    }
    let labels = made(&run);
    let mut by_teacher: BTreeMap<&str, usize> = BTreeMap::new();
    for (_, _, z, t) in &labels {
        *by_teacher.entry(t.as_str()).or_default() += 1;
        let want = if t == "human:Alice" { 0.8 } else { 0.7 };
        assert!((z - want).abs() < 1e-6, "{t} answered {z}");
    }
    assert_eq!(
        by_teacher.keys().copied().collect::<Vec<_>>(),
        ["human:Alice", "human:Bob"],
        "each label records the name its page keeps"
    );
    // Some pair was answered by both people (a repeat), never twice by one.
    let mut by_pair: BTreeMap<(i64, i64), Vec<&str>> = BTreeMap::new();
    for (l, r, _, t) in &labels {
        by_pair.entry((*l, *r)).or_default().push(t);
    }
    let repeated: Vec<_> = by_pair.values().filter(|t| t.len() > 1).collect();
    assert!(
        !repeated.is_empty(),
        "no pair shown to both: {by_pair:?} (pages saw {shown:?})"
    );
    for t in &repeated {
        assert_eq!(t.len(), 2, "{t:?}");
        assert!(
            t.contains(&"human:Alice") && t.contains(&"human:Bob"),
            "{t:?}"
        );
    }
    // Their agreement: same side of 0.5 on every repeat, |dz| = 0.1.
    run.wait("the agreement in the labeler's status", 30, |r| {
        r.status("labeler-status.json")["agreement"]["pairs"].as_u64()
            == Some(repeated.len() as u64)
    });
    let a = &run.status("labeler-status.json")["agreement"];
    assert_eq!(a["same_side"].as_f64(), Some(1.0), "{a}");
    assert!(
        (a["mean_abs_dz"].as_f64().unwrap() - 0.1).abs() < 1e-6,
        "{a}"
    );
    let _ = alice.close().await;
    let _ = bob.close().await;
}
