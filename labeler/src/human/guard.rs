//! Who may call the labeling page: the run's own host names ([`HostNames`], for `Host` and a
//! state-changing request's `Origin`), the token a request presents (header, cookie or query)
//! and its constant-time comparison. The middleware that applies them is the server's `auth`.

use axum::extract::Request;
use axum::http::header;
use subtle::ConstantTimeEq;

/// The names a request's `Host` (and a state-changing request's `Origin`) may give: the run's
/// own (loopback names and the bind address, with the page's port; with an unspecified bind
/// address also any IP literal and the machine's host name, with the port) and the configured
/// public names (`host`: any port; `host:port`: that one).
#[derive(Debug, Clone)]
pub struct HostNames {
    port: u16,
    own: Vec<String>,
    any_ip: bool,
    public: Vec<(String, Option<u16>)>,
}

/// `host[:port]` split, the host lower-cased (IPv6 in brackets); `None` if malformed.
pub fn split_authority(a: &str) -> Option<(String, Option<u16>)> {
    let a = a.trim();
    let (host, port) = if a.starts_with('[') {
        let end = a.find(']')?;
        let rest = &a[end + 1..];
        let port = match rest {
            "" => None,
            r => Some(r.strip_prefix(':')?),
        };
        (&a[..=end], port)
    } else {
        match a.rsplit_once(':') {
            Some((h, p)) => (h, Some(p)),
            None => (a, None),
        }
    };
    if host.is_empty()
        || (host.contains(':') && !host.starts_with('['))
        || !host
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"-._[]:".contains(&b))
    {
        return None;
    }
    let port = match port {
        Some(p) => Some(p.parse::<u16>().ok()?),
        None => None,
    };
    Some((host.to_ascii_lowercase(), port))
}

impl HostNames {
    /// The names of a page bound to `bind:port`, plus `public` (each checked by the caller
    /// with [`split_authority`]).
    pub fn new(bind: std::net::IpAddr, port: u16, public: &[String]) -> Self {
        let mut own: Vec<String> = ["localhost", "127.0.0.1", "[::1]"].map(String::from).into();
        if bind.is_unspecified() {
            if let Ok(h) = std::fs::read_to_string("/proc/sys/kernel/hostname") {
                let h = h.trim().to_ascii_lowercase();
                if !h.is_empty() {
                    own.push(h);
                }
            }
        } else {
            own.push(match bind {
                std::net::IpAddr::V6(v6) => format!("[{v6}]"),
                std::net::IpAddr::V4(v4) => v4.to_string(),
            });
        }
        Self {
            port,
            own,
            any_ip: bind.is_unspecified(),
            public: public.iter().filter_map(|p| split_authority(p)).collect(),
        }
    }

    /// The page's port.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// Whether `authority` (a Host header) names this page.
    pub fn allows(&self, authority: &str) -> bool {
        let Some((host, port)) = split_authority(authority) else {
            return false;
        };
        let ours = port == Some(self.port);
        (ours && self.own.contains(&host))
            || (ours
                && self.any_ip
                && host
                    .trim_start_matches('[')
                    .trim_end_matches(']')
                    .parse::<std::net::IpAddr>()
                    .is_ok())
            || self
                .public
                .iter()
                .any(|(h, p)| *h == host && (p.is_none() || *p == port))
    }

    /// Whether `origin` (an Origin header: `scheme://host[:port]`) is this page's.
    pub fn allows_origin(&self, origin: &str) -> bool {
        origin
            .strip_prefix("http://")
            .or_else(|| origin.strip_prefix("https://"))
            .is_some_and(|a| self.allows(a))
    }

    /// The names for a refusal's message.
    pub(super) fn describe(&self) -> String {
        let mut v: Vec<String> = self
            .own
            .iter()
            .map(|h| format!("{h}:{}", self.port))
            .collect();
        v.extend(self.public.iter().map(|(h, p)| match p {
            Some(p) => format!("{h}:{p}"),
            None => h.clone(),
        }));
        v.join(", ")
    }
}

/// Constant-time comparison of a presented token with the required one.
pub fn token_matches(presented: &str, required: &str) -> bool {
    // Equal lengths are compared in constant time; a length mismatch answers at once, which
    // tells only the length.
    presented.len() == required.len() && bool::from(presented.as_bytes().ct_eq(required.as_bytes()))
}

pub(super) fn presented_token(req: &Request, cookie: &str) -> Option<String> {
    let h = req.headers();
    if let Some(v) = h.get(header::AUTHORIZATION).and_then(|v| v.to_str().ok())
        && let Some(t) = v.strip_prefix("Bearer ")
    {
        return Some(t.trim().to_string());
    }
    for c in h
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
    {
        for part in c.split(';') {
            if let Some(t) = part.trim().strip_prefix(cookie)
                && let Some(t) = t.strip_prefix('=')
            {
                return Some(t.to_string());
            }
        }
    }
    req.uri().query().and_then(|q| {
        q.split('&')
            .find_map(|kv| kv.strip_prefix("token="))
            .map(str::to_string)
    })
}

pub(super) fn clip_text(s: &str) -> String {
    s.chars().take(60).collect()
}
