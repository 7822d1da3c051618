//! Fused targets from the fusion service (paper 3.2, Algorithm 1).

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use crate::{impl_message, BoundedVec, Header};

pub const MAX_TRACKS: usize = 8;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub enum TrackStatus {
    /// Seen, not yet confirmed (fewer than M hits of N).
    #[default]
    Tentative,
    Confirmed,
    /// Confirmed, but without a recent observation: predicted only.
    Coasting,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct Track {
    pub id: u32,
    pub status: TrackStatus,
    pub position_ned_m: [f64; 3],
    pub velocity_ned_m_s: [f64; 3],
    /// Row-major 3x3 position covariance.
    pub position_cov_m2: [f64; 9],
    /// Row-major 3x3 velocity covariance.
    pub velocity_cov_m2_s2: [f64; 9],
    /// 0 (useless) to 1 (best), from hit ratio and covariance.
    pub quality: f32,
    pub hits: u32,
    pub first_seen_ns: u64,
    pub last_update_ns: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct Tracks {
    pub header: Header,
    /// The track that gimbal and planner follow, if any.
    pub primary_id: u32,
    pub has_primary: bool,
    pub tracks: BoundedVec<Track, MAX_TRACKS>,
    /// Observations the tracker had taken in (fused, started a track, or rejected) when this
    /// was published: replaying the same observations to this count reproduces the message.
    pub observations_taken: u64,
}

impl Tracks {
    pub fn primary(&self) -> Option<&Track> {
        self.has_primary
            .then(|| self.tracks.iter().find(|t| t.id == self.primary_id))
            .flatten()
    }
}

impl_message!(Tracks);
