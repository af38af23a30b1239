//! Durable preference-label store (SQLite).
//!
//! Human preference labels are the most expensive data in RLHPS-rs, so this
//! module is written so that no crash, kill or bad input loses one:
//!
//! * every label is validated before it reaches the database, and the schema
//!   repeats the essential checks as `CHECK` constraints;
//! * [`PreferenceDb::insert`] returns only after its transaction has
//!   committed with `PRAGMA synchronous=FULL` in WAL mode, i.e. after the WAL
//!   has been fsynced: once it returns `Ok`, the label survives `kill -9` and
//!   power loss, and the caller may acknowledge it;
//! * inserts are idempotent on `label_id` (a retried label is reported as
//!   [`InsertOutcome::Duplicate`]), and a *different* label under an id that
//!   is already stored is refused with [`DbError::Conflict`] — the stored
//!   label is never overwritten;
//! * nothing in this module deletes or updates a row.
//!
//! There is deliberately no reward column: the predictor must never see true
//! rewards.
//!
//! # Schema (version 2, kept in `PRAGMA user_version`)
//!
//! ```sql
//! CREATE TABLE preferences (
//!     seq              INTEGER PRIMARY KEY AUTOINCREMENT, -- the rowid: insertion order
//!     label_id         INTEGER NOT NULL UNIQUE,  -- u64 stored as its i64 bit pattern
//!     z                REAL    NOT NULL CHECK (z >= 0.0 AND z <= 1.0), -- weight on LEFT
//!     labeler_kind     TEXT    NOT NULL CHECK (length(labeler_kind) > 0),
//!     left_segment_id  INTEGER NOT NULL,         -- u64 as i64 bit pattern
//!     right_segment_id INTEGER NOT NULL,         -- u64 as i64 bit pattern
//!     created_unix_ms  INTEGER NOT NULL,         -- when the labeler made the judgement
//!     received_unix_ms INTEGER NOT NULL,         -- when this database stored it
//!     len              INTEGER NOT NULL CHECK (len > 0),     -- steps per clip
//!     obs_dim          INTEGER NOT NULL CHECK (obs_dim > 0),
//!     act_dim          INTEGER NOT NULL CHECK (act_dim > 0),
//!     left_obs         BLOB    NOT NULL CHECK (length(left_obs)  = 4 * len * obs_dim),
//!     left_act         BLOB    NOT NULL CHECK (length(left_act)  = 4 * len * act_dim),
//!     right_obs        BLOB    NOT NULL CHECK (length(right_obs) = 4 * len * obs_dim),
//!     right_act        BLOB    NOT NULL CHECK (length(right_act) = 4 * len * act_dim),
//!     teacher          TEXT    NOT NULL DEFAULT 'unrecorded' CHECK (length(teacher) > 0)
//! ) STRICT;
//! ```
//!
//! `teacher` (version 2) names the teacher the label came from (`perfect`, `stoc`,
//! `custom:beta=1,mistake=0.1`, `human`; `rlhps_shared::teacher`). A version-1 database is
//! upgraded in place when opened: the column is added and its labels read `unrecorded`.
//!
//! Blobs hold `f32` arrays as little-endian bytes, row-major `[len][dim]`.
//!
//! `label_id` is a `UNIQUE` column rather than the rowid because label ids
//! need not arrive in increasing order (ids above `i64::MAX` even sort
//! negative as rowids), while [`PreferenceDb::load_all`] and
//! [`PreferenceDb::load_since`] need the insertion order. `AUTOINCREMENT`
//! guarantees that `seq` only ever grows.
//!
//! Every connection sets `PRAGMA journal_mode=WAL` (readers never block the
//! writer), `PRAGMA synchronous=FULL` and a 5 s busy timeout.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use rusqlite::{Connection, ErrorCode, OpenFlags, OptionalExtension, TransactionBehavior, params};
use serde::{Deserialize, Serialize};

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

