//! The schema (version 2), the upgrade from version 1, and opening a database: the pragmas
//! durability depends on, the schema created or checked in one transaction.

use std::path::Path;
use std::time::Duration;

use rusqlite::{Connection, OpenFlags, TransactionBehavior};

use super::{DbError, PreferenceDb, Result};

/// The schema version this build writes and reads (`PRAGMA user_version`).
pub const SCHEMA_VERSION: i64 = 2;

/// The teacher of a label stored before teachers were recorded (schema version 1).
pub const UNRECORDED_TEACHER: &str = "unrecorded";

/// Upgrades a version-1 database to version 2.
const MIGRATE_1_TO_2: &str = "ALTER TABLE preferences ADD COLUMN teacher TEXT NOT NULL \
     DEFAULT 'unrecorded' CHECK (length(teacher) > 0);";

/// How long a statement waits for another connection's lock before failing.
pub const BUSY_TIMEOUT: Duration = Duration::from_secs(5);

const CREATE_SCHEMA: &str = "
CREATE TABLE preferences (
    seq              INTEGER PRIMARY KEY AUTOINCREMENT,
    label_id         INTEGER NOT NULL UNIQUE,
    z                REAL    NOT NULL CHECK (z >= 0.0 AND z <= 1.0),
    labeler_kind     TEXT    NOT NULL CHECK (length(labeler_kind) > 0),
    left_segment_id  INTEGER NOT NULL,
    right_segment_id INTEGER NOT NULL,
    created_unix_ms  INTEGER NOT NULL,
    received_unix_ms INTEGER NOT NULL,
    len              INTEGER NOT NULL CHECK (len > 0),
    obs_dim          INTEGER NOT NULL CHECK (obs_dim > 0),
    act_dim          INTEGER NOT NULL CHECK (act_dim > 0),
    left_obs         BLOB    NOT NULL CHECK (length(left_obs)  = 4 * len * obs_dim),
    left_act         BLOB    NOT NULL CHECK (length(left_act)  = 4 * len * act_dim),
    right_obs        BLOB    NOT NULL CHECK (length(right_obs) = 4 * len * obs_dim),
    right_act        BLOB    NOT NULL CHECK (length(right_act) = 4 * len * act_dim),
    teacher          TEXT    NOT NULL DEFAULT 'unrecorded' CHECK (length(teacher) > 0)
) STRICT;
";

