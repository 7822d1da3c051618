//! One suite of behaviour, run against every transport: iceoryx2, Zenoh and in-process.

use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use trackdrop_bus::in_process::InProcessBus;
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::zenoh::{ZenohBus, ZenohSettings};
use trackdrop_bus::{
    recv_timeout, FramePublisher, FrameSubscriber, Publisher, Subscriber, Transport, Wake,
};
use trackdrop_messages::{topics, FrameHeader, Header, Ping, PixelEncoding};

const PATIENCE: Duration = Duration::from_secs(10);

/// A vehicle id no other test (or test run) uses, so iceoryx2 services never collide.
fn unique_vehicle() -> String {
    static NEXT: AtomicU32 = AtomicU32::new(0);
    format!(
        "suite-{}-{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    )
}

fn ipc_pair() -> (IpcBus, IpcBus) {
    let vehicle = unique_vehicle();
    (
        IpcBus::open(&vehicle, "suite-a").unwrap(),
        IpcBus::open(&vehicle, "suite-b").unwrap(),
    )
}

fn in_process_pair() -> (
    trackdrop_bus::in_process::InProcessNode,
    trackdrop_bus::in_process::InProcessNode,
) {
    let bus = InProcessBus::new();
    let vehicle = unique_vehicle();
    (bus.node(&vehicle), bus.node(&vehicle))
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn zenoh_pair() -> (ZenohBus, ZenohBus) {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let listener = ZenohSettings {
        listen: vec![endpoint.clone()],
        ..Default::default()
    };
    let connector = ZenohSettings {
        listen: vec![],
        connect: vec![endpoint],
        ..Default::default()
    };
    let vehicle = unique_vehicle();
    (
        ZenohBus::new(listener.open().unwrap(), &vehicle),
        ZenohBus::new(connector.open().unwrap(), &vehicle),
    )
}

fn ping(seq: u64) -> Ping {
    Ping {
        header: Header {
            stamp_ns: 1000 + seq,
            seq,
            ..Default::default()
        },
        origin_ns: seq * 7,
        origin_seq: seq,
    }
}

/// The handshake's probes, and the marker that ends it.
const PROBE: u64 = 999_999;
const MARKER: u64 = 999_998;

/// Sends probes until the subscriber has seen one (Zenoh drops messages sent before the peer's
/// subscription has propagated), then a marker, and receives up to it: a publisher's messages
/// arrive in order on every transport, so no probe is left in flight after it.
fn connect<T: Transport>(
    bus: &T,
    publisher: &mut T::Publisher<Ping>,
    subscriber: &mut T::Subscriber<Ping>,
) {
    let start = Instant::now();
    loop {
        publisher.send(&ping(PROBE)).unwrap();
        if recv_timeout(bus, subscriber, Duration::from_millis(50))
            .unwrap()
            .is_some()
        {
            break;
        }
        assert!(start.elapsed() < PATIENCE, "subscriber never connected");
    }
    publisher.send(&ping(MARKER)).unwrap();
    while recv_timeout(bus, subscriber, PATIENCE)
        .unwrap()
        .expect("the handshake's marker")
        .origin_seq
        != MARKER
    {}
}

fn messages_arrive_in_order_and_unchanged<T: Transport>((a, b): (T, T)) {
    let mut publisher = a.publisher(topics::PING).unwrap();
    let mut subscriber = b.subscriber(topics::PING).unwrap();
    connect(&b, &mut publisher, &mut subscriber);
    for seq in 0..10 {
        publisher.send(&ping(seq)).unwrap();
    }
    let mut received = Vec::new();
    while received.len() < 10 {
        match recv_timeout(&b, &mut subscriber, PATIENCE).unwrap() {
            Some(message) => received.push(message),
            None => panic!("only {} of 10 messages arrived", received.len()),
        }
    }
    assert_eq!(received, (0..10).map(ping).collect::<Vec<_>>());
}

fn waiting_without_data_times_out<T: Transport>((_, b): (T, T)) {
    let subscriber = b.subscriber(topics::PONG).unwrap();
    let start = Instant::now();
    let wake = b
        .wait_any(&[subscriber.waker()], Duration::from_millis(100))
        .unwrap();
    assert_eq!(wake, Wake::Timeout);
    assert!(start.elapsed() >= Duration::from_millis(90));
}

/// A loop whose deadline has just passed asks for a zero (or sub-microsecond) wait; a socket
/// timeout of zero means "forever", which once hung the planner until the supervisor killed it.
fn a_zero_wait_returns_at_once<T: Transport>((_, b): (T, T)) {
    let subscriber = b.subscriber(topics::PONG).unwrap();
    for timeout in [Duration::ZERO, Duration::from_nanos(300)] {
        let start = Instant::now();
        let wake = b.wait_any(&[subscriber.waker()], timeout).unwrap();
        assert_eq!(wake, Wake::Timeout);
        assert!(
            start.elapsed() < Duration::from_millis(50),
            "{timeout:?} waited {:?}",
            start.elapsed()
        );
    }
}

fn waiting_with_data_pending_returns_at_once<T: Transport>((a, b): (T, T)) {
    let mut publisher = a.publisher(topics::PING).unwrap();
    let mut subscriber = b.subscriber(topics::PING).unwrap();
    connect(&b, &mut publisher, &mut subscriber);
    publisher.send(&ping(1)).unwrap();
    let start = Instant::now();
    let wake = b.wait_any(&[subscriber.waker()], PATIENCE).unwrap();
    assert_eq!(wake, Wake::Data);
    assert!(start.elapsed() < PATIENCE / 2);
    // A wake may come from a delivery counted before this wait (the queue transports count
    // deliveries, not what is left), so the ping may still be on its way.
    let received = recv_timeout(&b, &mut subscriber, PATIENCE / 2).unwrap();
    assert_eq!(received, Some(ping(1)));
}

fn a_frame_arrives_with_its_pixels<T: Transport>((a, b): (T, T)) {
    let header = FrameHeader::packed(
        Header {
            stamp_ns: 123,
            seq: 4,
            ..Default::default()
        },
        640,
        480,
        PixelEncoding::Bgr8,
    );
    let len = header.payload_len().unwrap();
    let mut publisher = a.frame_publisher(topics::CAMERA_FRAME, len).unwrap();
    let mut subscriber = b.frame_subscriber(topics::CAMERA_FRAME).unwrap();
    let pattern = |i: usize| (i % 251) as u8;
    let start = Instant::now();
    let checked = loop {
        publisher
            .publish_with(header, |_, pixels| {
                for (i, p) in pixels.iter_mut().enumerate() {
                    *p = pattern(i);
                }
            })
            .unwrap();
        b.wait_any(&[subscriber.waker()], Duration::from_millis(100))
            .unwrap();
        let received = subscriber
            .try_recv_with(|received, pixels| {
                (
                    *received,
                    pixels.iter().enumerate().all(|(i, p)| *p == pattern(i)),
                    pixels.len(),
                )
            })
            .unwrap();
        if let Some(result) = received {
            break result;
        }
        assert!(start.elapsed() < PATIENCE, "no frame arrived");
    };
    assert_eq!(checked, (header, true, len));
}

fn a_frame_whose_size_changes_while_filling_is_refused<T: Transport>((a, _): (T, T)) {
    let header = FrameHeader::packed(Header::default(), 4, 4, PixelEncoding::Gray8);
    let mut publisher = a.frame_publisher(topics::CAMERA_FRAME, 16).unwrap();
    let err = publisher
        .publish_with(header, |header, _| header.width_px = 8)
        .unwrap_err();
    assert!(
        matches!(err, trackdrop_bus::SendError::Frame { .. }),
        "{err}"
    );
}

fn another_vehicle_is_not_heard<T: Transport>((a, b): (T, T), other: T) {
    let mut ours = a.publisher(topics::PING).unwrap();
    let mut theirs = other.publisher(topics::PING).unwrap();
    let mut subscriber = b.subscriber(topics::PING).unwrap();
    connect(&b, &mut ours, &mut subscriber);
    for seq in 0..5 {
        theirs.send(&ping(100 + seq)).unwrap();
    }
    ours.send(&ping(1)).unwrap();
    let first = recv_timeout(&b, &mut subscriber, PATIENCE).unwrap();
    assert_eq!(first, Some(ping(1)));
    std::thread::sleep(Duration::from_millis(100));
    assert_eq!(subscriber.try_recv().unwrap(), None);
}

macro_rules! suite {
    ($transport:ident, $pair:expr, $other:expr) => {
        mod $transport {
            use super::*;

            #[test]
            fn messages_arrive_in_order_and_unchanged() {
                super::messages_arrive_in_order_and_unchanged($pair());
            }

            #[test]
            fn waiting_without_data_times_out() {
                super::waiting_without_data_times_out($pair());
            }

            #[test]
            fn a_zero_wait_returns_at_once() {
                super::a_zero_wait_returns_at_once($pair());
            }

            #[test]
            fn waiting_with_data_pending_returns_at_once() {
                super::waiting_with_data_pending_returns_at_once($pair());
            }

            #[test]
            fn a_frame_arrives_with_its_pixels() {
                super::a_frame_arrives_with_its_pixels($pair());
            }

            #[test]
            fn a_frame_whose_size_changes_while_filling_is_refused() {
                super::a_frame_whose_size_changes_while_filling_is_refused($pair());
            }

            #[test]
            fn another_vehicle_is_not_heard() {
                let (a, b, other) = $other();
                super::another_vehicle_is_not_heard((a, b), other);
            }
        }
    };
}

suite!(ipc, ipc_pair, || {
    let (a, b) = ipc_pair();
    (
        a,
        b,
        IpcBus::open(&unique_vehicle(), "suite-other").unwrap(),
    )
});

suite!(in_process, in_process_pair, || {
    let bus = InProcessBus::new();
    let vehicle = unique_vehicle();
    (
        bus.node(&vehicle),
        bus.node(&vehicle),
        bus.node(&unique_vehicle()),
    )
});

suite!(zenoh, zenoh_pair, || {
    let (a, b) = zenoh_pair();
    let session = a.session().clone();
    (a, b, ZenohBus::new(session, &unique_vehicle()))
});
