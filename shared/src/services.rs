//! One builder per iceoryx2 service and one constructor per port, so that all three processes
//! open each service and each port the same way (the first creator fixes a service's QoS; a later
//! opener asking for more fails).
//!
//! Every run gets its own iceoryx2 domain: the node's `global.prefix` is derived from the run
//! folder's absolute path ([`domain_prefix`]), so parallel runs and tests never see each other's
//! services. Service names are `rlhps/<run>/<service>`, each with an event service of the same
//! name to wake a waiting process.

use std::path::Path;
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use crate::wire::{Ack, PreferenceHeader, SegmentHeader, WeightsHeader};

/// iceoryx2 service flavour used throughout (inter-process, single-threaded ports).
pub type Ipc = ipc::Service;

/// The `segments` service.
pub type Segments = PubSubFactory<Ipc, [f32], SegmentHeader>;
/// The `preferences` service.
pub type Preferences = PubSubFactory<Ipc, [f32], PreferenceHeader>;
/// The `acks` service.
pub type Acks = PubSubFactory<Ipc, Ack, ()>;
/// The `reward-weights` service.
pub type RewardWeights = PubSubFactory<Ipc, [f32], WeightsHeader>;
/// An event service beside one of the above.
pub type Events = EventFactory<Ipc>;

/// The agent's port on `segments`.
pub type SegmentPublisher = Publisher<Ipc, [f32], SegmentHeader>;
/// The labeler's port on `segments`.
pub type SegmentSubscriber = Subscriber<Ipc, [f32], SegmentHeader>;
/// The labeler's port on `preferences`.
pub type PreferencePublisher = Publisher<Ipc, [f32], PreferenceHeader>;
/// The predictor's port on `preferences`.
pub type PreferenceSubscriber = Subscriber<Ipc, [f32], PreferenceHeader>;
/// The predictor's port on `acks`.
pub type AckPublisher = Publisher<Ipc, Ack, ()>;
/// The labeler's port on `acks`.
pub type AckSubscriber = Subscriber<Ipc, Ack, ()>;
/// The predictor's port on `reward-weights`.
pub type WeightsPublisher = Publisher<Ipc, [f32], WeightsHeader>;
/// The agent's and the labeler's port on `reward-weights`.
pub type WeightsSubscriber = Subscriber<Ipc, [f32], WeightsHeader>;

/// Segments a labeler may hold unread: the agent publishes a handful per rollout.
pub const SEGMENT_BUFFER: usize = 64;
/// Preferences the predictor may hold unread (a labeler resends a backlog after a restart).
pub const PREFERENCE_BUFFER: usize = 256;
/// Acks the labeler may hold unread.
pub const ACK_BUFFER: usize = 256;
/// Publishers per service: the live process plus its replacement during a restart or swap.
pub const MAX_PUBLISHERS: usize = 4;
/// Subscribers per service: one per process kind, plus replacements and tools.
pub const MAX_SUBSCRIBERS: usize = 8;
/// Processes that may open a service at once.
pub const MAX_NODES: usize = 16;
/// A publisher blocked by a full subscriber gives up after this long (a killed subscriber must
/// never block the agent forever; iceoryx2 issue #314).
pub const BACKPRESSURE_TIMEOUT: Duration = Duration::from_secs(2);
/// How often publishers of history-carrying services call `update_connections()`.
pub const CONNECTION_REFRESH: Duration = Duration::from_millis(50);

/// An IPC set-up failure, with what to check.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// Node creation failed.
    #[error("creating the iceoryx2 node {name}: {message} (is /dev/shm writable and not full?)")]
    Node {
        /// Node name.
        name: String,
        /// iceoryx2's error.
        message: String,
    },
    /// A service could not be opened or created.
    #[error(
        "opening service {service}: {message} (a process of another build may hold it: stop the run's processes and start them from one build)"
    )]
    Service {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        message: String,
    },
    /// A port could not be created.
    #[error("creating a {port} port on {service}: {message}")]
    Port {
        /// Port kind.
        port: &'static str,
        /// Service name.
        service: String,
        /// iceoryx2's error.
        message: String,
    },
    /// Sending failed.
    #[error("sending on {service}: {message}")]
    Send {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        message: String,
    },
}

