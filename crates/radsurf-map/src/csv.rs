//! Records as CSV: the columns `origin, seq, t0, t1, x0, y0, x1, y1, counts` (one record a
//! line after a header that names them), as `shared/peers/mlem_numpy_peer.py --records-csv`
//! writes them, so that another reconstruction can run on the very same input. The detector's
//! calibration is not in the file: the caller gives it.

use crate::record::{Record, RecordError};
use radsurf_math::Calibration;
use thiserror::Error;

/// The header the reader expects (spaces around the names are allowed).
pub const HEADER: [&str; 9] = [
    "origin", "seq", "t0", "t1", "x0", "y0", "x1", "y1", "counts",
];

/// Why a CSV of records cannot be read; nothing is returned then.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CsvError {
    /// The first line is not the expected header.
    #[error("line 1: the header must be `origin,seq,t0,t1,x0,y0,x1,y1,counts`, got `{0}`")]
    Header(String),
    /// A line has another number of fields.
    #[error("line {0}: {1} fields, expected 9")]
    Fields(usize, usize),
    /// A field does not parse.
    #[error("line {line}: column `{column}`: `{value}` is not {what}")]
    Value {
        /// 1-based line number.
        line: usize,
        /// The column's name.
        column: &'static str,
        /// The text found.
        value: String,
        /// What was expected.
        what: &'static str,
    },
    /// The record is not valid (see [`RecordError`]).
    #[error("line {0}: {1}")]
    Record(usize, RecordError),
    /// Two lines have the same origin and sequence number.
    #[error("line {0}: origin {1} sequence {2} appears twice")]
    Duplicate(usize, u32, u64),
}

/// Reads `text` into records with calibration `cal`, in file order.
pub fn records_from_csv(text: &str, cal: Calibration) -> Result<Vec<Record>, CsvError> {
    let mut lines = text.lines().enumerate();
    let header = lines.next().map(|(_, l)| l).unwrap_or("");
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    if names != HEADER {
        return Err(CsvError::Header(header.to_string()));
    }
    let mut out = Vec::new();
    let mut seen = std::collections::HashSet::new();
    for (n, line) in lines {
        let line_no = n + 1;
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if f.len() != HEADER.len() {
            return Err(CsvError::Fields(line_no, f.len()));
        }
        let bad = |k: usize, what: &'static str| CsvError::Value {
            line: line_no,
            column: HEADER[k],
            value: f[k].to_string(),
            what,
        };
        let int = |k: usize| {
            f[k].parse::<u64>()
                .map_err(|_| bad(k, "a non-negative integer"))
        };
        let num = |k: usize| {
            f[k].parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad(k, "a finite number"))
        };
        let origin = u32::try_from(int(0)?).map_err(|_| bad(0, "a robot id below 2^32"))?;
        let r = Record {
            origin,
            seq: int(1)?,
            t0: num(2)?,
            t1: num(3)?,
            p0: [num(4)?, num(5)?],
            p1: [num(6)?, num(7)?],
            counts: int(8)?,
            chi: cal.chi,
            standoff_m: cal.standoff_m,
            background_cps: cal.background_cps,
        };
        r.validate().map_err(|e| CsvError::Record(line_no, e))?;
        if !seen.insert(r.key()) {
            return Err(CsvError::Duplicate(line_no, r.origin, r.seq));
        }
        out.push(r);
    }
    Ok(out)
}

/// Writes `records` in the same columns (the calibration is not written: the reader gives
/// it). [`records_from_csv`] reads back exactly these records.
pub fn records_to_csv<'a>(records: impl IntoIterator<Item = &'a Record>) -> String {
    let mut out = HEADER.join(",");
    out.push('\n');
    for r in records {
        // `{}` on f64 writes the shortest text that reads back to the same bits.
        out.push_str(&format!(
            "{},{},{},{},{},{},{},{},{}\n",
            r.origin, r.seq, r.t0, r.t1, r.p0[0], r.p0[1], r.p1[0], r.p1[1], r.counts
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cal() -> Calibration {
        Calibration {
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 2.0,
        }
    }

    #[test]
    fn reads_the_peers_format() {
        let text = "origin,seq,t0,t1,x0,y0,x1,y1,counts\n1,0,0.0,1.0,0.000000,4.000000,1.000000,4.000000,2\n1,1,1.0,2.0,1.0,4.0,2.0,4.0,7\n";
        let rs = records_from_csv(text, cal()).unwrap();
        assert_eq!(rs.len(), 2);
        assert_eq!(rs[1].counts, 7);
        assert_eq!(rs[1].p1, [2.0, 4.0]);
        assert_eq!(rs[0].background_cps, 2.0);
    }

    #[test]
    fn written_records_read_back_to_the_bit() {
        let rs = vec![Record {
            origin: 7,
            seq: 3,
            t0: 0.1 + 0.2,
            t1: 1.0 / 3.0 + 1.0,
            p0: [1e-9, 12.345678901234567],
            p1: [2.0, -0.0],
            counts: 42,
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 2.0,
        }];
        assert_eq!(records_from_csv(&records_to_csv(&rs), cal()).unwrap(), rs);
    }

    #[test]
    fn bad_input_names_the_line_and_column() {
        let h = "origin,seq,t0,t1,x0,y0,x1,y1,counts\n";
        let cases = [
            ("a,b\n".to_string(), "line 1"),
            (format!("{h}1,0,0,1,0,0,1,0\n"), "line 2: 8 fields"),
            (format!("{h}1,0,0,1,0,0,1,0,-3\n"), "column `counts`"),
            (format!("{h}1,0,0,1,nan,0,1,0,3\n"), "column `x0`"),
            (format!("{h}1,0,1,0,0,0,1,0,3\n"), "line 2: record"),
            (
                format!("{h}1,0,0,1,0,0,1,0,3\n1,0,1,2,1,0,2,0,3\n"),
                "line 3: origin 1 sequence 0",
            ),
        ];
        for (text, want) in cases {
            let e = records_from_csv(&text, cal()).unwrap_err().to_string();
            assert!(e.contains(want), "{e} lacks {want}");
        }
    }
}
