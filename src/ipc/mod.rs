//! The daemon's publishing side of the zero-copy IPC (iceoryx2).
//!
//! [`Publishers::new`] creates one iceoryx2 node and the five services of
//! `stairsense-msgs` under [`IpcConfig::prefix`]:
//!
//! | service | payload | QoS |
//! | --- | --- | --- |
//! | `polar` | `[f32]` + [`PolarHeader`] user header | `polar_max_subscribers`, buffer `polar_buffer`, history 0, one borrowed sample per subscriber |
//! | `stairs` | [`StairsMsg`] | `max_subscribers`, buffer `subscriber_buffer`, history `history` |
//! | `health` | [`HealthMsg`] | as `stairs` |
//! | `recon` | `[f32]` depth map (z mm, NaN = invalid) + [`ReconHeader`] user header | `recon_max_subscribers`, buffer `recon_buffer`, history 0, one borrowed sample per subscriber |
//! | `events` | event ids `EVENT_POLAR/STAIRS/HEALTH/RECON` after every send | listeners for all subscribers; two notifiers per daemon (`recon` has its own, see below), so a stop gives two `EVENT_PUBLISHER_GONE` and a crash two `EVENT_PUBLISHER_DEAD` |
//!
//! Every publish-subscribe service has **safe overflow** on: the publisher
//! never blocks on a slow subscriber, the subscriber's oldest sample is
//! overwritten instead (the subscriber sees a gap in `seq`).
//!
//! Shared memory is reserved up front per publisher:
//! `(subscribers × (buffer + borrowed) + history + loans) × sample size`.
//! For `polar` at 1224×1024×3 f32 (15 MB a sample) with 4 subscribers and
//! buffer 2 that is 13 samples, about 195 MB of `/dev/shm` (tmpfs pages,
//! touched as they are used); size `polar_max_subscribers`/`polar_buffer`
//! deliberately. `recon` at its default maximum ROI of 640×512 f32 (1.3 MB a
//! sample, `recon_max_width × recon_max_height`) with 4 subscribers and buffer
//! 2 is 13 samples too, about 17 MB.
//!
//! # Threads
//!
//! `Publishers<ipc::Service>` (the default, [`IpcPublishers`]) is not `Send`:
//! iceoryx2's `ipc` ports must stay on the thread that created their node.
//! Create it on the publishing stage's own thread. If it has to move between
//! threads, use [`ThreadsafePublishers`] (`ipc_threadsafe::Service`), which is
//! `Send` at the cost of a mutex per operation. Both talk to the same
//! subscribers: the service variant is a property of the process, not of the
//! shared memory.
//!
//! # Signals
//!
//! The node is created with `SignalHandlingMode::Disabled`: the daemon owns
//! SIGINT/SIGTERM. Drop the [`Publishers`] on shutdown so that the services
//! are removed cleanly; after a crash the next node that opens them (daemon
//! or subscriber) cleans the dead node up.
//!
//! # Per-frame cost
//!
//! `publish_*` loan a sample in the preallocated shared memory, write into it
//! and send: no heap allocation per call (checked by `tests/ipc_alloc.rs`).
//! `publish_recon` is called from the reconstruction thread a few times a
//! second: use [`ThreadsafePublishers`] (the daemon shares one behind an `Arc`);
//! its ports are mutex-protected, so it may be called concurrently with the
//! other `publish_*`. It uses its own publisher and notifier: that thread runs
//! in SCHED_IDLE, and one preempted while holding a lock the stairs publish
//! also needs would hold the verdict back for as long as other work keeps
//! the cores busy (a priority inversion).

use std::mem::MaybeUninit;
use std::time::Duration;

