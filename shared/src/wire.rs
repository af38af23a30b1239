//! The messages the three processes exchange over iceoryx2, one type per message.
//!
//! Every header starts with [`MAGIC`] and [`WIRE_VERSION`]; a message from another build is
//! rejected by [`check_version`] with an error that says so, and every payload is checked for its
//! length and for non-finite numbers before anything reads it.
//!
//! | service | header | payload (`[f32]`, in this order) | publisher -> subscribers |
//! |---|---|---|---|
//! | `segments` | [`SegmentHeader`] | obs `[len*obs_dim]`, act `[len*act_dim]`, true reward `[len]`, qpos `[len*nq]`, objective `[len]` (only with [`SegmentHeader::objective`] set) | agent -> labeler |
//! | `preferences` | [`PreferenceHeader`] (with the teacher's name) | left obs, left act, right obs, right act (`len*obs_dim`, `len*act_dim` each) | labeler -> predictor |
//! | `acks` | - | [`Ack`] (fixed size) | predictor -> labeler |
//! | `reward-weights` | [`WeightsHeader`] | the ensemble's flat parameters (`reward_net` order) | predictor -> agent, labeler |
//!
//! A preference carries both clips' observations and actions, so the predictor never needs a
//! join, and no reward: the predictor cannot train on a true reward it never receives.

use iceoryx2::prelude::ZeroCopySend;

use crate::envs::Robot;
use rlhps_run::objective::Objective;

/// `b"RLHP"`: the first field of every header.
pub const MAGIC: u32 = u32::from_le_bytes(*b"RLHP");
/// Bumped whenever a header or payload layout changes (3: [`PreferenceHeader::teacher`]; 4: a
/// segment's objective, [`SegmentHeader::objective`]).
pub const WIRE_VERSION: u32 = 4;

pub use rlhps_run::teacher::TEACHER_LEN;

/// A message that must not be used, and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    /// Not one of ours, or from an incompatible build.
    #[error(
        "message has magic {magic:#x} / wire version {version}, this build speaks {MAGIC:#x} / {WIRE_VERSION}: run all three binaries from the same build"
    )]
    Version {
        /// Magic found.
        magic: u32,
        /// Version found.
        version: u32,
    },
    /// The payload length does not match the header's dimensions.
    #[error("{what}: payload has {got} floats, the header's dimensions need {want}")]
    Length {
        /// Which message.
        what: &'static str,
        /// Floats received.
        got: usize,
        /// Floats the header implies.
        want: usize,
    },
    /// A field is out of range.
    #[error("{what}: {detail}")]
    Invalid {
        /// Which message.
        what: &'static str,
        /// What is wrong.
        detail: String,
    },
    /// NaN or an infinity in the payload.
    #[error("{what}: payload value {index} is {value}, not finite")]
    NonFinite {
        /// Which message.
        what: &'static str,
        /// Position.
        index: usize,
        /// The value.
        value: f32,
    },
}

/// Checks magic and version.
pub fn check_version(magic: u32, version: u32) -> Result<(), WireError> {
    if magic != MAGIC || version != WIRE_VERSION {
        return Err(WireError::Version { magic, version });
    }
    Ok(())
}

fn check_finite(what: &'static str, data: &[f32]) -> Result<(), WireError> {
    match data.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(WireError::NonFinite {
            what,
            index,
            value: data[index],
        }),
        None => Ok(()),
    }
}

/// Checks `[len, obs_dim, act_dim, robot]` of a clip-carrying header, the payload length it
/// implies, and that every payload value is finite.
fn check_shape(
    what: &'static str,
    [len, obs_dim, act_dim, robot]: [u32; 4],
    want: usize,
    payload: &[f32],
) -> Result<(), WireError> {
    if len == 0 || obs_dim == 0 || act_dim == 0 || robot_from_id(robot).is_none() {
        return Err(WireError::Invalid {
            what,
            detail: format!("len {len}, obs_dim {obs_dim}, act_dim {act_dim}, robot {robot}"),
        });
    }
    if payload.len() != want {
        return Err(WireError::Length {
            what,
            got: payload.len(),
            want,
        });
    }
    check_finite(what, payload)
}

/// Robot id on the wire.
pub fn robot_id(robot: Robot) -> u32 {
    Robot::ALL.iter().position(|r| *r == robot).unwrap_or(0) as u32
}

/// Robot from its wire id.
pub fn robot_from_id(id: u32) -> Option<Robot> {
    Robot::ALL.get(id as usize).copied()
}

