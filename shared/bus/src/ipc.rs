//! iceoryx2: zero-copy shared memory between the processes on board.
//!
//! Each topic is a publish-subscribe service plus an event service of the same name: a
//! publisher notifies after each send, and a subscriber's listener is what [`Transport::wait_any`]
//! waits on, so no service polls.
//!
//! Restarts: a process killed with SIGKILL leaves its node, ports and shared memory behind.
//! [`IpcBus::open`] removes the resources of every dead node before it opens anything, so a
//! restarted service takes the place of its dead predecessor (iceoryx2 issues #21, #601, #1584
//! describe what goes wrong otherwise), and opening a service retries while another process is
//! still cleaning it up.

use core::time::Duration;
use std::sync::Once;

use iceoryx2::node::NodeView;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::port::{DegradationAction, DegradationCause, DegradationInfo};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::{EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::waitset::WaitSetRunResult;
use trackdrop_messages::{FrameHeader, FrameTopic, Message, Topic};

use crate::{
    check_frame_len, frame_len, topic_key, FramePublisher, FrameSubscriber, OpenError, Publisher,
    ReceiveError, SendError, Subscriber, Transport, WaitError, Wake,
};

type Ipc = ipc::Service;

/// Limits every process uses for every topic, so that whoever creates a service first creates it
/// with room for all. Heartbeats have a publisher per service, hence the publisher count.
const MAX_PUBLISHERS: usize = 24;
const MAX_SUBSCRIBERS: usize = 16;
const MAX_NODES: usize = 48;
/// Messages a slow subscriber keeps; older ones are overwritten (safe overflow).
const MESSAGE_BUFFER: usize = 16;
/// Frames are only useful fresh: a slow detector gets the newest two.
const FRAME_BUFFER: usize = 2;
/// How often opening a service is retried while another process is cleaning it up.
const OPEN_ATTEMPTS: u32 = 20;
const OPEN_RETRY_PAUSE: Duration = Duration::from_millis(25);

/// One process's node on the shared-memory bus.
pub struct IpcBus {
    node: Node<Ipc>,
    vehicle: String,
}

fn quiet_iceoryx_logs() {
    static ONCE: Once = Once::new();
    // iceoryx2 warns on every start that it runs without a config file; keep its errors only,
    // unless IOX2_LOG_LEVEL asks for more.
    ONCE.call_once(|| set_log_level_from_env_or(LogLevel::Error));
}

impl IpcBus {
    /// Creates this process's node, named after the service instance, and cleans up after dead
    /// processes first.
    pub fn open(vehicle: &str, node_name: &str) -> Result<Self, OpenError> {
        quiet_iceoryx_logs();
        let connect = |reason: String| OpenError::Connect { reason };
        let name = NodeName::new(node_name)
            .map_err(|e| connect(format!("invalid node name `{node_name}`: {e:?}")))?;
        let node = NodeBuilder::new()
            .name(&name)
            // The service runtime owns SIGINT/SIGTERM; iceoryx2 must not swallow them.
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| connect(format!("cannot create iceoryx2 node: {e}")))?;
        let cleanup = node.try_cleanup_dead_nodes();
        if cleanup.cleanups > 0 || cleanup.failed_cleanups > 0 {
            tracing::info!(
                removed = cleanup.cleanups,
                failed = cleanup.failed_cleanups,
                "cleaned up after dead iceoryx2 nodes"
            );
        }
        Ok(Self {
            node,
            vehicle: vehicle.to_owned(),
        })
    }

    fn service_name(&self, topic: &str) -> Result<(String, ServiceName), OpenError> {
        let key = topic_key(&self.vehicle, topic);
        let name = ServiceName::new(&key).map_err(|e| OpenError::Service {
            topic: key.clone(),
            reason: format!("invalid service name: {e:?}"),
        })?;
        Ok((key, name))
    }

    fn event_ports(&self, key: &str, name: &ServiceName) -> Result<EventService, OpenError> {
        let service = retry_open(key, || {
            self.node
                .service_builder(name)
                .event()
                .max_notifiers(MAX_PUBLISHERS)
                .max_listeners(MAX_SUBSCRIBERS)
                .max_nodes(MAX_NODES)
                .open_or_create()
        })?;
        Ok(EventService(service))
    }
}

struct EventService(iceoryx2::service::port_factory::event::PortFactory<Ipc>);

impl EventService {
    fn notifier(&self, key: &str) -> Result<Notifier<Ipc>, OpenError> {
        self.0
            .notifier_builder()
            .create()
            .map_err(|e| port_error(key, e))
    }

