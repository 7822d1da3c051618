use std::cell::RefCell;
use std::sync::Arc;
use std::time::Duration;

use trackdrop_bus::{OpenError, ReceiveError, SendError, Subscriber, Transport, WaitError, Wake};
use trackdrop_messages::{
    topics, FixedStr, Heartbeat, LogLevel, LogLine, Message, Name, Reason, ServiceState, Topic,
};

use crate::{Clock, Outbox, RunError, SharedCounters, StopFlag};

/// Often enough that a supervisor notices a hung service within a second.
pub const DEFAULT_HEARTBEAT_PERIOD: Duration = Duration::from_millis(200);

/// A running service's place on the bus: its identity, clock, counters and heartbeat.
pub struct ServiceNode<T: Transport> {
    bus: T,
    clock: Arc<dyn Clock>,
    name: Name,
    vehicle: String,
    stop: StopFlag,
    counters: SharedCounters,
    /// Behind a `RefCell` so that a loop can beat while it holds borrows of the bus.
    heart: RefCell<Heart<T::Publisher<Heartbeat>>>,
    /// The service's log lines go out with each heartbeat (`logging`).
    log: RefCell<Outbox<T::Publisher<LogLine>, LogLine>>,
}

struct Heart<P> {
    outbox: Outbox<P, Heartbeat>,
    period_ns: u64,
    next_beat_ns: u64,
    state: ServiceState,
    reason: Reason,
}

impl<T: Transport> ServiceNode<T> {
    pub fn new(
        bus: T,
        clock: Arc<dyn Clock>,
        vehicle: &str,
        name: &str,
        stop: StopFlag,
    ) -> Result<Self, RunError> {
        let name = Name::new(name).map_err(|e| RunError::Failed(e.to_string()))?;
        let counters = SharedCounters::default();
        let log = Outbox::new(bus.publisher(topics::LOG)?, name, counters.clone());
        let heart = Heart {
            outbox: Outbox::new(bus.publisher(topics::HEARTBEAT)?, name, counters.clone()),
            period_ns: DEFAULT_HEARTBEAT_PERIOD.as_nanos() as u64,
            next_beat_ns: clock.now_ns(),
            state: ServiceState::Starting,
            reason: Reason::default(),
        };
        Ok(Self {
            bus,
            clock,
            name,
            vehicle: vehicle.to_owned(),
            stop,
            counters,
            heart: RefCell::new(heart),
            log: RefCell::new(log),
        })
    }

    pub fn bus(&self) -> &T {
        &self.bus
    }

    pub fn now_ns(&self) -> u64 {
        self.clock.now_ns()
    }

    /// The service's clock, for threads that stamp what they receive (a device reader).
    pub fn clock(&self) -> Arc<dyn Clock> {
        self.clock.clone()
    }

    pub fn name(&self) -> Name {
        self.name
    }

    pub fn vehicle(&self) -> &str {
        &self.vehicle
    }

    pub fn stop_flag(&self) -> &StopFlag {
        &self.stop
    }

    pub fn counters(&self) -> &SharedCounters {
        &self.counters
    }

    pub fn should_stop(&self) -> bool {
        self.stop.is_requested()
    }

    /// A publisher whose messages carry this service's name and their own sequence numbers.
    pub fn outbox<M: Message>(
        &self,
        topic: Topic<M>,
    ) -> Result<Outbox<T::Publisher<M>, M>, OpenError> {
        Ok(Outbox::new(
            self.bus.publisher(topic)?,
            self.name,
            self.counters.clone(),
        ))
    }

    pub fn subscriber<M: Message>(&self, topic: Topic<M>) -> Result<T::Subscriber<M>, OpenError> {
        self.bus.subscriber(topic)
    }

    /// Changes the reported state, with no reason; a change is announced at once, not at the
    /// next beat.
    pub fn set_state(&self, state: ServiceState) -> Result<(), SendError> {
        self.report(state, Reason::default())
    }

    /// Reports `Degraded` and why (the first reason, when several hold); a new reason is
    /// announced at once, like a new state.
    pub fn degrade(&self, why: &dyn core::fmt::Display) -> Result<(), SendError> {
        self.report(ServiceState::Degraded, Reason::truncated(&why.to_string()))
    }

    fn report(&self, state: ServiceState, reason: Reason) -> Result<(), SendError> {
        let mut heart = self.heart.borrow_mut();
        if (state, reason) != (heart.state, heart.reason) {
            if state == ServiceState::Degraded && reason != heart.reason {
                tracing::warn!("degraded: {reason}");
            }
            heart.state = state;
            heart.reason = reason;
            self.beat(&mut heart)?;
        }
        Ok(())
    }