/// The run's iceoryx2 domain prefix: `rlhps_<16 hex digits of a hash of the run path>_`.
pub fn domain_prefix(run_dir: &Path) -> String {
    let abs = std::fs::canonicalize(run_dir).unwrap_or_else(|_| run_dir.to_path_buf());
    // FNV-1a: stable across builds and processes (std's hasher is randomly seeded).
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in abs.to_string_lossy().bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("rlhps_{h:016x}_")
}

/// The short run name used in service names (the folder's last component).
pub fn run_name(run_dir: &Path) -> String {
    run_dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "run".to_string())
}

/// A node in the run's domain, with iceoryx2's signal handling off (the binaries own SIGTERM).
pub fn node(run_dir: &Path, name: &str) -> Result<Node<Ipc>, IpcError> {
    let err = |message: String| IpcError::Node {
        name: name.to_string(),
        message,
    };
    let mut config = Config::default();
    config.global.prefix =
        FileName::new(domain_prefix(run_dir).as_bytes()).map_err(|e| err(format!("{e:?}")))?;
    let node_name = NodeName::new(name).map_err(|e| err(format!("{e:?}")))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(|e| err(format!("{e:?}")))
}

fn service_name(run_dir: &Path, what: &str) -> String {
    format!("rlhps/{}/{what}", run_name(run_dir))
}

