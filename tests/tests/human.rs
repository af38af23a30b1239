//! A person labels in the browser: a real short run (`deploy/rlhps run --labeler human`) and
//! real headless Chromium (Debian's `chromium` + `chromium-driver`, over WebDriver with
//! fantoccini). The page plays two clips whose frames change; the slider at 0.8 and Submit put a
//! label with z = 0.8, kind `human` and the name typed once on the page (kept in the browser) into
//! the predictor's `preferences.sqlite`; each bad input
//! is refused with a 4xx that the page shows and changes nothing; a reload keeps the open pair,
//! two pages get two pairs; a kill -9 of the predictor and of the labeler loses no answer (the
//! answers by label id, z and kind, in the outbox and the database);
//! human -> scaled -> human keeps every answer, and a swap to the
//! estimator fits it on the person's labels (clip features); a token-protected
//! labeler answers 401 without its token and serves the page with it; misconfigurations (an
//! explicit port in use, `token = "none"` off loopback, unknown kind) stop `deploy/rlhps run` at
//! once with the reason. Safe by default (issue 21): the run's random token is in the printed
//! URL (which Chromium labels through) and in no log; requests naming a foreign Host, changes
//! from a foreign Origin and requests without the token are refused; two labelers on the
//! default port both start, the second on the next free one (`human_safety.rs`).
//!
//! `RLHPS_SCREENSHOTS=DIR` saves the page's screenshots there (docs/ has the committed ones).

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use fantoccini::Locator;
use rlhps_tests::http::get as http_get;
use rlhps_tests::page::{
    browser, chromedriver, config, js, page_post, screenshot, shown_pair, wait_js,
};
use rlhps_tests::run::{Labels, db_labels, made_labels};
use rlhps_tests::util::{bin, test_dir};
use serde_json::{Value, json};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn deploy(args: &[&str]) -> std::process::Output {
    Command::new(repo().join("deploy/rlhps"))
        .args(args)
        .env("RLHPS_BIN_DIR", bin("rlhps-agent").parent().unwrap())
        .output()
        .expect("running deploy/rlhps")
}

/// A run under `deploy/rlhps run --detach`, stopped when dropped.
struct Run {
    dir: PathBuf,
    /// What `deploy/rlhps run` printed on stderr.
    stderr: String,
}

impl Run {
    fn start(name: &str, kind: &str, extra: &str) -> Run {
        let root = test_dir(name);
        let cfg = root.join("test.toml");
        std::fs::write(&cfg, config(kind, 0, extra)).unwrap();
        let dir = root.join("run");
        let out = deploy(&[
            "run",
            "--run",
            dir.to_str().unwrap(),
            "--config",
            cfg.to_str().unwrap(),
            "--detach",
        ]);
        let stderr = String::from_utf8_lossy(&out.stderr).to_string();
        assert!(out.status.success(), "deploy/rlhps run failed: {stderr}");
        Run { dir, stderr }
    }

    fn status(&self, file: &str) -> Value {
        std::fs::read_to_string(self.dir.join(file))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or(Value::Null)
    }

    fn url(&self) -> String {
        self.status("labeler-status.json")["url"]
            .as_str()
            .unwrap_or("")
            .to_string()
    }

    /// (z, kind) of every label in the predictor's database.
    fn labels(&self) -> Vec<(f64, String)> {
        let path = self.dir.join("preferences.sqlite");
        let Ok(conn) = rusqlite::Connection::open_with_flags(
            &path,
            rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY,
        ) else {
            return vec![];
        };
        let Ok(mut stmt) = conn.prepare("SELECT z, labeler_kind FROM preferences ORDER BY seq")
        else {
            return vec![];
        };
        stmt.query_map([], |r| Ok((r.get(0)?, r.get(1)?)))
            .map(|rows| rows.filter_map(Result::ok).collect())
            .unwrap_or_default()
    }

    fn human_labels(&self) -> usize {
        self.labels().iter().filter(|(_, k)| k == "human").count()
    }

