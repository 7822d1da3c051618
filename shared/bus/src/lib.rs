//! The bus: typed publish/subscribe between trackdrop's services.
//!
//! One [`Transport`] trait, three implementations:
//! - [`ipc::IpcBus`]: iceoryx2 shared memory between processes on board. Frames are loaned,
//!   written in place and sent without a copy; subscribers wait on iceoryx2 events.
//! - [`zenoh::ZenohBus`]: Zenoh between machines (the gateway to the ground station), with the
//!   [`trackdrop_messages::wire`] encoding.
//! - [`in_process::InProcessBus`]: queues inside one process, for tests that run a service's
//!   logic without processes or swap one service for a test double.
//!
//! Service names are `trackdrop/<vehicle>/<topic>` on every transport, so one vehicle id keeps
//! vehicles (and parallel tests) apart.
//!
//! The iceoryx2 and Zenoh transports are the features `iceoryx2` and `zenoh` (both by default):
//! a ground station builds with Zenoh alone.
//!
//! Publishers send what they are given: filling in the header (sequence number, source) is the
//! service runtime's job, so that a gateway can forward a message unchanged.

mod error;
pub mod in_process;
#[cfg(feature = "iceoryx2")]
pub mod ipc;
mod queue;
mod signal;
#[cfg(feature = "zenoh")]
pub mod zenoh;

use core::time::Duration;

pub use error::{OpenError, ReceiveError, SendError, WaitError};
use trackdrop_messages::{FrameHeader, FrameTopic, Message, Topic};

/// The key of a topic on one vehicle: `trackdrop/<vehicle>/<topic>`.
pub fn topic_key(vehicle: &str, topic: &str) -> String {
    format!("trackdrop/{vehicle}/{topic}")
}

/// A way to move messages between services.
pub trait Transport {
    type Publisher<M: Message>: Publisher<M>;
    /// Owned (no borrowed state), so a service can hold subscribers of many types at once.
    type Subscriber<M: Message>: Subscriber<M, Waker = Self::Waker> + 'static;
    type FramePublisher: FramePublisher;
    type FrameSubscriber: FrameSubscriber<Waker = Self::Waker>;
    /// What [`Transport::wait_any`] waits on; each subscriber hands out its own.
    type Waker: ?Sized;

    fn publisher<M: Message>(&self, topic: Topic<M>) -> Result<Self::Publisher<M>, OpenError>;
    fn subscriber<M: Message>(&self, topic: Topic<M>) -> Result<Self::Subscriber<M>, OpenError>;
    /// `max_frame_bytes` sizes the shared-memory pool on transports that have one.
    fn frame_publisher(
        &self,
        topic: FrameTopic,
        max_frame_bytes: usize,
    ) -> Result<Self::FramePublisher, OpenError>;
    fn frame_subscriber(&self, topic: FrameTopic) -> Result<Self::FrameSubscriber, OpenError>;

    /// Blocks until one of the subscribers behind `wakers` may have data, or `timeout` passes.
    /// iceoryx2 may also return early on a signal ([`Wake::Interrupted`]); loops check their
    /// stop flag at least every timeout either way. A wake-up is a hint: receive with
    /// `try_recv` until it returns `None`. With no wakers it waits out `timeout` (the
    /// in-process and Zenoh transports may wake early on any data).
    fn wait_any(&self, wakers: &[&Self::Waker], timeout: Duration) -> Result<Wake, WaitError>;
}

/// Why [`Transport::wait_any`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    Data,
    Timeout,
    /// A signal arrived (e.g. SIGTERM): check whether to stop.
    Interrupted,
}

pub trait Publisher<M: Message> {
    fn send(&mut self, message: &M) -> Result<(), SendError>;
}

pub trait Subscriber<M: Message> {
    type Waker: ?Sized;

    /// The next message, if one is waiting. A payload that cannot be decoded is an error for
    /// that message only: the next call goes on with the next one.
    fn try_recv(&mut self) -> Result<Option<M>, ReceiveError>;
    fn waker(&self) -> &Self::Waker;
}