/// Header of a trajectory segment (service `segments`, published by the agent).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("rlhps::SegmentHeader")]
pub struct SegmentHeader {
    /// [`MAGIC`].
    pub magic: u32,
    /// [`WIRE_VERSION`].
    pub version: u32,
    /// Unique per agent run (agent start time in the high bits, a counter below).
    pub segment_id: u64,
    /// Agent timestep at the segment's last step.
    pub agent_step: u64,
    /// Sum of the true rewards over the segment.
    pub true_return: f64,
    /// [`robot_id`].
    pub robot: u32,
    /// Steps.
    pub len: u32,
    /// Observation length.
    pub obs_dim: u32,
    /// Action length.
    pub act_dim: u32,
    /// qpos length.
    pub nq: u32,
    /// Bit set of `SEGMENT_*` flags ([`SEGMENT_CROSSES_RESET`]); also keeps the layout free of
    /// implicit padding.
    pub flags: u32,
    /// The objective whose per-step values the payload carries after qpos
    /// (`rlhps_run::objective::Objective::id`; 0: none, no such part).
    pub objective: u32,
    /// Zero; keeps the layout free of implicit padding.
    pub reserved: u32,
    /// Sum of the objective's values over the segment (0 without an objective).
    pub objective_return: f64,
}

/// [`SegmentHeader::flags`] bit: the window crosses an episode reset, so its qpos jumps (a
/// teleport on screen). Fine for the reward model and the synthetic oracles; never shown to a
/// person.
pub const SEGMENT_CROSSES_RESET: u32 = 1;

/// [`SegmentHeader::flags`] bit: a labelling-only segment (`agent.explore_segments`), played by
/// the agent's second environment with scaled policy noise; PPO never trained on its steps.
pub const SEGMENT_EXPLORE: u32 = 2;

/// A segment decoded from a payload, borrowing it.
#[derive(Debug, Clone, Copy)]
pub struct SegmentView<'a> {
    /// The header.
    pub header: SegmentHeader,
    /// `[len, obs_dim]`.
    pub obs: &'a [f32],
    /// `[len, act_dim]` (the actions applied, clipped to the box).
    pub act: &'a [f32],
    /// `[len]` true per-step rewards (labeler and evaluation only).
    pub true_rewards: &'a [f32],
    /// `[len, nq]` for rendering.
    pub qpos: &'a [f32],
    /// The objective and its `[len]` per-step values, when the agent computes one.
    pub objective: Option<(Objective, &'a [f32])>,
}

impl SegmentHeader {
    /// Whether the segment lies inside one episode (may be shown to a person).
    pub fn in_one_episode(&self) -> bool {
        self.flags & SEGMENT_CROSSES_RESET == 0
    }

    /// Floats in the payload this header describes.
    pub fn payload_len(&self) -> usize {
        let len = self.len as usize;
        let objective = usize::from(self.objective != 0);
        len * (self.obs_dim as usize + self.act_dim as usize + 1 + self.nq as usize + objective)
    }

    /// Checks the header against `payload` and splits it.
    pub fn decode<'a>(&self, payload: &'a [f32]) -> Result<SegmentView<'a>, WireError> {
        const WHAT: &str = "segment";
        check_version(self.magic, self.version)?;
        check_shape(
            WHAT,
            [self.len, self.obs_dim, self.act_dim, self.robot],
            self.payload_len(),
            payload,
        )?;
        if !self.true_return.is_finite() || !self.objective_return.is_finite() {
            return Err(WireError::Invalid {
                what: WHAT,
                detail: format!(
                    "true_return is {}, objective_return {}",
                    self.true_return, self.objective_return
                ),
            });
        }
        let objective = match self.objective {
            0 => None,
            id => Some(Objective::from_id(id).ok_or_else(|| WireError::Invalid {
                what: WHAT,
                detail: format!("objective {id} is none this build knows: run all three binaries from the same build"),
            })?),
        };
        let len = self.len as usize;
        let (obs, rest) = payload.split_at(len * self.obs_dim as usize);
        let (act, rest) = rest.split_at(len * self.act_dim as usize);
        let (true_rewards, rest) = rest.split_at(len);
        let (qpos, values) = rest.split_at(len * self.nq as usize);
        Ok(SegmentView {
            header: *self,
            obs,
            act,
            true_rewards,
            qpos,
            objective: objective.map(|o| (o, values)),
        })
    }
}

pub use rlhps_run::kind::LabelerKind;

