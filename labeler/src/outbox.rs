//! The labeler's durable record (`labeler-outbox.sqlite` in the run folder): every label made
//! (for the schedule's count and the scaled oracle's return history, across restarts and swaps)
//! and every label not yet acknowledged by the predictor, with its whole message, so it is resent
//! after any restart. A label is committed here before it is first sent.

use std::path::Path;

use anyhow::Context;
use rusqlite::{Connection, OptionalExtension, params};

use rlhps_shared::files::unix_ms;
use rlhps_shared::wire::{self, MAGIC, PreferenceHeader, TEACHER_LEN, WIRE_VERSION};

/// The teacher recorded for a label from before teachers were recorded.
pub const UNRECORDED_TEACHER: &str = "unrecorded";

/// One label as kept for resending.
#[derive(Debug, Clone, PartialEq)]
pub struct Pending {
    /// The message header.
    pub header: PreferenceHeader,
    /// Its payload (both clips' obs and act).
    pub payload: Vec<f32>,
}

/// A label as the outbox recorded it (for the estimator's fit).
#[derive(Debug, Clone, PartialEq)]
pub struct MadeLabel {
    /// Kind that gave it.
    pub kind: String,
    /// Weight on the left clip.
    pub z: f64,
    /// True returns of both clips (the synthetic teachers' input).
    pub left_return: f64,
    /// See `left_return`.
    pub right_return: f64,
    /// Steps per clip (0 when the clips were not asked for or not kept).
    pub len: usize,
    /// Both clips, `[left obs, left act, right obs, right act]`, when asked for and kept.
    pub clips: Option<Vec<f32>>,
}

/// The outbox database.
pub struct Outbox {
    conn: Connection,
}

