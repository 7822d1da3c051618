//! Zenoh: the link off the vehicle (ground station, other vehicles). Messages travel in the
//! [`trackdrop_messages::wire`] encoding under `trackdrop/<vehicle>/<topic>`, each sample's
//! encoding naming its type and schema version (`trackdrop/bincode;Tracks;v5`), which the
//! schema the gateway serves describes.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use trackdrop_messages::{wire, FrameHeader, FrameTopic, Message, Topic};
use zenoh::Wait;

mod settings;
pub use settings::{ZenohSettings, ZenohTls};

use crate::queue::{Inbox, QueueFrameSubscriber, QueueSubscriber};
use crate::signal::Signal;
use crate::{
    encode_filled_frame, topic_key, FramePublisher, OpenError, Publisher, SendError, Transport,
    WaitError, Wake,
};

/// One process's Zenoh endpoint for one vehicle's topics.
pub struct ZenohBus {
    session: zenoh::Session,
    vehicle: String,
    signal: Arc<Signal>,
    seen: Mutex<u64>,
}

impl ZenohBus {
    pub fn new(session: zenoh::Session, vehicle: &str) -> Self {
        Self {
            session,
            vehicle: vehicle.to_owned(),
            signal: Arc::new(Signal::default()),
            seen: Mutex::new(0),
        }
    }

    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    fn publisher_for(&self, key: &str, encoding: String) -> Result<ZenohPublisherCore, OpenError> {
        let publisher = self
            .session
            .declare_publisher(key.to_owned())
            .encoding(encoding)
            .wait()
            .map_err(|e| OpenError::Port {
                topic: key.to_owned(),
                reason: e.to_string(),
            })?;
        Ok(ZenohPublisherCore {
            key: key.to_owned(),
            publisher,
        })
    }

    fn inbox_for(&self, key: &str) -> Result<(Arc<Inbox>, ZenohKeepalive), OpenError> {
        let inbox = Inbox::new(self.signal.clone());
        let sink = inbox.clone();
        let subscriber = self
            .session
            .declare_subscriber(key.to_owned())
            .callback(move |sample| sink.deliver(sample.payload().to_bytes().into_owned()))
            .wait()
            .map_err(|e| OpenError::Port {
                topic: key.to_owned(),
                reason: e.to_string(),
            })?;
        Ok((inbox, ZenohKeepalive(subscriber)))
    }
}

