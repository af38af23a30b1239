//! The database's errors, each with the fix it suggests.

use std::fmt;
use std::path::{Path, PathBuf};

use rusqlite::ErrorCode;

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
        /// The version this build reads ([`SCHEMA_VERSION`](super::SCHEMA_VERSION)).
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
    pub(super) fn sqlite(path: &Path, op: &'static str) -> impl FnOnce(rusqlite::Error) -> Self {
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
