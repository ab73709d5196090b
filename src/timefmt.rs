//! Times as the field writes them: ISO 8601 UTC wall-clock times and video times.

/// ISO 8601 UTC timestamp of a Unix time with `decimals` digits of seconds, rounded to that
/// precision (so that start + t for t = 0.6 s reads .600, not .599 from the sum's float error).
pub fn format_timestamp(unix_s: f64, decimals: usize) -> String {
    let scale = 10i64.pow(decimals as u32);
    let ticks = (unix_s * scale as f64).round() as i64;
    let (secs, f) = (ticks.div_euclid(scale), ticks.rem_euclid(scale));
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let (y, m, d) = civil_from_days(days);
    let (hh, mm, ss) = (rem / 3600, (rem % 3600) / 60, rem % 60);
    if decimals == 0 {
        return format!("{y:04}-{m:02}-{d:02}T{hh:02}:{mm:02}:{ss:02}Z");
    }
    format!("{y:04}-{m:02}-{d:02}T{hh:02}:{mm:02}:{ss:02}.{f:0decimals$}Z")
}

/// Gregorian date of a count of days since 1970-01-01 (Howard Hinnant's algorithm).
/// The current time as ISO 8601 UTC, whole seconds.
pub fn now_iso8601() -> String {
    let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0);
    format_timestamp(now.floor(), 0)
}

pub fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

/// Days since 1970-01-01 of a Gregorian date.
pub fn days_from_civil(y: i64, m: u32, d: u32) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y.rem_euclid(400);
    let m = m as i64;
    let doy = (153 * (if m > 2 { m - 3 } else { m + 9 }) + 2) / 5 + d as i64 - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// Parses an ISO 8601 date-time (`2026-06-01T08:00:00Z`, `2026-06-01 08:00:00.25`,
/// `2026-06-01T10:00:00+02:00`; no zone means UTC) to Unix seconds.
pub fn parse_iso8601(text: &str) -> Result<f64, String> {
    let bad = || format!("'{text}' is not an ISO 8601 date-time (e.g. 2026-06-01T08:00:00Z)");
    let t = text.trim();
    if t.len() < 10 {
        return Err(bad());
    }
    let (date, rest) = t.split_at(10);
    let mut d = date.split('-');
    let (y, m, day) = (d.next(), d.next(), d.next());
    let y: i64 = y.and_then(|v| v.parse().ok()).ok_or_else(bad)?;
    let m: u32 = m.and_then(|v| v.parse().ok()).filter(|m| (1..=12).contains(m)).ok_or_else(bad)?;
    let day: u32 = day.and_then(|v| v.parse().ok()).filter(|d| (1..=31).contains(d)).ok_or_else(bad)?;
    let mut secs = days_from_civil(y, m, day) as f64 * 86_400.0;
    let rest = rest.trim_start_matches(['T', 't', ' ']);
    if rest.is_empty() {
        return Ok(secs);
    }
    // Split off the zone.
    let (clock, zone) = match rest.find(['Z', 'z', '+', '-']) {
        Some(i) => rest.split_at(i),
        None => (rest, ""),
    };
    let mut parts = clock.split(':');
    let hh: f64 = parts.next().and_then(|v| v.parse().ok()).filter(|h| *h < 24.0).ok_or_else(bad)?;
    let mm: f64 = parts.next().map_or(Some(0.0), |v| v.parse().ok()).filter(|m| *m < 60.0).ok_or_else(bad)?;
    let ss: f64 = parts.next().map_or(Some(0.0), |v| v.parse().ok()).filter(|s| *s < 61.0).ok_or_else(bad)?;
    if parts.next().is_some() {
        return Err(bad());
    }
    secs += hh * 3600.0 + mm * 60.0 + ss;
    match zone {
        "" | "Z" | "z" => {}
        z => {
            let sign = if z.starts_with('-') { -1.0 } else { 1.0 };
            let z = &z[1..];
            let (zh, zm) = if let Some((h, m)) = z.split_once(':') {
                (h, m)
            } else if z.len() == 4 {
                z.split_at(2)
            } else {
                (z, "0")
            };
            let zh: f64 = zh.parse().map_err(|_| bad())?;
            let zm: f64 = zm.parse().map_err(|_| bad())?;
            secs -= sign * (zh * 3600.0 + zm * 60.0);
        }
    }
    Ok(secs)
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
        for days in [-1000, 0, 365, 20_000, 20_605] {
            let (y, m, d) = civil_from_days(days);
            assert_eq!(days_from_civil(y, m, d), days);
        }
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
    }

    #[test]
    fn hms_formats_video_times() {
        assert_eq!(format_hms(3723.4567, 3), "01:02:03.457");
        assert_eq!(format_hms(59.9996, 3), "00:01:00.000");
        assert_eq!(format_hms(0.04, 6), "00:00:00.040000");
    }
}
