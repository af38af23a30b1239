//! The labeling page is safe by default (issue 21), checked on lone labelers of kind human (no
//! agent, no predictor): the run's random token is in the printed URL and in no log; requests
//! naming a foreign Host, changes from a foreign Origin and requests without the token are
//! refused; two labelers on the default port both start, the second on the next free one.

use std::path::PathBuf;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use rlhps_tests::http::raw as http_raw;
use rlhps_tests::page::config;
use rlhps_tests::util::{bin, test_dir};
use serde_json::Value;

/// A labeler of kind human alone on a run directory with `toml`: (process, URL, stderr file).
/// The caller kills and waits for it.
#[allow(clippy::zombie_processes)]
fn lone_labeler(name: &str, toml: &str) -> (Child, String, PathBuf) {
    let dir = test_dir(name).join("run");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("config.toml"), toml).unwrap();
    let log = dir.join("labeler.stderr");
    let mut child = Command::new(bin("rlhps-labeler"))
        .args(["--run", dir.to_str().unwrap()])
        .env("RAYON_NUM_THREADS", "1")
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let start = Instant::now();
    loop {
        let s: Value = std::fs::read_to_string(dir.join("labeler-status.json"))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or(Value::Null);
        if let Some(u) = s["url"].as_str() {
            return (child, u.to_string(), log);
        }
        if start.elapsed() > Duration::from_secs(30) {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "labeler {name} never reported its page:\n{}",
                std::fs::read_to_string(&log).unwrap_or_default()
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Safe by default (issue 21): with nothing configured, the page takes a random token (in the
/// URL only) and the default port, or the next free one above it; it answers only requests
/// that name its own host, changes nothing for a foreign Origin, and needs its token.
#[test]
fn the_page_is_safe_by_default() {
    let defaults = config("human", 0, "").replace("port = 0\n", "");
    let (mut a, url_a, log_a) = lone_labeler("human-safe-a", &defaults);
    let (mut b, url_b, log_b) = lone_labeler("human-safe-b", &defaults);
    let port_of = |u: &str| -> u16 {
        u.trim_start_matches("http://127.0.0.1:")
            .split('/')
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    let (pa, pb) = (port_of(&url_a), port_of(&url_b));
    assert!(
        (8750..8770).contains(&pa) && (8750..8770).contains(&pb) && pb > pa,
        "two labelers on the default port both start, the second above the first: {url_a} {url_b}"
    );
    let token = url_a.split("/?token=").nth(1).unwrap().to_string();
    assert_eq!(token.len(), 32, "{url_a}");
    assert_ne!(
        Some(token.as_str()),
        url_b.split("/?token=").nth(1),
        "a token per run"
    );
    let addr = format!("127.0.0.1:{pa}");
    let bearer = format!("Authorization: Bearer {token}\r\n");
    let get = |path: &str, host: &str, extra: &str| {
        http_raw(
            &addr,
            &format!("GET {path} HTTP/1.1\r\nHost: {host}\r\n{extra}"),
            "",
        )
    };
    let own = addr.clone();

    // The token: none or a wrong one is refused, the right one (header, cookie) accepted.
    for (what, extra) in [
        ("no token", String::new()),
        (
            "a wrong token",
            "Authorization: Bearer 0123456789abcdef0123456789abcdef\r\n".into(),
        ),
        (
            "the other run's cookie",
            format!(
                "Cookie: rlhps_token_{pa}={}\r\n",
                url_b.split("/?token=").nth(1).unwrap()
            ),
        ),
    ] {
        let (status, text) = get("/api/progress", &own, &extra);
        assert_eq!(status, 401, "{what}: {text}");
        assert!(text.contains("needs its token"), "{what}: {text}");
    }
    let (status, text) = get(&format!("/?token={token}"), &own, "");
    assert_eq!(status, 200, "{text}");
    assert!(
        text.contains(&format!(
            "rlhps_token_{pa}={token}; HttpOnly; SameSite=Strict"
        )),
        "the tokened GET sets the page's cookie: {text}"
    );
    let cookie = format!("Cookie: rlhps_token_{pa}={token}\r\n");
    for (host, extra) in [
        (own.as_str(), bearer.as_str()),
        (&format!("localhost:{pa}"), cookie.as_str()),
    ] {
        let (status, text) = get("/api/progress?session=abcdefgh", host, extra);
        assert_eq!(status, 200, "{host}: {text}");
    }

    // Host: only the run's own names, even with the token.
    for host in [
        "evil.example".to_string(),
        format!("evil.example:{pa}"),
        format!("127.0.0.1:{}", pa + 1000),
    ] {
        let (status, text) = get("/api/progress", &host, &bearer);
        assert_eq!(status, 403, "Host {host}: {text}");
        assert!(text.contains("answers only to its own names"), "{text}");
    }

    // Origin: a foreign one changes nothing, even with the token; the page's own passes.
    let answer = r#"{"session": "abcdefgh", "pair": "12345", "z": 0.8}"#;
    let post = |extra: &str| {
        http_raw(
            &addr,
            &format!(
                "POST /api/answer HTTP/1.1\r\nHost: {own}\r\nContent-Type: application/json\r\n{cookie}{extra}"
            ),
            answer,
        )
    };
    for extra in [
        "Origin: http://evil.example\r\n",
        "Origin: null\r\n",
        "Sec-Fetch-Site: cross-site\r\n",
    ] {
        let (status, text) = post(extra);
        assert_eq!(status, 403, "{extra}: {text}");
        assert!(text.contains("another site"), "{text}");
    }
    let (status, text) = post(&format!("Origin: http://127.0.0.1:{pa}\r\n"));
    assert_eq!(
        status, 404,
        "the page's own origin reaches the answer path: {text}"
    );

    for c in [&mut a, &mut b] {
        let _ = c.kill();
        let _ = c.wait();
    }
    let (la, lb) = (
        std::fs::read_to_string(&log_a).unwrap(),
        std::fs::read_to_string(&log_b).unwrap(),
    );
    assert!(
        lb.contains(&format!(
            "port 8750 is taken: the labeling page listens on {pb}"
        )),
        "{lb}"
    );
    for (log, url) in [(&la, &url_a), (&lb, &url_b)] {
        let t = url.split("/?token=").nth(1).unwrap();
        assert!(
            log.contains("labeling page ready") && !log.contains(t),
            "the log names the page, never its token:\n{log}"
        );
    }
}
