//! Storing a label (validated, idempotent, committed before it returns) and reading labels back.

use rusqlite::{OptionalExtension, TransactionBehavior, params};

use super::preference::same_label;
use super::rows::{RawRow, SELECT_COLUMNS, f32s_to_le_bytes, now_unix_ms};
use super::{DbError, PreferenceDb, Result, StoredPreference};

/// What [`PreferenceDb::insert`] did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InsertOutcome {
    /// The label was new and is now committed.
    Inserted,
    /// The identical label was already stored; nothing changed.
    Duplicate,
}

impl PreferenceDb {
    /// Stores one label durably.
    ///
    /// Validates first ([`StoredPreference::validate`]); an invalid label is
    /// [`DbError::Invalid`] and nothing is written. The same label again
    /// (same `label_id`, identical content) is [`InsertOutcome::Duplicate`];
    /// a different label under a stored `label_id` is [`DbError::Conflict`]
    /// and the stored one is kept. Returns only after the transaction has
    /// committed (and, with `synchronous=FULL`, reached the disk), so the
    /// caller may acknowledge the label as soon as this returns `Ok`.
    pub fn insert(&mut self, p: &StoredPreference) -> Result<InsertOutcome> {
        p.validate()?;
        let path = self.path.as_path();
        let left_obs = f32s_to_le_bytes(&p.left_obs);
        let left_act = f32s_to_le_bytes(&p.left_act);
        let right_obs = f32s_to_le_bytes(&p.right_obs);
        let right_act = f32s_to_le_bytes(&p.right_act);

        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(DbError::sqlite(path, "starting an insert"))?;
        let existing = {
            let mut stmt = tx
                .prepare_cached(&format!(
                    "SELECT {SELECT_COLUMNS} FROM preferences WHERE label_id = ?1"
                ))
                .map_err(DbError::sqlite(path, "looking up a label"))?;
            stmt.query_row([p.label_id.cast_signed()], RawRow::read)
                .optional()
                .map_err(DbError::sqlite(path, "looking up a label"))?
        };
        if let Some(stored) = existing {
            // The transaction rolls back on drop; it wrote nothing.
            let (_, stored) = stored.decode(path)?;
            return if same_label(&stored, p) {
                Ok(InsertOutcome::Duplicate)
            } else {
                Err(DbError::Conflict {
                    label_id: p.label_id,
                })
            };
        }
        {
            let mut stmt = tx
                .prepare_cached(
                    "INSERT INTO preferences (label_id, z, labeler_kind, left_segment_id, \
                     right_segment_id, created_unix_ms, received_unix_ms, len, obs_dim, act_dim, \
                     left_obs, left_act, right_obs, right_act, teacher) \
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15)",
                )
                .map_err(DbError::sqlite(path, "inserting a label"))?;
            stmt.execute(params![
                p.label_id.cast_signed(),
                // `+ 0.0` turns -0.0 into 0.0, as SQLite would anyway.
                f64::from(p.z + 0.0),
                p.labeler_kind,
                p.left_segment_id.cast_signed(),
                p.right_segment_id.cast_signed(),
                p.created_unix_ms,
                now_unix_ms(),
                i64::from(p.len),
                i64::from(p.obs_dim),
                i64::from(p.act_dim),
                left_obs,
                left_act,
                right_obs,
                right_act,
                p.teacher,
            ])
            .map_err(DbError::sqlite(path, "inserting a label"))?;
        }
        tx.commit()
            .map_err(DbError::sqlite(path, "committing a label"))?;
        Ok(InsertOutcome::Inserted)
    }

    /// Number of stored labels.
    pub fn count(&self) -> Result<u64> {
        let n: i64 = self
            .conn
            .query_row("SELECT count(*) FROM preferences", [], |row| row.get(0))
            .map_err(DbError::sqlite(&self.path, "counting labels"))?;
        Ok(n.cast_unsigned())
    }

