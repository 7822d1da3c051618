//! Log file names that sort by time and say when the flight was: `uav1-20261213-235959-000.mcap`.

use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// Year, month, day of a count of days since 1970-01-01 (proleptic Gregorian; H. Hinnant's
/// `civil_from_days`).
fn civil_from_days(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let year = yoe + era * 400 + i64::from(month <= 2);
    (year, month, day)
}

/// `{vehicle}-{UTC date}-{UTC time}-{index}.mcap`.
pub fn log_name(vehicle: &str, at: SystemTime, index: u32) -> String {
    let seconds = at
        .duration_since(UNIX_EPOCH)
        .unwrap_or(Duration::ZERO)
        .as_secs() as i64;
    let (year, month, day) = civil_from_days(seconds.div_euclid(86_400));
    let of_day = seconds.rem_euclid(86_400);
    format!(
        "{vehicle}-{year:04}{month:02}{day:02}-{:02}{:02}{:02}-{index:03}.mcap",
        of_day / 3_600,
        of_day / 60 % 60,
        of_day % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_carry_the_utc_date_and_time() {
        // 2026-12-13 23:59:59 UTC and a leap day.
        let at = UNIX_EPOCH + Duration::from_secs(1_797_206_399);
        assert_eq!(log_name("uav1", at, 2), "uav1-20261213-235959-002.mcap");
        let leap = UNIX_EPOCH + Duration::from_secs(951_782_400);
        assert_eq!(log_name("v", leap, 0), "v-20000229-000000-000.mcap");
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(-1), (1969, 12, 31));
    }
}