use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::notifier::{Notifier, NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::{LoanError, SendError};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::port_factory::{event as event_factory, publish_subscribe as pubsub_factory};

use crate::polar::planes::Products;
use stairsense_msgs::{
    DepthStats, EVENT_HEALTH, EVENT_ID_MAX, EVENT_POLAR, EVENT_PUBLISHER_DEAD, EVENT_PUBLISHER_GONE, EVENT_RECON,
    EVENT_STAIRS, MSG_VERSION, POLAR_PLANES, RECON_REASON_MAX, RECON_REASON_NONE, RECON_STAGE_PUBLISH,
    RECON_STATUS_DEGRADED, RECON_STATUS_NONE, RECON_STATUS_OK, SERVICE_EVENTS, SERVICE_HEALTH, SERVICE_POLAR,
    SERVICE_RECON, SERVICE_STAIRS, STAGE_PUBLISH,
};
pub use stairsense_msgs::{HealthMsg, PolarHeader, ReconHeader, StairsMsg};

/// Publishers on `ipc::Service`: not `Send`, create them on the thread that publishes.
pub type IpcPublishers = Publishers<ipc::Service>;
/// Publishers on `ipc_threadsafe::Service`: `Send`, may move between threads.
pub type ThreadsafePublishers = Publishers<ipc_threadsafe::Service>;

/// What the daemon's IPC looks like.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IpcConfig {
    /// Prefix of every service name, e.g. `"stairsense/"` → `stairsense/polar`.
    pub prefix: String,
    /// iceoryx2 node name (shown by `iox2 node list`).
    pub node_name: String,
    /// Subscribers each of `stairs` and `health` supports.
    pub max_subscribers: usize,
    /// Samples a `stairs`/`health` subscriber queues before the oldest is overwritten.
    pub subscriber_buffer: usize,
    /// Samples of `stairs`/`health` a subscriber that connects late still gets.
    pub history: usize,
    /// Subscribers the `polar` service supports (each costs `polar_buffer + 1` frames of shm).
    pub polar_max_subscribers: usize,
    /// Frames a `polar` subscriber queues before the oldest is overwritten.
    pub polar_buffer: usize,
    /// Largest product plane the `polar` slice holds, pixels.
    pub max_width: usize,
    pub max_height: usize,
    /// Publishers per service: 1 daemon, plus one spare so that a restarted
    /// daemon can come up while the dead one's slot still awaits cleanup.
    pub max_publishers: usize,
    /// Largest `recon` depth map (ROI) the slice holds, pixels; a larger ROI
    /// is refused by `publish_recon` with [`IpcError::ReconTooLarge`].
    pub recon_max_width: usize,
    pub recon_max_height: usize,
    /// Subscribers the `recon` service supports (each costs `recon_buffer + 1` depth maps of shm).
    pub recon_max_subscribers: usize,
    /// Depth maps a `recon` subscriber queues before the oldest is overwritten.
    pub recon_buffer: usize,
}

impl Default for IpcConfig {
    fn default() -> Self {
        IpcConfig {
            prefix: stairsense_msgs::DEFAULT_PREFIX.to_owned(),
            node_name: "stairsense".to_owned(),
            max_subscribers: 8,
            subscriber_buffer: 4,
            history: 1,
            polar_max_subscribers: 4,
            polar_buffer: 2,
            max_width: 1224,
            max_height: 1024,
            max_publishers: 2,
            recon_max_width: 640,
            recon_max_height: 512,
            recon_max_subscribers: 4,
            recon_buffer: 2,
        }
    }
}

impl IpcConfig {
    /// Elements of the largest `polar` slice (planes × width × height).
    pub fn max_polar_len(&self) -> usize {
        POLAR_PLANES as usize * self.max_width * self.max_height
    }

    /// Elements of the largest `recon` slice (width × height).
    pub fn max_recon_len(&self) -> usize {
        self.recon_max_width * self.recon_max_height
    }
}

