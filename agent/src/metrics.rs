//! Scalar metrics logger for the PPO trainer: a CSV file and a TensorBoard event file.
//!
//! Layout of a run directory `dir`:
//! - `dir/metrics.csv`: long format, header `global_step,wall_time,key,value`, one row per
//!   scalar per [`Metrics::dump`]; `wall_time` is Unix seconds (f64), keys look like
//!   `charts/episodic_return` or `losses/value_loss`.
//! - `dir/tb/events.out.tfevents.<unix_secs>.<hostname>.rlhps`: TFRecord stream of
//!   hand-encoded `tensorflow.Event` protobufs. Each record is `u64 LE length`,
//!   `u32 LE masked crc32c(length bytes)`, `data`, `u32 LE masked crc32c(data)`. The first
//!   Event holds `file_version = "brain.Event:2"`; each dump then writes one Event with
//!   `wall_time`, `step` and a Summary holding one `simple_value` (f32) per buffered key.
//!   A resumed run ([`Metrics::append`]) starts a new event file; TensorBoard merges them.

use anyhow::{Context, Result};
use std::fs::{self, File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// Header line of `metrics.csv`.
pub const CSV_HEADER: &str = "global_step,wall_time,key,value";

/// Buffers scalars with [`Metrics::record`] and writes them to both sinks on [`Metrics::dump`].
/// Scalars still buffered when it is dropped are lost.
pub struct Metrics {
    csv: (BufWriter<File>, PathBuf),
    tb: (BufWriter<File>, PathBuf),
    pending: Vec<(String, f64)>,
}

impl Metrics {
    /// Starts a fresh run in `dir` (created if missing), truncating any `metrics.csv`.
    pub fn create(dir: &Path) -> Result<Metrics> {
        Self::open(dir, false)
    }

    /// Reopens `dir` for a resumed run: appends to `metrics.csv` (writing the header only if
    /// the file is new or empty) and starts a new TensorBoard event file.
    pub fn append(dir: &Path) -> Result<Metrics> {
        Self::open(dir, true)
    }

    fn open(dir: &Path, append: bool) -> Result<Metrics> {
        let tb_dir = dir.join("tb");
        fs::create_dir_all(&tb_dir).with_context(|| format!("creating {}", tb_dir.display()))?;
        let csv_path = dir.join(rlhps_shared::dir::METRICS);
        let fresh = !append || !fs::metadata(&csv_path).is_ok_and(|md| md.len() > 0);
        let secs = wall_time() as u64;
        let name = format!("events.out.tfevents.{secs}.{}.rlhps", hostname());
        let mut m = Metrics {
            csv: writer(csv_path, append)?,
            // Append: two runs started in the same second share one file, which stays valid.
            tb: writer(tb_dir.join(name), true)?,
            pending: Vec::new(),
        };
        if fresh {
            let res = writeln!(m.csv.0, "{CSV_HEADER}");
            res.with_context(|| format!("writing {}", m.csv.1.display()))?;
        }
        let mut event = Vec::new();
        put_double(&mut event, 1, wall_time());
        put_bytes(&mut event, 3, b"brain.Event:2");
        m.write_event(&event)?;
        m.flush()?;
        Ok(m)
    }

    /// Buffers `value` under `key` until the next [`Metrics::dump`]; a repeated key overwrites.
    pub fn record(&mut self, key: &str, value: f64) {
        match self.pending.iter_mut().find(|(k, _)| k == key) {
            Some(slot) => slot.1 = value,
            None => self.pending.push((key.to_owned(), value)),
        }
    }

    /// Writes every buffered scalar at `step` to the CSV and the event file, then flushes both.
    /// Does nothing when no scalar is buffered.
    pub fn dump(&mut self, step: u64) -> Result<()> {
        if self.pending.is_empty() {
            return Ok(());
        }
        let wall = wall_time();
        let mut summary = Vec::new();
        for (key, value) in std::mem::take(&mut self.pending) {
            let res = writeln!(self.csv.0, "{step},{wall},{},{value}", csv_field(&key));
            res.with_context(|| format!("writing {}", self.csv.1.display()))?;
            let mut v = Vec::new();
            put_bytes(&mut v, 1, key.as_bytes()); // Value.tag
            v.push(2 << 3 | 5); // Value.simple_value: fixed32 float
            v.extend_from_slice(&(value as f32).to_le_bytes());
            put_bytes(&mut summary, 1, &v); // Summary.value
        }
        let mut event = Vec::new();
        put_double(&mut event, 1, wall); // Event.wall_time
        put_varint(&mut event, 2 << 3); // Event.step: int64 varint
        put_varint(&mut event, step);
        put_bytes(&mut event, 5, &summary); // Event.summary
        self.write_event(&event)?;
        self.flush()
    }

    fn write_event(&mut self, data: &[u8]) -> Result<()> {
        let len = (data.len() as u64).to_le_bytes();
        let mut rec = Vec::with_capacity(data.len() + 16);
        rec.extend_from_slice(&len);
        rec.extend_from_slice(&masked_crc(&len).to_le_bytes());
        rec.extend_from_slice(data);
        rec.extend_from_slice(&masked_crc(data).to_le_bytes());
        let res = self.tb.0.write_all(&rec);
        res.with_context(|| format!("writing {}", self.tb.1.display()))
    }

    fn flush(&mut self) -> Result<()> {
        for (w, path) in [&mut self.csv, &mut self.tb] {
            let res = w.flush();
            res.with_context(|| format!("flushing {}", path.display()))?;
        }
        Ok(())
    }
}

/// Opens `path` for writing (appending or truncating), keeping the path for error context.
fn writer(path: PathBuf, append: bool) -> Result<(BufWriter<File>, PathBuf)> {
    let mut opts = OpenOptions::new();
    opts.create(true).write(true);
    let file = opts.append(append).truncate(!append).open(&path);
    let file = file.with_context(|| format!("opening {}", path.display()))?;
    Ok((BufWriter::new(file), path))
}

fn wall_time() -> f64 {
    let now = SystemTime::now().duration_since(UNIX_EPOCH);
    now.unwrap_or_default().as_secs_f64()
}

fn hostname() -> String {
    let raw = fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default();
    let ok = |c: &char| c.is_ascii_alphanumeric() || *c == '-' || *c == '_';
    let name: String = raw.trim().chars().filter(ok).collect();
    if name.is_empty() {
        "localhost".into()
    } else {
        name
    }
}

/// Quotes a CSV field when it holds a comma, quote or line break.
fn csv_field(s: &str) -> String {
    match s.contains([',', '"', '\n', '\r']) {
        true => format!("\"{}\"", s.replace('"', "\"\"")),
        false => s.to_owned(),
    }
}

fn masked_crc(data: &[u8]) -> u32 {
    let crc = crc32c::crc32c(data);
    crc.rotate_right(15).wrapping_add(0xa282_ead8) // rotate_right(15) == (crc >> 15) | (crc << 17)
}

fn put_varint(buf: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        buf.push((v as u8) | 0x80);
        v >>= 7;
    }
    buf.push(v as u8);
}