/// Header of a preference (service `preferences`, published by the labeler).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("rlhps::PreferenceHeader")]
pub struct PreferenceHeader {
    /// [`MAGIC`].
    pub magic: u32,
    /// [`WIRE_VERSION`].
    pub version: u32,
    /// Unique label id (random 64 bits); the predictor inserts idempotently on it.
    pub label_id: u64,
    /// Left segment's id.
    pub left_segment_id: u64,
    /// Right segment's id.
    pub right_segment_id: u64,
    /// When the label was made (Unix ms).
    pub created_unix_ms: i64,
    /// Weight on the left clip, in [0, 1].
    pub z: f32,
    /// [`LabelerKind::id`].
    pub kind: u32,
    /// [`robot_id`].
    pub robot: u32,
    /// Steps of each clip.
    pub len: u32,
    /// Observation length.
    pub obs_dim: u32,
    /// Action length.
    pub act_dim: u32,
    /// The teacher the label came from (`perfect`, `stoc`, `custom:beta=1`, `human`...): ASCII,
    /// NUL-padded ([`PreferenceHeader::set_teacher`], [`teacher_field`]).
    pub teacher: [u8; TEACHER_LEN],
}

impl Default for PreferenceHeader {
    fn default() -> Self {
        Self {
            magic: 0,
            version: 0,
            label_id: 0,
            left_segment_id: 0,
            right_segment_id: 0,
            created_unix_ms: 0,
            z: 0.0,
            kind: 0,
            robot: 0,
            len: 0,
            obs_dim: 0,
            act_dim: 0,
            teacher: [0; TEACHER_LEN],
        }
    }
}

/// `name` as the NUL-padded field of [`PreferenceHeader::teacher`]; `None` when it is empty,
/// longer than [`TEACHER_LEN`] or not printable ASCII.
pub fn teacher_field(name: &str) -> Option<[u8; TEACHER_LEN]> {
    let ok =
        !name.is_empty() && name.len() <= TEACHER_LEN && name.bytes().all(|b| b.is_ascii_graphic());
    ok.then(|| {
        let mut f = [0; TEACHER_LEN];
        f[..name.len()].copy_from_slice(name.as_bytes());
        f
    })
}

/// The name in a [`PreferenceHeader::teacher`] field; `None` unless it is [`teacher_field`]'s.
pub fn teacher_name(field: &[u8; TEACHER_LEN]) -> Option<&str> {
    let end = field.iter().position(|&b| b == 0).unwrap_or(TEACHER_LEN);
    let (name, pad) = field.split_at(end);
    let ok = !name.is_empty()
        && name.iter().all(|b| b.is_ascii_graphic())
        && pad.iter().all(|&b| b == 0);
    ok.then(|| std::str::from_utf8(name).ok()).flatten()
}

/// A preference decoded from a payload, borrowing it.
#[derive(Debug, Clone, Copy)]
pub struct PreferenceView<'a> {
    /// The header.
    pub header: PreferenceHeader,
    /// Labeler kind.
    pub kind: LabelerKind,
    /// Left clip observations `[len, obs_dim]`.
    pub left_obs: &'a [f32],
    /// Left clip actions.
    pub left_act: &'a [f32],
    /// Right clip observations.
    pub right_obs: &'a [f32],
    /// Right clip actions.
    pub right_act: &'a [f32],
}

impl PreferenceHeader {
    /// Sets [`PreferenceHeader::teacher`]; `false` (and the field unchanged) when `name` is
    /// empty, longer than [`TEACHER_LEN`] or not printable ASCII.
    pub fn set_teacher(&mut self, name: &str) -> bool {
        match teacher_field(name) {
            Some(f) => {
                self.teacher = f;
                true
            }
            None => false,
        }
    }

    /// Floats in the payload this header describes.
    pub fn payload_len(&self) -> usize {
        2 * self.len as usize * (self.obs_dim as usize + self.act_dim as usize)
    }

    /// Checks the header against `payload` and splits it.
    pub fn decode<'a>(&self, payload: &'a [f32]) -> Result<PreferenceView<'a>, WireError> {
        const WHAT: &str = "preference";
        check_version(self.magic, self.version)?;
        if !(self.z.is_finite() && (0.0..=1.0).contains(&self.z)) {
            return Err(WireError::Invalid {
                what: WHAT,
                detail: format!("z = {} is outside [0, 1]", self.z),
            });
        }
        let kind = LabelerKind::from_id(self.kind).ok_or_else(|| WireError::Invalid {
            what: WHAT,
            detail: format!("unknown labeler kind {}", self.kind),
        })?;
        if teacher_name(&self.teacher).is_none() {
            return Err(WireError::Invalid {
                what: WHAT,
                detail: "the teacher's name is empty or not printable ASCII".into(),
            });
        }
        check_shape(
            WHAT,
            [self.len, self.obs_dim, self.act_dim, self.robot],
            self.payload_len(),
            payload,
        )?;
        let (o, a) = (
            self.len as usize * self.obs_dim as usize,
            self.len as usize * self.act_dim as usize,
        );
        let (left_obs, rest) = payload.split_at(o);
        let (left_act, rest) = rest.split_at(a);
        let (right_obs, right_act) = rest.split_at(o);
        Ok(PreferenceView {
            header: *self,
            kind,
            left_obs,
            left_act,
            right_obs,
            right_act,
        })
    }
}

