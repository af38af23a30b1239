//! The predictor's iceoryx2 ports in the run's domain: preferences in, acks out, reward weights
//! out. Decoding happens here, so the loop only sees owned preferences or a reason to refuse one.

use std::path::Path;
use std::time::Instant;

use iceoryx2::port::SendError;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use tracing::warn;

use rlhps_shared::services::{
    self, AckPublisher, CONNECTION_REFRESH, Ipc, IpcError, PreferenceSubscriber, WeightsPublisher,
};
use rlhps_shared::wire::{Ack, AckStatus, PreferenceView, WeightsHeader};

use crate::db::StoredPreference;

/// A preference as it arrived.
pub enum Incoming {
    /// Decoded (its dimensions are not checked against the run yet).
    Decoded(StoredPreference),
    /// Refused by the wire's validation (version, lengths, NaN...).
    Malformed {
        /// The label id its header carries.
        label_id: u64,
        /// Why.
        why: String,
    },
}

/// The predictor's ports.
pub struct Ports {
    _node: Node<Ipc>,
    preferences: PreferenceSubscriber,
    preference_listener: Listener<Ipc>,
    acks: AckPublisher,
    ack_notifier: Notifier<Ipc>,
    weights: WeightsPublisher,
    weights_notifier: Notifier<Ipc>,
    last_refresh: Instant,
}

impl Ports {
    /// Opens the predictor's ports in `run_dir`'s domain, for ensembles of `param_count`
    /// parameters.
    pub fn open(run_dir: &Path, param_count: usize) -> anyhow::Result<Self> {
        let node = services::node(run_dir, "predictor")?;
        let preferences = services::preference_subscriber(&node, run_dir)?;
        let preference_listener = services::preference_listener(&node, run_dir)?;
        let acks = services::ack_publisher(&node, run_dir)?;
        let ack_notifier = services::ack_notifier(&node, run_dir)?;
        let weights = services::weights_publisher(&node, run_dir, param_count)?;
        let weights_notifier = services::weights_notifier(&node, run_dir)?;
        Ok(Self {
            _node: node,
            preferences,
            preference_listener,
            acks,
            ack_notifier,
            weights,
            weights_notifier,
            last_refresh: Instant::now(),
        })
    }

    /// Waits for the next preference event, at most [`CONNECTION_REFRESH`].
    pub fn wait(&self) {
        let _ = self
            .preference_listener
            .timed_wait(|_| {}, CONNECTION_REFRESH);
    }

    /// The next preference that arrived, if any (a receive error is logged and ends the batch).
    pub fn next_preference(&self) -> Option<Incoming> {
        let sample = match self.preferences.receive() {
            Ok(Some(s)) => s,
            Ok(None) => return None,
            Err(e) => {
                warn!("receiving a preference: {e:?}");
                return None;
            }
        };
        let header = *sample.user_header();
        Some(match header.decode(sample.payload()) {
            Ok(view) => Incoming::Decoded(stored_from(&view)),
            Err(e) => Incoming::Malformed {
                label_id: header.label_id,
                why: e.to_string(),
            },
        })
    }

    /// Acknowledges label `label_id` with `status`.
    pub fn ack(&self, label_id: u64, status: AckStatus) -> Result<usize, SendError> {
        self.acks.send_copy(Ack::new(label_id, status))
    }

    /// Wakes the labeler after acks were sent.
    pub fn notify_acks(&self) {
        let _ = self.ack_notifier.notify();
    }

    /// Publishes weights with `header` and wakes their subscribers.
    pub fn publish_weights(&self, header: WeightsHeader, flat: &[f32]) -> Result<(), IpcError> {
        let mut sample = self
            .weights
            .loan_slice_uninit(flat.len())
            .map_err(|e| services::send_err("reward-weights", e))?;
        *sample.user_header_mut() = header;
        sample
            .write_from_slice(flat)
            .send()
            .map_err(|e| services::send_err("reward-weights", e))?;
        let _ = self.weights_notifier.notify();
        Ok(())
    }

    /// Every [`CONNECTION_REFRESH`], connects late subscribers: the weights' history reaches
    /// them only on `update_connections()`.
    pub fn refresh(&mut self) {
        if self.last_refresh.elapsed() >= CONNECTION_REFRESH {
            let _ = self.weights.update_connections();
            self.last_refresh = Instant::now();
        }
    }
}

/// An owned copy of a decoded preference, as the database stores it.
fn stored_from(view: &PreferenceView<'_>) -> StoredPreference {
    let h = &view.header;
    StoredPreference {
        label_id: h.label_id,
        z: h.z,
        labeler_kind: view.kind.name().to_string(),
        teacher: view.teacher().to_string(),
        left_segment_id: h.left_segment_id,
        right_segment_id: h.right_segment_id,
        created_unix_ms: h.created_unix_ms,
        len: h.len,
        obs_dim: h.obs_dim,
        act_dim: h.act_dim,
        left_obs: view.left_obs.to_vec(),
        left_act: view.left_act.to_vec(),
        right_obs: view.right_obs.to_vec(),
        right_act: view.right_act.to_vec(),
    }
}