    /// Number of stored labels per `labeler_kind`, sorted by kind.
    pub fn counts_by_kind(&self) -> Result<Vec<(String, u64)>> {
        let err = || DbError::sqlite(&self.path, "counting labels by kind");
        let mut stmt = self
            .conn
            .prepare_cached(
                "SELECT labeler_kind, count(*) FROM preferences \
                 GROUP BY labeler_kind ORDER BY labeler_kind",
            )
            .map_err(err())?;
        let rows = stmt
            .query_map([], |row| {
                Ok((
                    row.get::<_, String>(0)?,
                    row.get::<_, i64>(1)?.cast_unsigned(),
                ))
            })
            .map_err(err())?;
        rows.collect::<rusqlite::Result<Vec<_>>>().map_err(err())
    }

    /// Number of stored labels per teacher, sorted by teacher (`unrecorded`: stored before
    /// teachers were recorded).
    pub fn counts_by_teacher(&self) -> Result<Vec<(String, u64)>> {
        let err = || DbError::sqlite(&self.path, "counting labels by teacher");
        let mut stmt = self
            .conn
            .prepare_cached(
                "SELECT teacher, count(*) FROM preferences GROUP BY teacher ORDER BY teacher",
            )
            .map_err(err())?;
        let rows = stmt
            .query_map([], |row| {
                Ok((
                    row.get::<_, String>(0)?,
                    row.get::<_, i64>(1)?.cast_unsigned(),
                ))
            })
            .map_err(err())?;
        rows.collect::<rusqlite::Result<Vec<_>>>().map_err(err())
    }

    /// Whether a label with this id is stored.
    pub fn contains(&self, label_id: u64) -> Result<bool> {
        self.conn
            .query_row(
                "SELECT EXISTS (SELECT 1 FROM preferences WHERE label_id = ?1)",
                [label_id.cast_signed()],
                |row| row.get(0),
            )
            .map_err(DbError::sqlite(&self.path, "looking up a label"))
    }

    /// Every stored label, in insertion order.
    pub fn load_all(&self) -> Result<Vec<StoredPreference>> {
        Ok(self
            .load_since(i64::MIN)?
            .into_iter()
            .map(|(_, p)| p)
            .collect())
    }