impl PreferenceView<'_> {
    /// The teacher the label came from (checked by [`PreferenceHeader::decode`]).
    pub fn teacher(&self) -> &str {
        teacher_name(&self.header.teacher).unwrap_or_default()
    }
}

/// What the predictor did with a preference.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AckStatus {
    /// Committed to the database now.
    Stored,
    /// Already in the database (a resend).
    Duplicate,
    /// Refused as invalid; resending will not help.
    Rejected,
}

/// Acknowledgement of one preference (service `acks`, published by the predictor).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("rlhps::Ack")]
pub struct Ack {
    /// [`MAGIC`].
    pub magic: u32,
    /// [`WIRE_VERSION`].
    pub version: u32,
    /// The label acknowledged.
    pub label_id: u64,
    /// 0 stored, 1 duplicate, 2 rejected.
    pub status: u32,
    /// Keeps the layout free of implicit padding.
    pub reserved: u32,
}

impl Ack {
    /// A current-version ack.
    pub fn new(label_id: u64, status: AckStatus) -> Self {
        Self {
            magic: MAGIC,
            version: WIRE_VERSION,
            label_id,
            status: status as u32,
            reserved: 0,
        }
    }

    /// Checks version and status.
    pub fn decode(&self) -> Result<(u64, AckStatus), WireError> {
        check_version(self.magic, self.version)?;
        let status = match self.status {
            0 => AckStatus::Stored,
            1 => AckStatus::Duplicate,
            2 => AckStatus::Rejected,
            s => {
                return Err(WireError::Invalid {
                    what: "ack",
                    detail: format!("unknown status {s}"),
                });
            }
        };
        Ok((self.label_id, status))
    }
}

/// Header of the reward-ensemble weights (service `reward-weights`, published by the predictor).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("rlhps::WeightsHeader")]
pub struct WeightsHeader {
    /// [`MAGIC`].
    pub magic: u32,
    /// [`WIRE_VERSION`].
    pub version: u32,
    /// Increases with every training round of the predictor (persisted across restarts).
    pub weights_version: u64,
    /// Labels the ensemble was trained on.
    pub labels_trained_on: u64,
    /// Held-out accuracy (NaN when there is no validation split yet).
    pub val_accuracy: f32,
    /// [`robot_id`].
    pub robot: u32,
    /// Observation length of the net's input.
    pub obs_dim: u32,
    /// Action length of the net's input.
    pub act_dim: u32,
    /// Hidden units.
    pub hidden: u32,
    /// Ensemble members.
    pub members: u32,
    /// Floats in the payload.
    pub param_count: u32,
    /// Keeps the layout free of implicit padding.
    pub reserved: u32,
}

