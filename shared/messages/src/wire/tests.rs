use proptest::prelude::*;

use super::*;
use crate::*;

fn header() -> Header {
    Header {
        stamp_ns: 1_000_000_007,
        seq: 42,
        source: Name::new("fusion").unwrap(),
    }
}

fn tracks() -> Tracks {
    let mut tracks = Tracks {
        header: header(),
        primary_id: 7,
        has_primary: true,
        observations_taken: 12,
        ..Default::default()
    };
    tracks
        .tracks
        .push(Track {
            id: 7,
            status: TrackStatus::Confirmed,
            position_ned_m: [12.5, -3.25, 0.0],
            velocity_ned_m_s: [1.5, 0.5, 0.0],
            quality: 0.75,
            hits: 9,
            ..Default::default()
        })
        .unwrap();
    tracks
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[test]
#[allow(
    clippy::too_many_lines,
    reason = "one round trip per message type, listed in one place"
)]
fn every_message_type_round_trips() {
    fn round_trip<M: Message>(message: M) {
        let bytes = encode(&message).unwrap();
        assert_eq!(decode::<M>(&bytes).unwrap(), message, "{}", M::TYPE_NAME);
    }
    round_trip(tracks());
    round_trip(UavState {
        header: header(),
        position_ned_m: [1.0, 2.0, -20.0],
        ned_from_body_wxyz: [1.0, 0.0, 0.0, 0.0],
        altitude_source: AltitudeSource::Barometer,
        ..Default::default()
    });
    round_trip(GimbalState {
        header: header(),
        tilt_rad: 0.3,
        roll_rad: -0.05,
        ..Default::default()
    });
    round_trip(VehicleStatus {
        header: header(),
        autopilot: AutopilotKind::ArduCopter,
        armed: true,
        custom_mode: 5,
        mode: Name::new("LOITER").unwrap(),
        pilot_override_ns: 9,
        override_mode: Name::new("LOITER").unwrap(),
        ..Default::default()
    });
    let mut detections = Detections {
        header: header(),
        ..Default::default()
    };
    detections
        .detections
        .push(Detection {
            centre_px: [320.5, 240.25],
            confidence: 0.9,
            ..Default::default()
        })
        .unwrap();
    round_trip(detections);
    round_trip(Observation {
        header: header(),
        features: PlatformFeatures {
            height_m: 80.0,
            ..Default::default()
        },
        ..Default::default()
    });
    round_trip(GimbalRateCommand {
        header: header(),
        mode: GimbalMode::Track,
        yaw_rate_rad_s: -0.25,
        ..Default::default()
    });
    round_trip(GuidanceSetpoint::default());
    round_trip(ReleasePlan {
        refusal: RefusalReason::NotAuthorized,
        state: PlannerState::Refused,
        ..Default::default()
    });
    round_trip(ReleaseCommand::default());
    let mut command = OperatorCommand {
        action: OperatorAction::Abort,
        nonce: 99,
        ..Default::default()
    };
    command.credentials.scheme = CredentialScheme::Ed25519;
    for i in 0..64u8 {
        command.credentials.signature.push(i).unwrap();
    }
    round_trip(command);
    round_trip(Heartbeat {
        header: header(),
        state: ServiceState::Degraded,
        pid: 4242,
        counters: Counters {
            received: 1,
            published: 2,
            rejected: 3,
            stale: 4,
        },
        reason: FixedStr::truncated("no GIMBAL_DEVICE_ATTITUDE_STATUS for 2 s"),
        rejections: BoundedVec::from_iter_truncating([RejectionCount {
            reason: FixedStr::truncated("ATTITUDE with a non-finite value"),
            count: 3,
        }])
        .0,
    });
    let mut health = Health::default();
    health
        .services
        .push(ServiceHealth {
            name: Name::new("gimbal").unwrap(),
            state: SupervisedState::BackingOff,
            restarts: 2,
            heartbeat_age_ns: u64::MAX,
            last_exit_code: -9,
            ..Default::default()
        })
        .unwrap();
    round_trip(health);
    round_trip(ServiceEvent {
        kind: EventKind::Restarted,
        detail: FixedStr::truncated("killed by signal 9"),
        ..Default::default()
    });
    round_trip(Ping {
        header: header(),
        origin_ns: 5,
        origin_seq: 6,
    });
}

// Golden vectors: these bytes are the protocol. If one of these fails, a field, its order or its
// encoding changed: bump SCHEMA_VERSION and renew the bytes on purpose.
#[test]
fn ping_encoding_is_pinned() {
    let ping = Ping {
        header: header(),
        origin_ns: 5,
        origin_seq: 6,
    };
    assert_eq!(
        hex(&encode(&ping).unwrap()),
        concat!(
            "0500",             // schema version 5
            "cdc1daae",         // FNV-1a of "trackdrop::Ping" (0xaedac1cd)
            "0000",             // reserved
            "07ca9a3b00000000", // stamp_ns
            "2a00000000000000", // seq
            "0600000000000000",
            "667573696f6e",     // source: length, "fusion"
            "0500000000000000", // origin_ns
            "0600000000000000", // origin_seq
        )
    );
}