/// Columns of a stored preference, in the order [`RawRow::read`] reads them.
const SELECT_COLUMNS: &str = "seq, label_id, z, labeler_kind, left_segment_id, right_segment_id, \
     created_unix_ms, len, obs_dim, act_dim, left_obs, left_act, right_obs, right_act, teacher";

/// `Result` with [`DbError`] as the default error.
pub type Result<T, E = DbError> = std::result::Result<T, E>;

/// One preference label between two clips, as stored.
///
/// `z` is the weight on the LEFT clip: 1.0 means left is better, 0.0 right is
/// better, 0.5 equally good. Observation and action arrays are row-major
/// `[len][obs_dim]` and `[len][act_dim]`. There is deliberately no reward
/// field: the predictor must never see true rewards.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StoredPreference {
    /// Unique id of the label, assigned by the labeler.
    pub label_id: u64,
    /// Weight on the left clip, in `[0, 1]`; `-0.0` is stored as `0.0`.
    pub z: f32,
    /// What produced the label (e.g. `"human"`, `"synthetic"`); not empty.
    pub labeler_kind: String,
    /// Id of the left clip's segment.
    pub left_segment_id: u64,
    /// Id of the right clip's segment.
    pub right_segment_id: u64,
    /// When the labeler made the judgement, milliseconds since the Unix epoch.
    pub created_unix_ms: i64,
    /// Steps per clip (both clips have the same length); greater than 0.
    pub len: u32,
    /// Observation size per step; greater than 0.
    pub obs_dim: u32,
    /// Action size per step; greater than 0.
    pub act_dim: u32,
    /// Left clip observations, `len * obs_dim` values.
    pub left_obs: Vec<f32>,
    /// Left clip actions, `len * act_dim` values.
    pub left_act: Vec<f32>,
    /// Right clip observations, `len * obs_dim` values.
    pub right_obs: Vec<f32>,
    /// Right clip actions, `len * act_dim` values.
    pub right_act: Vec<f32>,
    /// The teacher the label came from (`perfect`, `stoc`, `human`...); not empty.
    pub teacher: String,
}

impl StoredPreference {
    /// Checks everything [`PreferenceDb::insert`] requires: `z` finite and in
    /// `[0, 1]`, `labeler_kind` not empty, `len`, `obs_dim` and `act_dim`
    /// greater than 0, every array of length `len * dim` and every value
    /// finite. The error is [`DbError::Invalid`] naming the field.
    pub fn validate(&self) -> Result<()> {
        let id = self.label_id;
        let invalid = |msg: String| Err(DbError::Invalid(format!("label {id}: {msg}")));
        if !self.z.is_finite() || !(0.0..=1.0).contains(&self.z) {
            return invalid(format!("z = {} is not in [0, 1]", self.z));
        }
        if self.labeler_kind.is_empty() {
            return invalid("labeler_kind is empty".to_owned());
        }
        if self.teacher.is_empty() {
            return invalid("teacher is empty".to_owned());
        }
        for (name, value) in [
            ("len", self.len),
            ("obs_dim", self.obs_dim),
            ("act_dim", self.act_dim),
        ] {
            if value == 0 {
                return invalid(format!("{name} is 0"));
            }
        }
        let steps = u64::from(self.len);
        let obs_len = steps * u64::from(self.obs_dim);
        let act_len = steps * u64::from(self.act_dim);
        for (name, values, expected, dim_name) in [
            ("left_obs", &self.left_obs, obs_len, "obs_dim"),
            ("left_act", &self.left_act, act_len, "act_dim"),
            ("right_obs", &self.right_obs, obs_len, "obs_dim"),
            ("right_act", &self.right_act, act_len, "act_dim"),
        ] {
            if values.len() as u64 != expected {
                return invalid(format!(
                    "{name} has {} values, expected len * {dim_name} = {expected}",
                    values.len()
                ));
            }
            if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                return invalid(format!("{name}[{i}] = {} is not finite", values[i]));
            }
        }
        Ok(())
    }
}

/// What [`PreferenceDb::insert`] did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InsertOutcome {
    /// The label was new and is now committed.
    Inserted,
    /// The identical label was already stored; nothing changed.
    Duplicate,
}