    /// Sends a heartbeat when one is due; call it on every loop iteration.
    pub fn keep_alive(&self) -> Result<(), SendError> {
        let mut heart = self.heart.borrow_mut();
        if self.clock.now_ns() >= heart.next_beat_ns {
            self.beat(&mut heart)?;
        }
        Ok(())
    }

    fn beat(&self, heart: &mut Heart<T::Publisher<Heartbeat>>) -> Result<(), SendError> {
        let now = self.clock.now_ns();
        heart.next_beat_ns = now + heart.period_ns;
        let beat = Heartbeat {
            state: heart.state,
            pid: std::process::id(),
            counters: self.counters.snapshot(),
            reason: heart.reason,
            rejections: self.counters.rejections(),
            ..Default::default()
        };
        heart.outbox.publish(now, beat)?;
        self.publish_log(now)
    }

    /// The lines logged since the last beat, and a word on those a flood pushed out.
    fn publish_log(&self, now: u64) -> Result<(), SendError> {
        let (lines, dropped) = crate::logging::take_lines();
        let mut log = self.log.borrow_mut();
        for line in lines {
            log.publish(now, line)?;
        }
        if dropped > 0 {
            let line = LogLine {
                level: LogLevel::Warn,
                target: FixedStr::truncated(module_path!()),
                message: FixedStr::truncated(&format!("{dropped} log lines dropped (a flood)")),
                ..Default::default()
            };
            log.publish(now, line)?;
        }
        Ok(())
    }

    /// Time left until the next heartbeat is due.
    pub fn until_next_beat(&self) -> Duration {
        let next = self.heart.borrow().next_beat_ns;
        Duration::from_nanos(next.saturating_sub(self.clock.now_ns()))
    }

    /// Waits for data on `wakers` for at most `max_wait`, and never past the next heartbeat.
    pub fn wait(&self, wakers: &[&T::Waker], max_wait: Duration) -> Result<Wake, WaitError> {
        self.bus
            .wait_any(wakers, max_wait.min(self.until_next_beat()))
    }

    /// Hands every waiting message to `handle`, counting each as received. Undecodable ones
    /// are counted as rejected, logged and skipped; only a broken link is an error.
    pub fn drain<M: Message, S: Subscriber<M>>(
        &self,
        subscriber: &mut S,
        mut handle: impl FnMut(M),
    ) -> Result<(), ReceiveError> {
        let received = |m| {
            self.counters.received();
            handle(m);
            Ok::<_, ReceiveError>(())
        };
        trackdrop_bus::drain(subscriber, received, |e| self.counters.reject(e)).map(|_| ())
    }
}

#[cfg(test)]
mod tests {
    use trackdrop_bus::in_process::InProcessBus;
    use trackdrop_bus::Publisher;
    use trackdrop_messages::Ping;

    use super::*;
    use crate::ManualClock;

    #[test]
    fn drain_counts_received_and_rejected_and_beats_carry_the_counts() {
        let bus = InProcessBus::new();
        let clock = Arc::new(ManualClock::new(1_000));
        let node =
            ServiceNode::new(bus.node("v"), clock.clone(), "v", "unit", StopFlag::new()).unwrap();
        let peer = bus.node("v");
        let mut beats = peer.subscriber(topics::HEARTBEAT).unwrap();
        let mut pings = node.subscriber(topics::PING).unwrap();
        peer.inject_raw(topics::PING.name(), b"junk".to_vec());
        peer.publisher(topics::PING)
            .unwrap()
            .send(&Ping::default())
            .unwrap();
        let mut seen = 0;
        node.drain(&mut pings, |_| seen += 1).unwrap();
        assert_eq!(seen, 1);
        node.keep_alive().unwrap();
        let beat = beats
            .try_recv()
            .unwrap()
            .expect("a heartbeat is due at start");
        assert_eq!((beat.counters.received, beat.counters.rejected), (1, 1));
        assert_eq!(beat.header.source.as_str(), "unit");
        // Not due again until the period has passed on the service's clock.
        node.keep_alive().unwrap();
        assert!(beats.try_recv().unwrap().is_none());
        clock.advance_ns(DEFAULT_HEARTBEAT_PERIOD.as_nanos() as u64);
        node.keep_alive().unwrap();
        assert_eq!(beats.try_recv().unwrap().map(|b| b.header.seq), Some(1));
    }
}
