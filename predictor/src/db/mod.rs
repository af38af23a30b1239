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
//!
//! # Layout
//! - `schema`: the schema, its version and migration, and opening a database (pragmas).
//! - `error`: [`DbError`] and the fix each SQLite error suggests.
//! - `preference`: [`StoredPreference`], its validation and label identity.
//! - `queries`: storing a label ([`PreferenceDb::insert`]) and reading labels back.
//! - `rows`: a row as SQLite returns it and its blobs of little-endian `f32`s.

use std::path::{Path, PathBuf};

use rusqlite::Connection;

mod error;
mod preference;
mod queries;
mod rows;
mod schema;
#[cfg(test)]
mod test_util;

pub use error::DbError;
pub use preference::StoredPreference;
pub use queries::InsertOutcome;
pub use schema::{BUSY_TIMEOUT, SCHEMA_VERSION, UNRECORDED_TEACHER};

/// `Result` with [`DbError`] as the default error.
pub type Result<T, E = DbError> = std::result::Result<T, E>;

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
    /// The path this database was opened with.
    pub fn path(&self) -> &Path {
        &self.path
    }
}