    fn listener(&self, key: &str) -> Result<Listener<Ipc>, OpenError> {
        self.0
            .listener_builder()
            .create()
            .map_err(|e| port_error(key, e))
    }
}

fn port_error(key: &str, e: impl core::fmt::Display) -> OpenError {
    OpenError::Port {
        topic: key.to_owned(),
        reason: e.to_string(),
    }
}

/// An error opening a service that may go away if we try again: another process is cleaning
/// the service up after a dead node, or creating and removing it at that moment.
trait Transient: core::fmt::Display {
    fn is_transient(&self) -> bool;
}

impl Transient for PublishSubscribeOpenOrCreateError {
    fn is_transient(&self) -> bool {
        matches!(
            self,
            PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                PublishSubscribeOpenError::ServiceInCorruptedState
            ) | PublishSubscribeOpenOrCreateError::SystemInFlux
        )
    }
}

impl Transient for EventOpenOrCreateError {
    fn is_transient(&self) -> bool {
        matches!(
            self,
            EventOpenOrCreateError::EventOpenError(EventOpenError::ServiceInCorruptedState)
                | EventOpenOrCreateError::SystemInFlux
        )
    }
}

/// Runs `open`, retrying while it fails with a transient error.
fn retry_open<T, E: Transient>(
    key: &str,
    mut open: impl FnMut() -> Result<T, E>,
) -> Result<T, OpenError> {
    let mut attempt = 1;
    loop {
        match open() {
            Ok(service) => return Ok(service),
            Err(e) if e.is_transient() && attempt < OPEN_ATTEMPTS => {
                tracing::debug!(topic = key, attempt, reason = %e, "service busy, retrying");
                attempt += 1;
                std::thread::sleep(OPEN_RETRY_PAUSE);
            }
            Err(e) => {
                return Err(OpenError::Service {
                    topic: key.to_owned(),
                    reason: e.to_string(),
                })
            }
        }
    }
}

pub struct IpcPublisher<M: Message> {
    key: String,
    publisher: IoxPublisher<Ipc, M, ()>,
    notifier: Notifier<Ipc>,
}

impl<M: Message> Publisher<M> for IpcPublisher<M> {
    fn send(&mut self, message: &M) -> Result<(), SendError> {
        let transport = |e: &dyn core::fmt::Display| SendError::Transport {
            topic: self.key.clone(),
            reason: e.to_string(),
        };
        let sample = self.publisher.loan_uninit().map_err(|e| transport(&e))?;
        sample
            .write_payload(*message)
            .send()
            .map_err(|e| transport(&e))?;
        notify(&self.notifier, &self.key);
        Ok(())
    }
}

/// A receiver that died mid-operation can leave its connection corrupted. That must not fail
/// the sender's other deliveries (and with them the sending service): log it and go on; the
/// dead node's resources go when the next node is created or the supervisor restarts it.
fn tolerate_broken_receiver(cause: DegradationCause, info: &DegradationInfo) -> DegradationAction {
    let cause = match cause {
        DegradationCause::FailedToEstablishConnection => "no connection could be established",
        DegradationCause::ConnectionCorrupted => "the connection is corrupted",
    };
    tracing::warn!(
        cause,
        sender = info.sender_port_id,
        receiver = info.receiver_port_id,
        "degraded iceoryx2 connection, skipping it"
    );
    DegradationAction::Ignore
}

/// A missed notification delays a subscriber until its next wake-up; it never loses data, so it
/// is logged, not returned.
fn notify(notifier: &Notifier<Ipc>, key: &str) {
    if let Err(e) = notifier.notify() {
        tracing::debug!(topic = key, error = %e, "notification failed");
    }
}

pub struct IpcSubscriber<M: Message> {
    key: String,
    subscriber: IoxSubscriber<Ipc, M, ()>,
    listener: Listener<Ipc>,
}

impl<M: Message> Subscriber<M> for IpcSubscriber<M> {
    type Waker = Listener<Ipc>;

    fn try_recv(&mut self) -> Result<Option<M>, ReceiveError> {
        match self.subscriber.receive() {
            Ok(sample) => Ok(sample.map(|sample| *sample.payload())),
            Err(e) => Err(ReceiveError::Transport {
                topic: self.key.clone(),
                reason: e.to_string(),
            }),
        }
    }

    fn waker(&self) -> &Listener<Ipc> {
        &self.listener
    }
}

pub struct IpcFramePublisher {
    key: String,
    publisher: IoxPublisher<Ipc, [u8], FrameHeader>,
    notifier: Notifier<Ipc>,
}

