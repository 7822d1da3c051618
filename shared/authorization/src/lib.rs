//! The operator's say. A release needs an authorization for the track, signed (Ed25519) by a
//! configured operator key, not expired, and with a nonce above every one that key used
//! before, so a recorded command cannot be replayed; an abort withdraws everything and is
//! accepted even unsigned, because stopping must never be harder than starting.
//!
//! The signature covers `SIGNED_DOMAIN`, the vehicle id, the action, the track id, the nonce
//! and the expiry, little-endian: a command for one vehicle is worthless on another.

use std::collections::HashMap;

use ed25519_dalek::{Signature, Verifier, VerifyingKey};
use serde::{Deserialize, Serialize};
use trackdrop_messages::{CredentialScheme, OperatorAction, OperatorCommand, RefusalReason};

pub const SIGNED_DOMAIN: &[u8] = b"trackdrop-operator-command-v1";

/// An operator's public key, as configured.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatorKey {
    pub key_id: u32,
    /// 32 bytes, hex.
    pub public_key_hex: String,
}

impl OperatorKey {
    /// The public half of `signing`, configured as `key_id`.
    pub fn of(key_id: u32, signing: &ed25519_dalek::SigningKey) -> Self {
        Self {
            key_id,
            public_key_hex: hex::encode(signing.verifying_key().to_bytes()),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AuthError {
    #[error("operator key {0}: not 32 bytes of hex, or not a valid Ed25519 key")]
    BadKey(u32),
    #[error("unsigned command")]
    Unsigned,
    #[error("unknown operator key {0}")]
    UnknownKey(u32),
    #[error("bad signature")]
    BadSignature,
    #[error("nonce {nonce} is not above {last}: a replay")]
    Replay { nonce: u64, last: u64 },
    #[error("already expired")]
    Expired,
    /// A bench release where an authorization belongs, or the other way round: a signature
    /// for one is never taken for the other.
    #[error("the wrong kind of command for this topic")]
    WrongAction,
}

/// An operator's private key as `trackdrop keygen` writes it: 64 hex digits (surrounding
/// whitespace ignored); `None` if the text is not one.
pub fn signing_key_from_hex(text: &str) -> Option<ed25519_dalek::SigningKey> {
    let bytes: [u8; 32] = hex::decode(text.trim()).ok()?.try_into().ok()?;
    Some(ed25519_dalek::SigningKey::from_bytes(&bytes))
}

/// The bytes an operator signs.
pub fn signed_bytes(vehicle: &str, command: &OperatorCommand) -> Vec<u8> {
    let mut bytes = SIGNED_DOMAIN.to_vec();
    bytes.extend_from_slice(&(vehicle.len() as u32).to_le_bytes());
    bytes.extend_from_slice(vehicle.as_bytes());
    bytes.push(match command.action {
        OperatorAction::Authorize => 1,
        OperatorAction::Abort => 2,
        OperatorAction::BenchRelease => 3,
    });
    bytes.extend_from_slice(&command.target_track_id.to_le_bytes());
    bytes.extend_from_slice(&command.nonce.to_le_bytes());
    bytes.extend_from_slice(&command.expires_unix_ms.to_le_bytes());
    bytes
}

/// `command` signed by `key` (configured as `key_id`) for `vehicle`: what a ground station
/// sends.
pub fn sign(
    key: &ed25519_dalek::SigningKey,
    key_id: u32,
    vehicle: &str,
    mut command: OperatorCommand,
) -> OperatorCommand {
    use ed25519_dalek::Signer;
    let mut signature = trackdrop_messages::BoundedVec::default();
    for b in key.sign(&signed_bytes(vehicle, &command)).to_bytes() {
        // 64 bytes into a list of 64.
        let _ = signature.push(b);
    }
    command.credentials = trackdrop_messages::Credentials {
        scheme: CredentialScheme::Ed25519,
        key_id,
        signature,
    };
    command
}

/// An authorization of `track_id` until `expires_unix_ms`, signed by `key` (configured as
/// `key_id`) for `vehicle`.
pub fn sign_authorization(
    key: &ed25519_dalek::SigningKey,
    key_id: u32,
    vehicle: &str,
    track_id: u32,
    nonce: u64,
    expires_unix_ms: u64,
) -> OperatorCommand {
    let command = OperatorCommand {
        action: OperatorAction::Authorize,
        target_track_id: track_id,
        nonce,
        expires_unix_ms,
        ..Default::default()
    };
    sign(key, key_id, vehicle, command)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Authorization {
    pub track_id: u32,
    pub expires_unix_ms: u64,
    pub nonce: u64,
}

pub struct Authorizer {
    vehicle: String,
    keys: HashMap<u32, VerifyingKey>,
    last_nonce: HashMap<u32, u64>,
    current: Option<Authorization>,
    aborted: bool,
    /// How many authorizations were accepted so far: a planner that must wait for the
    /// operator to decide again compares it with the count it saw.
    accepted: u64,
}

impl Authorizer {
    pub fn new(vehicle: &str, keys: &[OperatorKey]) -> Result<Self, AuthError> {
        let mut parsed = HashMap::new();
        for k in keys {
            let bytes: [u8; 32] = hex::decode(&k.public_key_hex)
                .ok()
                .and_then(|b| b.try_into().ok())
                .ok_or(AuthError::BadKey(k.key_id))?;
            let key = VerifyingKey::from_bytes(&bytes).map_err(|_| AuthError::BadKey(k.key_id))?;
            parsed.insert(k.key_id, key);
        }
        Ok(Self {
            vehicle: vehicle.to_owned(),
            keys: parsed,
            last_nonce: HashMap::new(),
            current: None,
            aborted: false,
            accepted: 0,
        })
    }

    /// Takes a command from the ground; says why it is refused if it is.
    pub fn apply(&mut self, command: &OperatorCommand, now_unix_ms: u64) -> Result<(), AuthError> {
        match command.action {
            OperatorAction::Abort => {
                self.current = None;
                self.aborted = true;
                return Ok(());
            }
            OperatorAction::BenchRelease => return Err(AuthError::WrongAction),
            OperatorAction::Authorize => {}
        }
        self.verify(command)?;
        if command.expires_unix_ms <= now_unix_ms {
            return Err(AuthError::Expired);
        }
        self.current = Some(Authorization {
            track_id: command.target_track_id,
            expires_unix_ms: command.expires_unix_ms,
            nonce: command.nonce,
        });
        // A fresh, signed authorization after an abort is the operator deciding again.
        self.aborted = false;
        self.accepted += 1;
        Ok(())
    }

    /// A signed bench release (`trackdrop actuate release`), checked as an authorization is:
    /// a configured key's signature for this vehicle, a fresh nonce, not expired. Whether the
    /// vehicle may release now is the caller's to judge.
    pub fn bench_release(
        &mut self,
        command: &OperatorCommand,
        now_unix_ms: u64,
    ) -> Result<(), AuthError> {
        if command.action != OperatorAction::BenchRelease {
            return Err(AuthError::WrongAction);
        }
        self.verify(command)?;
        if command.expires_unix_ms <= now_unix_ms {
            return Err(AuthError::Expired);
        }
        Ok(())
    }

    /// How many authorizations have been accepted, ever.
    pub fn accepted(&self) -> u64 {
        self.accepted
    }

    fn verify(&mut self, command: &OperatorCommand) -> Result<(), AuthError> {
        let c = &command.credentials;
        if c.scheme != CredentialScheme::Ed25519 {
            return Err(AuthError::Unsigned);
        }
        let key = self
            .keys
            .get(&c.key_id)
            .ok_or(AuthError::UnknownKey(c.key_id))?;
        let bytes: [u8; 64] = c
            .signature
            .as_slice()
            .try_into()
            .map_err(|_| AuthError::BadSignature)?;
        key.verify(
            &signed_bytes(&self.vehicle, command),
            &Signature::from_bytes(&bytes),
        )
        .map_err(|_| AuthError::BadSignature)?;
        let last = self.last_nonce.get(&c.key_id).copied().unwrap_or(0);
        if command.nonce <= last {
            return Err(AuthError::Replay {
                nonce: command.nonce,
                last,
            });
        }
        self.last_nonce.insert(c.key_id, command.nonce);
        Ok(())
    }

    /// The authorization for `track_id` at `now_unix_ms`, or why there is none.
    pub fn check(&self, track_id: u32, now_unix_ms: u64) -> Result<Authorization, RefusalReason> {
        if self.aborted {
            return Err(RefusalReason::Aborted);
        }
        match self.current {
            None => Err(RefusalReason::NotAuthorized),
            Some(a) if a.track_id != track_id => Err(RefusalReason::NotAuthorized),
            Some(a) if a.expires_unix_ms <= now_unix_ms => Err(RefusalReason::AuthorizationExpired),
            Some(a) => Ok(a),
        }
    }
}

#[cfg(test)]
mod tests {
    use ed25519_dalek::SigningKey;

    use super::*;

    fn operator() -> (SigningKey, OperatorKey) {
        let signing = SigningKey::from_bytes(&[7u8; 32]);
        let key = OperatorKey::of(1, &signing);
        (signing, key)
    }

    fn signed(
        signing: &SigningKey,
        vehicle: &str,
        track: u32,
        nonce: u64,
        expires_unix_ms: u64,
    ) -> OperatorCommand {
        sign_authorization(signing, 1, vehicle, track, nonce, expires_unix_ms)
    }

    #[test]
    fn a_signed_fresh_authorization_for_the_track_is_the_only_way_in() {
        let (signing, key) = operator();
        let mut auth = Authorizer::new("uav1", &[key]).unwrap();
        assert_eq!(auth.check(3, 1_000), Err(RefusalReason::NotAuthorized));
        auth.apply(&signed(&signing, "uav1", 3, 1, 5_000), 1_000)
            .unwrap();
        assert_eq!(auth.check(3, 1_000).unwrap().nonce, 1);
        assert_eq!(
            auth.check(4, 1_000),
            Err(RefusalReason::NotAuthorized),
            "another track"
        );
        assert_eq!(
            auth.check(3, 5_000),
            Err(RefusalReason::AuthorizationExpired)
        );
    }

    #[test]
    fn forgeries_replays_and_other_vehicles_commands_are_refused() {
        let (signing, key) = operator();
        let mut auth = Authorizer::new("uav1", &[key]).unwrap();
        let good = signed(&signing, "uav1", 3, 10, 9_000);
        auth.apply(&good, 0).unwrap();
        assert_eq!(
            auth.apply(&good, 0),
            Err(AuthError::Replay {
                nonce: 10,
                last: 10
            })
        );
        let mut tampered = signed(&signing, "uav1", 3, 11, 9_000);
        tampered.target_track_id = 4;
        assert_eq!(auth.apply(&tampered, 0), Err(AuthError::BadSignature));
        assert_eq!(
            auth.apply(&signed(&signing, "uav2", 3, 12, 9_000), 0),
            Err(AuthError::BadSignature)
        );
        let unsigned = OperatorCommand {
            nonce: 13,
            expires_unix_ms: 9_000,
            ..Default::default()
        };
        assert_eq!(auth.apply(&unsigned, 0), Err(AuthError::Unsigned));
        let other_key = SigningKey::from_bytes(&[9u8; 32]);
        assert_eq!(
            auth.apply(&signed(&other_key, "uav1", 3, 14, 9_000), 0),
            Err(AuthError::BadSignature)
        );
        assert_eq!(
            auth.apply(&signed(&signing, "uav1", 3, 15, 100), 200),
            Err(AuthError::Expired)
        );
    }

    #[test]
    fn an_abort_always_wins_even_unsigned() {
        let (signing, key) = operator();
        let mut auth = Authorizer::new("uav1", &[key]).unwrap();
        auth.apply(&signed(&signing, "uav1", 3, 1, 9_000), 0)
            .unwrap();
        let abort = OperatorCommand {
            action: OperatorAction::Abort,
            ..Default::default()
        };
        auth.apply(&abort, 0).unwrap();
        assert_eq!(auth.check(3, 0), Err(RefusalReason::Aborted));
        auth.apply(&signed(&signing, "uav1", 3, 2, 9_000), 0)
            .unwrap();
        assert!(
            auth.check(3, 0).is_ok(),
            "a new signed authorization decides again"
        );
    }

    /// Rotation as docs/security.md describes it: the new key is listed beside the old, the
    /// station switches to it, then the old one is removed from the planner's config.
    #[test]
    fn a_rotated_key_works_beside_the_old_one_and_the_removed_one_stops_working() {
        let (old, old_key) = operator();
        let new = SigningKey::from_bytes(&[8u8; 32]);
        let new_key = OperatorKey::of(2, &new);
        let authorize = |signing: &SigningKey, key_id, nonce| {
            let command = OperatorCommand {
                action: OperatorAction::Authorize,
                target_track_id: 3,
                nonce,
                expires_unix_ms: 9_000,
                ..Default::default()
            };
            sign(signing, key_id, "uav1", command)
        };
        let mut both = Authorizer::new("uav1", &[old_key, new_key.clone()]).unwrap();
        both.apply(&authorize(&old, 1, 50), 0).unwrap();
        // Nonces are per key: the new key starts low without being taken for a replay.
        both.apply(&authorize(&new, 2, 1), 0).unwrap();
        assert_eq!(
            both.check(3, 0).unwrap().nonce,
            1,
            "the new key's authorization holds"
        );
        assert_eq!(
            both.apply(&authorize(&new, 1, 51), 0),
            Err(AuthError::BadSignature),
            "the new key cannot speak for the old key's id"
        );
        let mut rotated = Authorizer::new("uav1", &[new_key]).unwrap();
        assert_eq!(
            rotated.apply(&authorize(&old, 1, 52), 0),
            Err(AuthError::UnknownKey(1))
        );
        rotated.apply(&authorize(&new, 2, 2), 0).unwrap();
    }

    #[test]
    fn a_malformed_key_is_a_config_error() {
        let bad = OperatorKey {
            key_id: 2,
            public_key_hex: "abcd".into(),
        };
        assert!(matches!(
            Authorizer::new("uav1", &[bad]),
            Err(AuthError::BadKey(2))
        ));
    }

    #[test]
    fn a_bench_release_is_signed_like_an_authorization_and_never_taken_for_one() {
        let (signing, key) = operator();
        let mut authorizer = Authorizer::new("uav1", &[key]).unwrap();
        let bench = sign(
            &signing,
            1,
            "uav1",
            OperatorCommand {
                action: OperatorAction::BenchRelease,
                nonce: 5,
                expires_unix_ms: 2_000,
                ..Default::default()
            },
        );
        assert_eq!(authorizer.apply(&bench, 1_000), Err(AuthError::WrongAction));
        assert_eq!(authorizer.bench_release(&bench, 1_000), Ok(()));
        assert!(matches!(
            authorizer.bench_release(&bench, 1_000),
            Err(AuthError::Replay { .. })
        ));
        let for_another = sign(&signing, 1, "uav2", OperatorCommand { nonce: 6, ..bench });
        assert_eq!(
            authorizer.bench_release(&for_another, 1_000),
            Err(AuthError::BadSignature)
        );
        let authorization = sign_authorization(&signing, 1, "uav1", 3, 7, 2_000);
        assert_eq!(
            authorizer.bench_release(&authorization, 1_000),
            Err(AuthError::WrongAction)
        );
        // An authorization signed, then relabelled a bench release, fails its signature.
        let relabelled = OperatorCommand {
            action: OperatorAction::BenchRelease,
            nonce: 8,
            ..sign_authorization(&signing, 1, "uav1", 0, 8, 2_000)
        };
        assert_eq!(
            authorizer.bench_release(&relabelled, 1_000),
            Err(AuthError::BadSignature)
        );
    }
}
