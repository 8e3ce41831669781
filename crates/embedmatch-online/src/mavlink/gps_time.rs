//! The frame's time as GPS_INPUT carries it: UNIX microseconds, and GPS week
//! and milliseconds into the week.

/// GPS time started at 1980-01-06 00:00:00 UTC, this many seconds after the UNIX
/// epoch.
pub const GPS_EPOCH_UNIX_S: u64 = 315_964_800;
/// GPS time runs ahead of UTC by the leap seconds since 1980: 18 since
/// 2017-01-01 (none announced after it as of this writing). A frame time before
/// 2017 would be off by the leap seconds added since; flights are not.
pub const GPS_LEAP_SECONDS: u64 = 18;
const WEEK_MS: u64 = 7 * 24 * 3600 * 1000;

/// GPS week number and milliseconds into that week.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GpsWeekTime {
    pub week: u16,
    pub week_ms: u32,
}

/// The GPS week time of a UNIX time in microseconds; `None` before the GPS
/// epoch or past week 65535 (the year 3236).
pub fn gps_week_time(unix_us: u64) -> Option<GpsWeekTime> {
    let unix_ms = unix_us / 1000;
    let gps_ms = unix_ms
        .checked_sub(GPS_EPOCH_UNIX_S * 1000)?
        .checked_add(GPS_LEAP_SECONDS * 1000)?;
    let week = u16::try_from(gps_ms / WEEK_MS).ok()?;
    let week_ms = u32::try_from(gps_ms % WEEK_MS).ok()?;
    Some(GpsWeekTime { week, week_ms })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_instants_convert() {
        // 2017-01-01T00:00:00Z (UNIX 1483228800) was GPS week 1930, Sunday
        // 00:00:18 GPS: 18 000 ms into the week.
        let t = gps_week_time(1_483_228_800_000_000).unwrap();
        assert_eq!(
            t,
            GpsWeekTime {
                week: 1930,
                week_ms: 18_000
            }
        );
        // The GPS epoch itself, less the leap seconds: week 0, 18 s in.
        let t = gps_week_time(GPS_EPOCH_UNIX_S * 1_000_000).unwrap();
        assert_eq!(
            t,
            GpsWeekTime {
                week: 0,
                week_ms: 18_000
            }
        );
        assert_eq!(gps_week_time(0), None);
        assert_eq!(gps_week_time(u64::MAX), None);
    }
}
