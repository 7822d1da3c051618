//! When a supervised service counts as hung.

/// How long a running service has been silent, if that is past its limit: the heartbeat
/// timeout once it has beaten, the longer startup allowance until its first heartbeat.
pub(crate) fn silent_too_long(
    started_ns: u64,
    last_heartbeat_ns: Option<u64>,
    now_ns: u64,
    (heartbeat_timeout_ns, startup_timeout_ns): (u64, u64),
) -> Option<u64> {
    let (since, limit) = match last_heartbeat_ns {
        Some(at) => (at, heartbeat_timeout_ns),
        None => (started_ns, startup_timeout_ns),
    };
    let silent = now_ns.saturating_sub(since);
    (silent > limit).then_some(silent)
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn a_starting_service_has_the_startup_allowance_and_a_beating_one_the_heartbeat_timeout() {
        let limits = (2_000 * MS, 10_000 * MS);
        let s = 1_000 * MS;
        // 5 s after its start without a heartbeat: still starting.
        assert_eq!(silent_too_long(s, None, s + 5_000 * MS, limits), None);
        assert_eq!(
            silent_too_long(s, None, s + 10_001 * MS, limits),
            Some(10_001 * MS)
        );
        // Once it has beaten, 2 s of silence is enough.
        let beat = s + 500 * MS;
        assert_eq!(
            silent_too_long(s, Some(beat), beat + 2_000 * MS, limits),
            None
        );
        assert_eq!(
            silent_too_long(s, Some(beat), beat + 2_001 * MS, limits),
            Some(2_001 * MS)
        );
    }
}