/// Answers queries on one key with a fixed document until dropped.
pub struct Served(#[allow(dead_code)] zenoh::query::Queryable<()>);

impl ZenohBus {
    /// Answers every query on `trackdrop/<vehicle>/<name>` with `body` (of `encoding`), as
    /// the gateway serves the message schema.
    pub fn serve(&self, name: &str, body: String, encoding: &str) -> Result<Served, OpenError> {
        let key = topic_key(&self.vehicle, name);
        let reply_key = key.clone();
        let encoding = zenoh::bytes::Encoding::from(encoding);
        let queryable = self
            .session
            .declare_queryable(key.clone())
            .callback(move |query| {
                // A querier that went away is no fault of ours.
                let _ = query
                    .reply(reply_key.clone(), body.clone())
                    .encoding(encoding.clone())
                    .wait();
            })
            .wait()
            .map_err(|e| OpenError::Port {
                topic: key,
                reason: e.to_string(),
            })?;
        Ok(Served(queryable))
    }

    /// Asks `trackdrop/<vehicle>/<name>` (what another process [`serve`](Self::serve)s there)
    /// for at most `timeout`, without waiting: the answer is [`Asked::answer`]'s.
    pub fn ask(&self, name: &str, timeout: Duration) -> Result<Asked, OpenError> {
        let key = topic_key(&self.vehicle, name);
        let replies = self
            .session
            .get(key.clone())
            .timeout(timeout)
            .wait()
            .map_err(|e| OpenError::Port {
                topic: key,
                reason: e.to_string(),
            })?;
        Ok(Asked(replies))
    }
}

/// A question on its way (see [`ZenohBus::ask`]).
pub struct Asked(zenoh::handlers::FifoChannelHandler<zenoh::query::Reply>);

/// Where a question stands.
#[derive(Debug, Clone, PartialEq)]
pub enum Answer {
    /// No answer yet, and time left for one.
    Waiting,
    /// The first answer's body.
    Answered(Vec<u8>),
    /// Over without an answer: nobody serves the key, or it did not answer in time.
    Unanswered,
}

impl Asked {
    /// The first answer if one has come, without waiting for it.
    pub fn answer(&self) -> Answer {
        loop {
            match self.0.try_recv() {
                Ok(Some(reply)) => {
                    if let Ok(sample) = reply.result() {
                        return Answer::Answered(sample.payload().to_bytes().into_owned());
                    }
                }
                Ok(None) => return Answer::Waiting,
                // Every reply is in once the query is done: its channel closes.
                Err(_) => return Answer::Unanswered,
            }
        }
    }
}

/// Undeclares the Zenoh subscriber when the trackdrop subscriber is dropped.
pub struct ZenohKeepalive(#[allow(dead_code)] zenoh::pubsub::Subscriber<()>);

struct ZenohPublisherCore {
    key: String,
    publisher: zenoh::pubsub::Publisher<'static>,
}

impl ZenohPublisherCore {
    fn put(&self, payload: Vec<u8>) -> Result<(), SendError> {
        self.publisher
            .put(payload)
            .wait()
            .map_err(|e| SendError::Transport {
                topic: self.key.clone(),
                reason: e.to_string(),
            })
    }
}

pub struct ZenohPublisher<M> {
    core: ZenohPublisherCore,
    _message: core::marker::PhantomData<fn(M)>,
}

impl<M: Message> Publisher<M> for ZenohPublisher<M> {
    fn send(&mut self, message: &M) -> Result<(), SendError> {
        let payload = wire::encode(message).map_err(|e| SendError::Encode {
            topic: self.core.key.clone(),
            reason: e.to_string(),
        })?;
        self.core.put(payload)
    }
}

pub struct ZenohFramePublisher {
    core: ZenohPublisherCore,
}

impl FramePublisher for ZenohFramePublisher {
    fn publish_with(
        &mut self,
        header: FrameHeader,
        fill: impl FnOnce(&mut FrameHeader, &mut [u8]),
    ) -> Result<(), SendError> {
        let payload = encode_filled_frame(&self.core.key, header, fill)?;
        self.core.put(payload)
    }
}

impl Transport for ZenohBus {
    type Publisher<M: Message> = ZenohPublisher<M>;
    type Subscriber<M: Message> = QueueSubscriber<M, ZenohKeepalive>;
    type FramePublisher = ZenohFramePublisher;
    type FrameSubscriber = QueueFrameSubscriber<ZenohKeepalive>;
    type Waker = Signal;

    fn publisher<M: Message>(&self, topic: Topic<M>) -> Result<Self::Publisher<M>, OpenError> {
        Ok(ZenohPublisher {
            core: self.publisher_for(
                &topic_key(&self.vehicle, topic.name()),
                wire::encoding_of::<M>(),
            )?,
            _message: core::marker::PhantomData,
        })
    }

    fn subscriber<M: Message>(&self, topic: Topic<M>) -> Result<Self::Subscriber<M>, OpenError> {
        let key = topic_key(&self.vehicle, topic.name());
        let (inbox, keepalive) = self.inbox_for(&key)?;
        Ok(QueueSubscriber::new(
            &key,
            inbox,
            self.signal.clone(),
            keepalive,
        ))
    }

    fn frame_publisher(
        &self,
        topic: FrameTopic,
        _max_frame_bytes: usize,
    ) -> Result<Self::FramePublisher, OpenError> {
        Ok(ZenohFramePublisher {
            core: self.publisher_for(
                &topic_key(&self.vehicle, topic.name()),
                wire::frame_encoding(),
            )?,
        })
    }

    fn frame_subscriber(&self, topic: FrameTopic) -> Result<Self::FrameSubscriber, OpenError> {
        let key = topic_key(&self.vehicle, topic.name());
        let (inbox, keepalive) = self.inbox_for(&key)?;
        Ok(QueueFrameSubscriber::new(
            &key,
            inbox,
            self.signal.clone(),
            keepalive,
        ))
    }

    /// Every subscriber of this bus shares its signal, so the list is not needed.
    fn wait_any(&self, _wakers: &[&Signal], timeout: Duration) -> Result<Wake, WaitError> {
        let mut seen = self.seen.lock().unwrap_or_else(|e| e.into_inner());
        Ok(self.signal.wait_past(&mut seen, timeout))
    }
}
