//! One stored label, its validation, and when two labels are the same label.

use serde::{Deserialize, Serialize};

use super::{DbError, Result};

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
    /// Checks everything [`PreferenceDb::insert`](super::PreferenceDb::insert) requires: `z` finite and in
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

/// Whether two valid labels are the same label, comparing floats bit for bit
/// (`z` after the `-0.0` -> `0.0` normalisation SQLite applies to REALs).
pub(super) fn same_label(a: &StoredPreference, b: &StoredPreference) -> bool {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::db::test_util::{TempDb, sample};
    use crate::db::{InsertOutcome, PreferenceDb};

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
}