/// What can go wrong creating the services or publishing.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    #[error("invalid iceoryx2 name {name:?}: {reason}")]
    InvalidName { name: String, reason: String },
    #[error("invalid IPC config: {0}")]
    InvalidConfig(String),
    #[error("cannot create the iceoryx2 node: {0:?}")]
    Node(NodeCreationFailure),
    #[error("cannot open or create service {service}: {source:?}")]
    PubSubService { service: String, source: PublishSubscribeOpenOrCreateError },
    #[error("cannot open or create event service {service}: {source:?}")]
    EventService { service: String, source: EventOpenOrCreateError },
    #[error("cannot create a publisher on {service}: {source:?}")]
    Publisher { service: String, source: PublisherCreateError },
    #[error("cannot create the notifier on {service}: {source:?}")]
    Notifier { service: String, source: NotifierCreateError },
    #[error("polar products {width}x{height} exceed the configured maximum of {max_width}x{max_height}")]
    FrameTooLarge { width: usize, height: usize, max_width: usize, max_height: usize },
    #[error("polar products are inconsistent: {width}x{height} but planes of {intensity}/{dop}/{aop} elements")]
    BadProducts { width: usize, height: usize, intensity: usize, dop: usize, aop: usize },
    #[error("recon ROI {width}x{height} exceeds the configured maximum of {max_width}x{max_height}")]
    ReconTooLarge { width: usize, height: usize, max_width: usize, max_height: usize },
    #[error("recon depth map is {width}x{height} but has {len} elements")]
    ReconBadLength { width: usize, height: usize, len: usize },
    #[error("recon header has status {status} / reason {reason}, not a RECON_STATUS_* / RECON_REASON_* value")]
    ReconBadCode { status: u8, reason: u8 },
    #[error("cannot loan a sample on {service}: {source:?}")]
    Loan { service: &'static str, source: LoanError },
    #[error("cannot send on {service}: {source:?}")]
    Send { service: &'static str, source: SendError },
    #[error("cannot notify the event service: {0:?}")]
    Notify(NotifierNotifyError),
}

/// Result of one publish.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Published {
    /// `publish_ns` written into the sample.
    pub publish_ns: u64,
    /// Subscribers the sample was delivered to.
    pub subscribers: usize,
    /// Listeners woken on the event service.
    pub listeners: usize,
}

/// Subscribers and listeners per service, from the services' shared state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct Connections {
    pub polar_subscribers: usize,
    pub stairs_subscribers: usize,
    pub health_subscribers: usize,
    pub recon_subscribers: usize,
    pub listeners: usize,
}

/// The daemon's ports. Fields drop in declaration order: ports before
/// services before the node.
pub struct Publishers<S: Service> {
    polar: Publisher<S, [f32], PolarHeader>,
    stairs: Publisher<S, StairsMsg, ()>,
    health: Publisher<S, HealthMsg, ()>,
    recon: Publisher<S, [f32], ReconHeader>,
    notifier: Notifier<S>,
    /// `publish_recon`'s own: the best-effort reconstruction thread (SCHED_IDLE)
    /// must share no lock with the verdict's path, and a notifier's
    /// connection list is behind one.
    recon_notifier: Notifier<S>,
    polar_service: pubsub_factory::PortFactory<S, [f32], PolarHeader>,
    stairs_service: pubsub_factory::PortFactory<S, StairsMsg, ()>,
    health_service: pubsub_factory::PortFactory<S, HealthMsg, ()>,
    recon_service: pubsub_factory::PortFactory<S, [f32], ReconHeader>,
    events_service: event_factory::PortFactory<S>,
    max_polar_len: usize,
    max_width: usize,
    max_height: usize,
    recon_max_width: usize,
    recon_max_height: usize,
    node: Node<S>,
}

fn service_name(prefix: &str, service: &str) -> Result<ServiceName, IpcError> {
    let name = stairsense_msgs::service_name(prefix, service);
    ServiceName::new(&name).map_err(|e| IpcError::InvalidName { name, reason: format!("{e:?}") })
}