impl WeightsHeader {
    /// Checks the header against `payload` (the caller checks the dims against its env).
    pub fn check(&self, payload: &[f32]) -> Result<(), WireError> {
        const WHAT: &str = "reward weights";
        check_version(self.magic, self.version)?;
        if payload.len() != self.param_count as usize {
            return Err(WireError::Length {
                what: WHAT,
                got: payload.len(),
                want: self.param_count as usize,
            });
        }
        check_finite(WHAT, payload)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn segment_header(len: u32) -> SegmentHeader {
        SegmentHeader {
            magic: MAGIC,
            version: WIRE_VERSION,
            segment_id: 1,
            agent_step: 50,
            true_return: 3.0,
            robot: robot_id(Robot::Hopper),
            len,
            obs_dim: 2,
            act_dim: 1,
            nq: 3,
            flags: 0,
            ..Default::default()
        }
    }

    #[test]
    fn segment_round_trip_and_rejections() {
        let h = segment_header(2);
        let payload: Vec<f32> = (0..h.payload_len()).map(|i| i as f32).collect();
        let v = h.decode(&payload).unwrap();
        assert_eq!(v.obs, &[0.0, 1.0, 2.0, 3.0]);
        assert_eq!(v.act, &[4.0, 5.0]);
        assert_eq!(v.true_rewards, &[6.0, 7.0]);
        assert_eq!(v.qpos.len(), 6);

        let mut bad = payload.clone();
        bad[3] = f32::NAN;
        assert!(matches!(
            h.decode(&bad),
            Err(WireError::NonFinite { index: 3, .. })
        ));
        assert!(matches!(
            h.decode(&payload[1..]),
            Err(WireError::Length { .. })
        ));
        assert!(v.objective.is_none());
        let old = SegmentHeader { version: 3, ..h };
        let e = old.decode(&payload).unwrap_err();
        assert!(e.to_string().contains("same build"), "{e}");

        // With an objective its values follow qpos.
        let h = SegmentHeader {
            objective: Objective::Backflip.id(),
            objective_return: 1.5,
            ..segment_header(2)
        };
        assert_eq!(h.payload_len(), payload.len() + 2);
        let payload: Vec<f32> = (0..h.payload_len()).map(|i| i as f32).collect();
        let v = h.decode(&payload).unwrap();
        assert_eq!(v.qpos, &[8.0, 9.0, 10.0, 11.0, 12.0, 13.0]);
        assert_eq!(
            v.objective,
            Some((Objective::Backflip, &[14.0f32, 15.0][..]))
        );
        let e = SegmentHeader { objective: 77, ..h }
            .decode(&payload)
            .unwrap_err();
        assert!(e.to_string().contains("objective 77"), "{e}");
        assert!(matches!(
            h.decode(&payload[..payload.len() - 1]),
            Err(WireError::Length { .. })
        ));
    }

    #[test]
    fn preference_rejects_z_outside_unit_interval() {
        let mut h = PreferenceHeader {
            magic: MAGIC,
            version: WIRE_VERSION,
            label_id: 9,
            left_segment_id: 1,
            right_segment_id: 2,
            created_unix_ms: 0,
            z: 0.7,
            kind: LabelerKind::Scaled.id(),
            robot: 0,
            len: 1,
            obs_dim: 1,
            act_dim: 1,
            teacher: teacher_field("stoc").unwrap(),
        };
        let payload = [1.0, 2.0, 3.0, 4.0];
        let v = h.decode(&payload).unwrap();
        assert_eq!(v.teacher(), "stoc");
        assert_eq!(
            (v.left_obs, v.left_act, v.right_obs, v.right_act),
            (&[1.0][..], &[2.0][..], &[3.0][..], &[4.0][..])
        );
        assert_eq!(v.kind, LabelerKind::Scaled);
        h.z = 1.5;
        assert!(
            h.decode(&payload)
                .unwrap_err()
                .to_string()
                .contains("outside [0, 1]")
        );
        h.z = f32::NAN;
        assert!(h.decode(&payload).is_err());
    }

    #[test]
    fn teacher_names_round_trip_and_bad_ones_are_refused() {
        let long = "x".repeat(TEACHER_LEN);
        for name in ["perfect", "custom:beta=1,mistake=0.1", long.as_str()] {
            let f = teacher_field(name).unwrap();
            assert_eq!(teacher_name(&f), Some(name));
        }
        let too_long = "x".repeat(TEACHER_LEN + 1);
        for bad in ["", "with space", "é", too_long.as_str()] {
            assert_eq!(teacher_field(bad), None, "{bad:?}");
        }
        assert_eq!(teacher_name(&[0; TEACHER_LEN]), None);
        let mut f = teacher_field("stoc").unwrap();
        f[10] = b'x';
        assert_eq!(teacher_name(&f), None, "bytes after the NUL");
        let mut h = PreferenceHeader::default();
        assert!(h.set_teacher("perfect") && !h.set_teacher(""));
        assert_eq!(teacher_name(&h.teacher), Some("perfect"));
        let payload = [0.0; 4];
        let h = PreferenceHeader {
            magic: MAGIC,
            version: WIRE_VERSION,
            z: 0.5,
            len: 1,
            obs_dim: 1,
            act_dim: 1,
            ..Default::default()
        };
        let e = h.decode(&payload).unwrap_err().to_string();
        assert!(e.contains("teacher"), "{e}");
    }

    #[test]
    fn ack_round_trip() {
        let a = Ack::new(77, AckStatus::Duplicate);
        assert_eq!(a.decode().unwrap(), (77, AckStatus::Duplicate));
        assert!(Ack { status: 9, ..a }.decode().is_err());
    }
}
