//! How the report writes its cells: the paper's order of conditions and robots, a robot's name
//! as the paper writes it, an estimate with its interval. Shared by every table (`report`,
//! `teachers`, `levers`) and the plots.

use crate::grid::ROBOTS;
use crate::stats::Estimate;

/// The conditions in the paper's order; any other sorts after them by name.
pub(crate) const ORDER: [&str; 7] = [
    "ppo",
    "rlhp-700",
    "rlhp-1400",
    "rlhps-700",
    "rlhps-1400",
    "demo30-1400",
    "demo50-1400",
];

pub(crate) fn order_key(c: &str) -> (usize, String) {
    (
        ORDER.iter().position(|o| *o == c).unwrap_or(ORDER.len()),
        c.to_string(),
    )
}

pub(crate) fn robot_key(r: &str) -> (usize, String) {
    (
        ROBOTS.iter().position(|o| *o == r).unwrap_or(ROBOTS.len()),
        r.to_string(),
    )
}

/// The robot's name as the paper writes it (`halfcheetah` -> `HalfCheetah`).
pub(crate) fn robot_title(r: &str) -> String {
    match r {
        "hopper" => "Hopper".into(),
        "walker2d" => "Walker2d".into(),
        "halfcheetah" => "HalfCheetah".into(),
        "swimmer" => "Swimmer".into(),
        "ant" => "Ant".into(),
        o => o.to_string(),
    }
}

/// `value [lo, hi]` with `digits` decimals (`n/a` when not finite).
pub(crate) fn fmt_est(e: &Estimate, digits: usize) -> String {
    if !e.value.is_finite() {
        return "n/a".into();
    }
    format!("{:.d$} [{:.d$}, {:.d$}]", e.value, e.lo, e.hi, d = digits)
}
