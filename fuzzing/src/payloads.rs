//! Payloads as every transport delivers them (iceoryx2, Zenoh from the ground or to it, a
//! replayed log): `wire::decode` of each message type, and the operator command on its way to
//! the planner's authorizer.

use ed25519_dalek::{Signature, SigningKey, Verifier};
use trackdrop_authorization::{signed_bytes, Authorizer, OperatorKey};
use trackdrop_messages::wire::{self, ENVELOPE_BYTES};
use trackdrop_messages::{
    CameraThumbnail, Detections, FrameHeader, GimbalRateCommand, GimbalState, GuidanceSetpoint,
    Health, Heartbeat, Message, Observation, OperatorAction, OperatorCommand, Ping, ReleaseCommand,
    ReleasePlan, ServiceEvent, SimTruth, Tracks, UavState,
};

/// The key the operator-command target configures; its seed is public, so the corpus can hold
/// a command it signed.
pub const OPERATOR_SEED: [u8; 32] = [7; 32];
pub const VEHICLE: &str = "fuzz";
/// The vehicle's clock for the target (UTC ms): commands expiring later are live.
pub const NOW_UNIX_MS: u64 = 1_800_000_000_000;

/// With the selector's top bit set, the body comes after the right envelope for the type, so
/// the fuzzer spends its time in the body rather than guessing the type's fingerprint.
fn payload<M: Message>(selector: u8, body: &[u8]) -> Vec<u8> {
    if selector & 0x80 == 0 {
        return body.to_vec();
    }
    let mut payload = wire::encode(&M::default()).expect("a default message encodes");
    payload.truncate(ENVELOPE_BYTES);
    payload.extend_from_slice(body);
    payload
}

/// A decoded message encodes to bytes that decode to a message that encodes to the same bytes:
/// what one hop does, the next undoes.
fn round_trip<M: Message>(selector: u8, body: &[u8]) {
    let Ok(message) = wire::decode::<M>(&payload::<M>(selector, body)) else {
        return;
    };
    let once = wire::encode(&message).expect("a decoded message encodes");
    let again = wire::encode(&wire::decode::<M>(&once).expect("its encoding decodes"))
        .expect("a decoded message encodes");
    assert_eq!(once, again, "{} changes on a second hop", M::TYPE_NAME);
}

const TYPES: &[fn(u8, &[u8])] = &[
    round_trip::<CameraThumbnail>,
    round_trip::<Detections>,
    round_trip::<UavState>,
    round_trip::<GimbalState>,
    round_trip::<Observation>,
    round_trip::<Tracks>,
    round_trip::<GimbalRateCommand>,
    round_trip::<GuidanceSetpoint>,
    round_trip::<ReleasePlan>,
    round_trip::<ReleaseCommand>,
    round_trip::<OperatorCommand>,
    round_trip::<Heartbeat>,
    round_trip::<Health>,
    round_trip::<ServiceEvent>,
    round_trip::<Ping>,
    round_trip::<SimTruth>,
];

/// A selector byte (type, and whether to supply the envelope), then the payload.
pub fn bus_payload(data: &[u8]) {
    let Some((&selector, body)) = data.split_first() else {
        return;
    };
    if usize::from(selector & 0x7f) == TYPES.len() {
        // A frame: its header, then pixels that the receiver checks against the header.
        if let Ok((header, pixels)) = wire::decode_frame(body) {
            let _ = header.check_payload(pixels);
            let encoded = wire::encode(&header).expect("a decoded header encodes");
            round_trip::<FrameHeader>(0, &encoded);
        }
        return;
    }
    TYPES[usize::from(selector & 0x7f) % TYPES.len()](selector, body);
}

/// The planner's authorizer with the target's key configured as key 1.
pub fn authorizer() -> Authorizer {
    let key = OperatorKey {
        key_id: 1,
        public_key_hex: hex::encode(
            SigningKey::from_bytes(&OPERATOR_SEED)
                .verifying_key()
                .as_bytes(),
        ),
    };
    Authorizer::new(VEHICLE, &[key]).expect("a valid key")
}

/// The command in a corpus input: an operator command's body, after its envelope.
pub fn decode_command(data: &[u8]) -> Option<OperatorCommand> {
    wire::decode::<OperatorCommand>(&payload::<OperatorCommand>(0x80, data)).ok()
}

/// An operator command payload, as the gateway hands it to the planner. Whatever the bytes,
/// an authorization is taken only with a signature that verifies against the configured key,
/// checked here with the key directly rather than through the authorizer.
pub fn operator_command(data: &[u8]) {
    let Some(command) = decode_command(data) else {
        return;
    };
    let signing = SigningKey::from_bytes(&OPERATOR_SEED);
    let mut authorizer = authorizer();
    let accepted = authorizer.apply(&command, NOW_UNIX_MS).is_ok();
    if accepted && command.action == OperatorAction::Authorize {
        let signature = Signature::from_slice(command.credentials.signature.as_slice())
            .expect("an accepted command has a 64-byte signature");
        assert!(
            signing
                .verifying_key()
                .verify(&signed_bytes(VEHICLE, &command), &signature)
                .is_ok(),
            "authorized without a valid signature: {command:?}"
        );
        assert!(
            command.expires_unix_ms > NOW_UNIX_MS,
            "authorized while expired"
        );
        assert!(authorizer
            .check(command.target_track_id, NOW_UNIX_MS)
            .is_ok());
    }
    // The same command again is a replay.
    if command.action == OperatorAction::Authorize {
        assert!(
            authorizer.apply(&command, NOW_UNIX_MS).is_err(),
            "replay accepted"
        );
    }
}
