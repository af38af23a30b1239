//! The agent's metrics file (`metrics.csv`: a header, then `global_step,wall_time,key,value`
//! rows, appended while the run trains): the one reader every program uses.
//!
//! A live run may be writing the last line: only whole lines (ending in a newline) count, and a
//! line that does not parse as four fields (step, seconds, key, number) is skipped.

use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

/// One row of `metrics.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row<'a> {
    /// The agent's `global_step` when it was logged.
    pub step: u64,
    /// Seconds since the agent's process started (its `wall_time`).
    pub wall: f64,
    /// The metric's name (`charts/episodic_return`, `losses/value_loss`...).
    pub key: &'a str,
    /// Its value (may be NaN or infinite; callers filter).
    pub value: f64,
}

/// One line as a row (None: the header, a malformed line, or not four fields).
pub fn parse_row(line: &str) -> Option<Row<'_>> {
    let mut f = line.split(',');
    let (step, wall, key, value) = (f.next()?, f.next()?, f.next()?, f.next()?);
    if f.next().is_some() {
        return None;
    }
    Some(Row {
        step: step.parse().ok()?,
        wall: wall.parse().ok()?,
        key,
        value: value.parse().ok()?,
    })
}

/// The rows of a `metrics.csv` text, its whole lines only.
pub fn rows(text: &str) -> impl DoubleEndedIterator<Item = Row<'_>> {
    let whole = match text.rfind('\n') {
        Some(i) => &text[..=i],
        None => "",
    };
    whole.lines().filter_map(parse_row)
}

/// The last `bytes` of the file at `path`, from its first whole line on ("" when missing).
pub fn tail(path: &Path, bytes: u64) -> String {
    let Ok(mut f) = std::fs::File::open(path) else {
        return String::new();
    };
    let len = f.metadata().map(|m| m.len()).unwrap_or(0);
    let start = len.saturating_sub(bytes);
    let mut buf = Vec::new();
    if f.seek(SeekFrom::Start(start)).is_err() || f.read_to_end(&mut buf).is_err() {
        return String::new();
    }
    let text = String::from_utf8_lossy(&buf).into_owned();
    match (start > 0, text.find('\n')) {
        // Mid-file: the first line is cut.
        (true, Some(i)) => text[i + 1..].to_owned(),
        (true, None) => String::new(),
        (false, _) => text,
    }
}

/// The newest `global_step` in the file at `path` (0 when there is none).
pub fn last_step(path: &Path) -> u64 {
    rows(&tail(path, 4096)).next_back().map_or(0, |r| r.step)
}

/// The newest row of `key` in the file at `path` (step and value), looking at its tail first
/// and at the whole file only when the tail has none.
pub fn last_of(path: &Path, key: &str) -> Option<(u64, f64)> {
    let newest = |text: &str| {
        rows(text)
            .rev()
            .find(|r| r.key == key)
            .map(|r| (r.step, r.value))
    };
    newest(&tail(path, 64 * 1024)).or_else(|| newest(&std::fs::read_to_string(path).ok()?))
}

#[cfg(test)]
mod tests {
    use super::*;

    const CSV: &str = "global_step,wall_time,key,value\n\
        2048,1.5,charts/learning_rate,0.0003\n\
        2048,1.5,charts/recent_return,12.5\n\
        bad line\n\
        4096,3.0,charts/learning_rate,0.00029\n\
        4096,3.0,charts/recent_return,NaN\n\
        6144,4.5,charts/recent_return,20";

    #[test]
    fn rows_skip_the_header_malformed_lines_and_a_half_written_last_line() {
        let r: Vec<_> = rows(CSV).collect();
        assert_eq!(r.len(), 4);
        assert_eq!(
            r[0],
            Row {
                step: 2048,
                wall: 1.5,
                key: "charts/learning_rate",
                value: 0.0003
            }
        );
        assert!(r[3].value.is_nan());
        assert_eq!(parse_row("1,2,a,3,4"), None);
        assert_eq!(parse_row("global_step,wall_time,key,value"), None);
        assert_eq!(rows("no newline at all").count(), 0);
    }

    #[test]
    fn last_step_and_last_of_read_the_newest_whole_rows_of_a_file() {
        let d = std::env::temp_dir().join(format!("rlhps-run-metrics-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join("metrics.csv");
        std::fs::write(&p, CSV).unwrap();
        assert_eq!(last_step(&p), 4096);
        assert_eq!(last_of(&p, "charts/learning_rate"), Some((4096, 0.00029)));
        assert!(last_of(&p, "charts/recent_return").unwrap().1.is_nan());
        assert_eq!(last_of(&p, "losses/none"), None);
        // A long file: the tail starts mid-line, the key's newest row is found all the same.
        let mut long = String::from("global_step,wall_time,key,value\n1,0.1,charts/rare,7\n");
        for i in 2..20_000 {
            long.push_str(&format!("{i},0.2,charts/often,1\n"));
        }
        std::fs::write(&p, &long).unwrap();
        assert_eq!(last_step(&p), 19_999);
        assert_eq!(last_of(&p, "charts/rare"), Some((1, 7.0)));
        assert_eq!(last_step(&d.join("missing.csv")), 0);
        std::fs::remove_dir_all(&d).unwrap();
    }
}