fn put_double(buf: &mut Vec<u8>, field: u64, v: f64) {
    put_varint(buf, field << 3 | 1);
    buf.extend_from_slice(&v.to_le_bytes());
}

fn put_bytes(buf: &mut Vec<u8>, field: u64, data: &[u8]) {
    put_varint(buf, field << 3 | 2);
    put_varint(buf, data.len() as u64);
    buf.extend_from_slice(data);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every TFRecord of every event file under `dir/tb`, asserting both crcs.
    fn read_records(dir: &Path) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        for entry in fs::read_dir(dir.join("tb")).unwrap() {
            let bytes = fs::read(entry.unwrap().path()).unwrap();
            let mut rest = &bytes[..];
            while !rest.is_empty() {
                let word = |i: usize| u32::from_le_bytes(rest[i..i + 4].try_into().unwrap());
                let len = u64::from_le_bytes(rest[..8].try_into().unwrap()) as usize;
                assert_eq!(word(8), masked_crc(&rest[..8]), "length crc");
                assert_eq!(word(12 + len), masked_crc(&rest[12..12 + len]), "data crc");
                out.push(rest[12..12 + len].to_vec());
                rest = &rest[16 + len..];
            }
        }
        out
    }

    #[test]
    fn writes_csv_and_event_file_and_appends() {
        let unique = format!("rlhps-metrics-{}-{}", std::process::id(), wall_time());
        let dir = std::env::temp_dir().join(unique);
        let mut m = Metrics::create(&dir).unwrap();
        for step in [0u64, 128, 256] {
            m.record("charts/episodic_return", step as f64 * 0.5);
            m.record("losses/value_loss", 1.25);
            m.dump(step).unwrap();
        }
        m.dump(300).unwrap(); // nothing buffered: no row, no record
        drop(m);
        let mut m = Metrics::append(&dir).unwrap();
        m.record("charts/episodic_return", -3.0);
        m.dump(384).unwrap();
        drop(m);

        let csv = fs::read_to_string(dir.join("metrics.csv")).unwrap();
        let mut lines = csv.lines();
        assert_eq!(lines.next(), Some(CSV_HEADER));
        let rows: Vec<String> = lines
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                assert!(f.len() == 4 && f[1].parse::<f64>().unwrap() > 1e9, "{l}");
                format!("{},{},{}", f[0], f[2], f[3])
            })
            .collect();
        let want = [
            "0,charts/episodic_return,0",
            "0,losses/value_loss,1.25",
            "128,charts/episodic_return,64",
            "128,losses/value_loss,1.25",
            "256,charts/episodic_return,128",
            "256,losses/value_loss,1.25",
            "384,charts/episodic_return,-3",
        ];
        assert_eq!(rows, want);

        let recs = read_records(&dir);
        assert_eq!(recs.len(), 2 + 4); // two file_version events, four scalar events
        let has = |r: &&Vec<u8>, s: &[u8]| r.windows(s.len()).any(|w| w == s);
        let versions = recs.iter().filter(|r| has(r, b"brain.Event:2"));
        assert_eq!(versions.count(), 2);
        let first = recs.iter().find(|r| has(r, b"losses/value_loss"));
        let first = first.unwrap();
        assert_eq!(first[..1], [0x09], "wall_time double");
        assert_eq!(first[9..11], [0x10, 0x00], "step 0 varint");
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn encodes_crc_varints_and_csv() {
        // From tensorboard.summary.writer.record_writer.masked_crc32c.
        assert_eq!(masked_crc(b"123456789"), 0xc78a_b0e5);
        let mut b = Vec::new();
        put_varint(&mut b, 300);
        assert_eq!(b, [0xac, 0x02]);
        assert_eq!(csv_field("a,b\"c"), "\"a,b\"\"c\"");
        assert_eq!(csv_field("charts/x"), "charts/x");
    }
}
