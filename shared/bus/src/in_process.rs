//! Queues inside one process: every service's logic can run in a test without processes, and a
//! test can stand in for any service. Messages are encoded with the wire format on the way, so
//! a test exercises the same bytes a Zenoh link carries.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, Weak};
use std::time::Duration;

use trackdrop_messages::{wire, FrameHeader, FrameTopic, Message, Topic};

use crate::queue::{Inbox, QueueFrameSubscriber, QueueSubscriber};
use crate::signal::Signal;
use crate::{
    encode_filled_frame, topic_key, FramePublisher, OpenError, Publisher, SendError, Transport,
    WaitError, Wake,
};

type Routes = Mutex<HashMap<String, Vec<Weak<Inbox>>>>;

/// The broker: one per test, shared by all of its nodes.
#[derive(Clone, Default)]
pub struct InProcessBus {
    routes: Arc<Routes>,
}

impl InProcessBus {
    pub fn new() -> Self {
        Self::default()
    }

    /// A node's view of the bus: what one service would hold.
    pub fn node(&self, vehicle: &str) -> InProcessNode {
        InProcessNode {
            routes: self.routes.clone(),
            vehicle: vehicle.to_owned(),
            signal: Arc::new(Signal::default()),
            seen: Mutex::new(0),
        }
    }
}

pub struct InProcessNode {
    routes: Arc<Routes>,
    vehicle: String,
    signal: Arc<Signal>,
    seen: Mutex<u64>,
}

fn deliver(routes: &Routes, key: &str, payload: Vec<u8>) {
    let mut routes = routes.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(inboxes) = routes.get_mut(key) {
        inboxes.retain(|inbox| inbox.strong_count() > 0);
        for inbox in inboxes.iter().filter_map(Weak::upgrade) {
            inbox.deliver(payload.clone());
        }
    }
}

impl InProcessNode {
    fn register(&self, key: &str) -> Arc<Inbox> {
        let inbox = Inbox::new(self.signal.clone());
        self.routes
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .entry(key.to_owned())
            .or_default()
            .push(Arc::downgrade(&inbox));
        inbox
    }
}

pub struct InProcessPublisher<M> {
    key: String,
    routes: Arc<Routes>,
    _message: core::marker::PhantomData<fn(M)>,
}

impl<M: Message> Publisher<M> for InProcessPublisher<M> {
    fn send(&mut self, message: &M) -> Result<(), SendError> {
        let payload = wire::encode(message).map_err(|e| SendError::Encode {
            topic: self.key.clone(),
            reason: e.to_string(),
        })?;
        deliver(&self.routes, &self.key, payload);
        Ok(())
    }
}

pub struct InProcessFramePublisher {
    key: String,
    routes: Arc<Routes>,
}

impl FramePublisher for InProcessFramePublisher {
    fn publish_with(
        &mut self,
        header: FrameHeader,
        fill: impl FnOnce(&mut FrameHeader, &mut [u8]),
    ) -> Result<(), SendError> {
        let payload = encode_filled_frame(&self.key, header, fill)?;
        deliver(&self.routes, &self.key, payload);
        Ok(())
    }
}

impl Transport for InProcessNode {
    type Publisher<M: Message> = InProcessPublisher<M>;
    /// The inbox itself keeps the registration alive: the broker holds only a weak reference.
    type Subscriber<M: Message> = QueueSubscriber<M, ()>;
    type FramePublisher = InProcessFramePublisher;
    type FrameSubscriber = QueueFrameSubscriber<()>;
    type Waker = Signal;

    fn publisher<M: Message>(&self, topic: Topic<M>) -> Result<Self::Publisher<M>, OpenError> {
        Ok(InProcessPublisher {
            key: topic_key(&self.vehicle, topic.name()),
            routes: self.routes.clone(),
            _message: core::marker::PhantomData,
        })
    }

    fn subscriber<M: Message>(&self, topic: Topic<M>) -> Result<Self::Subscriber<M>, OpenError> {
        let key = topic_key(&self.vehicle, topic.name());
        let inbox = self.register(&key);
        Ok(QueueSubscriber::new(&key, inbox, self.signal.clone(), ()))
    }

    fn frame_publisher(
        &self,
        topic: FrameTopic,
        _max_frame_bytes: usize,
    ) -> Result<Self::FramePublisher, OpenError> {
        Ok(InProcessFramePublisher {
            key: topic_key(&self.vehicle, topic.name()),
            routes: self.routes.clone(),
        })
    }

    fn frame_subscriber(&self, topic: FrameTopic) -> Result<Self::FrameSubscriber, OpenError> {
        let key = topic_key(&self.vehicle, topic.name());
        let inbox = self.register(&key);
        Ok(QueueFrameSubscriber::new(
            &key,
            inbox,
            self.signal.clone(),
            (),
        ))
    }

    /// Every subscriber of this node shares the node's signal, so the list is not needed.
    fn wait_any(&self, _wakers: &[&Signal], timeout: Duration) -> Result<Wake, WaitError> {
        let mut seen = self.seen.lock().unwrap_or_else(|e| e.into_inner());
        Ok(self.signal.wait_past(&mut seen, timeout))
    }
}

/// Lets tests hand raw bytes to subscribers, as a broken or hostile peer would.
impl InProcessNode {
    pub fn inject_raw(&self, topic: &str, payload: Vec<u8>) {
        deliver(&self.routes, &topic_key(&self.vehicle, topic), payload);
    }
}
