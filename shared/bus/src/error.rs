use trackdrop_messages::wire::DecodeError;
use trackdrop_messages::FrameError;

/// Creating a publisher or subscriber failed.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The bus itself (iceoryx2 node, Zenoh session) could not be set up.
    #[error("cannot connect to the bus: {reason}")]
    Connect { reason: String },
    /// The topic's service could not be opened or created, e.g. because a peer created it with
    /// another payload type or incompatible limits.
    #[error("cannot open topic `{topic}`: {reason}")]
    Service { topic: String, reason: String },
    /// The service exists, but no port could be added (e.g. all publisher slots are taken).
    #[error("cannot create a port on topic `{topic}`: {reason}")]
    Port { topic: String, reason: String },
}

#[derive(Debug, thiserror::Error)]
pub enum SendError {
    #[error("cannot encode a message for `{topic}`: {reason}")]
    Encode { topic: String, reason: String },
    #[error("frame for `{topic}` is invalid: {source}")]
    Frame {
        topic: String,
        #[source]
        source: FrameError,
    },
    /// The transport refused it (shared memory exhausted, session closed, ...).
    #[error("cannot send on `{topic}`: {reason}")]
    Transport { topic: String, reason: String },
}

#[derive(Debug, thiserror::Error)]
pub enum ReceiveError {
    /// Bytes that are not a valid message of the topic's type: counted as rejected.
    #[error("undecodable message on `{topic}`: {source}")]
    Decode {
        topic: String,
        #[source]
        source: DecodeError,
    },
    /// A frame whose payload does not match its header: counted as rejected.
    #[error("invalid frame on `{topic}`: {source}")]
    Frame {
        topic: String,
        #[source]
        source: FrameError,
    },
    #[error("cannot receive on `{topic}`: {reason}")]
    Transport { topic: String, reason: String },
    #[error(transparent)]
    Wait(#[from] WaitError),
}

impl ReceiveError {
    /// Whether the error concerns one bad message (reject it and go on) rather than the link.
    pub fn is_bad_message(&self) -> bool {
        matches!(
            self,
            ReceiveError::Decode { .. } | ReceiveError::Frame { .. }
        )
    }
}

#[derive(Debug, thiserror::Error)]
#[error("waiting for messages failed: {reason}")]
pub struct WaitError {
    pub reason: String,
}
