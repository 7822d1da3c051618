//! Bounded inboxes of encoded messages, and the subscribers that decode from them: the shared
//! receive side of the in-process and Zenoh transports.

use std::collections::VecDeque;
use std::marker::PhantomData;
use std::sync::{Arc, Mutex};

use trackdrop_messages::{wire, FrameHeader, Message};

use crate::signal::Signal;
use crate::{FrameSubscriber, ReceiveError, Subscriber};

/// How many undelivered messages a subscriber keeps; beyond that the oldest is dropped, as
/// iceoryx2's safe overflow does, so a slow reader sees the newest data.
pub(crate) const INBOX_CAPACITY: usize = 64;

/// Encoded payloads waiting for one subscriber.
pub(crate) struct Inbox {
    queue: Mutex<VecDeque<Vec<u8>>>,
    signal: Arc<Signal>,
}

impl Inbox {
    pub(crate) fn new(signal: Arc<Signal>) -> Arc<Self> {
        Arc::new(Self {
            queue: Mutex::new(VecDeque::new()),
            signal,
        })
    }

    pub(crate) fn deliver(&self, payload: Vec<u8>) {
        {
            let mut queue = self.queue.lock().unwrap_or_else(|e| e.into_inner());
            if queue.len() == INBOX_CAPACITY {
                queue.pop_front();
            }
            queue.push_back(payload);
        }
        self.signal.notify();
    }

    fn take(&self) -> Option<Vec<u8>> {
        self.queue
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .pop_front()
    }
}

/// Decodes messages of type `M` from an inbox. `K` keeps the delivery alive (a broker
/// registration, a Zenoh subscriber) for as long as the subscriber lives.
pub struct QueueSubscriber<M, K> {
    topic: String,
    inbox: Arc<Inbox>,
    signal: Arc<Signal>,
    _keepalive: K,
    _message: PhantomData<fn() -> M>,
}

impl<M, K> QueueSubscriber<M, K> {
    pub(crate) fn new(topic: &str, inbox: Arc<Inbox>, signal: Arc<Signal>, keepalive: K) -> Self {
        Self {
            topic: topic.to_owned(),
            inbox,
            signal,
            _keepalive: keepalive,
            _message: PhantomData,
        }
    }
}

impl<M: Message, K> Subscriber<M> for QueueSubscriber<M, K> {
    type Waker = Signal;

    fn try_recv(&mut self) -> Result<Option<M>, ReceiveError> {
        let Some(payload) = self.inbox.take() else {
            return Ok(None);
        };
        wire::decode(&payload)
            .map(Some)
            .map_err(|source| ReceiveError::Decode {
                topic: self.topic.clone(),
                source,
            })
    }

    fn waker(&self) -> &Signal {
        &self.signal
    }
}

/// Frames from an inbox, in [`wire::encode_frame`]'s layout.
pub struct QueueFrameSubscriber<K>(QueueSubscriber<FrameHeader, K>);

impl<K> QueueFrameSubscriber<K> {
    pub(crate) fn new(topic: &str, inbox: Arc<Inbox>, signal: Arc<Signal>, keepalive: K) -> Self {
        Self(QueueSubscriber::new(topic, inbox, signal, keepalive))
    }
}

impl<K> FrameSubscriber for QueueFrameSubscriber<K> {
    type Waker = Signal;

    fn try_recv_with<R>(
        &mut self,
        read: impl FnOnce(&FrameHeader, &[u8]) -> R,
    ) -> Result<Option<R>, ReceiveError> {
        let Some(payload) = self.0.inbox.take() else {
            return Ok(None);
        };
        let topic = &self.0.topic;
        let (header, pixels) =
            wire::decode_frame(&payload).map_err(|source| ReceiveError::Decode {
                topic: topic.clone(),
                source,
            })?;
        header
            .check_payload(pixels)
            .map_err(|source| ReceiveError::Frame {
                topic: topic.clone(),
                source,
            })?;
        Ok(Some(read(&header, pixels)))
    }

    fn waker(&self) -> &Signal {
        &self.0.signal
    }
}
