//! Civil time: UTC dates and times to seconds since 1970-01-01T00:00:00Z and back (proleptic
//! Gregorian calendar, no leap seconds, as RFC 3339 and ISO 8601 timestamps count), and ISO
//! 8601 durations. Pure arithmetic; the scenario's start time and the N42 files use it.

/// Days from 1970-01-01 to the date `y-m-d` (Howard Hinnant's `days_from_civil`).
pub fn days_from_civil(y: i64, m: u32, d: u32) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (i64::from(m) + 9) % 12;
    let doy = (153 * mp + 2) / 5 + i64::from(d) - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// The date `(y, m, d)` of a day number from 1970-01-01 (the inverse of [`days_from_civil`]).
pub fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (
        if m <= 2 {
            yoe + era * 400 + 1
        } else {
            yoe + era * 400
        },
        m,
        d,
    )
}

fn leap(y: i64) -> bool {
    y % 4 == 0 && (y % 100 != 0 || y % 400 == 0)
}

/// Parses `YYYY-MM-DDTHH:MM:SS[.fff...][Z|+hh:mm|-hh:mm]` (no zone: UTC) into whole seconds
/// since 1970-01-01T00:00:00Z and the fraction of a second in [0, 1).
pub fn parse_datetime(text: &str) -> Result<(i64, f64), String> {
    let bad = || format!("`{text}` is not a date and time like 2026-12-14T09:00:00Z");
    let t = text.trim();
    let (date, rest) = t.split_once(['T', ' ']).ok_or_else(bad)?;
    let d: Vec<&str> = date.split('-').collect();
    if d.len() != 3 || d[0].len() != 4 || d[1].len() != 2 || d[2].len() != 2 {
        return Err(bad());
    }
    let (clock, offset_s) = if let Some(c) = rest.strip_suffix('Z') {
        (c, 0i64)
    } else if let Some(k) = rest.rfind(['+', '-']) {
        let (c, z) = rest.split_at(k);
        let sign = if z.starts_with('-') { -1 } else { 1 };
        let (hh, mm) = z[1..].split_once(':').ok_or_else(bad)?;
        let (hh, mm): (i64, i64) = (
            hh.parse().map_err(|_| bad())?,
            mm.parse().map_err(|_| bad())?,
        );
        if hh > 23 || mm > 59 {
            return Err(bad());
        }
        (c, sign * (hh * 3600 + mm * 60))
    } else {
        (rest, 0)
    };
    let h: Vec<&str> = clock.split(':').collect();
    if h.len() != 3 || h[0].len() != 2 || h[1].len() != 2 {
        return Err(bad());
    }
    let (whole, frac) = match h[2].split_once('.') {
        Some((w, f)) if !f.is_empty() && f.bytes().all(|b| b.is_ascii_digit()) => {
            (w, format!("0.{f}").parse::<f64>().map_err(|_| bad())?)
        }
        Some(_) => return Err(bad()),
        None => (h[2], 0.0),
    };
    if whole.len() != 2 {
        return Err(bad());
    }
    let num = |s: &str| -> Result<u32, String> {
        if s.bytes().all(|b| b.is_ascii_digit()) {
            s.parse::<u32>().map_err(|_| bad())
        } else {
            Err(bad())
        }
    };
    let (y, mo, da) = (i64::from(num(d[0])?), num(d[1])?, num(d[2])?);
    let (hh, mm, ss) = (num(h[0])?, num(h[1])?, num(whole)?);
    let month_days = [
        31,
        28 + u32::from(leap(y)),
        31,
        30,
        31,
        30,
        31,
        31,
        30,
        31,
        30,
        31,
    ];
    if !(1..=12).contains(&mo)
        || da == 0
        || da > month_days[mo as usize - 1]
        || hh > 23
        || mm > 59
        || ss > 59
    {
        return Err(bad());
    }
    let s = days_from_civil(y, mo, da) * 86_400 + i64::from(hh * 3600 + mm * 60 + ss) - offset_s;
    Ok((s, frac))
}

