//! A stored row as SQLite returns it, decoded and re-validated, and the blobs of
//! little-endian `f32`s the arrays are stored as.

use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

use super::{DbError, Result, StoredPreference};

/// Columns of a stored preference, in the order [`RawRow::read`] reads them.
pub(super) const SELECT_COLUMNS: &str = "seq, label_id, z, labeler_kind, left_segment_id, right_segment_id, \
     created_unix_ms, len, obs_dim, act_dim, left_obs, left_act, right_obs, right_act, teacher";

/// A row selected with [`SELECT_COLUMNS`], as SQLite returned it.
pub(super) struct RawRow {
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
    pub(super) fn read(row: &rusqlite::Row<'_>) -> rusqlite::Result<Self> {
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
    pub(super) fn decode(self, path: &Path) -> Result<(i64, StoredPreference)> {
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

pub(super) fn f32s_to_le_bytes(values: &[f32]) -> Vec<u8> {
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

pub(super) fn now_unix_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_millis()).unwrap_or(i64::MAX))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::db::PreferenceDb;
    use crate::db::test_util::{TempDb, raw, sample};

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
}
