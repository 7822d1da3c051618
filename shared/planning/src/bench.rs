//! A bench release (`trackdrop actuate release`): the gripper fired on the ground to test it,
//! with the operator's signature like any release, and only while the autopilot says the
//! vehicle is disarmed: a propeller that can spin is no bench.

use trackdrop_messages::{ReleaseCommand, VehicleStatus};

#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum BenchRefusal {
    #[error("the vehicle is armed")]
    Armed,
    #[error("no vehicle status from the autopilot in the last {max_age_ms} ms")]
    NoVehicleStatus { max_age_ms: u64 },
}

/// The release command for a signed bench release at `now_ns`, or why not.
pub fn bench_release(
    vehicle: Option<&VehicleStatus>,
    now_ns: u64,
    max_age_ns: u64,
) -> Result<ReleaseCommand, BenchRefusal> {
    let fresh = vehicle.filter(|v| now_ns.saturating_sub(v.header.stamp_ns) <= max_age_ns);
    match fresh {
        None => Err(BenchRefusal::NoVehicleStatus {
            max_age_ms: max_age_ns / 1_000_000,
        }),
        Some(v) if v.armed => Err(BenchRefusal::Armed),
        Some(_) => Ok(ReleaseCommand {
            predicted_miss_m: f64::NAN,
            ..Default::default()
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    #[test]
    fn only_a_vehicle_known_to_be_disarmed_releases_on_the_bench() {
        let mut status = VehicleStatus::default();
        status.header.stamp_ns = 10 * S;
        assert!(bench_release(Some(&status), 11 * S, 3 * S).is_ok());
        assert_eq!(
            bench_release(Some(&status), 14 * S, 3 * S),
            Err(BenchRefusal::NoVehicleStatus { max_age_ms: 3_000 })
        );
        assert!(bench_release(None, 11 * S, 3 * S).is_err());
        status.armed = true;
        assert_eq!(
            bench_release(Some(&status), 11 * S, 3 * S),
            Err(BenchRefusal::Armed)
        );
    }
}
