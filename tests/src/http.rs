//! Raw HTTP/1.1 to the labeling page, as a browser or an intruder would send it (no client
//! library: the tests choose every header, Host and Origin included).

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::time::Duration;

/// A port nothing listens on now.
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// `host:port` of a page URL (`http://127.0.0.1:8750/?token=...`).
pub fn hostport(url: &str) -> String {
    url.trim_start_matches("http://")
        .split('/')
        .next()
        .unwrap_or_default()
        .to_string()
}

/// Sends `head` (request line and headers, each ending in CRLF), a Content-Length and
/// `Connection: close`, then `body`: (status, the whole response).
pub fn raw(addr: &str, head: &str, body: &str) -> (u16, String) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(
        s,
        "{head}Content-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    let mut out = String::new();
    let _ = s.read_to_string(&mut out);
    let status = out
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    (status, out)
}

/// A GET of `path` from the page at `url_base` with extra `header` lines: (status, the whole
/// response).
pub fn get(url_base: &str, path: &str, header: &str) -> (u16, String) {
    let hp = hostport(url_base);
    raw(
        &hp,
        &format!("GET {path} HTTP/1.1\r\nHost: {hp}\r\n{header}"),
        "",
    )
}

/// `method path` with a JSON `body` to the page at `url`, with the URL's token as a Bearer
/// header: (status, the response's body).
pub fn call(url: &str, method: &str, path: &str, body: Option<&str>) -> (u16, String) {
    let hp = hostport(url);
    let auth = url
        .split_once("token=")
        .map(|(_, t)| format!("Authorization: Bearer {t}\r\n"))
        .unwrap_or_default();
    let (status, out) = raw(
        &hp,
        &format!(
            "{method} {path} HTTP/1.1\r\nHost: {hp}\r\n{auth}Content-Type: application/json\r\n"
        ),
        body.unwrap_or(""),
    );
    let body = out
        .split_once("\r\n\r\n")
        .map_or("", |(_, b)| b)
        .to_string();
    (status, body)
}