#[test]
fn tracks_encoding_is_pinned() {
    let bytes = encode(&tracks()).unwrap();
    assert_eq!(hex(&bytes), GOLDEN_TRACKS);
}

const GOLDEN_TRACKS: &str = concat!(
    "050059076d1f0000", // envelope: version 5, FNV-1a of "trackdrop::Tracks"
    "07ca9a3b000000002a000000000000000600000000000000667573696f6e", // header
    "0700000001", // primary_id 7, has_primary
    "0100000000000000", // 1 track
    "0700000001000000", // id 7, status Confirmed
    "00000000000029400000000000000ac00000000000000000", // position 12.5, -3.25, 0
    "000000000000f83f000000000000e03f0000000000000000", // velocity 1.5, 0.5, 0
    "000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000", // position covariance
    "000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000", // velocity covariance
    "0000403f09000000", // quality 0.75 (f32), hits 9
    "00000000000000000000000000000000", // first_seen_ns, last_update_ns
    "0c00000000000000", // observations_taken 12
);

#[test]
fn the_fingerprint_is_fnv1a() {
    // Published FNV-1a 32 test vectors.
    assert_eq!(type_fingerprint(""), 0x811c9dc5);
    assert_eq!(type_fingerprint("a"), 0xe40c292c);
    assert_eq!(type_fingerprint("foobar"), 0xbf9cf968);
}

#[test]
fn a_payload_of_another_type_is_refused() {
    let bytes = encode(&Ping::default()).unwrap();
    assert!(matches!(
        decode::<Heartbeat>(&bytes),
        Err(DecodeError::WrongType {
            type_name: "trackdrop::Heartbeat",
            ..
        })
    ));
}

#[test]
fn another_schema_version_is_refused() {
    let mut bytes = encode(&Ping::default()).unwrap();
    bytes[0] = 9;
    assert_eq!(
        decode::<Ping>(&bytes),
        Err(DecodeError::SchemaVersion { found: 9 })
    );
}

#[test]
fn trailing_bytes_are_refused() {
    let mut bytes = encode(&Ping::default()).unwrap();
    bytes.push(0);
    assert!(matches!(
        decode::<Ping>(&bytes),
        Err(DecodeError::TrailingBytes { trailing: 1, .. })
    ));
}

#[test]
fn a_truncated_body_is_refused() {
    let bytes = encode(&tracks()).unwrap();
    assert!(matches!(
        decode::<Tracks>(&bytes[..bytes.len() - 3]),
        Err(DecodeError::Body { .. })
    ));
}

#[test]
fn a_list_longer_than_its_capacity_is_refused() {
    let mut bytes = encode(&Tracks::default()).unwrap();
    // The track list's length sits after the header (8+8+8, empty source), primary_id (4) and has_primary (1).
    let at = ENVELOPE_BYTES + 24 + 4 + 1;
    assert_eq!(&bytes[at..at + 8], &[0; 8]);
    bytes[at] = (MAX_TRACKS + 1) as u8;
    assert!(matches!(
        decode::<Tracks>(&bytes),
        Err(DecodeError::Body { .. })
    ));
}

#[test]
fn a_name_longer_than_its_capacity_is_refused() {
    let mut bytes = encode(&Ping::default()).unwrap();
    let at = ENVELOPE_BYTES + 16;
    bytes[at] = 25;
    bytes.extend_from_slice(&[b'x'; 25]);
    assert!(matches!(
        decode::<Ping>(&bytes),
        Err(DecodeError::Body { .. })
    ));
}

#[test]
fn a_frame_round_trips_with_its_pixels() {
    let header = FrameHeader::packed(header(), 2, 2, PixelEncoding::Gray8);
    let bytes = encode_frame(&header, &[1, 2, 3, 4]).unwrap();
    let (decoded, pixels) = decode_frame(&bytes).unwrap();
    assert_eq!((decoded, pixels), (header, &[1u8, 2, 3, 4][..]));
}

#[test]
fn a_frame_with_a_header_length_past_the_end_is_refused() {
    let mut bytes = encode_frame(&FrameHeader::default(), &[]).unwrap();
    bytes[0] = 0xff;
    assert!(matches!(
        decode_frame(&bytes),
        Err(DecodeError::TooShort { .. })
    ));
}

proptest! {
    #[test]
    fn arbitrary_bytes_never_panic(body in proptest::collection::vec(any::<u8>(), 0..600)) {
        let mut bytes = encode(&Tracks::default()).unwrap()[..ENVELOPE_BYTES].to_vec();
        bytes.extend_from_slice(&body);
        let _ = decode::<Tracks>(&bytes);
        let _ = decode::<Tracks>(&body);
    }

    #[test]
    fn flipping_any_byte_never_panics(at in 0usize..400, value in any::<u8>()) {
        let mut bytes = encode(&tracks()).unwrap();
        let at = at % bytes.len();
        bytes[at] = value;
        let _ = decode::<Tracks>(&bytes);
    }
}