impl<S: Service> Publishers<S> {
    /// Creates the node, opens or creates the five services and their ports.
    /// A service left by a dead daemon is reclaimed: opening it cleans up the
    /// dead node first (iceoryx2 `cleanup_dead_nodes_on_open`).
    pub fn new(cfg: &IpcConfig) -> Result<Self, IpcError> {
        if cfg.max_width == 0 || cfg.max_height == 0 {
            return Err(IpcError::InvalidConfig("max_width and max_height must be > 0".into()));
        }
        if cfg.max_subscribers == 0 || cfg.polar_max_subscribers == 0 || cfg.max_publishers == 0 {
            return Err(IpcError::InvalidConfig(
                "max_subscribers, polar_max_subscribers and max_publishers must be > 0".into(),
            ));
        }
        if cfg.subscriber_buffer == 0 || cfg.polar_buffer == 0 {
            return Err(IpcError::InvalidConfig("subscriber_buffer and polar_buffer must be > 0".into()));
        }
        if cfg.recon_max_width == 0
            || cfg.recon_max_height == 0
            || cfg.recon_max_subscribers == 0
            || cfg.recon_buffer == 0
        {
            return Err(IpcError::InvalidConfig(
                "recon_max_width, recon_max_height, recon_max_subscribers and recon_buffer must be > 0".into(),
            ));
        }
        let node_name = NodeName::new(&cfg.node_name)
            .map_err(|e| IpcError::InvalidName { name: cfg.node_name.clone(), reason: format!("{e:?}") })?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<S>()
            .map_err(IpcError::Node)?;

        let polar_name = service_name(&cfg.prefix, SERVICE_POLAR)?;
        let polar_service = node
            .service_builder(&polar_name)
            .publish_subscribe::<[f32]>()
            .user_header::<PolarHeader>()
            .enable_safe_overflow(true)
            .max_publishers(cfg.max_publishers)
            .max_subscribers(cfg.polar_max_subscribers)
            .subscriber_max_buffer_size(cfg.polar_buffer)
            .subscriber_max_borrowed_samples(1)
            .history_size(0)
            .open_or_create()
            .map_err(|source| IpcError::PubSubService { service: polar_name.to_string(), source })?;
        let max_polar_len = cfg.max_polar_len();
        let polar = polar_service
            .publisher_builder()
            .initial_max_slice_len(max_polar_len)
            // Frames never grow past the configured maximum: a static segment,
            // reserved once, and a clear error instead of a reallocation.
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1)
            .create()
            .map_err(|source| IpcError::Publisher { service: polar_name.to_string(), source })?;