/// Errors of the preference database.
#[derive(Debug)]
pub enum DbError {
    /// SQLite could not open or create the file.
    Open {
        /// The database path.
        path: PathBuf,
        /// SQLite's error.
        source: rusqlite::Error,
    },
    /// An SQLite call failed.
    Sqlite {
        /// The database path.
        path: PathBuf,
        /// What was being done, e.g. `"inserting a label"`.
        op: &'static str,
        /// SQLite's error.
        source: rusqlite::Error,
    },
    /// The database was written by another schema version.
    SchemaVersion {
        /// The database path.
        path: PathBuf,
        /// The version found in `PRAGMA user_version`.
        found: i64,
        /// The version this build reads ([`SCHEMA_VERSION`]).
        supported: i64,
    },
    /// The file is an SQLite database, but not a preference database.
    NotPreferenceDb {
        /// The database path.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// SQLite did not take a setting that durability depends on
    /// (`journal_mode=WAL`, e.g. on some network file systems, or
    /// `synchronous=FULL`).
    Pragma {
        /// The database path.
        path: PathBuf,
        /// The pragma, e.g. `"journal_mode"`.
        name: &'static str,
        /// The value asked for.
        wanted: &'static str,
        /// The value SQLite reports instead.
        found: String,
    },
    /// A label failed validation; the message names the field. Nothing was
    /// stored.
    Invalid(String),
    /// A different label is already stored under this id; the stored label
    /// was kept and nothing was written.
    Conflict {
        /// The id both labels claim.
        label_id: u64,
    },
    /// A stored row does not decode; the database was damaged outside this
    /// module.
    Corrupt {
        /// The database path.
        path: PathBuf,
        /// The row's `seq` (rowid).
        seq: i64,
        /// What is wrong with it.
        reason: String,
    },
}

impl DbError {
    fn sqlite(path: &Path, op: &'static str) -> impl FnOnce(rusqlite::Error) -> Self {
        let path = path.to_path_buf();
        move |source| Self::Sqlite { path, op, source }
    }
}

/// The fix to suggest for an SQLite error, where one is known.
fn sqlite_hint(err: &rusqlite::Error) -> &'static str {
    match err.sqlite_error_code() {
        Some(ErrorCode::DatabaseBusy | ErrorCode::DatabaseLocked) => {
            ": another connection held the lock for more than 5 s; retry, and check that no process keeps a long transaction open"
        }
        Some(ErrorCode::ReadOnly | ErrorCode::PermissionDenied) => {
            ": make the database file, its -wal and -shm files and their directory writable by this user"
        }
        Some(ErrorCode::DiskFull) => ": free disk space, then retry",
        Some(ErrorCode::CannotOpen) => {
            ": check that the directory exists and is writable by this user"
        }
        Some(ErrorCode::NotADatabase) => {
            ": the file is not an SQLite database; pass the path of a preference database or of a file that does not exist yet"
        }
        Some(ErrorCode::DatabaseCorrupt) => {
            ": the file is damaged; stop writing to it, copy it with its -wal file and restore from a backup (`sqlite3 FILE .recover` may save rows)"
        }
        Some(ErrorCode::SystemIoFailure) => ": check the disk and the file system",
        _ => "",
    }
}