/// Retries `open_or_create` briefly: a concurrent dead-node cleanup can make it fail
/// transiently (iceoryx2 #1578).
fn retry<T, E: std::fmt::Debug>(
    service: &str,
    mut f: impl FnMut() -> Result<T, E>,
) -> Result<T, IpcError> {
    let mut last = String::new();
    for _ in 0..40 {
        match f() {
            Ok(v) => return Ok(v),
            Err(e) => {
                last = format!("{e:?}");
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    }
    Err(IpcError::Service {
        service: service.to_string(),
        message: last,
    })
}

fn name(s: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(s).map_err(|e| IpcError::Service {
        service: s.to_string(),
        message: format!("{e:?}"),
    })
}

/// `segments`: agent -> labeler. Bounded backpressure, no silent overflow.
pub fn segments(node: &Node<Ipc>, run_dir: &Path) -> Result<Segments, IpcError> {
    let s = service_name(run_dir, "segments");
    let n = name(&s)?;
    retry(&s, || {
        node.service_builder(&n)
            .publish_subscribe::<[f32]>()
            .user_header::<SegmentHeader>()
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .subscriber_max_buffer_size(SEGMENT_BUFFER)
            .history_size(0)
            .enable_safe_overflow(false)
            .open_or_create()
    })
}

/// `preferences`: labeler -> predictor. No silent overflow: an undeliverable label stays in the
/// labeler's outbox and is resent.
pub fn preferences(node: &Node<Ipc>, run_dir: &Path) -> Result<Preferences, IpcError> {
    let s = service_name(run_dir, "preferences");
    let n = name(&s)?;
    retry(&s, || {
        node.service_builder(&n)
            .publish_subscribe::<[f32]>()
            .user_header::<PreferenceHeader>()
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .subscriber_max_buffer_size(PREFERENCE_BUFFER)
            .history_size(0)
            .enable_safe_overflow(false)
            .open_or_create()
    })
}

/// `acks`: predictor -> labeler. Losing one only causes a resend, so safe overflow is fine.
pub fn acks(node: &Node<Ipc>, run_dir: &Path) -> Result<Acks, IpcError> {
    let s = service_name(run_dir, "acks");
    let n = name(&s)?;
    retry(&s, || {
        node.service_builder(&n)
            .publish_subscribe::<Ack>()
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .subscriber_max_buffer_size(ACK_BUFFER)
            .history_size(0)
            .enable_safe_overflow(true)
            .open_or_create()
    })
}

/// `reward-weights`: predictor -> agent and labeler. History 1 with safe overflow: a late or
/// restarted subscriber gets the latest weights (pushed on the publisher's `update_connections`).
pub fn reward_weights(node: &Node<Ipc>, run_dir: &Path) -> Result<RewardWeights, IpcError> {
    let s = service_name(run_dir, "reward-weights");
    let n = name(&s)?;
    retry(&s, || {
        node.service_builder(&n)
            .publish_subscribe::<[f32]>()
            .user_header::<WeightsHeader>()
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .subscriber_max_buffer_size(1)
            .history_size(1)
            .enable_safe_overflow(true)
            .open_or_create()
    })
}

/// The event service beside `what` (`segments`, `preferences`, `acks`, `reward-weights`).
pub fn events(node: &Node<Ipc>, run_dir: &Path, what: &str) -> Result<Events, IpcError> {
    let s = service_name(run_dir, what);
    let n = name(&s)?;
    retry(&s, || {
        node.service_builder(&n)
            .event()
            .max_notifiers(MAX_PUBLISHERS * 2)
            .max_listeners(MAX_SUBSCRIBERS * 2)
            .max_nodes(MAX_NODES)
            .open_or_create()
    })
}

/// A backpressure handler: retry a full receiver for [`BACKPRESSURE_TIMEOUT`], then `fallback`.
fn retry_then(
    fallback: BackpressureAction,
) -> impl Fn(&BackpressureInfo) -> BackpressureAction + Send + 'static {
    move |info: &BackpressureInfo| {
        if info.elapsed_time < BACKPRESSURE_TIMEOUT {
            BackpressureAction::Retry
        } else {
            fallback
        }
    }
}

/// The agent's segment publisher, for segments of up to `max_slice_len` floats. A full labeler
/// is retried for [`BACKPRESSURE_TIMEOUT`], then the segment is dropped: a dead or stalled labeler
/// must never stop training.
pub fn segment_publisher(
    node: &Node<Ipc>,
    run_dir: &Path,
    max_slice_len: usize,
) -> Result<SegmentPublisher, IpcError> {
    segments(node, run_dir)?
        .publisher_builder()
        .initial_max_slice_len(max_slice_len)
        .set_backpressure_handler(retry_then(BackpressureAction::DiscardData))
        .create()
        .map_err(|e| port_err("publisher", "segments", e))
}

/// The labeler's segment subscriber, holding up to [`SEGMENT_BUFFER`] unread.
pub fn segment_subscriber(node: &Node<Ipc>, run_dir: &Path) -> Result<SegmentSubscriber, IpcError> {
    segments(node, run_dir)?
        .subscriber_builder()
        .buffer_size(SEGMENT_BUFFER)
        .create()
        .map_err(|e| port_err("subscriber", "segments", e))
}

/// The labeler's preference publisher, for messages of up to `max_slice_len` floats. A full
/// predictor is retried for [`BACKPRESSURE_TIMEOUT`], then the send fails: a stalled or killed
/// predictor must not block the labeler, and the label stays in its outbox for a resend.
pub fn preference_publisher(
    node: &Node<Ipc>,
    run_dir: &Path,
    max_slice_len: usize,
) -> Result<PreferencePublisher, IpcError> {
    preferences(node, run_dir)?
        .publisher_builder()
        .initial_max_slice_len(max_slice_len)
        .set_backpressure_handler(retry_then(BackpressureAction::DiscardDataAndFail))
        .create()
        .map_err(|e| port_err("publisher", "preferences", e))
}

/// The predictor's preference subscriber, holding up to [`PREFERENCE_BUFFER`] unread.
pub fn preference_subscriber(
    node: &Node<Ipc>,
    run_dir: &Path,
) -> Result<PreferenceSubscriber, IpcError> {
    preferences(node, run_dir)?
        .subscriber_builder()
        .buffer_size(PREFERENCE_BUFFER)
        .create()
        .map_err(|e| port_err("subscriber", "preferences", e))
}

/// The predictor's ack publisher (iceoryx2's defaults: `acks` has safe overflow).
pub fn ack_publisher(node: &Node<Ipc>, run_dir: &Path) -> Result<AckPublisher, IpcError> {
    acks(node, run_dir)?
        .publisher_builder()
        .create()
        .map_err(|e| port_err("publisher", "acks", e))
}

/// The labeler's ack subscriber, holding up to [`ACK_BUFFER`] unread.
pub fn ack_subscriber(node: &Node<Ipc>, run_dir: &Path) -> Result<AckSubscriber, IpcError> {
    acks(node, run_dir)?
        .subscriber_builder()
        .buffer_size(ACK_BUFFER)
        .create()
        .map_err(|e| port_err("subscriber", "acks", e))
}

/// The predictor's weights publisher, for ensembles of up to `param_count` parameters.
pub fn weights_publisher(
    node: &Node<Ipc>,
    run_dir: &Path,
    param_count: usize,
) -> Result<WeightsPublisher, IpcError> {
    reward_weights(node, run_dir)?
        .publisher_builder()
        .initial_max_slice_len(param_count)
        .create()
        .map_err(|e| port_err("publisher", "reward-weights", e))
}

/// A weights subscriber (the service's buffer of one: the latest weights only).
pub fn weights_subscriber(node: &Node<Ipc>, run_dir: &Path) -> Result<WeightsSubscriber, IpcError> {
    reward_weights(node, run_dir)?
        .subscriber_builder()
        .create()
        .map_err(|e| port_err("subscriber", "reward-weights", e))
}

fn notifier(node: &Node<Ipc>, run_dir: &Path, what: &str) -> Result<Notifier<Ipc>, IpcError> {
    events(node, run_dir, what)?
        .notifier_builder()
        .create()
        .map_err(|e| port_err("notifier", what, e))
}

fn listener(node: &Node<Ipc>, run_dir: &Path, what: &str) -> Result<Listener<Ipc>, IpcError> {
    events(node, run_dir, what)?
        .listener_builder()
        .create()
        .map_err(|e| port_err("listener", what, e))
}

/// Wakes the labeler after segments were published (the agent).
pub fn segment_notifier(node: &Node<Ipc>, run_dir: &Path) -> Result<Notifier<Ipc>, IpcError> {
    notifier(node, run_dir, "segments")
}

/// Waits for published segments (the labeler).
pub fn segment_listener(node: &Node<Ipc>, run_dir: &Path) -> Result<Listener<Ipc>, IpcError> {
    listener(node, run_dir, "segments")
}

/// Wakes the predictor after a preference was published (the labeler).
pub fn preference_notifier(node: &Node<Ipc>, run_dir: &Path) -> Result<Notifier<Ipc>, IpcError> {
    notifier(node, run_dir, "preferences")
}

/// Waits for published preferences (the predictor).
pub fn preference_listener(node: &Node<Ipc>, run_dir: &Path) -> Result<Listener<Ipc>, IpcError> {
    listener(node, run_dir, "preferences")
}

/// Tells the labeler that acks were published (the predictor).
pub fn ack_notifier(node: &Node<Ipc>, run_dir: &Path) -> Result<Notifier<Ipc>, IpcError> {
    notifier(node, run_dir, "acks")
}

/// Tells subscribers that new weights were published (the predictor).
pub fn weights_notifier(node: &Node<Ipc>, run_dir: &Path) -> Result<Notifier<Ipc>, IpcError> {
    notifier(node, run_dir, "reward-weights")
}

/// Waits for published weights.
pub fn weights_listener(node: &Node<Ipc>, run_dir: &Path) -> Result<Listener<Ipc>, IpcError> {
    listener(node, run_dir, "reward-weights")
}

/// Maps a port-creation error.
pub fn port_err(port: &'static str, service: &str, e: impl std::fmt::Debug) -> IpcError {
    IpcError::Port {
        port,
        service: service.to_string(),
        message: format!("{e:?}"),
    }
}

/// Maps a send error.
pub fn send_err(service: &str, e: impl std::fmt::Debug) -> IpcError {
    IpcError::Send {
        service: service.to_string(),
        message: format!("{e:?}"),
    }
}

/// Removes what dead processes of this domain left behind (a supervisor calls it between
/// restarts; node creation also does it).
pub fn cleanup_dead_nodes(run_dir: &Path) {
    let mut config = Config::default();
    if let Ok(prefix) = FileName::new(domain_prefix(run_dir).as_bytes()) {
        config.global.prefix = prefix;
        let _ = Node::<Ipc>::list(&config, |state| {
            if let NodeState::Dead(view) = state {
                let _ = view.try_remove_stale_resources();
            }
            CallbackProgression::Continue
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::AckStatus;
    use iceoryx2::port::update_connections::UpdateConnections;

    /// Every port of the three processes opens on one run's services, and messages pass.
    #[test]
    fn every_port_opens_and_messages_pass() {
        let run = std::env::temp_dir().join(format!("rlhps-services-test-{}", std::process::id()));
        std::fs::create_dir_all(&run).unwrap();
        let node = node(&run, "test").unwrap();

        let seg_sub = segment_subscriber(&node, &run).unwrap();
        let seg_pub = segment_publisher(&node, &run, 16).unwrap();
        let _ = (
            segment_notifier(&node, &run).unwrap(),
            segment_listener(&node, &run).unwrap(),
        );
        let sample = seg_pub.loan_slice_uninit(16).unwrap();
        assert_eq!(sample.write_from_fn(|i| i as f32).send().unwrap(), 1);
        assert_eq!(seg_sub.receive().unwrap().unwrap().payload()[3], 3.0);

        let pref_sub = preference_subscriber(&node, &run).unwrap();
        let pref_pub = preference_publisher(&node, &run, 8).unwrap();
        let _ = (
            preference_notifier(&node, &run).unwrap(),
            preference_listener(&node, &run).unwrap(),
        );
        let sample = pref_pub.loan_slice_uninit(8).unwrap();
        assert_eq!(sample.write_from_fn(|_| 0.5).send().unwrap(), 1);
        assert_eq!(pref_sub.receive().unwrap().unwrap().payload().len(), 8);

        let ack_sub = ack_subscriber(&node, &run).unwrap();
        let ack_pub = ack_publisher(&node, &run).unwrap();
        ack_notifier(&node, &run).unwrap();
        ack_pub.send_copy(Ack::new(7, AckStatus::Stored)).unwrap();
        let ack = ack_sub.receive().unwrap().unwrap();
        assert_eq!(ack.payload().decode().unwrap(), (7, AckStatus::Stored));

        // Weights have history: a subscriber that comes later still gets the latest.
        let w_pub = weights_publisher(&node, &run, 4).unwrap();
        let _ = (
            weights_notifier(&node, &run).unwrap(),
            weights_listener(&node, &run).unwrap(),
        );
        let sample = w_pub.loan_slice_uninit(4).unwrap();
        sample.write_from_fn(|i| i as f32).send().unwrap();
        let w_sub = weights_subscriber(&node, &run).unwrap();
        w_pub.update_connections().unwrap();
        assert_eq!(
            w_sub.receive().unwrap().unwrap().payload(),
            [0.0, 1.0, 2.0, 3.0]
        );

        drop((
            seg_sub, seg_pub, pref_sub, pref_pub, ack_sub, ack_pub, w_pub, w_sub,
        ));
        drop(node);
        let _ = std::fs::remove_dir_all(&run);
    }
}