    /// The labels stored after the row `after_rowid`, in insertion order,
    /// each with its rowid (`seq`). Pass 0 for all rows, then the last rowid
    /// seen to fetch only newer labels (incremental training). Rowids only
    /// grow, so no label is skipped or returned twice.
    pub fn load_since(&self, after_rowid: i64) -> Result<Vec<(i64, StoredPreference)>> {
        let path = self.path.as_path();
        let err = || DbError::sqlite(path, "loading labels");
        let mut stmt = self
            .conn
            .prepare_cached(&format!(
                "SELECT {SELECT_COLUMNS} FROM preferences WHERE seq > ?1 ORDER BY seq"
            ))
            .map_err(err())?;
        let rows = stmt.query_map([after_rowid], RawRow::read).map_err(err())?;
        let mut out = Vec::new();
        for row in rows {
            out.push(row.map_err(err())?.decode(path)?);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::db::test_util::{TempDb, assert_bit_exact, raw, sample};
    use std::io::{BufRead, BufReader};
    use std::path::Path;
    use std::process::{Command, Stdio};
    use std::sync::mpsc;
    use std::time::Duration;

    #[test]
    fn round_trip_is_bit_exact_and_in_insertion_order() {
        let tmp = TempDb::new("roundtrip");
        let mut db = PreferenceDb::open(&tmp.0).unwrap();
        let ids = [
            u64::MAX,
            7,
            1 << 63,
            0,
            i64::MAX as u64,
            i64::MAX as u64 + 2,
            3,
        ];
        let zs = [0.0, 1.0, 0.5, 0.1, 0.999_999_94, 1.0e-30, 0.75];
        let mut stored = Vec::new();
        for (i, (&id, &z)) in ids.iter().zip(&zs).enumerate() {
            let mut p = sample(id, 3 + i as u32, 17, 6);
            p.z = z;
            p.labeler_kind = format!("kind-ü-{i}");
            p.created_unix_ms = if i % 2 == 0 { i64::MIN + i as i64 } else { -5 };
            assert_eq!(db.insert(&p).unwrap(), InsertOutcome::Inserted);
            stored.push(p);
        }
        let loaded = db.load_all().unwrap();
        assert_eq!(loaded.len(), stored.len());
        for (a, b) in stored.iter().zip(&loaded) {
            assert_bit_exact(a, b);
        }
        assert_eq!(db.count().unwrap(), ids.len() as u64);
        for &id in &ids {
            assert!(db.contains(id).unwrap());
        }
        assert!(!db.contains(8).unwrap());
        assert!(!db.contains(u64::MAX - 1).unwrap());

        // The bytes on disk are little-endian f32s.
        let blob: Vec<u8> = raw(&tmp.0)
            .query_row(
                "SELECT left_obs FROM preferences WHERE label_id = ?1",
                [u64::MAX.cast_signed()],
                |r| r.get(0),
            )
            .unwrap();
        assert_eq!(blob.len(), 4 * 3 * 17);
        assert_eq!(blob[..4], stored[0].left_obs[0].to_le_bytes());
    }

    #[test]
    fn negative_zero_z_is_stored_as_zero() {
        let tmp = TempDb::new("negzero");
        let mut db = PreferenceDb::open(&tmp.0).unwrap();
        let mut p = sample(1, 2, 3, 1);
        p.z = -0.0;
        assert_eq!(db.insert(&p).unwrap(), InsertOutcome::Inserted);
        let loaded = db.load_all().unwrap();
        assert_eq!(loaded[0].z.to_bits(), 0.0_f32.to_bits());
        // Resending the same label (with -0.0 again) is still a duplicate.
        assert_eq!(db.insert(&p).unwrap(), InsertOutcome::Duplicate);
        p.z = 0.0;
        assert_eq!(db.insert(&p).unwrap(), InsertOutcome::Duplicate);
    }

    #[test]
    fn duplicate_insert_is_idempotent() {
        let tmp = TempDb::new("dup");
        let mut db = PreferenceDb::open(&tmp.0).unwrap();
        let p = sample(u64::MAX - 3, 5, 4, 2);
        assert_eq!(db.insert(&p).unwrap(), InsertOutcome::Inserted);
        assert_eq!(db.insert(&p).unwrap(), InsertOutcome::Duplicate);
        assert_eq!(db.insert(&p.clone()).unwrap(), InsertOutcome::Duplicate);
        assert_eq!(db.count().unwrap(), 1);
        assert_bit_exact(&db.load_all().unwrap()[0], &p);
    }

    #[test]
    fn conflicting_content_is_refused_and_stored_label_kept() {
        let tmp = TempDb::new("conflict");
        let mut db = PreferenceDb::open(&tmp.0).unwrap();
        let p = sample(42, 4, 3, 2);
        db.insert(&p).unwrap();

        let mut variants = Vec::new();
        let mut q = p.clone();
        q.z = 0.75;
        variants.push(q);
        let mut q = p.clone();
        q.labeler_kind = "synthetic".to_owned();
        variants.push(q);
        let mut q = p.clone();
        q.right_segment_id ^= 1;
        variants.push(q);
        let mut q = p.clone();
        q.created_unix_ms += 1;
        variants.push(q);
        // Same numeric value, different bits: still a different label.
        let mut q = p.clone();
        let i = q
            .left_obs
            .iter()
            .position(|v| v.to_bits() == 0)
            .unwrap_or(0);
        q.left_obs[i] = -q.left_obs[i];
        if q.left_obs[i].to_bits() == p.left_obs[i].to_bits() {
            q.left_obs[i] = 1.0;
        }
        variants.push(q);
        let mut q = p.clone();
        q.right_act[7] = f32::from_bits(q.right_act[7].to_bits() ^ 1);
        variants.push(q);
        // Same arrays, other shape.
        let mut q = p.clone();
        q.len = 2;
        q.obs_dim = 6;
        q.act_dim = 4;
        variants.push(q);

        for q in &variants {
            match db.insert(q) {
                Err(DbError::Conflict { label_id }) => assert_eq!(label_id, 42),
                other => panic!("expected Conflict, got {other:?}"),
            }
        }
        assert_eq!(db.count().unwrap(), 1);
        assert_bit_exact(&db.load_all().unwrap()[0], &p);
        let msg = DbError::Conflict { label_id: 42 }.to_string();
        assert!(
            msg.contains("label 42") && msg.contains("new label_id"),
            "{msg}"
        );
    }

    #[test]
    fn reopen_after_drop_sees_everything() {
        let tmp = TempDb::new("reopen");
        let labels: Vec<_> = (0..20).map(|i| sample(1000 + i, 2, 5, 3)).collect();
        {
            let mut db = PreferenceDb::open(&tmp.0).unwrap();
            for p in &labels[..10] {
                db.insert(p).unwrap();
            }
        }
        {
            let mut db = PreferenceDb::open(&tmp.0).unwrap();
            assert_eq!(db.count().unwrap(), 10);
            for p in &labels[10..] {
                db.insert(p).unwrap();
            }
            // Re-sent after a restart: still recognised.
            assert_eq!(db.insert(&labels[3]).unwrap(), InsertOutcome::Duplicate);
        }
        let db = PreferenceDb::open(&tmp.0).unwrap();
        let loaded = db.load_all().unwrap();
        assert_eq!(loaded.len(), 20);
        for (a, b) in labels.iter().zip(&loaded) {
            assert_bit_exact(a, b);
        }
    }

    #[test]
    fn concurrent_writers_lose_nothing() {
        let tmp = TempDb::new("writers");
        drop(PreferenceDb::open(&tmp.0).unwrap());
        let handles: Vec<_> = (0..3_u64)
            .map(|t| {
                let path = tmp.0.clone();
                std::thread::spawn(move || {
                    let mut db = PreferenceDb::open(&path).unwrap();
                    for i in 0..30 {
                        // Every thread also re-sends labels of the others.
                        let id = (i * 3 + t) % 60;
                        db.insert(&sample(id, 2, 2, 1)).unwrap();
                    }
                })
            })
            .collect();
        for h in handles {
            h.join().unwrap();
        }
        let db = PreferenceDb::open(&tmp.0).unwrap();
        let expected: std::collections::BTreeSet<u64> = (0..3)
            .flat_map(|t| (0..30).map(move |i| (i * 3 + t) % 60))
            .collect();
        assert_eq!(db.count().unwrap(), expected.len() as u64);
        for id in expected {
            assert_bit_exact(
                db.load_all()
                    .unwrap()
                    .iter()
                    .find(|p| p.label_id == id)
                    .unwrap(),
                &sample(id, 2, 2, 1),
            );
        }
    }

    #[test]
    fn counts_by_kind_groups_labels() {
        let tmp = TempDb::new("kinds");
        let mut db = PreferenceDb::open(&tmp.0).unwrap();
        assert!(db.counts_by_kind().unwrap().is_empty());
        for (i, kind) in [
            "synthetic",
            "human",
            "synthetic",
            "human",
            "synthetic",
            "oracle",
        ]
        .iter()
        .enumerate()
        {
            let mut p = sample(i as u64, 1, 1, 1);
            p.labeler_kind = (*kind).to_owned();
            db.insert(&p).unwrap();
        }
        assert_eq!(
            db.counts_by_kind().unwrap(),
            vec![
                ("human".to_owned(), 2),
                ("oracle".to_owned(), 1),
                ("synthetic".to_owned(), 3),
            ]
        );
        assert_eq!(db.count().unwrap(), 6);
    }

    #[test]
    fn load_since_returns_only_newer_rows() {
        let tmp = TempDb::new("since");
        let mut db = PreferenceDb::open(&tmp.0).unwrap();
        assert!(db.load_since(0).unwrap().is_empty());
        let first: Vec<_> = [u64::MAX, 5, 1 << 63]
            .iter()
            .map(|&id| sample(id, 2, 3, 1))
            .collect();
        for p in &first {
            db.insert(p).unwrap();
        }
        let all = db.load_since(0).unwrap();
        assert_eq!(all.len(), 3);
        assert!(all.windows(2).all(|w| w[0].0 < w[1].0));
        for ((_, a), b) in all.iter().zip(&first) {
            assert_bit_exact(a, b);
        }
        let last = all[2].0;
        assert!(db.load_since(last).unwrap().is_empty());
        db.insert(&sample(2, 2, 3, 1)).unwrap();
        db.insert(&first[0]).unwrap(); // duplicate: no new row
        let newer = db.load_since(last).unwrap();
        assert_eq!(newer.len(), 1);
        assert!(newer[0].0 > last);
        assert_eq!(newer[0].1.label_id, 2);
        let tail = db.load_since(all[0].0).unwrap();
        assert_eq!(
            tail.iter().map(|(_, p)| p.label_id).collect::<Vec<_>>(),
            vec![5, 1 << 63, 2]
        );
    }

    const KILL_CHILD_ENV: &str = "RLHPS_DB_TEST_KILL_CHILD_PATH";
    const KILL_ACKS: usize = 40;

    /// Run by [`kill9_loses_no_acknowledged_label`] as a child process: it
    /// inserts labels forever, printing `ACK id` after each commit.
    #[test]
    #[ignore = "helper process of kill9_loses_no_acknowledged_label"]
    fn kill9_child_writer() {
        let Some(path) = std::env::var_os(KILL_CHILD_ENV) else {
            return;
        };
        let mut db = PreferenceDb::open(Path::new(&path)).unwrap();
        for id in 0.. {
            db.insert(&sample(id, 8, 11, 3)).unwrap();
            println!("ACK {id}");
        }
    }

    #[test]
    fn kill9_loses_no_acknowledged_label() {
        let tmp = TempDb::new("kill9");
        let module = module_path!();
        let module = module.split_once("::").map_or(module, |(_, rest)| rest);
        let mut child = Command::new(std::env::current_exe().unwrap())
            .args([
                &format!("{module}::kill9_child_writer"),
                "--exact",
                "--ignored",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(KILL_CHILD_ENV, &tmp.0)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if let Some(id) = line.strip_prefix("ACK ")
                    && tx.send(id.parse::<u64>().unwrap()).is_err()
                {
                    break;
                }
            }
        });
        let mut acked = Vec::new();
        while acked.len() < KILL_ACKS {
            match rx.recv_timeout(Duration::from_secs(60)) {
                Ok(id) => acked.push(id),
                Err(e) => {
                    let _ = child.kill();
                    panic!("child writer stopped after {} acks: {e}", acked.len());
                }
            }
        }
        // SIGKILL, most likely in the middle of a transaction.
        child.kill().unwrap();
        child.wait().unwrap();

        let db = PreferenceDb::open(&tmp.0).unwrap();
        for &id in &acked {
            assert!(db.contains(id).unwrap(), "acknowledged label {id} lost");
        }
        let loaded = db.load_all().unwrap();
        assert!(loaded.len() >= acked.len());
        for (i, p) in loaded.iter().enumerate() {
            assert_bit_exact(p, &sample(i as u64, 8, 11, 3));
        }
    }
}
