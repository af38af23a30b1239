//! Test helpers of the database's modules: temporary databases and awkward labels.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

use rusqlite::Connection;

use super::StoredPreference;

/// A database path under the temp dir, removed (with -wal/-shm) on drop.
pub(super) struct TempDb(pub(super) PathBuf);

impl TempDb {
    pub(super) fn new(name: &str) -> Self {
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
pub(super) fn sample(label_id: u64, len: u32, obs_dim: u32, act_dim: u32) -> StoredPreference {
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

pub(super) fn assert_bit_exact(a: &StoredPreference, b: &StoredPreference) {
    assert_eq!(a, b);
    assert_eq!(bits(a), bits(b), "label {}", a.label_id);
}

pub(super) fn raw(path: &Path) -> Connection {
    Connection::open(path).unwrap()
}