impl FramePublisher for IpcFramePublisher {
    fn publish_with(
        &mut self,
        mut header: FrameHeader,
        fill: impl FnOnce(&mut FrameHeader, &mut [u8]),
    ) -> Result<(), SendError> {
        let len = frame_len(&self.key, &header)?;
        let transport = |e: &dyn core::fmt::Display| SendError::Transport {
            topic: self.key.clone(),
            reason: e.to_string(),
        };
        let sample = self
            .publisher
            .loan_slice_uninit(len)
            .map_err(|e| transport(&e))?;
        // SAFETY: the loaned chunk is mapped shared memory, zero-filled by the kernel when the
        // segment was created and since then only ever written with whole bytes, so every
        // byte is an initialised u8. `fill` is documented to write the whole frame.
        let mut sample = unsafe { sample.assume_init() };
        fill(&mut header, sample.payload_mut());
        check_frame_len(&self.key, &header, len)?;
        *sample.user_header_mut() = header;
        sample.send().map_err(|e| transport(&e))?;
        notify(&self.notifier, &self.key);
        Ok(())
    }
}

pub struct IpcFrameSubscriber {
    key: String,
    subscriber: IoxSubscriber<Ipc, [u8], FrameHeader>,
    listener: Listener<Ipc>,
}

impl FrameSubscriber for IpcFrameSubscriber {
    type Waker = Listener<Ipc>;

    fn try_recv_with<R>(
        &mut self,
        read: impl FnOnce(&FrameHeader, &[u8]) -> R,
    ) -> Result<Option<R>, ReceiveError> {
        let sample = self
            .subscriber
            .receive()
            .map_err(|e| ReceiveError::Transport {
                topic: self.key.clone(),
                reason: e.to_string(),
            })?;
        let Some(sample) = sample else {
            return Ok(None);
        };
        let header = sample.user_header();
        header
            .check_payload(sample.payload())
            .map_err(|source| ReceiveError::Frame {
                topic: self.key.clone(),
                source,
            })?;
        Ok(Some(read(header, sample.payload())))
    }

    fn waker(&self) -> &Listener<Ipc> {
        &self.listener
    }
}

impl Transport for IpcBus {
    type Publisher<M: Message> = IpcPublisher<M>;
    type Subscriber<M: Message> = IpcSubscriber<M>;
    type FramePublisher = IpcFramePublisher;
    type FrameSubscriber = IpcFrameSubscriber;
    type Waker = Listener<Ipc>;

    fn publisher<M: Message>(&self, topic: Topic<M>) -> Result<Self::Publisher<M>, OpenError> {
        let (key, name) = self.service_name(topic.name())?;
        let service = self.message_service::<M>(&key, &name)?;
        let publisher = service
            .publisher_builder()
            .set_degradation_handler(tolerate_broken_receiver)
            .create()
            .map_err(|e| port_error(&key, e))?;
        let notifier = self.event_ports(&key, &name)?.notifier(&key)?;
        Ok(IpcPublisher {
            key,
            publisher,
            notifier,
        })
    }

    fn subscriber<M: Message>(&self, topic: Topic<M>) -> Result<Self::Subscriber<M>, OpenError> {
        let (key, name) = self.service_name(topic.name())?;
        let service = self.message_service::<M>(&key, &name)?;
        let subscriber = service
            .subscriber_builder()
            .set_degradation_handler(tolerate_broken_receiver)
            .buffer_size(MESSAGE_BUFFER)
            .create()
            .map_err(|e| port_error(&key, e))?;
        let listener = self.event_ports(&key, &name)?.listener(&key)?;
        Ok(IpcSubscriber {
            key,
            subscriber,
            listener,
        })
    }

    fn frame_publisher(
        &self,
        topic: FrameTopic,
        max_frame_bytes: usize,
    ) -> Result<Self::FramePublisher, OpenError> {
        let (key, name) = self.service_name(topic.name())?;
        let service = self.frame_service(&key, &name)?;
        let publisher = service
            .publisher_builder()
            .set_degradation_handler(tolerate_broken_receiver)
            .initial_max_slice_len(max_frame_bytes)
            // A larger frame than announced reallocates instead of failing.
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(|e| port_error(&key, e))?;
        let notifier = self.event_ports(&key, &name)?.notifier(&key)?;
        Ok(IpcFramePublisher {
            key,
            publisher,
            notifier,
        })
    }