/// `YYYY-MM-DDTHH:MM:SS[.ffffff]Z` of `unix_s` whole seconds plus `micros` microseconds
/// (written only when not zero).
pub fn format_utc(unix_s: i64, micros: u32) -> String {
    let (days, secs) = (unix_s.div_euclid(86_400), unix_s.rem_euclid(86_400));
    let (y, m, d) = civil_from_days(days);
    let (hh, mm, ss) = (secs / 3600, secs / 60 % 60, secs % 60);
    if micros == 0 {
        format!("{y:04}-{m:02}-{d:02}T{hh:02}:{mm:02}:{ss:02}Z")
    } else {
        format!("{y:04}-{m:02}-{d:02}T{hh:02}:{mm:02}:{ss:02}.{micros:06}Z")
    }
}

/// Parses an ISO 8601 duration `PnDTnHnMnS` (each part optional, seconds may have a
/// fraction) into seconds.
pub fn parse_duration(text: &str) -> Result<f64, String> {
    let bad = || format!("`{text}` is not a duration like PT1.5S");
    let t = text.trim();
    let body = t.strip_prefix('P').ok_or_else(bad)?;
    let (days, time) = match body.split_once('T') {
        Some((d, tm)) => (d, tm),
        None => (body, ""),
    };
    let mut total = 0.0;
    let mut parts = 0;
    let mut take = |s: &str, units: &[(char, f64)]| -> Result<(), String> {
        let mut rest = s;
        for (u, scale) in units {
            if let Some(k) = rest.find(*u) {
                let v: f64 = rest[..k].parse().map_err(|_| bad())?;
                if !(v.is_finite() && v >= 0.0) {
                    return Err(bad());
                }
                total += v * scale;
                parts += 1;
                rest = &rest[k + 1..];
            }
        }
        if rest.is_empty() {
            Ok(())
        } else {
            Err(bad())
        }
    };
    take(days, &[('D', 86_400.0)])?;
    take(time, &[('H', 3600.0), ('M', 60.0), ('S', 1.0)])?;
    if parts == 0 || (body.contains('T') && time.is_empty()) {
        return Err(bad());
    }
    Ok(total)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn days_and_dates_convert_both_ways() {
        // Reference values from Python's datetime.
        assert_eq!(days_from_civil(1970, 1, 1), 0);
        assert_eq!(days_from_civil(2000, 3, 1), 11_017);
        assert_eq!(days_from_civil(2026, 12, 14), 20_801);
        for z in [-800_000, -1, 0, 59, 60, 11_016, 20_801, 1_000_000] {
            let (y, m, d) = civil_from_days(z);
            assert_eq!(days_from_civil(y, m, d), z);
        }
    }

    #[test]
    fn datetimes_parse_with_fractions_and_offsets() {
        assert_eq!(
            parse_datetime("2000-01-01T00:00:00Z"),
            Ok((946_684_800, 0.0))
        );
        assert_eq!(
            parse_datetime("2024-02-29T23:59:59+00:00"),
            Ok((1_709_251_199, 0.0))
        );
        assert_eq!(
            parse_datetime("2024-02-29T23:59:59"),
            Ok((1_709_251_199, 0.0))
        );
        assert_eq!(
            parse_datetime("2024-03-01T01:59:59+02:00"),
            Ok((1_709_251_199, 0.0))
        );
        assert_eq!(
            parse_datetime("2024-02-29T18:59:59-05:00"),
            Ok((1_709_251_199, 0.0))
        );
        assert_eq!(
            parse_datetime("2024-02-29T23:59:59.25Z"),
            Ok((1_709_251_199, 0.25))
        );
        for bad in [
            "2023-02-29T00:00:00Z",
            "2024-13-01T00:00:00Z",
            "yesterday",
            "2024-01-01",
            "2024-01-01T24:00:00Z",
            "2024-01-01T00:00:00.Z",
            "2024-01-01T00:00:0xZ",
        ] {
            assert!(parse_datetime(bad).is_err(), "{bad}");
        }
        assert_eq!(format_utc(1_709_251_199, 0), "2024-02-29T23:59:59Z");
        assert_eq!(
            format_utc(946_684_800, 250_000),
            "2000-01-01T00:00:00.250000Z"
        );
    }

    #[test]
    fn durations_parse() {
        assert_eq!(parse_duration("PT1S"), Ok(1.0));
        assert_eq!(parse_duration("PT1.000000S"), Ok(1.0));
        assert_eq!(parse_duration("PT1M2.5S"), Ok(62.5));
        assert_eq!(parse_duration("P1DT1H"), Ok(90_000.0));
        for bad in ["1S", "PT", "P", "PT-1S", "PT1X", "PTS"] {
            assert!(parse_duration(bad).is_err(), "{bad}");
        }
    }
}
