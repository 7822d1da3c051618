//! The operator's signed commands: an Ed25519 key read from a file, each command signed for one
//! vehicle with a fresh nonce and an expiry (docs/security.md), published over Zenoh.

use std::path::Path;

use ed25519_dalek::SigningKey;
use trackdrop_authorization::sign;
use trackdrop_bus::zenoh::ZenohBus;
use trackdrop_bus::{OpenError, SendError, Transport};
use trackdrop_messages::{topics, Name, OperatorAction, OperatorCommand};
use trackdrop_runtime::{unix_ms, Clock, MonotonicClock, Outbox, SharedCounters};

#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    #[error("cannot read key {path}: {source}")]
    Read {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("{0} does not hold 32 bytes of hex")]
    Malformed(std::path::PathBuf),
}

/// The private key `trackdrop keygen` wrote.
pub fn read_key(path: &Path) -> Result<SigningKey, KeyError> {
    let text = std::fs::read_to_string(path).map_err(|source| KeyError::Read {
        path: path.to_owned(),
        source,
    })?;
    trackdrop_authorization::signing_key_from_hex(&text)
        .ok_or_else(|| KeyError::Malformed(path.to_owned()))
}

/// Signs and sends commands for one operator key to one vehicle.
pub struct Operator {
    key: SigningKey,
    key_id: u32,
    vehicle: String,
    last_nonce: u64,
    outbox: Outbox<<ZenohBus as Transport>::Publisher<OperatorCommand>, OperatorCommand>,
}

impl Operator {
    pub fn new(
        bus: &ZenohBus,
        key: SigningKey,
        key_id: u32,
        vehicle: &str,
    ) -> Result<Self, OpenError> {
        Ok(Self {
            key,
            key_id,
            vehicle: vehicle.to_owned(),
            last_nonce: 0,
            outbox: Outbox::new(
                bus.publisher(topics::OPERATOR_COMMAND)?,
                Name::new("ground").expect("a valid name"),
                SharedCounters::default(),
            ),
        })
    }

    /// Authorizes `track_id` for `valid_s`, or (`Abort`) withdraws every authorization.
    pub fn send(
        &mut self,
        action: OperatorAction,
        track_id: u32,
        valid_s: f64,
    ) -> Result<OperatorCommand, SendError> {
        // Milliseconds since 1970, and never the same twice: the planner refuses a reused nonce.
        let nonce = unix_ms().max(self.last_nonce + 1);
        self.last_nonce = nonce;
        let command = sign(
            &self.key,
            self.key_id,
            &self.vehicle,
            OperatorCommand {
                action,
                target_track_id: track_id,
                nonce,
                // Saturating: an absurd validity (the caller's to refuse) must not wrap around.
                expires_unix_ms: unix_ms().saturating_add((valid_s.max(0.0) * 1e3) as u64),
                ..Default::default()
            },
        );
        self.outbox.publish(MonotonicClock.now_ns(), command)?;
        Ok(command)
    }
}