fn blob(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn floats(b: &[u8]) -> Vec<f32> {
    b.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

impl Outbox {
    /// Opens (creating if needed) the outbox at `path`.
    pub fn open(path: &Path) -> anyhow::Result<Self> {
        let conn = Connection::open(path)
            .with_context(|| format!("opening labeler outbox {}", path.display()))?;
        conn.busy_timeout(std::time::Duration::from_secs(5))?;
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "synchronous", "FULL")?;
        conn.execute_batch(
            "CREATE TABLE IF NOT EXISTS made (
                 label_id INTEGER PRIMARY KEY, kind TEXT NOT NULL, z REAL NOT NULL,
                 left_segment_id INTEGER NOT NULL, right_segment_id INTEGER NOT NULL,
                 left_return REAL NOT NULL, right_return REAL NOT NULL, created_unix_ms INTEGER NOT NULL);
             CREATE TABLE IF NOT EXISTS pending (
                 label_id INTEGER PRIMARY KEY, z REAL NOT NULL, kind INTEGER NOT NULL,
                 left_segment_id INTEGER NOT NULL, right_segment_id INTEGER NOT NULL,
                 created_unix_ms INTEGER NOT NULL, robot INTEGER NOT NULL, len INTEGER NOT NULL,
                 obs_dim INTEGER NOT NULL, act_dim INTEGER NOT NULL, payload BLOB NOT NULL,
                 last_sent_unix_ms INTEGER NOT NULL);
             CREATE TABLE IF NOT EXISTS clips (
                 label_id INTEGER PRIMARY KEY, len INTEGER NOT NULL, obs_dim INTEGER NOT NULL,
                 act_dim INTEGER NOT NULL, payload BLOB NOT NULL);",
        )
        .with_context(|| format!("creating the outbox schema in {}", path.display()))?;
        // Outboxes from before the estimator lack `made.base_z`: add it (NULL for old labels).
        let has_base_z = conn
            .prepare("SELECT 1 FROM pragma_table_info('made') WHERE name = 'base_z'")?
            .exists([])?;
        if !has_base_z {
            conn.execute_batch("ALTER TABLE made ADD COLUMN base_z REAL")
                .with_context(|| format!("upgrading the outbox schema in {}", path.display()))?;
        }
        // Outboxes from before the teachers lack `teacher` in `made` and `pending`: add it (NULL,
        // read as "unrecorded", for old labels).
        for table in ["made", "pending"] {
            let has_teacher = conn
                .prepare(&format!(
                    "SELECT 1 FROM pragma_table_info('{table}') WHERE name = 'teacher'"
                ))?
                .exists([])?;
            if !has_teacher {
                conn.execute_batch(&format!("ALTER TABLE {table} ADD COLUMN teacher TEXT"))
                    .with_context(|| {
                        format!("upgrading the outbox schema in {}", path.display())
                    })?;
            }
        }
        Ok(Self { conn })
    }

    /// Records a new label, its clips and its message, in one transaction. `base_z` is the
    /// synthetic base's own answer beside an estimated label; the teacher is the header's.
    pub fn add(
        &mut self,
        p: &Pending,
        kind: &str,
        left_return: f64,
        right_return: f64,
        base_z: Option<f64>,
    ) -> anyhow::Result<()> {
        let h = &p.header;
        let teacher = wire::teacher_name(&h.teacher)
            .context("a label's teacher must be named (PreferenceHeader::set_teacher)")?;
        let tx = self.conn.transaction()?;
        tx.execute(
            "INSERT INTO made (label_id, kind, z, left_segment_id, right_segment_id, left_return,
                               right_return, created_unix_ms, base_z, teacher)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10)",
            params![
                h.label_id as i64,
                kind,
                h.z,
                h.left_segment_id as i64,
                h.right_segment_id as i64,
                left_return,
                right_return,
                h.created_unix_ms,
                base_z,
                teacher
            ],
        )?;
        tx.execute(
            "INSERT INTO clips VALUES (?1, ?2, ?3, ?4, ?5)",
            params![
                h.label_id as i64,
                h.len,
                h.obs_dim,
                h.act_dim,
                blob(&p.payload)
            ],
        )?;
        tx.execute(
            "INSERT INTO pending (label_id, z, kind, left_segment_id, right_segment_id,
                                  created_unix_ms, robot, len, obs_dim, act_dim, payload,
                                  last_sent_unix_ms, teacher)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, 0, ?12)",
            params![
                h.label_id as i64,
                h.z,
                h.kind,
                h.left_segment_id as i64,
                h.right_segment_id as i64,
                h.created_unix_ms,
                h.robot,
                h.len,
                h.obs_dim,
                h.act_dim,
                blob(&p.payload),
                teacher
            ],
        )?;
        tx.commit().context("committing a label to the outbox")?;
        Ok(())
    }

    /// The predictor acknowledged `label_id`: it no longer needs resending.
    pub fn acked(&self, label_id: u64) -> anyhow::Result<bool> {
        Ok(self.conn.execute(
            "DELETE FROM pending WHERE label_id = ?1",
            params![label_id as i64],
        )? > 0)
    }

    /// Notes that `label_id` was (re)sent now.
    pub fn sent(&self, label_id: u64) -> anyhow::Result<()> {
        self.conn.execute(
            "UPDATE pending SET last_sent_unix_ms = ?2 WHERE label_id = ?1",
            params![label_id as i64, unix_ms()],
        )?;
        Ok(())
    }

    /// Pending labels last sent more than `older_than_ms` ago (never-sent ones first).
    pub fn due(&self, older_than_ms: u64, limit: usize) -> anyhow::Result<Vec<Pending>> {
        let cutoff = unix_ms() - older_than_ms as i64;
        let mut stmt = self.conn.prepare(
            "SELECT label_id, z, kind, left_segment_id, right_segment_id, created_unix_ms, robot, len, obs_dim, act_dim, payload, teacher
             FROM pending WHERE last_sent_unix_ms <= ?1 ORDER BY last_sent_unix_ms, label_id LIMIT ?2",
        )?;
        let rows = stmt.query_map(params![cutoff, limit as i64], |r| {
            let teacher: Option<String> = r.get(11)?;
            Ok(Pending {
                header: PreferenceHeader {
                    magic: MAGIC,
                    version: WIRE_VERSION,
                    label_id: r.get::<_, i64>(0)? as u64,
                    z: r.get(1)?,
                    kind: r.get(2)?,
                    left_segment_id: r.get::<_, i64>(3)? as u64,
                    right_segment_id: r.get::<_, i64>(4)? as u64,
                    created_unix_ms: r.get(5)?,
                    robot: r.get(6)?,
                    len: r.get(7)?,
                    obs_dim: r.get(8)?,
                    act_dim: r.get(9)?,
                    teacher: teacher
                        .as_deref()
                        .and_then(wire::teacher_field)
                        .or_else(|| wire::teacher_field(UNRECORDED_TEACHER))
                        .unwrap_or([0; TEACHER_LEN]),
                },
                payload: floats(&r.get::<_, Vec<u8>>(10)?),
            })
        })?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    /// Labels made so far (all kinds, all labeler generations of this run).
    pub fn made_count(&self) -> anyhow::Result<u64> {
        Ok(self
            .conn
            .query_row("SELECT COUNT(*) FROM made", [], |r| r.get::<_, i64>(0))? as u64)
    }

    /// Creation times (Unix ms) of the newest `n` labels of `kind`, newest first.
    pub fn recent_times_ms(&self, kind: &str, n: usize) -> anyhow::Result<Vec<i64>> {
        let mut stmt = self.conn.prepare(
            "SELECT created_unix_ms FROM made WHERE kind = ?1 ORDER BY created_unix_ms DESC LIMIT ?2",
        )?;
        let rows = stmt.query_map(params![kind, n as i64], |r| r.get::<_, i64>(0))?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    /// Labels made by `kind`.
    pub fn count_kind(&self, kind: &str) -> anyhow::Result<u64> {
        Ok(self.conn.query_row(
            "SELECT COUNT(*) FROM made WHERE kind = ?1",
            params![kind],
            |r| r.get::<_, i64>(0),
        )? as u64)
    }

    /// Labels made by any kind but `kind`.
    pub fn count_not_kind(&self, kind: &str) -> anyhow::Result<u64> {
        Ok(self.conn.query_row(
            "SELECT COUNT(*) FROM made WHERE kind != ?1",
            params![kind],
            |r| r.get::<_, i64>(0),
        )? as u64)
    }

    /// Every label made by any kind but `kind`, oldest first, with its clips when `with_clips`
    /// (labels from before clips were kept have none).
    pub fn labels_not_kind(&self, kind: &str, with_clips: bool) -> anyhow::Result<Vec<MadeLabel>> {
        let mut stmt = self.conn.prepare(
            "SELECT m.kind, m.z, m.left_return, m.right_return, c.len, c.payload
             FROM made m LEFT JOIN clips c ON c.label_id = m.label_id AND ?2
             WHERE m.kind != ?1 ORDER BY m.rowid",
        )?;
        let rows = stmt.query_map(params![kind, with_clips], |r| {
            let payload: Option<Vec<u8>> = r.get(5)?;
            Ok(MadeLabel {
                kind: r.get(0)?,
                z: r.get(1)?,
                left_return: r.get(2)?,
                right_return: r.get(3)?,
                len: r.get::<_, Option<i64>>(4)?.unwrap_or(0) as usize,
                clips: payload.map(|b| floats(&b)),
            })
        })?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    /// Labels made per teacher (`unrecorded` for labels from before teachers were recorded),
    /// sorted by name.
    pub fn teachers(&self) -> anyhow::Result<Vec<(String, u64)>> {
        let mut stmt = self.conn.prepare(
            "SELECT COALESCE(teacher, ?1) AS t, COUNT(*) FROM made GROUP BY t ORDER BY t",
        )?;
        let rows = stmt.query_map(params![UNRECORDED_TEACHER], |r| {
            Ok((r.get::<_, String>(0)?, r.get::<_, i64>(1)? as u64))
        })?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    /// (left segment id, right segment id, z) of every label of `kind`, oldest first (a person's
    /// repeated pairs are scored for agreement from these: `rlhps_run::agreement`).
    pub fn answers_of(&self, kind: &str) -> anyhow::Result<Vec<(u64, u64, f64)>> {
        let mut stmt = self.conn.prepare(
            "SELECT left_segment_id, right_segment_id, z FROM made WHERE kind = ?1 ORDER BY rowid",
        )?;
        let rows = stmt.query_map(params![kind], |r| {
            Ok((
                r.get::<_, i64>(0)? as u64,
                r.get::<_, i64>(1)? as u64,
                r.get(2)?,
            ))
        })?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    /// Labels not yet acknowledged.
    pub fn pending_count(&self) -> anyhow::Result<u64> {
        Ok(self
            .conn
            .query_row("SELECT COUNT(*) FROM pending", [], |r| r.get::<_, i64>(0))?
            as u64)
    }

    /// Every segment return labelled so far, both sides (the scaled oracle's history R).
    pub fn returns(&self) -> anyhow::Result<Vec<f64>> {
        let mut stmt = self
            .conn
            .prepare("SELECT left_return, right_return FROM made ORDER BY rowid")?;
        let rows = stmt.query_map([], |r| Ok([r.get::<_, f64>(0)?, r.get::<_, f64>(1)?]))?;
        let mut out = Vec::new();
        for pair in rows {
            out.extend(pair?);
        }
        Ok(out)
    }

    /// Segment-id pairs already asked (so a restarted labeler does not ask them again).
    pub fn asked_pairs(&self) -> anyhow::Result<Vec<(u64, u64)>> {
        let mut stmt = self
            .conn
            .prepare("SELECT left_segment_id, right_segment_id FROM made")?;
        let rows = stmt.query_map([], |r| {
            Ok((r.get::<_, i64>(0)? as u64, r.get::<_, i64>(1)? as u64))
        })?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    /// Whether `label_id` is still pending.
    pub fn is_pending(&self, label_id: u64) -> anyhow::Result<bool> {
        Ok(self
            .conn
            .query_row(
                "SELECT 1 FROM pending WHERE label_id = ?1",
                params![label_id as i64],
                |_| Ok(()),
            )
            .optional()?
            .is_some())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pending(id: u64) -> Pending {
        Pending {
            header: PreferenceHeader {
                magic: MAGIC,
                version: WIRE_VERSION,
                label_id: id,
                left_segment_id: 1,
                right_segment_id: 2,
                created_unix_ms: 5,
                z: 0.75,
                kind: 1,
                robot: 0,
                len: 1,
                obs_dim: 1,
                act_dim: 1,
                teacher: wire::teacher_field("custom:mistake=0.2").unwrap(),
            },
            payload: vec![1.0, -2.0, 3.5, f32::MIN_POSITIVE],
        }
    }

    #[test]
    fn labels_survive_reopen_until_acked() {
        let path = std::env::temp_dir().join(format!("rlhps-outbox-{}.sqlite", std::process::id()));
        let _ = std::fs::remove_file(&path);
        {
            let mut o = Outbox::open(&path).unwrap();
            o.add(&pending(u64::MAX - 3), "scaled", 10.0, 4.0, None)
                .unwrap();
            o.add(&pending(7), "scaled", 1.0, 2.0, None).unwrap();
        }
        let o = Outbox::open(&path).unwrap();
        assert_eq!(
            (o.made_count().unwrap(), o.pending_count().unwrap()),
            (2, 2)
        );
        let due = o.due(0, 10).unwrap();
        assert_eq!(due.len(), 2);
        assert!(
            due.contains(&pending(u64::MAX - 3)),
            "resent message is bit-identical"
        );
        assert_eq!(o.returns().unwrap(), vec![10.0, 4.0, 1.0, 2.0]);
        assert_eq!(
            o.teachers().unwrap(),
            vec![("custom:mistake=0.2".into(), 2)]
        );
        o.sent(7).unwrap();
        assert_eq!(
            o.due(60_000, 10).unwrap().len(),
            1,
            "just-sent labels wait for the resend delay"
        );
        assert!(o.acked(7).unwrap());
        assert!(!o.is_pending(7).unwrap());
        assert_eq!(
            (o.made_count().unwrap(), o.pending_count().unwrap()),
            (2, 1)
        );
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn an_old_outbox_gains_the_teacher_column_and_resends_as_unrecorded() {
        let path =
            std::env::temp_dir().join(format!("rlhps-outbox-old-{}.sqlite", std::process::id()));
        let _ = std::fs::remove_file(&path);
        {
            // The schema before the teachers, with one pending label.
            let c = Connection::open(&path).unwrap();
            c.execute_batch(
                "CREATE TABLE made (
                     label_id INTEGER PRIMARY KEY, kind TEXT NOT NULL, z REAL NOT NULL,
                     left_segment_id INTEGER NOT NULL, right_segment_id INTEGER NOT NULL,
                     left_return REAL NOT NULL, right_return REAL NOT NULL, created_unix_ms INTEGER NOT NULL,
                     base_z REAL);
                 CREATE TABLE pending (
                     label_id INTEGER PRIMARY KEY, z REAL NOT NULL, kind INTEGER NOT NULL,
                     left_segment_id INTEGER NOT NULL, right_segment_id INTEGER NOT NULL,
                     created_unix_ms INTEGER NOT NULL, robot INTEGER NOT NULL, len INTEGER NOT NULL,
                     obs_dim INTEGER NOT NULL, act_dim INTEGER NOT NULL, payload BLOB NOT NULL,
                     last_sent_unix_ms INTEGER NOT NULL);
                 INSERT INTO made VALUES (5, 'scaled', 0.75, 1, 2, 3.0, 1.0, 0, NULL);
                 INSERT INTO pending VALUES (5, 0.75, 1, 1, 2, 0, 0, 1, 1, 1, x'0000803f0000803f0000803f0000803f', 0);",
            )
            .unwrap();
        }
        let mut o = Outbox::open(&path).unwrap();
        let due = o.due(0, 10).unwrap();
        assert_eq!(due.len(), 1);
        assert_eq!(
            wire::teacher_name(&due[0].header.teacher),
            Some(UNRECORDED_TEACHER)
        );
        o.add(&pending(9), "oracle", 1.0, 0.0, None).unwrap();
        assert_eq!(
            o.teachers().unwrap(),
            vec![
                ("custom:mistake=0.2".into(), 1),
                (UNRECORDED_TEACHER.into(), 1)
            ]
        );
        let _ = std::fs::remove_file(&path);
    }
}