        let stairs_name = service_name(&cfg.prefix, SERVICE_STAIRS)?;
        let stairs_service = node
            .service_builder(&stairs_name)
            .publish_subscribe::<StairsMsg>()
            .enable_safe_overflow(true)
            .max_publishers(cfg.max_publishers)
            .max_subscribers(cfg.max_subscribers)
            .subscriber_max_buffer_size(cfg.subscriber_buffer)
            .history_size(cfg.history)
            .open_or_create()
            .map_err(|source| IpcError::PubSubService { service: stairs_name.to_string(), source })?;
        let stairs = stairs_service
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|source| IpcError::Publisher { service: stairs_name.to_string(), source })?;

        let health_name = service_name(&cfg.prefix, SERVICE_HEALTH)?;
        let health_service = node
            .service_builder(&health_name)
            .publish_subscribe::<HealthMsg>()
            .enable_safe_overflow(true)
            .max_publishers(cfg.max_publishers)
            .max_subscribers(cfg.max_subscribers)
            .subscriber_max_buffer_size(cfg.subscriber_buffer)
            .history_size(cfg.history)
            .open_or_create()
            .map_err(|source| IpcError::PubSubService { service: health_name.to_string(), source })?;
        let health = health_service
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|source| IpcError::Publisher { service: health_name.to_string(), source })?;

        let recon_name = service_name(&cfg.prefix, SERVICE_RECON)?;
        let recon_service = node
            .service_builder(&recon_name)
            .publish_subscribe::<[f32]>()
            .user_header::<ReconHeader>()
            .enable_safe_overflow(true)
            .max_publishers(cfg.max_publishers)
            .max_subscribers(cfg.recon_max_subscribers)
            .subscriber_max_buffer_size(cfg.recon_buffer)
            .subscriber_max_borrowed_samples(1)
            .history_size(0)
            .open_or_create()
            .map_err(|source| IpcError::PubSubService { service: recon_name.to_string(), source })?;
        let recon = recon_service
            .publisher_builder()
            .initial_max_slice_len(cfg.max_recon_len())
            // As `polar`: one static segment for the largest ROI, no reallocation.
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1)
            .create()
            .map_err(|source| IpcError::Publisher { service: recon_name.to_string(), source })?;

        let events_name = service_name(&cfg.prefix, SERVICE_EVENTS)?;
        let events_service = node
            .service_builder(&events_name)
            .event()
            // Two per daemon: `notifier` and `recon_notifier`.
            .max_notifiers(2 * cfg.max_publishers)
            .max_listeners(cfg.max_subscribers + cfg.polar_max_subscribers + cfg.recon_max_subscribers)
            .event_id_max_value(EVENT_ID_MAX)
            .notifier_dropped_event(EventId::new(EVENT_PUBLISHER_GONE))
            .notifier_dead_event(EventId::new(EVENT_PUBLISHER_DEAD))
            .open_or_create()
            .map_err(|source| IpcError::EventService { service: events_name.to_string(), source })?;
        let notifier = events_service
            .notifier_builder()
            .create()
            .map_err(|source| IpcError::Notifier { service: events_name.to_string(), source })?;
        let recon_notifier = events_service
            .notifier_builder()
            .create()
            .map_err(|source| IpcError::Notifier { service: events_name.to_string(), source })?;

        Ok(Publishers {
            polar,
            stairs,
            health,
            recon,
            notifier,
            recon_notifier,
            polar_service,
            stairs_service,
            health_service,
            recon_service,
            events_service,
            max_polar_len,
            max_width: cfg.max_width,
            max_height: cfg.max_height,
            recon_max_width: cfg.recon_max_width,
            recon_max_height: cfg.recon_max_height,
            node,
        })
    }

    /// The iceoryx2 node (for its id or to list services).
    pub fn node(&self) -> &Node<S> {
        &self.node
    }

    /// Elements of the largest `polar` slice this publisher can send.
    pub fn max_polar_len(&self) -> usize {
        self.max_polar_len
    }

    /// Ports connected right now (counts include dead processes' ports until
    /// their nodes are cleaned up).
    pub fn connections(&self) -> Connections {
        Connections {
            polar_subscribers: self.polar_service.dynamic_config().number_of_subscribers(),
            stairs_subscribers: self.stairs_service.dynamic_config().number_of_subscribers(),
            health_subscribers: self.health_service.dynamic_config().number_of_subscribers(),
            recon_subscribers: self.recon_service.dynamic_config().number_of_subscribers(),
            listeners: self.events_service.dynamic_config().number_of_listeners(),
        }
    }

    /// Publishes intensity, DoP and AoP of `products` as one `polar` sample.
    ///
    /// `header` gives `seq`, `capture_ns`, `layout_deg`, `stream` and the
    /// stage times of the earlier stages; this fills in `version`, `planes`,
    /// `width`, `height`, `publish_ns` and the publish stage's start and end
    /// (the end is `publish_ns`, taken just before the send). The planes are
    /// copied straight into the loaned shared memory.
    pub fn publish_polar(&self, header: &PolarHeader, products: &Products) -> Result<Published, IpcError> {
        let start_ns = stairsense_msgs::monotonic_ns();
        let (w, h) = (products.width, products.height);
        let n = w * h;
        if products.intensity.len() != n || products.dop.len() != n || products.aop.len() != n {
            return Err(IpcError::BadProducts {
                width: w,
                height: h,
                intensity: products.intensity.len(),
                dop: products.dop.len(),
                aop: products.aop.len(),
            });
        }
        if w > self.max_width || h > self.max_height || n * POLAR_PLANES as usize > self.max_polar_len {
            return Err(IpcError::FrameTooLarge {
                width: w,
                height: h,
                max_width: self.max_width,
                max_height: self.max_height,
            });
        }
        let mut sample = self
            .polar
            .loan_slice_uninit(n * POLAR_PLANES as usize)
            .map_err(|source| IpcError::Loan { service: SERVICE_POLAR, source })?;
        {
            let payload = sample.payload_mut();
            let (i_dst, rest) = payload.split_at_mut(n);
            let (d_dst, a_dst) = rest.split_at_mut(n);
            copy_into(i_dst, &products.intensity);
            copy_into(d_dst, &products.dop);
            copy_into(a_dst, &products.aop);
        }
        // SAFETY: the three copies above wrote all `3 * n` elements of the slice.
        let mut sample = unsafe { sample.assume_init() };
        let publish_ns = stairsense_msgs::monotonic_ns();
        {
            let hdr = sample.user_header_mut();
            *hdr = *header;
            hdr.version = MSG_VERSION;
            hdr.planes = POLAR_PLANES;
            hdr._reserved0 = 0;
            hdr.width = w as u32;
            hdr.height = h as u32;
            hdr.stage_start_ns[STAGE_PUBLISH] = start_ns;
            hdr.stage_end_ns[STAGE_PUBLISH] = publish_ns;
            hdr.publish_ns = publish_ns;
        }
        let subscribers = sample.send().map_err(|source| IpcError::Send { service: SERVICE_POLAR, source })?;
        let listeners = notify(&self.notifier, EVENT_POLAR)?;
        Ok(Published { publish_ns, subscribers, listeners })
    }

    /// Publishes `msg` on `stairs` (with `version` and `publish_ns` set).
    pub fn publish_stairs(&self, msg: &StairsMsg) -> Result<Published, IpcError> {
        let sample = self.stairs.loan_uninit().map_err(|source| IpcError::Loan { service: SERVICE_STAIRS, source })?;
        let publish_ns = stairsense_msgs::monotonic_ns();
        let mut out = *msg;
        out.version = MSG_VERSION;

        out.publish_ns = publish_ns;
        let subscribers =
            sample.write_payload(out).send().map_err(|source| IpcError::Send { service: SERVICE_STAIRS, source })?;
        let listeners = notify(&self.notifier, EVENT_STAIRS)?;
        Ok(Published { publish_ns, subscribers, listeners })
    }

    /// Publishes `msg` on `health` (with `version` and `publish_ns` set).
    pub fn publish_health(&self, msg: &HealthMsg) -> Result<Published, IpcError> {
        let mut sample =
            self.health.loan_uninit().map_err(|source| IpcError::Loan { service: SERVICE_HEALTH, source })?;
        let publish_ns = stairsense_msgs::monotonic_ns();
        // Written in place: HealthMsg is 744 bytes, no need for a stack copy.
        let out = sample.payload_mut().write(*msg);
        out.version = MSG_VERSION;
        out.publish_ns = publish_ns;
        // SAFETY: `write` initialised the whole payload.
        let sample = unsafe { sample.assume_init() };
        let subscribers = sample.send().map_err(|source| IpcError::Send { service: SERVICE_HEALTH, source })?;
        let listeners = notify(&self.notifier, EVENT_HEALTH)?;
        Ok(Published { publish_ns, subscribers, listeners })
    }

    /// Largest `recon` ROI this publisher can send, (width, height) pixels.
    pub fn recon_max_size(&self) -> (usize, usize) {
        (self.recon_max_width, self.recon_max_height)
    }

    /// Publishes one depth map of the polarization reconstruction on `recon`.
    ///
    /// `header` gives `seq`, `polar_seq`, `tof_seq`, `capture_ns`, `status`,
    /// `reason`/`reason_flags`, the stereo and reconstruction stage times, the
    /// ROI (`roi_col0`, `roi_row0`, `width`, `height`), the image size, the
    /// camera model and `stereo_coverage`. `depth_mm` is the `width * height`
    /// depth map, row-major, z in mm. This copies `depth_mm` straight into the
    /// loaned shared memory, writing NaN for every value that is not a finite
    /// z > 0 (so 0-filled holes need no conversion), computes `valid_count`,
    /// `valid_fraction` and `depth_min/max/mean_mm` from what it wrote, sets
    /// `version`, `publish_ns`, the reserved fields, the bit of `reason` in
    /// `reason_flags` and the publish stage's start and end (the end is
    /// `publish_ns`), sends and notifies `EVENT_RECON`.
    ///
    /// Errors, with nothing sent: [`IpcError::ReconTooLarge`] for an ROI
    /// beyond `recon_max_width × recon_max_height`,
    /// [`IpcError::ReconBadLength`] when `depth_mm.len() != width * height`,
    /// [`IpcError::ReconBadCode`] for an unknown status or reason. An empty
    /// ROI (0×0, e.g. with `RECON_STATUS_NONE`) is sent as an empty slice.
    pub fn publish_recon(&self, header: &ReconHeader, depth_mm: &[f32]) -> Result<Published, IpcError> {
        let start_ns = stairsense_msgs::monotonic_ns();
        let (w, h) = (header.width as usize, header.height as usize);
        if w > self.recon_max_width || h > self.recon_max_height {
            return Err(IpcError::ReconTooLarge {
                width: w,
                height: h,
                max_width: self.recon_max_width,
                max_height: self.recon_max_height,
            });
        }
        let n = w * h;
        if depth_mm.len() != n {
            return Err(IpcError::ReconBadLength { width: w, height: h, len: depth_mm.len() });
        }
        if !matches!(header.status, RECON_STATUS_NONE | RECON_STATUS_OK | RECON_STATUS_DEGRADED)
            || header.reason > RECON_REASON_MAX
        {
            return Err(IpcError::ReconBadCode { status: header.status, reason: header.reason });
        }
        let mut sample =
            self.recon.loan_slice_uninit(n).map_err(|source| IpcError::Loan { service: SERVICE_RECON, source })?;
        for (d, &z) in sample.payload_mut().iter_mut().zip(depth_mm) {
            d.write(stairsense_msgs::depth_or_nan(z));
        }
        // SAFETY: the loop above wrote all `n` elements (`depth_mm.len() == n`).
        let mut sample = unsafe { sample.assume_init() };
        // From what was written (still in cache): the stats describe the payload exactly.
        let stats = DepthStats::of(sample.payload());
        let publish_ns = stairsense_msgs::monotonic_ns();
        {
            let hdr = sample.user_header_mut();
            *hdr = *header;
            hdr.version = MSG_VERSION;
            hdr._reserved0 = [0; 2];
            hdr._reserved1 = 0;
            if header.reason != RECON_REASON_NONE {
                hdr.reason_flags |= ReconHeader::reason_flag(header.reason);
            }
            hdr.valid_count = stats.valid_count;
            hdr.valid_fraction = stats.valid_fraction;
            hdr.depth_min_mm = stats.min_mm;
            hdr.depth_max_mm = stats.max_mm;
            hdr.depth_mean_mm = stats.mean_mm;
            hdr.stage_start_ns[RECON_STAGE_PUBLISH] = start_ns;
            hdr.stage_end_ns[RECON_STAGE_PUBLISH] = publish_ns;
            hdr.publish_ns = publish_ns;
            hdr.stairs.version = MSG_VERSION;
            hdr.stairs.publish_ns = publish_ns;
        }
        let subscribers = sample.send().map_err(|source| IpcError::Send { service: SERVICE_RECON, source })?;
        let listeners = notify(&self.recon_notifier, EVENT_RECON)?;
        Ok(Published { publish_ns, subscribers, listeners })
    }

    /// Removes resources of dead nodes (crashed subscribers or an earlier
    /// daemon) now instead of at the next open. Returns how many were cleaned.
    pub fn cleanup_dead_nodes(&self, timeout: Duration) -> usize {
        let state = self.node.blocking_cleanup_dead_nodes(timeout);
        state.cleanups as usize
    }
}

