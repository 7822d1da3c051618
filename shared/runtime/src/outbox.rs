use trackdrop_bus::{Publisher, SendError};
use trackdrop_messages::{Message, Name};

use crate::SharedCounters;

/// A publisher that fills in each message's sequence number and source, and counts it.
pub struct Outbox<P, M> {
    publisher: P,
    source: Name,
    next_seq: u64,
    counters: SharedCounters,
    _message: core::marker::PhantomData<fn(M)>,
}

impl<P: Publisher<M>, M: Message> Outbox<P, M> {
    pub fn new(publisher: P, source: Name, counters: SharedCounters) -> Self {
        Self {
            publisher,
            source,
            next_seq: 0,
            counters,
            _message: core::marker::PhantomData,
        }
    }

    /// Sends `message` stamped with `stamp_ns`, the time its data refers to.
    pub fn publish(&mut self, stamp_ns: u64, mut message: M) -> Result<(), SendError> {
        let header = message.header_mut();
        header.stamp_ns = stamp_ns;
        header.seq = self.next_seq;
        header.source = self.source;
        self.publisher.send(&message)?;
        self.next_seq += 1;
        self.counters.published();
        Ok(())
    }
}