impl fmt::Display for DbError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Open { path, source } => write!(
                f,
                "cannot open preference database {}: {source}{}",
                path.display(),
                match sqlite_hint(source) {
                    "" => ": check that the directory exists and is writable by this user",
                    hint => hint,
                }
            ),
            Self::Sqlite { path, op, source } => write!(
                f,
                "preference database {}: SQLite error while {op}: {source}{}",
                path.display(),
                sqlite_hint(source)
            ),
            Self::SchemaVersion {
                path,
                found,
                supported,
            } => write!(
                f,
                "database {} was written by schema version {found}, this build reads {supported}: use the build that wrote it",
                path.display()
            ),
            Self::NotPreferenceDb { path, reason } => write!(
                f,
                "{} is not a preference database ({reason}): pass the path of a preference database or of a file that does not exist yet",
                path.display()
            ),
            Self::Pragma {
                path,
                name,
                wanted,
                found,
            } => write!(
                f,
                "preference database {}: SQLite refused PRAGMA {name}={wanted} (it reports {found:?}), so labels would not be stored durably: put the database on a local file system",
                path.display()
            ),
            Self::Invalid(msg) => write!(f, "invalid preference label: {msg}"),
            Self::Conflict { label_id } => write!(
                f,
                "label {label_id} is already stored with different content (the stored label was kept): the labeler must give every new judgement a new label_id"
            ),
            Self::Corrupt { path, seq, reason } => write!(
                f,
                "preference database {} is corrupt at row seq={seq} ({reason}): restore it from a backup; this build never writes such a row",
                path.display()
            ),
        }
    }
}

impl std::error::Error for DbError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Open { source, .. } | Self::Sqlite { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// The preference database: one SQLite connection.
///
/// Several `PreferenceDb`s (in one or several processes) may open the same
/// file; SQLite serialises the writers and WAL lets readers run alongside.
#[derive(Debug)]
pub struct PreferenceDb {
    conn: Connection,
    path: PathBuf,
}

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

    /// The path this database was opened with.
    pub fn path(&self) -> &Path {
        &self.path
    }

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

/// Whether two valid labels are the same label, comparing floats bit for bit
/// (`z` after the `-0.0` -> `0.0` normalisation SQLite applies to REALs).
fn same_label(a: &StoredPreference, b: &StoredPreference) -> bool {
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    a.label_id == b.label_id
        && (a.z + 0.0).to_bits() == (b.z + 0.0).to_bits()
        && a.labeler_kind == b.labeler_kind
        && a.teacher == b.teacher
        && a.left_segment_id == b.left_segment_id
        && a.right_segment_id == b.right_segment_id
        && a.created_unix_ms == b.created_unix_ms
        && a.len == b.len
        && a.obs_dim == b.obs_dim
        && a.act_dim == b.act_dim
        && bits(&a.left_obs) == bits(&b.left_obs)
        && bits(&a.left_act) == bits(&b.left_act)
        && bits(&a.right_obs) == bits(&b.right_obs)
        && bits(&a.right_act) == bits(&b.right_act)
}

/// A row selected with [`SELECT_COLUMNS`], as SQLite returned it.
struct RawRow {
    seq: i64,
    label_id: i64,
    z: f64,
    labeler_kind: String,
    left_segment_id: i64,
    right_segment_id: i64,
    created_unix_ms: i64,
    len: i64,
    obs_dim: i64,
    act_dim: i64,
    left_obs: Vec<u8>,
    left_act: Vec<u8>,
    right_obs: Vec<u8>,
    right_act: Vec<u8>,
    teacher: String,
}

impl RawRow {
    fn read(row: &rusqlite::Row<'_>) -> rusqlite::Result<Self> {
        Ok(Self {
            seq: row.get(0)?,
            label_id: row.get(1)?,
            z: row.get(2)?,
            labeler_kind: row.get(3)?,
            left_segment_id: row.get(4)?,
            right_segment_id: row.get(5)?,
            created_unix_ms: row.get(6)?,
            len: row.get(7)?,
            obs_dim: row.get(8)?,
            act_dim: row.get(9)?,
            left_obs: row.get(10)?,
            left_act: row.get(11)?,
            right_obs: row.get(12)?,
            right_act: row.get(13)?,
            teacher: row.get(14)?,
        })
    }