/// Sends `event` to every listener; returns how many it reached.
fn notify<S: Service>(notifier: &Notifier<S>, event: usize) -> Result<usize, IpcError> {
    notifier.notify_with_custom_event_id(EventId::new(event)).map_err(IpcError::Notify)
}

/// A `PolarHeader` for the frame `meta` as sequence number `seq`: capture
/// time, mosaic layout and stream from the frame; the acquisition stage runs
/// from host receive (`host_rx_ns`) to this call. The caller fills the
/// pairing and polar stage times; `publish_polar` fills the rest.
pub fn polar_header(meta: &stairsense_drivers::FrameMeta, seq: u64) -> PolarHeader {
    let mut h = PolarHeader::ZERO;
    h.seq = seq;
    h.capture_ns = meta.host_rx_ns;
    h.layout_deg = meta.layout.map(|l| l.degrees()).unwrap_or([0; 4]);
    h.stream = meta.stream.index() as u32;
    h.stage_start_ns[stairsense_msgs::STAGE_ACQUISITION] = meta.host_rx_ns;
    h.stage_end_ns[stairsense_msgs::STAGE_ACQUISITION] = stairsense_msgs::monotonic_ns();
    h
}

#[inline]
fn copy_into(dst: &mut [MaybeUninit<f32>], src: &[f32]) {
    for (d, s) in dst.iter_mut().zip(src) {
        d.write(*s);
    }
}

// `ThreadsafePublishers` may move to the publishing thread, and be shared
// (`Arc`) by several publishing threads.
const _: () = {
    fn assert_send<T: Send>() {}
    fn assert_sync<T: Sync>() {}
    let _ = assert_send::<ThreadsafePublishers>;
    let _ = assert_sync::<ThreadsafePublishers>;
};
