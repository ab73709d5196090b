//! Times as the field writes them: ISO 8601 UTC wall-clock times and video times.

/// ISO 8601 UTC timestamp of a Unix time with `decimals` digits of seconds, rounded to that
/// precision (so that start + t for t = 0.6 s reads .600, not .599 from the sum's float error).
pub fn format_timestamp(unix_s: f64, decimals: usize) -> String {
    let scale = 10i64.pow(decimals as u32);
    let ticks = (unix_s * scale as f64).round() as i64;
    let (secs, f) = (ticks.div_euclid(scale), ticks.rem_euclid(scale));
    let Ok(t) = jiff::Timestamp::from_second(secs) else {
        return format!("{unix_s} s (outside the years -9999 to 9999)");
    };
    let t = t.to_zoned(jiff::tz::TimeZone::UTC).datetime();
    let (y, m, d, hh, mm, ss) = (t.year(), t.month(), t.day(), t.hour(), t.minute(), t.second());
    if decimals == 0 {
        return format!("{y:04}-{m:02}-{d:02}T{hh:02}:{mm:02}:{ss:02}Z");
    }
    format!("{y:04}-{m:02}-{d:02}T{hh:02}:{mm:02}:{ss:02}.{f:0decimals$}Z")
}

/// The current time as ISO 8601 UTC, whole seconds (a record of when a run happened; nothing
/// it decides depends on it).
pub fn now_iso8601() -> String {
    format_timestamp(jiff::Timestamp::now().as_second() as f64, 0)
}

/// Days since 1970-01-01 of a Gregorian date; `None` if there is no such date.
pub fn days_from_civil(y: i64, m: u32, d: u32) -> Option<i64> {
    let date = jiff::civil::Date::new(i16::try_from(y).ok()?, i8::try_from(m).ok()?, i8::try_from(d).ok()?).ok()?;
    Some(date.to_zoned(jiff::tz::TimeZone::UTC).ok()?.timestamp().as_second().div_euclid(86_400))
}

/// Parses an ISO 8601 date-time (`2026-06-01T08:00:00Z`, `2026-06-01 08:00:00.25`,
/// `2026-06-01T10:00:00+02:00`, `2026-06-01`; no zone means UTC) to Unix seconds.
pub fn parse_iso8601(text: &str) -> Result<f64, String> {
    let bad = || format!("'{text}' is not an ISO 8601 date-time (e.g. 2026-06-01T08:00:00Z)");
    let t = text.trim();
    let seconds = |ts: jiff::Timestamp| ts.as_second() as f64 + ts.subsec_nanosecond() as f64 * 1e-9;
    // With a zone (Z or an offset) it is an instant; without, a civil time taken as UTC. (A
    // civil parse would accept and drop an offset, so the instant is tried first.)
    if let Ok(ts) = t.parse::<jiff::Timestamp>() {
        return Ok(seconds(ts));
    }
    let civil = t
        .parse::<jiff::civil::DateTime>()
        .or_else(|_| t.parse::<jiff::civil::Date>().map(|d| d.to_datetime(jiff::civil::Time::midnight())));
    let utc = civil.ok().and_then(|c| c.to_zoned(jiff::tz::TimeZone::UTC).ok()).ok_or_else(bad)?;
    Ok(seconds(utc.timestamp()))
}

/// A video time as HH:MM:SS.mmm (hours not wrapped).
pub fn format_hms(t: f64, decimals: usize) -> String {
    let scale = 10f64.powi(decimals as i32);
    let total = (t.max(0.0) * scale).round() as u64;
    let unit = scale as u64;
    let (whole, frac) = (total / unit, total % unit);
    let (h, m, s) = (whole / 3600, (whole % 3600) / 60, whole % 60);
    if decimals == 0 {
        format!("{h:02}:{m:02}:{s:02}")
    } else {
        format!("{h:02}:{m:02}:{s:02}.{frac:0decimals$}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps_are_iso_8601() {
        assert_eq!(format_timestamp(0.0, 0), "1970-01-01T00:00:00Z");
        assert_eq!(format_timestamp(1_780_300_800.5, 2), "2026-06-01T08:00:00.50Z");
        assert_eq!(days_from_civil(1970, 1, 1), Some(0));
        assert_eq!(days_from_civil(2026, 6, 1), Some(20_605));
        assert_eq!(days_from_civil(1967, 4, 7), Some(-1000));
        assert_eq!(days_from_civil(2026, 2, 30), None, "no such date");
    }

    #[test]
    fn wall_clock_times_round_to_the_shown_precision() {
        // 1780300800 + 0.6 is 1780300800.5999999 in f64: it used to read .599.
        assert_eq!(format_timestamp(1_780_300_800.0 + 0.6, 3), "2026-06-01T08:00:00.600Z");
        assert_eq!(format_timestamp(1_780_300_800.999_6, 3), "2026-06-01T08:00:01.000Z");
        assert_eq!(format_timestamp(1_780_300_859.999_9, 0), "2026-06-01T08:01:00Z");
        assert_eq!(format_timestamp(-0.25, 2), "1969-12-31T23:59:59.75Z");
    }

    #[test]
    fn iso_8601_round_trips_and_zones_apply() {
        assert_eq!(parse_iso8601("2026-06-01T08:00:00Z"), Ok(1_780_300_800.0));
        assert_eq!(parse_iso8601("2026-06-01 08:00:00.5"), Ok(1_780_300_800.5));
        assert_eq!(parse_iso8601("2026-06-01T10:00:00+02:00"), Ok(1_780_300_800.0));
        assert_eq!(parse_iso8601("2026-06-01T07:30-0030"), Ok(1_780_300_800.0));
        assert_eq!(parse_iso8601("2026-06-01"), Ok(1_780_272_000.0));
        assert!(parse_iso8601("yesterday").is_err());
        assert!(parse_iso8601("2026-13-01T00:00:00Z").is_err());
        assert!(parse_iso8601("2026-06-01T25:00:00Z").is_err());
        assert!(parse_iso8601("").is_err());
        assert_eq!(parse_iso8601(" 2026-06-01T08:00:00.250z "), Ok(1_780_300_800.25));
    }

    #[test]
    fn hms_formats_video_times() {
        assert_eq!(format_hms(3723.4567, 3), "01:02:03.457");
        assert_eq!(format_hms(59.9996, 3), "00:01:00.000");
        assert_eq!(format_hms(0.04, 6), "00:00:00.040000");
    }
}