impl PreferenceDb {
    /// Opens the database at `path`, creating the file and the schema if
    /// missing.
    ///
    /// Enables WAL, `synchronous=FULL` and a 5 s busy timeout. Refuses a
    /// database of another schema version ([`DbError::SchemaVersion`]) and an
    /// SQLite file that is not a preference database
    /// ([`DbError::NotPreferenceDb`]). The directory must exist.
    pub fn open(path: &Path) -> Result<Self> {
        // No SQLITE_OPEN_URI: a path is always a file name.
        let flags = OpenFlags::SQLITE_OPEN_READ_WRITE
            | OpenFlags::SQLITE_OPEN_CREATE
            | OpenFlags::SQLITE_OPEN_NO_MUTEX;
        let mut conn =
            Connection::open_with_flags(path, flags).map_err(|source| DbError::Open {
                path: path.to_path_buf(),
                source,
            })?;
        conn.busy_timeout(BUSY_TIMEOUT)
            .map_err(DbError::sqlite(path, "setting the busy timeout"))?;

        conn.pragma_update(None, "synchronous", "FULL")
            .map_err(DbError::sqlite(path, "setting synchronous=FULL"))?;
        let synchronous: i64 = conn
            .pragma_query_value(None, "synchronous", |row| row.get(0))
            .map_err(DbError::sqlite(path, "reading PRAGMA synchronous"))?;
        // 2 is FULL, 3 EXTRA (stronger still).
        if synchronous < 2 {
            return Err(DbError::Pragma {
                path: path.to_path_buf(),
                name: "synchronous",
                wanted: "FULL",
                found: synchronous.to_string(),
            });
        }

        // One IMMEDIATE transaction: two processes creating the same new file
        // cannot both create the schema.
        let tx = conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(DbError::sqlite(path, "starting the schema check"))?;
        let version: i64 = tx
            .pragma_query_value(None, "user_version", |row| row.get(0))
            .map_err(DbError::sqlite(path, "reading PRAGMA user_version"))?;
        let has_table = |name: &str| {
            tx.query_row(
                "SELECT count(*) FROM sqlite_schema WHERE type = 'table' AND name = ?1",
                [name],
                |row| row.get::<_, i64>(0),
            )
            .map(|n| n > 0)
            .map_err(DbError::sqlite(path, "reading the schema"))
        };
        match version {
            0 => {
                let tables: i64 = tx
                    .query_row(
                        "SELECT count(*) FROM sqlite_schema WHERE type = 'table'",
                        [],
                        |row| row.get(0),
                    )
                    .map_err(DbError::sqlite(path, "reading the schema"))?;
                if tables > 0 {
                    return Err(DbError::NotPreferenceDb {
                        path: path.to_path_buf(),
                        reason: format!(
                            "it has {tables} table(s) but no schema version (user_version 0)"
                        ),
                    });
                }
                tx.execute_batch(CREATE_SCHEMA)
                    .map_err(DbError::sqlite(path, "creating the schema"))?;
                tx.pragma_update(None, "user_version", SCHEMA_VERSION)
                    .map_err(DbError::sqlite(path, "setting PRAGMA user_version"))?;
            }
            1 | SCHEMA_VERSION => {
                if !has_table("preferences")? {
                    return Err(DbError::NotPreferenceDb {
                        path: path.to_path_buf(),
                        reason: format!(
                            "user_version is {version} but there is no preferences table"
                        ),
                    });
                }
                if version == 1 {
                    tx.execute_batch(MIGRATE_1_TO_2)
                        .map_err(DbError::sqlite(path, "adding the teacher column"))?;
                    tx.pragma_update(None, "user_version", SCHEMA_VERSION)
                        .map_err(DbError::sqlite(path, "setting PRAGMA user_version"))?;
                }
            }
            found => {
                return Err(DbError::SchemaVersion {
                    path: path.to_path_buf(),
                    found,
                    supported: SCHEMA_VERSION,
                });
            }
        }
        tx.commit()
            .map_err(DbError::sqlite(path, "committing the schema"))?;

        // WAL is switched on only now, so that a file that is not ours is
        // refused above without being changed.
        let mode: String = conn
            .pragma_update_and_check(None, "journal_mode", "WAL", |row| row.get(0))
            .map_err(DbError::sqlite(path, "enabling WAL mode"))?;
        if !mode.eq_ignore_ascii_case("wal") {
            return Err(DbError::Pragma {
                path: path.to_path_buf(),
                name: "journal_mode",
                wanted: "WAL",
                found: mode,
            });
        }

        Ok(Self {
            conn,
            path: path.to_path_buf(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::db::InsertOutcome;
    use crate::db::test_util::{TempDb, assert_bit_exact, raw, sample};

    #[test]
    fn committed_label_is_visible_to_a_second_connection() {
        let tmp = TempDb::new("wal");
        let mut writer = PreferenceDb::open(&tmp.0).unwrap();
        let reader = PreferenceDb::open(&tmp.0).unwrap();
        assert_eq!(reader.count().unwrap(), 0);
        let p = sample(u64::MAX, 3, 2, 2);
        writer.insert(&p).unwrap();
        // `writer` is still open: the label must already be committed.
        assert!(reader.contains(u64::MAX).unwrap());
        assert_bit_exact(&reader.load_all().unwrap()[0], &p);
        // And visible to a plain SQLite connection too.
        let n: i64 = raw(&tmp.0)
            .query_row("SELECT count(*) FROM preferences", [], |r| r.get(0))
            .unwrap();
        assert_eq!(n, 1);

        let mode: String = writer
            .conn
            .pragma_query_value(None, "journal_mode", |r| r.get(0))
            .unwrap();
        assert_eq!(mode, "wal");
        let sync: i64 = writer
            .conn
            .pragma_query_value(None, "synchronous", |r| r.get(0))
            .unwrap();
        assert_eq!(sync, 2, "synchronous must be FULL");
        let version: i64 = raw(&tmp.0)
            .pragma_query_value(None, "user_version", |r| r.get(0))
            .unwrap();
        assert_eq!(version, SCHEMA_VERSION);
    }

    #[test]
    fn other_schema_version_is_refused_with_a_clear_error() {
        let tmp = TempDb::new("version");
        drop(PreferenceDb::open(&tmp.0).unwrap());
        raw(&tmp.0).pragma_update(None, "user_version", 3).unwrap();
        let err = PreferenceDb::open(&tmp.0).unwrap_err();
        assert!(
            matches!(
                err,
                DbError::SchemaVersion {
                    found: 3,
                    supported: 2,
                    ..
                }
            ),
            "{err:?}"
        );
        let msg = err.to_string();
        assert!(
            msg.contains(
                "was written by schema version 3, this build reads 2: use the build that wrote it"
            ),
            "{msg}"
        );
        assert!(msg.contains(&tmp.0.display().to_string()), "{msg}");
    }

    #[test]
    fn a_version_1_database_is_upgraded_and_keeps_its_labels() {
        let tmp = TempDb::new("v1");
        {
            // The version-1 schema, with one label.
            let c = raw(&tmp.0);
            c.execute_batch(&CREATE_SCHEMA.replace(
                ",\n    teacher          TEXT    NOT NULL DEFAULT 'unrecorded' CHECK (length(teacher) > 0)",
                "",
            ))
            .unwrap();
            assert!(
                c.prepare("SELECT teacher FROM preferences").is_err(),
                "the test schema is version 1"
            );
            c.pragma_update(None, "user_version", 1).unwrap();
            c.execute(
                "INSERT INTO preferences (label_id, z, labeler_kind, left_segment_id, \
                 right_segment_id, created_unix_ms, received_unix_ms, len, obs_dim, act_dim, \
                 left_obs, left_act, right_obs, right_act) \
                 VALUES (5, 1.0, 'scaled', 1, 2, 3, 4, 1, 1, 1, x'00000000', x'00000000', x'00000000', x'00000000')",
                [],
            )
            .unwrap();
        }
        let mut db = PreferenceDb::open(&tmp.0).unwrap();
        let old = db.load_all().unwrap();
        assert_eq!(old.len(), 1);
        assert_eq!(old[0].teacher, UNRECORDED_TEACHER);
        let mut p = sample(6, 2, 3, 1);
        p.teacher = "stoc".to_owned();
        assert_eq!(db.insert(&p).unwrap(), InsertOutcome::Inserted);
        assert_eq!(
            db.counts_by_teacher().unwrap(),
            vec![("stoc".to_owned(), 1), (UNRECORDED_TEACHER.to_owned(), 1)]
        );
        drop(db);
        let version: i64 = raw(&tmp.0)
            .pragma_query_value(None, "user_version", |r| r.get(0))
            .unwrap();
        assert_eq!(version, SCHEMA_VERSION);
        // Opening again changes nothing.
        assert_eq!(PreferenceDb::open(&tmp.0).unwrap().count().unwrap(), 2);
        // A different teacher is a different label.
        let mut db = PreferenceDb::open(&tmp.0).unwrap();
        p.teacher = "mistake".to_owned();
        assert!(matches!(db.insert(&p), Err(DbError::Conflict { .. })));
        p.teacher = String::new();
        p.label_id = 7;
        assert!(matches!(db.insert(&p), Err(DbError::Invalid(_))));
    }

    #[test]
    fn foreign_files_are_refused() {
        // An SQLite database of something else.
        let tmp = TempDb::new("foreign");
        raw(&tmp.0)
            .execute_batch("CREATE TABLE t (x); INSERT INTO t VALUES (1);")
            .unwrap();
        let err = PreferenceDb::open(&tmp.0).unwrap_err();
        assert!(matches!(err, DbError::NotPreferenceDb { .. }), "{err:?}");
        assert!(err.to_string().contains("not a preference database"));
        // Left untouched.
        let n: i64 = raw(&tmp.0)
            .query_row("SELECT count(*) FROM t", [], |r| r.get(0))
            .unwrap();
        assert_eq!(n, 1);
        let mode: String = raw(&tmp.0)
            .pragma_query_value(None, "journal_mode", |r| r.get(0))
            .unwrap();
        assert_eq!(
            mode, "delete",
            "a foreign database must not be switched to WAL"
        );

        // Not SQLite at all.
        let tmp = TempDb::new("garbage");
        std::fs::write(&tmp.0, vec![0x5a_u8; 8192]).unwrap();
        let err = PreferenceDb::open(&tmp.0).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("not an SQLite database"), "{msg}");
        assert!(std::error::Error::source(&err).is_some());
        assert_eq!(std::fs::read(&tmp.0).unwrap(), vec![0x5a_u8; 8192]);

        // A directory that does not exist.
        let missing = std::env::temp_dir()
            .join(format!("rlhps-db-no-such-dir-{}", std::process::id()))
            .join("x.sqlite");
        let err = PreferenceDb::open(&missing).unwrap_err();
        assert!(matches!(err, DbError::Open { .. }), "{err:?}");
        assert!(err.to_string().contains("directory exists"), "{err}");
    }
}
