//! What a broken or hostile peer's bytes do to a subscriber: an error for that message, nothing
//! more.

use trackdrop_bus::in_process::InProcessBus;
use trackdrop_bus::{Publisher, ReceiveError, Subscriber, Transport};
use trackdrop_messages::{topics, Ping};

#[test]
fn an_undecodable_payload_is_an_error_for_that_message_only() {
    let bus = InProcessBus::new();
    let (peer, us) = (bus.node("v"), bus.node("v"));
    let mut subscriber = us.subscriber(topics::PING).unwrap();
    let mut publisher = peer.publisher(topics::PING).unwrap();
    peer.inject_raw(topics::PING.name(), b"\x01\x00garbage".to_vec());
    peer.inject_raw(topics::PONG.name(), Vec::new());
    publisher
        .send(&Ping {
            origin_ns: 7,
            ..Default::default()
        })
        .unwrap();

    let err = subscriber.try_recv().unwrap_err();
    assert!(err.is_bad_message(), "{err}");
    assert!(
        matches!(err, ReceiveError::Decode { ref topic, .. } if topic.ends_with("diagnostics/ping"))
    );
    assert_eq!(subscriber.try_recv().unwrap().map(|p| p.origin_ns), Some(7));
    assert_eq!(subscriber.try_recv().unwrap(), None);
}