    fn frame_subscriber(&self, topic: FrameTopic) -> Result<Self::FrameSubscriber, OpenError> {
        let (key, name) = self.service_name(topic.name())?;
        let service = self.frame_service(&key, &name)?;
        let subscriber = service
            .subscriber_builder()
            .set_degradation_handler(tolerate_broken_receiver)
            .buffer_size(FRAME_BUFFER)
            .create()
            .map_err(|e| port_error(&key, e))?;
        let listener = self.event_ports(&key, &name)?.listener(&key)?;
        Ok(IpcFrameSubscriber {
            key,
            subscriber,
            listener,
        })
    }

    fn wait_any(&self, wakers: &[&Listener<Ipc>], timeout: Duration) -> Result<Wake, WaitError> {
        let failed = |e: &dyn core::fmt::Display| WaitError {
            reason: e.to_string(),
        };
        // Waking a listener first means events that arrived since the last wait count at once.
        let mut pending = 0;
        for listener in wakers {
            pending += listener.try_wait(|_| {}).map_err(|e| failed(&e))?;
        }
        if pending > 0 {
            return Ok(Wake::Data);
        }
        // iceoryx2 waits on a socket timeout, and a timeout that rounds to zero microseconds
        // there means no timeout at all: a loop whose deadline just passed would block until
        // the next event. Nothing to wait for is nothing to wait for.
        if timeout < Duration::from_micros(1) {
            return Ok(Wake::Timeout);
        }
        // A WaitSet refuses to wait on nothing; a loop without inputs (a camera) just paces.
        if wakers.is_empty() {
            std::thread::sleep(timeout);
            return Ok(Wake::Timeout);
        }
        // One input, the common case: block on its listener alone, without a WaitSet's epoll.
        if let [listener] = wakers {
            return match listener.timed_wait(|_| {}, timeout) {
                Ok(0) => Ok(Wake::Timeout),
                Ok(_) => Ok(Wake::Data),
                Err(ListenerWaitError::InterruptSignal) => Ok(Wake::Interrupted),
                Err(e) => Err(failed(&e)),
            };
        }
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| failed(&e))?;
        let _guards = wakers
            .iter()
            .map(|listener| waitset.attach_notification(*listener))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| failed(&e))?;
        let mut woken = false;
        let result = waitset
            .wait_and_process_once_with_timeout(
                |_| {
                    woken = true;
                    CallbackProgression::Continue
                },
                timeout,
            )
            .map_err(|e| failed(&e))?;
        // Drain the events so the next wait blocks until new ones arrive.
        for listener in wakers {
            listener.try_wait(|_| {}).map_err(|e| failed(&e))?;
        }
        Ok(match result {
            WaitSetRunResult::Interrupt | WaitSetRunResult::TerminationRequest => Wake::Interrupted,
            _ if woken => Wake::Data,
            _ => Wake::Timeout,
        })
    }
}

impl IpcBus {
    fn message_service<M: Message>(
        &self,
        key: &str,
        name: &ServiceName,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, M, ()>,
        OpenError,
    > {
        retry_open(key, || {
            self.node
                .service_builder(name)
                .publish_subscribe::<M>()
                .max_publishers(MAX_PUBLISHERS)
                .max_subscribers(MAX_SUBSCRIBERS)
                .max_nodes(MAX_NODES)
                .subscriber_max_buffer_size(MESSAGE_BUFFER)
                .enable_safe_overflow(true)
                .open_or_create()
        })
    }

    fn frame_service(
        &self,
        key: &str,
        name: &ServiceName,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, [u8], FrameHeader>,
        OpenError,
    > {
        retry_open(key, || {
            self.node
                .service_builder(name)
                .publish_subscribe::<[u8]>()
                .user_header::<FrameHeader>()
                .max_publishers(MAX_PUBLISHERS)
                .max_subscribers(MAX_SUBSCRIBERS)
                .max_nodes(MAX_NODES)
                .subscriber_max_buffer_size(FRAME_BUFFER)
                .enable_safe_overflow(true)
                .open_or_create()
        })
    }
}

/// Process ids of iceoryx2 nodes whose process died without cleaning up, machine-wide.
pub fn dead_node_pids() -> Result<Vec<u32>, OpenError> {
    quiet_iceoryx_logs();
    let mut pids = Vec::new();
    Node::<Ipc>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = &state {
            if let Some(details) = NodeView::details(view) {
                pids.push(details.process_id().value() as u32);
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| OpenError::Connect {
        reason: format!("cannot list iceoryx2 nodes: {e}"),
    })?;
    Ok(pids)
}