    /// Decodes and re-validates the row; anything wrong is [`DbError::Corrupt`].
    fn decode(self, path: &Path) -> Result<(i64, StoredPreference)> {
        let seq = self.seq;
        let corrupt = |reason: String| DbError::Corrupt {
            path: path.to_path_buf(),
            seq,
            reason,
        };
        let dim = |name: &str, v: i64| {
            u32::try_from(v).map_err(|_| corrupt(format!("{name} = {v} is not a u32")))
        };
        let floats = |name: &str, bytes: &[u8]| {
            le_bytes_to_f32s(bytes).ok_or_else(|| {
                corrupt(format!(
                    "{name} has {} bytes, not a multiple of 4",
                    bytes.len()
                ))
            })
        };
        let p = StoredPreference {
            label_id: self.label_id.cast_unsigned(),
            // Exact: z was written from an f32.
            z: self.z as f32,
            labeler_kind: self.labeler_kind,
            left_segment_id: self.left_segment_id.cast_unsigned(),
            right_segment_id: self.right_segment_id.cast_unsigned(),
            created_unix_ms: self.created_unix_ms,
            len: dim("len", self.len)?,
            obs_dim: dim("obs_dim", self.obs_dim)?,
            act_dim: dim("act_dim", self.act_dim)?,
            left_obs: floats("left_obs", &self.left_obs)?,
            left_act: floats("left_act", &self.left_act)?,
            right_obs: floats("right_obs", &self.right_obs)?,
            right_act: floats("right_act", &self.right_act)?,
            teacher: self.teacher,
        };
        p.validate().map_err(|e| corrupt(e.to_string()))?;
        Ok((seq, p))
    }
}

fn f32s_to_le_bytes(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// `None` when the length is not a multiple of 4.
fn le_bytes_to_f32s(bytes: &[u8]) -> Option<Vec<f32>> {
    let chunks = bytes.chunks_exact(4);
    if !chunks.remainder().is_empty() {
        return None;
    }
    Some(
        chunks
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect(),
    )
}

fn now_unix_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_millis()).unwrap_or(i64::MAX))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{BufRead, BufReader};
    use std::process::{Command, Stdio};
    use std::sync::atomic::{AtomicU64, Ordering};
    use std::sync::mpsc;

    /// A database path under the temp dir, removed (with -wal/-shm) on drop.
    struct TempDb(PathBuf);

    impl TempDb {
        fn new(name: &str) -> Self {
            static COUNTER: AtomicU64 = AtomicU64::new(0);
            let nanos = SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .unwrap()
                .as_nanos();
            let n = COUNTER.fetch_add(1, Ordering::Relaxed);
            let path = std::env::temp_dir().join(format!(
                "rlhps-db-test-{name}-{}-{nanos}-{n}.sqlite",
                std::process::id()
            ));
            let db = Self(path);
            db.remove();
            db
        }

        fn remove(&self) {
            for suffix in ["", "-wal", "-shm", "-journal"] {
                let mut p = self.0.clone().into_os_string();
                p.push(suffix);
                let _ = std::fs::remove_file(p);
            }
        }
    }

    impl Drop for TempDb {
        fn drop(&mut self) {
            self.remove();
        }
    }

    /// A valid label whose arrays contain awkward but finite values.
    fn sample(label_id: u64, len: u32, obs_dim: u32, act_dim: u32) -> StoredPreference {
        let specials = [
            -0.0_f32,
            f32::MIN_POSITIVE,
            f32::MAX,
            f32::MIN,
            1.0e-45, // subnormal
            std::f32::consts::PI,
            -1.5,
        ];
        let fill = |n: u32, salt: u64| -> Vec<f32> {
            (0..u64::from(n))
                .map(|i| {
                    let k = i.wrapping_mul(2_654_435_761).wrapping_add(salt ^ label_id);
                    if k % 3 == 0 {
                        specials[(k % 7) as usize]
                    } else {
                        (k % 10_007) as f32 * 0.001 - 5.0
                    }
                })
                .collect()
        };
        StoredPreference {
            label_id,
            z: 0.25,
            labeler_kind: "human".to_owned(),
            left_segment_id: label_id.wrapping_mul(31).wrapping_add(u64::MAX / 2),
            right_segment_id: u64::MAX - label_id,
            created_unix_ms: 1_700_000_000_000 + label_id as i64 % 1000,
            len,
            obs_dim,
            act_dim,
            left_obs: fill(len * obs_dim, 1),
            left_act: fill(len * act_dim, 2),
            right_obs: fill(len * obs_dim, 3),
            right_act: fill(len * act_dim, 4),
            teacher: "perfect".to_owned(),
        }
    }

    fn bits(p: &StoredPreference) -> Vec<Vec<u32>> {
        [
            &vec![p.z],
            &p.left_obs,
            &p.left_act,
            &p.right_obs,
            &p.right_act,
        ]
        .iter()
        .map(|v| v.iter().map(|x| x.to_bits()).collect())
        .collect()
    }

    fn assert_bit_exact(a: &StoredPreference, b: &StoredPreference) {
        assert_eq!(a, b);
        assert_eq!(bits(a), bits(b), "label {}", a.label_id);
    }

    fn raw(path: &Path) -> Connection {
        Connection::open(path).unwrap()
    }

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
    fn invalid_labels_are_refused_and_nothing_is_stored() {
        let tmp = TempDb::new("invalid");
        let mut db = PreferenceDb::open(&tmp.0).unwrap();
        let good = sample(9, 4, 3, 2);
        type Edit = fn(&mut StoredPreference);
        let cases: Vec<(&str, Edit)> = vec![
            ("left_obs[5]", |p| p.left_obs[5] = f32::NAN),
            ("right_obs[0]", |p| p.right_obs[0] = f32::INFINITY),
            ("left_act[1]", |p| p.left_act[1] = f32::NEG_INFINITY),
            ("right_act[7]", |p| p.right_act[7] = f32::NAN),
            ("z = 1.5", |p| p.z = 1.5),
            ("z = -0.1", |p| p.z = -0.1),
            ("z = NaN", |p| p.z = f32::NAN),
            ("z = inf", |p| p.z = f32::INFINITY),
            ("left_obs has 11 values, expected len * obs_dim = 12", |p| {
                p.left_obs.pop();
            }),
            ("right_act has 9 values", |p| p.right_act.push(0.0)),
            ("left_act has 8 values, expected len * act_dim = 12", |p| {
                p.act_dim = 3;
            }),
            ("left_obs has 12 values, expected len * obs_dim = 15", |p| {
                p.len = 5;
            }),
            ("len is 0", |p| {
                p.len = 0;
                p.left_obs.clear();
                p.left_act.clear();
                p.right_obs.clear();
                p.right_act.clear();
            }),
            ("obs_dim is 0", |p| p.obs_dim = 0),
            ("act_dim is 0", |p| p.act_dim = 0),
            ("labeler_kind is empty", |p| p.labeler_kind.clear()),
        ];
        for (needle, edit) in cases {
            let mut p = good.clone();
            edit(&mut p);
            match db.insert(&p) {
                Err(DbError::Invalid(msg)) => {
                    assert!(msg.contains(needle), "{needle:?} not in {msg:?}");
                    assert!(msg.contains("label 9"), "{msg}");
                }
                other => panic!("{needle}: expected Invalid, got {other:?}"),
            }
        }
        assert_eq!(db.count().unwrap(), 0);
        assert!(!db.contains(9).unwrap());
        // The valid label still goes in afterwards.
        assert_eq!(db.insert(&good).unwrap(), InsertOutcome::Inserted);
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

    #[test]
    fn damaged_row_is_reported_as_corrupt() {
        let tmp = TempDb::new("corrupt");
        let mut db = PreferenceDb::open(&tmp.0).unwrap();
        db.insert(&sample(1, 2, 2, 1)).unwrap();
        // Written behind this module's back: a NaN inside left_obs.
        let mut bytes = f32s_to_le_bytes(&sample(1, 2, 2, 1).left_obs);
        bytes[..4].copy_from_slice(&f32::NAN.to_le_bytes());
        raw(&tmp.0)
            .execute(
                "UPDATE preferences SET left_obs = ?1 WHERE label_id = 1",
                [bytes],
            )
            .unwrap();
        let err = db.load_all().unwrap_err();
        assert!(matches!(err, DbError::Corrupt { seq: 1, .. }), "{err:?}");
        assert!(err.to_string().contains("left_obs[0]"), "{err}");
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