pub trait FramePublisher {
    /// Loans a buffer of `header.payload_len()` bytes, lets `fill` write every byte of it in
    /// place and sends it. On iceoryx2 the buffer is the shared memory the subscriber reads.
    /// `fill` may finish the header too (a camera knows the exposure time only once the
    /// driver hands over the buffer), but not change the payload length. Bytes `fill` leaves
    /// alone hold whatever the buffer held: an older frame on iceoryx2, zeros elsewhere.
    fn publish_with(
        &mut self,
        header: FrameHeader,
        fill: impl FnOnce(&mut FrameHeader, &mut [u8]),
    ) -> Result<(), SendError>;
}

/// The frame geometry may not change while `fill` runs: the buffer is already loaned.
fn check_frame_len(topic: &str, header: &FrameHeader, loaned: usize) -> Result<(), SendError> {
    let frame = |source| SendError::Frame {
        topic: topic.to_owned(),
        source,
    };
    let len = header.payload_len().map_err(frame)?;
    if len != loaned {
        return Err(frame(trackdrop_messages::FrameError::PayloadLength {
            expected: len,
            actual: loaned,
        }));
    }
    Ok(())
}

/// The copying transports' frame path: a buffer on the heap, filled, then encoded.
fn encode_filled_frame(
    topic: &str,
    mut header: FrameHeader,
    fill: impl FnOnce(&mut FrameHeader, &mut [u8]),
) -> Result<Vec<u8>, SendError> {
    let mut pixels = vec![0u8; frame_len(topic, &header)?];
    fill(&mut header, &mut pixels);
    check_frame_len(topic, &header, pixels.len())?;
    trackdrop_messages::wire::encode_frame(&header, &pixels).map_err(|e| SendError::Encode {
        topic: topic.to_owned(),
        reason: e.to_string(),
    })
}

/// A frame's payload length, or the send error that says why the header describes none.
fn frame_len(topic: &str, header: &FrameHeader) -> Result<usize, SendError> {
    header.payload_len().map_err(|source| SendError::Frame {
        topic: topic.to_owned(),
        source,
    })
}

pub trait FrameSubscriber {
    type Waker: ?Sized;

    /// Hands the next frame's header and pixels to `read`, if a frame is waiting. The payload
    /// is checked against the header first.
    fn try_recv_with<R>(
        &mut self,
        read: impl FnOnce(&FrameHeader, &[u8]) -> R,
    ) -> Result<Option<R>, ReceiveError>;
    fn waker(&self) -> &Self::Waker;
}

/// Hands every waiting message to `handle` until none is left, returning how many; a payload
/// that does not decode goes to `bad` and reading goes on. A broken link, or `handle` failing,
/// ends it with that error.
pub fn drain<M: Message, S: Subscriber<M>, E: From<ReceiveError>>(
    subscriber: &mut S,
    mut handle: impl FnMut(M) -> Result<(), E>,
    mut bad: impl FnMut(&ReceiveError),
) -> Result<usize, E> {
    let mut handled = 0;
    loop {
        match subscriber.try_recv() {
            Ok(Some(message)) => {
                handle(message)?;
                handled += 1;
            }
            Ok(None) => return Ok(handled),
            Err(e) if e.is_bad_message() => bad(&e),
            Err(e) => return Err(e.into()),
        }
    }
}

/// Waits on one subscriber for its next message.
pub fn recv_timeout<T: Transport, M: Message>(
    bus: &T,
    subscriber: &mut T::Subscriber<M>,
    timeout: Duration,
) -> Result<Option<M>, ReceiveError> {
    let deadline = std::time::Instant::now() + timeout;
    loop {
        if let Some(message) = subscriber.try_recv()? {
            return Ok(Some(message));
        }
        let left = deadline.saturating_duration_since(std::time::Instant::now());
        if left.is_zero() {
            return Ok(None);
        }
        bus.wait_any(&[subscriber.waker()], left)
            .map_err(ReceiveError::Wait)?;
    }
}