    /// Labels in the labeler's outbox (every label made).
    fn made(&self) -> i64 {
        let path = self.dir.join("labeler-outbox.sqlite");
        rusqlite::Connection::open_with_flags(&path, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
            .and_then(|c| c.query_row("SELECT COUNT(*) FROM made", [], |r| r.get(0)))
            .unwrap_or(-1)
    }

    fn log(&self, name: &str) -> String {
        std::fs::read_to_string(self.dir.join("logs").join(format!("{name}.log")))
            .unwrap_or_default()
    }

    fn wait(&self, what: &str, secs: u64, mut cond: impl FnMut(&Run) -> bool) {
        let start = Instant::now();
        while !cond(self) {
            assert!(
                start.elapsed() < Duration::from_secs(secs),
                "timed out after {secs} s waiting for {what}\nsupervisor:\n{}\nlabeler:\n{}\npredictor:\n{}",
                tail(&self.log("supervisor")),
                tail(&self.log("labeler")),
                tail(&self.log("predictor"))
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        let _ = deploy(&["stop", self.dir.to_str().unwrap_or("")]);
    }
}

fn tail(s: &str) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(15)..].join("\n")
}

#[tokio::test(flavor = "current_thread")]
async fn a_person_labels_in_chromium_while_training_runs() {
    let run = Run::start("human", "human", "");
    let url = run.url();
    assert!(url.starts_with("http://127.0.0.1:"), "url {url:?}");
    // Safe by default: a random token for the run, in the URL, never in a log; the status
    // file and the token's own file are the user's alone.
    let token = url.split("/?token=").nth(1).unwrap_or("").to_string();
    assert!(
        token.len() == 32 && token.bytes().all(|b| b.is_ascii_hexdigit()),
        "a random 128-bit token in the printed URL: {url:?}"
    );
    for f in ["labeler-status.json", "human-token"] {
        use std::os::unix::fs::PermissionsExt as _;
        let mode = std::fs::metadata(run.dir.join(f))
            .unwrap()
            .permissions()
            .mode();
        assert_eq!(mode & 0o077, 0, "{f} is private: {mode:o}");
    }
    assert!(
        run.stderr
            .contains(&format!("label in your browser: {url}")),
        "deploy/rlhps run prints the URL: {}",
        run.stderr
    );
    let status = deploy(&["status", run.dir.to_str().unwrap()]);
    assert!(
        String::from_utf8_lossy(&status.stdout).contains(&format!("labeling page: {url}")),
        "deploy/rlhps status shows the URL"
    );

    let driver = chromedriver();
    let c = browser(&driver).await;
    c.goto(&url).await.unwrap();
    let first = shown_pair(&c).await;

    // Two clips whose frames change, drawn in step (one clock, one frame index).
    let snap = "return [document.getElementById('left').toDataURL('image/png'), document.getElementById('right').toDataURL('image/png'), window.rlhps.state.lastIndex];";
    let a = js(&c, snap).await;
    let start = Instant::now();
    // Two clips that both begin at an episode's start can show the same pixels at one frame
    // (Hopper's reset noise is below a pixel), so "different clips" asks for some frame where
    // they differ.
    let (mut left_changed, mut right_changed, mut differ) = (false, false, a[0] != a[1]);
    while !(left_changed && right_changed && differ) {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "the clips' frames do not change (left {left_changed}, right {right_changed}) or the two clips never differ ({differ})"
        );
        tokio::time::sleep(Duration::from_millis(70)).await;
        let b = js(&c, snap).await;
        left_changed |= a[0] != b[0];
        right_changed |= a[1] != b[1];
        differ |= b[0] != b[1];
    }
    let text = c
        .find(Locator::Css("body"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    for want in [
        "1 = left absolutely preferred",
        "0.5 = no difference",
        "0 = right absolutely preferred",
        "real time",
        "of 40",
        "agent timestep",
        "validation accuracy",
    ] {
        assert!(text.contains(want), "page lacks '{want}':\n{text}");
    }
    assert!(
        !text.to_lowercase().contains("return"),
        "the page never shows a return:\n{text}"
    );
    // Slow motion: the playback line follows the speed.
    c.find(Locator::Css("#speeds button[data-speed='0.25']"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    let playback = c
        .find(Locator::Id("playback"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(playback.contains("0.25× real time"), "{playback}");
    screenshot(&c, "human-page.png").await;

    // The person's name, typed once (the "1" in it answers nothing), is kept in the browser.
    c.find(Locator::Id("name"))
        .await
        .unwrap()
        .send_keys("Ada 1")
        .await
        .unwrap();
    let kept = js(
        &c,
        "const n = document.getElementById('name'); n.blur(); return localStorage.getItem('rlhps-name');",
    )
    .await;
    assert_eq!(kept, json!("Ada 1"));
    assert_eq!(
        shown_pair(&c).await,
        first,
        "typing a name answered the pair"
    );

    // Reload: the open pair stays, and so does the name.
    c.refresh().await.unwrap();
    assert_eq!(shown_pair(&c).await, first, "a reload shows the open pair");
    assert_eq!(
        js(&c, "return document.getElementById('name').value;").await,
        json!("Ada 1")
    );

    // Slider to 0.8, Submit: saved, and the predictor stores z = 0.8, kind human.
    js(
        &c,
        "const z = document.getElementById('z'); z.value = '0.8'; z.dispatchEvent(new Event('input')); return true;",
    )
    .await;
    let zval = c
        .find(Locator::Id("zval"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert_eq!(zval, "0.80");
    let session = js(&c, "return window.rlhps.session;").await;
    let made_before = run.made();
    c.find(Locator::Id("submit"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    wait_js(
        &c,
        "'saved' on the page",
        20,
        "return document.getElementById('saved').textContent.startsWith('saved: z = 0.80');",
    )
    .await;
    assert_eq!(
        run.made(),
        made_before + 1,
        "in the outbox when the page says saved"
    );
    run.wait("the human label in preferences.sqlite", 30, |r| {
        r.labels()
            .iter()
            .any(|(z, k)| k == "human" && (z - 0.8).abs() < 1e-6)
    });
    // It records its annotator, the name the page keeps.
    let teacher: String = rusqlite::Connection::open(run.dir.join("preferences.sqlite"))
        .unwrap()
        .query_row(
            "SELECT teacher FROM preferences WHERE labeler_kind = 'human' AND abs(z - 0.8) < 1e-6",
            [],
            |r| r.get(0),
        )
        .unwrap();
    assert_eq!(teacher, "human:Ada_1", "a space is kept as '_'");
    let second = shown_pair(&c).await;
    assert_ne!(second, first, "the next pair after an answer");

    // Bad inputs: a 4xx with a message on the page, and nothing changes.
    let made = run.made();
    let body = |pair: &str, z: Value| json!({"session": session, "pair": pair, "z": z}).to_string();
    let replay = body(&first, json!(0.8));
    let huge = format!("{{\"pad\": \"{}\"}}", "x".repeat(4000));
    let cases: Vec<(&str, String, &str, u64, &str)> = vec![
        (
            "z above 1",
            body(&second, json!(1.5)),
            "application/json",
            400,
            "outside [0, 1]",
        ),
        (
            "z below 0",
            body(&second, json!(-0.1)),
            "application/json",
            400,
            "outside [0, 1]",
        ),
        (
            "z not a number",
            body(&second, json!("abc")),
            "application/json",
            400,
            "must be a number",
        ),
        (
            "unknown pair",
            body("12345", json!(0.5)),
            "application/json",
            404,
            "unknown",
        ),
        (
            "not a pair id",
            body("x'; drop", json!(0.5)),
            "application/json",
            400,
            "not a pair id",
        ),
        (
            "replayed answer",
            replay.clone(),
            "application/json",
            409,
            "already answered",
        ),
        (
            "body over the limit",
            huge,
            "application/json",
            413,
            "over 1024 bytes",
        ),
        (
            "wrong content type",
            body(&second, json!(0.5)),
            "text/plain",
            415,
            "application/json",
        ),
        (
            "not JSON",
            "z=0.5".to_string(),
            "application/json",
            400,
            "JSON object",
        ),
    ];
    for (what, b, ct, want, msg) in &cases {
        let (status, shown) = page_post(&c, "api/answer", b, ct).await;
        assert_eq!(status, *want, "{what}: {shown}");
        assert!(shown.contains(msg), "{what}: page shows '{shown}'");
        if *what == "z above 1" {
            screenshot(&c, "human-page-error.png").await;
        }
    }
    assert_eq!(run.made(), made, "refused requests change nothing");
    assert_eq!(shown_pair(&c).await, second, "still the same pair");

    // Two pages at once: another tab gets another pair, and cannot answer this tab's pair.
    let tab1 = c.window().await.unwrap();
    let tab2 = c.new_window(true).await.unwrap();
    c.switch_to_window(tab2.handle).await.unwrap();
    c.goto(&url).await.unwrap();
    let other = shown_pair(&c).await;
    assert_ne!(other, second, "two pages, two pairs");
    let session2 = js(&c, "return window.rlhps.session;").await;
    assert_ne!(session2, session);
    let cross = json!({"session": session2, "pair": second, "z": 0.3}).to_string();
    let (status, shown) = page_post(&c, "api/answer", &cross, "application/json").await;
    assert_eq!(status, 409, "{shown}");
    assert!(shown.contains("open on another page"), "{shown}");
    // Tab 2 answers its own pair with the keyboard-equivalent button.
    c.find(Locator::Id("btn-right"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    wait_js(
        &c,
        "tab 2's answer saved",
        20,
        "return document.getElementById('saved').textContent.startsWith('saved: z = 0.00');",
    )
    .await;
    c.switch_to_window(tab1).await.unwrap();
    // "Can't tell": no label, another pair.
    let made = run.made();
    c.find(Locator::Id("btn-skip"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    wait_js(
        &c,
        "skip",
        20,
        "return document.getElementById('saved').textContent.startsWith('skipped');",
    )
    .await;
    assert_eq!(run.made(), made, "skip makes no label");

    // human -> scaled -> human keeps every answer.
    run.wait("both human answers in the database", 30, |r| {
        r.human_labels() >= 2
    });
    // The answers by label id, as the outbox made them: the slider's 0.8 (as the wire's f32)
    // and the right button's 0.
    let human =
        |l: Labels| -> Labels { l.into_iter().filter(|(_, (_, k))| k == "human").collect() };
    let answers = human(made_labels(&run.dir).unwrap());
    let mut zs: Vec<f64> = answers.values().map(|(z, _)| *z).collect();
    zs.sort_by(f64::total_cmp);
    assert_eq!(zs, [0.0, f64::from(0.8f32)], "{answers:?}");
    // A kill -9 of the predictor, then of the labeler, loses no answer.
    for name in ["predictor", "labeler"] {
        let pid_file = run.dir.join("pids").join(format!("{name}.pid"));
        let pid = std::fs::read_to_string(&pid_file)
            .unwrap()
            .trim()
            .to_string();
        assert!(
            Command::new("kill")
                .args(["-9", &pid])
                .status()
                .unwrap()
                .success()
        );
        run.wait(&format!("{name} restarted by the supervisor"), 60, |_| {
            std::fs::read_to_string(&pid_file).is_ok_and(|p| p.trim() != pid)
        });
    }
    // Both answers in the database by label id, once, with their z, and the outbox still has
    // exactly them.
    run.wait(
        "both human answers in the database after kill -9",
        60,
        |r| db_labels(&r.dir).is_ok_and(|db| human(db) == answers),
    );
    assert_eq!(human(made_labels(&run.dir).unwrap()), answers);
    let out = deploy(&[
        "swap-labeler",
        run.dir.to_str().unwrap(),
        "--kind",
        "scaled",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    run.wait("scaled labels", 90, |r| {
        r.labels().iter().any(|(_, k)| k == "scaled")
    });
    let out = deploy(&["swap-labeler", run.dir.to_str().unwrap(), "--kind", "human"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("label in your browser: http://"), "{err}");
    assert_eq!(run.human_labels(), 2, "every answer kept across the swaps");
    let url2 = run.url();
    c.goto(&url2).await.unwrap();
    shown_pair(&c).await;
    c.find(Locator::Id("btn-left"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    run.wait("a third human label after swapping back", 30, |r| {
        r.human_labels() == 3
    });

    // human -> estimator: fitted on the labels the person gave (and the scaled ones), with
    // the clip features (no true return exists for a person), and the agent goes on.
    let mut last = shown_pair(&c).await;
    for n in 4..=8 {
        c.find(Locator::Id("btn-right"))
            .await
            .unwrap()
            .click()
            .await
            .unwrap();
        run.wait("the person's next answer", 30, |r| r.human_labels() >= n);
        if n < 8 {
            let prev = last.clone();
            last = wait_js(
                &c,
                "the next pair",
                90,
                &format!(
                    "const s = window.rlhps && window.rlhps.state; return s && s.pair && s.left && s.framesDrawn > 2 && s.pair.id !== {} ? s.pair.id : null;",
                    json!(prev)
                ),
            )
            .await
            .as_str()
            .unwrap()
            .to_string();
        }
    }
    let given: usize = run
        .labels()
        .iter()
        .filter(|(_, k)| k != "estimator")
        .count();
    let agent_pid = std::fs::read_to_string(run.dir.join("pids/agent.pid")).unwrap();
    let out = deploy(&[
        "swap-labeler",
        run.dir.to_str().unwrap(),
        "--kind",
        "estimator",
        "--base",
        "human",
        "--features",
        "clip",
        "--predict-share",
        "0.9",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    run.wait("estimated labels", 90, |r| {
        r.labels().iter().any(|(_, k)| k == "estimator")
    });
    assert_eq!(run.human_labels(), 8, "every answer kept");
    let log = run.log("labeler");
    let fitted: Vec<usize> = log
        .lines()
        .filter(|l| l.contains("estimator fitted"))
        .filter_map(|l| {
            l.split("labels=")
                .nth(1)?
                .split_whitespace()
                .next()?
                .parse()
                .ok()
        })
        .collect();
    assert!(
        fitted.first().is_some_and(|&n| n >= given && n >= 8),
        "the estimator is fitted on the {given} labels given so far, 8 of them human: {fitted:?}"
    );
    assert_eq!(
        std::fs::read_to_string(run.dir.join("pids/agent.pid")).unwrap(),
        agent_pid,
        "the agent never stopped"
    );

    // A token-protected labeler: 401 without the token, the page with it.
    let root = test_dir("human-token");
    let dir = root.join("run");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("config.toml"), config("human", 0, "")).unwrap();
    let mut labeler = Command::new(bin("rlhps-labeler"))
        .args(["--run", dir.to_str().unwrap(), "--token", "s3cret-token-42"])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    let turl = loop {
        let s: Value = std::fs::read_to_string(dir.join("labeler-status.json"))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or(Value::Null);
        if let Some(u) = s["url"].as_str() {
            break u.to_string();
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "no token labeler"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(turl.ends_with("/?token=s3cret-token-42"), "{turl}");
    let base = turl.split("/?").next().unwrap().to_string();
    for (path, header) in [
        ("/", ""),
        ("/api/progress", ""),
        ("/app.js", "Authorization: Bearer wrong-token-00\r\n"),
        (
            "/api/pair?session=abcdefgh",
            "Cookie: rlhps_token=s3cret-token-42\r\n",
        ),
    ] {
        let (status, text) = http_get(&base, path, header);
        assert_eq!(status, 401, "{path} {header}: {text}");
    }
    let (status, _) = http_get(
        &base,
        "/api/progress",
        "Authorization: Bearer s3cret-token-42\r\n",
    );
    assert_eq!(status, 200);
    c.goto(&format!("{base}/")).await.unwrap();
    let body = c
        .find(Locator::Css("body"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(body.contains("needs its token"), "{body}");
    c.goto(&turl).await.unwrap();
    wait_js(
        &c,
        "the token page's progress",
        20,
        "return document.getElementById('progress').textContent.includes('of 40');",
    )
    .await;
    let _ = labeler.kill();
    let _ = labeler.wait();
    c.close().await.unwrap();
    for name in ["labeler", "supervisor", "agent", "predictor"] {
        assert!(
            !run.log(name).contains(&token),
            "the token is in logs/{name}.log"
        );
    }
    assert!(
        run.log("labeler").contains("labeling page ready"),
        "the labeler logs the page (without its token)"
    );
}

/// Misconfigurations stop the run at once, with the reason, and are never restarted.
#[test]
fn misconfigured_human_labeler_stops_the_run_with_the_reason() {
    // The port is taken.
    let taken = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port();
    let root = test_dir("human-port");
    let cfg = root.join("test.toml");
    std::fs::write(&cfg, config("human", port, "")).unwrap();
    let dir = root.join("run");
    let start = Instant::now();
    let out = deploy(&[
        "run",
        "--run",
        dir.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("misconfigured")
            && err.contains(&format!("cannot listen on 127.0.0.1:{port}"))
            && err.contains(&format!("labeler.human.port = {port} is set")),
        "an explicit port stays strict: {err}"
    );
    assert!(start.elapsed() < Duration::from_secs(60), "stopped at once");
    let sup = std::fs::read_to_string(dir.join("logs/supervisor.log")).unwrap();
    assert!(!sup.contains("restarting in"), "never restarted:\n{sup}");
    drop(taken);

    // Off loopback with token = "none"; an unknown kind: exit 78 with the fix.
    let dir2 = root.join("run2");
    std::fs::create_dir_all(&dir2).unwrap();
    for (toml, args, want) in [
        (
            config("human", 0, "bind = \"0.0.0.0\"\ntoken = \"none\""),
            vec![],
            "token = \"none\" is allowed only on loopback",
        ),
        (
            config("human", 0, ""),
            vec!["--kind", "robot"],
            "unknown labeler kind 'robot'",
        ),
    ] {
        std::fs::write(dir2.join("config.toml"), toml).unwrap();
        let out = Command::new(bin("rlhps-labeler"))
            .arg("--run")
            .arg(&dir2)
            .args(args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(78), "{err}");
        assert!(err.contains(want), "{err}");
    }
}
