//! The labeling page in a real browser: Debian's headless Chromium over WebDriver
//! (chromedriver, fantoccini), the page's own state (`window.rlhps`), its POSTs, screenshots;
//! and the short human run's config the page tests share.

use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fantoccini::{Client, ClientBuilder};
use serde_json::{Value, json};

use crate::http::free_port;
use crate::util::test_dir;

/// A short Hopper run's config for labeler `kind` with the page on `port` (0: any free one) and
/// `extra` lines in `[labeler.human]`.
pub fn config(kind: &str, port: u16, extra: &str) -> String {
    format!(
        "env = \"hopper\"\nseed = 5\n[agent]\ntotal_timesteps = 400000\ncheckpoint_every = 50\nsegment_len = 25\nsegments_per_rollout = 8\n\
         [agent.ppo]\nnum_steps = 1024\nnum_minibatches = 16\nupdate_epochs = 2\n\
         [labeler]\nkind = \"{kind}\"\ntotal_labels = 40\ninitial_fraction = 0.1\nresend_after_ms = 300\n\
         [labeler.human]\nport = {port}\n{extra}\n\
         [predictor]\nmin_labels = 2\nepochs_per_round = 1\n"
    )
}

/// chromedriver on a free port, killed when dropped.
pub struct Driver {
    child: Child,
    port: u16,
    _profile: PathBuf,
}

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        // A failed test never closes its session: the browser would outlive chromedriver.
        let _ = Command::new("pkill")
            .arg("-f")
            .arg(format!("user-data-dir={}", self._profile.display()))
            .status();
    }
}

pub fn chromedriver() -> Driver {
    for exe in ["/usr/bin/chromium", "/usr/bin/chromedriver"] {
        assert!(
            Path::new(exe).is_file(),
            "{exe} is missing: run deploy/rlhps setup (it installs Debian's chromium and chromium-driver)"
        );
    }
    let port = free_port();
    let child = Command::new("/usr/bin/chromedriver")
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("starting chromedriver");
    let start = Instant::now();
    while TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "chromedriver did not listen"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    Driver {
        child,
        port,
        _profile: test_dir("chromium-profile"),
    }
}

pub async fn browser(driver: &Driver) -> Client {
    let mut caps = serde_json::Map::new();
    caps.insert(
        "goog:chromeOptions".into(),
        json!({
            "binary": "/usr/bin/chromium",
            "args": [
                "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--disable-background-networking", "--disable-component-update", "--no-first-run",
                "--window-size=1000,900",
                format!("--user-data-dir={}", driver._profile.display()),
            ],
        }),
    );
    ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
        .capabilities(caps)
        .connect(&format!("http://127.0.0.1:{}", driver.port))
        .await
        .expect("a Chromium session over WebDriver")
}

pub async fn js(c: &Client, script: &str) -> Value {
    c.execute(script, vec![])
        .await
        .unwrap_or_else(|e| panic!("script failed: {e}\n{script}"))
}

pub async fn wait_js(c: &Client, what: &str, secs: u64, script: &str) -> Value {
    let start = Instant::now();
    loop {
        let v = js(c, script).await;
        if !v.is_null() && v != json!(false) {
            return v;
        }
        assert!(
            start.elapsed() < Duration::from_secs(secs),
            "timed out after {secs} s waiting for {what}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// The id of the pair the page shows, once both clips are loaded and drawing.
pub async fn shown_pair(c: &Client) -> String {
    wait_js(
        c,
        "a pair on the page",
        90,
        "const s = window.rlhps && window.rlhps.state; return s && s.pair && s.left && s.framesDrawn > 2 ? s.pair.id : null;",
    )
    .await
    .as_str()
    .unwrap()
    .to_string()
}

pub async fn screenshot(c: &Client, name: &str) {
    if let Ok(dir) = std::env::var("RLHPS_SCREENSHOTS") {
        let png = c.screenshot().await.expect("screenshot");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(Path::new(&dir).join(name), png).unwrap();
    }
}

/// POSTs from the page (its cookies, its error display) and returns `[status, message shown]`.
pub async fn page_post(c: &Client, path: &str, body: &str, content_type: &str) -> (u64, String) {
    let script = format!(
        "return window.rlhps.post({}, {}, {}).then(r => [r.status, document.getElementById('error').textContent]);",
        json!(path),
        json!(body),
        json!(content_type)
    );
    let v = js(c, &script).await;
    (
        v[0].as_u64().unwrap_or(0),
        v[1].as_str().unwrap_or("").to_string(),
    )
}
