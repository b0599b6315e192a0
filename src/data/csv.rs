//! CSV ⇄ [`Dataset`]: a header row of channel names, one row per sample, numbers only.
//!
//! A column called `t` or `time` (seconds) gives the sample time (mean spacing; it must be
//! uniform within 1 %) and the start time, and is not a channel. Without it the sample time
//! must be given (`--sample-time`). The file is streamed: rows are parsed as they are read and
//! no strings are kept. Units are written in the header as `name [unit]` (`name[unit]` is read
//! too, except an array index such as `q[0]`, which is part of the name).

use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;

use nalgebra::DMatrix;
use rayon::prelude::*;
use thiserror::Error;

use super::{Channel, Dataset};

/// What can be wrong with a CSV file.
#[derive(Debug, Error)]
pub enum CsvError {
    /// The file could not be opened or read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// File name.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The first line is missing or has no column names.
    #[error("{path}: no header row; the first line must name the columns, e.g. `t,u1,y1`")]
    NoHeader {
        /// File name.
        path: String,
    },
    /// A field that is not a number.
    #[error("{path}: line {line}, column `{column}`: `{text}` is not a number")]
    NotANumber {
        /// File name.
        path: String,
        /// 1-based line number.
        line: usize,
        /// Column name.
        column: String,
        /// The field as found.
        text: String,
    },
    /// A row with a different number of fields than the header.
    #[error("{path}: line {line} has {got} fields, the header has {expected}")]
    Ragged {
        /// File name.
        path: String,
        /// 1-based line number.
        line: usize,
        /// Fields found.
        got: usize,
        /// Fields in the header.
        expected: usize,
    },
    /// Fewer than two data rows.
    #[error("{path}: {rows} data row(s); at least 2 are needed")]
    TooShort {
        /// File name.
        path: String,
        /// Rows found.
        rows: usize,
    },
    /// No time column and no sample time given.
    #[error("{path}: no `t`/`time` column; give the sample time in seconds (--sample-time)")]
    NoSampleTime {
        /// File name.
        path: String,
    },
    /// The time column is not uniformly spaced or not increasing.
    #[error("{path}: the time column is not uniform ({detail}); resample the data first")]
    NonUniformTime {
        /// File name.
        path: String,
        /// What was found.
        detail: String,
    },
    /// A given sample time that is not a positive number.
    #[error("sample time must be a positive number of seconds (got {0})")]
    BadSampleTime(f64),
    /// Two columns with the same name.
    #[error("{path}: column `{name}` appears twice")]
    DuplicateColumn {
        /// File name.
        path: String,
        /// The name.
        name: String,
    },
}

/// Read a CSV file into a dataset (see the module docs). `sample_time` (seconds) is used when
/// the file has no time column and overrides nothing otherwise.
pub fn read_csv(path: &Path, sample_time: Option<f64>) -> Result<Dataset, CsvError> {
    let name = path.display().to_string();
    let file = std::fs::File::open(path).map_err(|source| CsvError::Io {
        path: name.clone(),
        source,
    })?;
    read_csv_from(file, &name, sample_time)
}

/// A header cell as a channel: `name [unit]` (what mavid writes), or `name[unit]` unless the
/// brackets hold an array index (`q[0]` is a name); anything else is a name without a unit.
pub fn split_unit(h: &str) -> Channel {
    let h = h.trim();
    let plain = || Channel {
        name: h.to_string(),
        unit: String::new(),
    };
    let Some(inner) = h.strip_suffix(']') else {
        return plain();
    };
    let Some(a) = inner.rfind('[') else {
        return plain();
    };
    let (name, unit) = (inner[..a].trim_end(), inner[a + 1..].trim());
    let spaced = inner[..a].ends_with(char::is_whitespace);
    let index = unit.bytes().all(|b| b.is_ascii_digit());
    if name.is_empty() || unit.is_empty() || (!spaced && index) {
        return plain();
    }
    Channel {
        name: name.to_string(),
        unit: unit.to_string(),
    }
}

/// The header cell of a channel in a dataset CSV: `name [unit]`, or `name` without a unit
/// (read back by [`split_unit`]).
pub fn header_cell(c: &Channel) -> String {
    if c.unit.is_empty() {
        c.name.clone()
    } else {
        format!("{} [{}]", c.name, c.unit)
    }
}

/// [`read_csv`] from any reader; `name` is used in error messages and the provenance.
pub fn read_csv_from<R: Read>(
    reader: R,
    name: &str,
    sample_time: Option<f64>,
) -> Result<Dataset, CsvError> {
    if let Some(dt) = sample_time {
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(CsvError::BadSampleTime(dt));
        }
    }
    let mut rd = BufReader::with_capacity(1 << 16, reader);
    let mut line = Vec::with_capacity(256);
    let cols = read_header(&mut rd, &mut line, name)?;
    let ncol = cols.len();
    let time_col = cols.iter().position(|c| c.name == "t" || c.name == "time");
    let values = read_values(&mut rd, &cols, name)?;
    let rows = values.len() / ncol;
    if rows < 2 {
        return Err(CsvError::TooShort {
            path: name.into(),
            rows,
        });
    }
    let (dt, t0) = match time_col {
        Some(tc) => uniform_time(&values, ncol, rows, tc, name)?,
        None => (
            sample_time.ok_or_else(|| CsvError::NoSampleTime { path: name.into() })?,
            0.0,
        ),
    };
    let keep: Vec<usize> = (0..ncol).filter(|&j| Some(j) != time_col).collect();
    let mut m = DMatrix::zeros(rows, keep.len());
    for (jj, &j) in keep.iter().enumerate() {
        let col = m.column_mut(jj);
        for (k, v) in col.into_iter().enumerate() {
            *v = values[k * ncol + j];
        }
    }
    drop(values);
    Ok(Dataset {
        sample_time: dt,
        start_time: t0,
        channels: keep.iter().map(|&j| cols[j].clone()).collect(),
        values: m,
        provenance: name.to_string(),
    })
}

/// The I/O error of file `name`.
fn io_error(name: &str) -> impl Fn(std::io::Error) -> CsvError + '_ {
    move |source| CsvError::Io {
        path: name.to_string(),
        source,
    }
}

/// The header row (a leading byte-order mark dropped): one channel per column, names
/// non-empty and distinct.
fn read_header<R: Read>(
    rd: &mut BufReader<R>,
    line: &mut Vec<u8>,
    name: &str,
) -> Result<Vec<Channel>, CsvError> {
    if rd.read_until(b'\n', line).map_err(io_error(name))? == 0 {
        return Err(CsvError::NoHeader { path: name.into() });
    }
    let header = String::from_utf8_lossy(line)
        .trim_start_matches('\u{feff}')
        .trim()
        .to_string();
    let cols: Vec<Channel> = header.split(',').map(split_unit).collect();
    if header.is_empty() || cols.iter().any(|c| c.name.is_empty()) {
        return Err(CsvError::NoHeader { path: name.into() });
    }
    for (i, c) in cols.iter().enumerate() {
        if cols[..i].iter().any(|d| d.name == c.name) {
            return Err(CsvError::DuplicateColumn {
                path: name.into(),
                name: c.name.clone(),
            });
        }
    }
    Ok(cols)
}

/// The data rows after the header, row-major (blank lines skipped, line numbers counted
/// for errors); every row must have one number per column. The rows are read a few MiB at a
/// time and each piece is split at line ends and parsed on all cores.
fn read_values<R: Read>(
    rd: &mut BufReader<R>,
    cols: &[Channel],
    name: &str,
) -> Result<Vec<f64>, CsvError> {
    let parts = rayon::current_num_threads().max(1);
    let piece = parts * PART_BYTES;
    let mut values: Vec<f64> = Vec::new();
    let mut buf: Vec<u8> = Vec::with_capacity(piece + 4096);
    // Lines before the piece (the header is line 1).
    let mut lines_before = 1;
    loop {
        // `buf` holds the unfinished last line of the previous piece.
        let want = piece.saturating_sub(buf.len()).max(PART_BYTES);
        let got = rd
            .by_ref()
            .take(want as u64)
            .read_to_end(&mut buf)
            .map_err(io_error(name))?;
        let end = got < want;
        // The piece ends at its last line end; the rest waits for the next piece.
        let cut = if end {
            buf.len()
        } else {
            match buf.iter().rposition(|&b| b == b'\n') {
                Some(i) => i + 1,
                // One line longer than the piece: read on.
                None => continue,
            }
        };
        let text = &buf[..cut];
        let bounds = part_bounds(text, parts);
        let parsed: Vec<Result<Rows, RowError>> = bounds
            .par_windows(2)
            .map(|w| parse_rows(&text[w[0]..w[1]], cols))
            .collect();
        for r in parsed {
            match r {
                Ok(rows) => {
                    values.extend_from_slice(&rows.values);
                    lines_before += rows.lines;
                }
                Err(e) => return Err(e.at(lines_before, cols, name)),
            }
        }
        if end {
            break;
        }
        buf.drain(..cut);
    }
    Ok(values)
}

/// Bytes each core parses per piece of [`read_values`].
const PART_BYTES: usize = 1 << 20;

/// `parts` + 1 offsets into `text` that split it at line ends into up to `parts` pieces.
fn part_bounds(text: &[u8], parts: usize) -> Vec<usize> {
    let mut out = vec![0];
    let mut prev = 0;
    for i in 1..parts {
        let from = (text.len() * i / parts).max(prev);
        prev = match text[from..].iter().position(|&b| b == b'\n') {
            Some(j) => from + j + 1,
            None => text.len(),
        };
        out.push(prev);
    }
    out.push(text.len());
    out.dedup();
    out
}

/// The values and the number of lines (blank ones included) of a run of whole lines.
struct Rows {
    values: Vec<f64>,
    lines: usize,
}

/// What was wrong with a line of [`parse_rows`], its number counted from the run's start.
enum RowError {
    NotANumber {
        line: usize,
        column: usize,
        text: String,
    },
    Ragged {
        line: usize,
        got: usize,
    },
}

impl RowError {
    /// The error of file `name` with `before` lines ahead of the run.
    fn at(self, before: usize, cols: &[Channel], name: &str) -> CsvError {
        match self {
            RowError::NotANumber { line, column, text } => CsvError::NotANumber {
                path: name.into(),
                line: before + line,
                column: cols[column].name.clone(),
                text,
            },
            RowError::Ragged { line, got } => CsvError::Ragged {
                path: name.into(),
                line: before + line,
                got,
                expected: cols.len(),
            },
        }
    }
}

/// Parse a run of whole lines (the last may lack its line end).
fn parse_rows(text: &[u8], cols: &[Channel]) -> Result<Rows, RowError> {
    let ncol = cols.len();
    let mut values = Vec::with_capacity(text.len() / 8);
    let mut lines = 0;
    let mut rest = text;
    while !rest.is_empty() {
        let (line, next) = match rest.iter().position(|&b| b == b'\n') {
            Some(i) => (&rest[..i], &rest[i + 1..]),
            None => (rest, &rest[rest.len()..]),
        };
        rest = next;
        lines += 1;
        let mut l = line;
        while let Some(rest) = l.strip_suffix(b"\r") {
            l = rest;
        }
        if l.iter().all(|b| b.is_ascii_whitespace()) {
            continue;
        }
        let mut got = 0;
        for field in l.split(|&b| b == b',') {
            if got < ncol {
                values.push(parse_field(field).ok_or_else(|| RowError::NotANumber {
                    line: lines,
                    column: got,
                    text: String::from_utf8_lossy(field).into_owned(),
                })?);
            }
            got += 1;
        }
        if got != ncol {
            return Err(RowError::Ragged { line: lines, got });
        }
    }
    Ok(Rows { values, lines })
}

/// (sample time, start time) from time column `tc`: the mean step, which every step must
/// match within 1 %.
fn uniform_time(
    values: &[f64],
    ncol: usize,
    rows: usize,
    tc: usize,
    name: &str,
) -> Result<(f64, f64), CsvError> {
    let t = |k: usize| values[k * ncol + tc];
    let t0 = t(0);
    let dt = (t(rows - 1) - t0) / (rows - 1) as f64;
    if !(dt > 0.0 && dt.is_finite()) {
        return Err(CsvError::NonUniformTime {
            path: name.into(),
            detail: "it does not increase".into(),
        });
    }
    for k in 1..rows {
        let d = t(k) - t(k - 1);
        if (d - dt).is_nan() || (d - dt).abs() > 0.01 * dt {
            return Err(CsvError::NonUniformTime {
                path: name.into(),
                detail: format!("step {d} s at line {} against a mean of {dt} s", k + 2),
            });
        }
    }
    Ok((dt, t0))
}

#[inline]
fn parse_field(f: &[u8]) -> Option<f64> {
    if let Some(v) = parse_plain_decimal(f) {
        return Some(v);
    }
    let s = std::str::from_utf8(f).ok()?.trim();
    let s = s
        .strip_prefix('"')
        .and_then(|x| x.strip_suffix('"'))
        .unwrap_or(s);
    if s.is_empty() {
        return Some(f64::NAN);
    }
    s.parse::<f64>().ok()
}

/// Powers of ten that are exact in an f64 (10^22 is the largest).
const EXACT_POWERS_OF_TEN: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
];

/// A field of the form `[-+]digits[.digits]` (no spaces, quotes or exponent) whose digits
/// make an integer m ≤ 2^53 with at most 22 after the point: m / 10^f, which is then the
/// correctly rounded value (both are exact in an f64 and one division rounds once, Clinger's
/// fast path), so the same bits as `str::parse`. `None` for anything else, which
/// [`parse_field`] hands to `str::parse`.
#[inline]
fn parse_plain_decimal(f: &[u8]) -> Option<f64> {
    let (negative, digits) = match f.first()? {
        b'-' => (true, &f[1..]),
        b'+' => (false, &f[1..]),
        _ => (false, f),
    };
    let mut m: u64 = 0;
    let mut count = 0usize;
    let mut fraction: Option<usize> = None;
    for &b in digits {
        match b {
            b'0'..=b'9' => {
                // At most 19 digits cannot overflow a u64.
                count += 1;
                if count > 19 {
                    return None;
                }
                m = m * 10 + u64::from(b - b'0');
                if let Some(f) = fraction.as_mut() {
                    *f += 1;
                }
            }
            b'.' if fraction.is_none() => fraction = Some(0),
            _ => return None,
        }
    }
    let fraction = fraction.unwrap_or(0);
    if count == 0 || m > 1 << 53 || fraction >= EXACT_POWERS_OF_TEN.len() {
        return None;
    }
    let v = m as f64 / EXACT_POWERS_OF_TEN[fraction];
    Some(if negative { -v } else { v })
}

/// Write a dataset as CSV with a leading `t` column (seconds) and `name [unit]` headers where a
/// unit is known ([`header_cell`]). Values are written with full round-trip precision.
pub fn write_csv<W: Write>(mut w: W, data: &Dataset) -> std::io::Result<()> {
    let mut header = String::from("t");
    for c in &data.channels {
        header.push(',');
        header.push_str(&header_cell(c));
    }
    writeln!(w, "{header}")?;
    for k in 0..data.len() {
        write!(w, "{}", data.start_time + k as f64 * data.sample_time)?;
        for j in 0..data.channels.len() {
            write!(w, ",{}", data.values[(k, j)])?;
        }
        writeln!(w)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fast path gives what `str::parse` gives, bit for bit, wherever it answers.
    #[test]
    fn plain_decimals_parse_as_the_standard_parser_does() {
        let std_parse = |t: &str| t.parse::<f64>().ok().map(f64::to_bits);
        let fast = |t: &str| parse_plain_decimal(t.as_bytes()).map(f64::to_bits);
        let mut texts: Vec<String> = [
            "0",
            "-0",
            "+0",
            "0.",
            ".5",
            "-.5",
            "5.",
            "-",
            "+",
            ".",
            "",
            "1.2.3",
            "1e5",
            "--1",
            "9007199254740992",
            "9007199254740993",
            "0.1",
            "0.3",
            "123456789.987654321",
            "1234567890123456789",
            "12345678901234567890",
            "0.0000000000000000000001",
            "0.00000000000000000000001",
            "4.35",
            "-2.675",
            " 1",
            "1 ",
            "nan",
            "inf",
        ]
        .iter()
        .map(|t| t.to_string())
        .collect();
        // Values as they are written (shortest round trip and fixed precisions).
        let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
        for _ in 0..20_000 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let x = (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
            let scale = 10f64.powi((state % 13) as i32 - 6);
            let v = x * scale;
            texts.push(format!("{v}"));
            texts.push(format!("{v:.10}"));
            texts.push(format!("{:.3}", v * 1e3));
            texts.push(format!("{}", (state % 100_000) as i64 - 50_000));
        }
        let mut answered = 0;
        for t in &texts {
            if let Some(bits) = fast(t) {
                answered += 1;
                assert_eq!(Some(bits), std_parse(t), "{t:?}");
            }
        }
        // The fast path answers the plain decimals (most of the written values).
        assert!(
            answered > texts.len() * 3 / 4,
            "{answered} of {}",
            texts.len()
        );
        for t in [
            "1e5", "nan", "inf", " 1", "1 ", "-", ".", "", "1.2.3", "--1",
        ] {
            assert_eq!(fast(t), None, "{t:?}");
        }
        assert_eq!(fast("9007199254740993"), None);
    }

    #[test]
    fn long_files_keep_their_line_numbers() {
        // Megabytes of rows, blank and CRLF lines among them.
        let rows = 300_000;
        let mut text = String::from("t,a\n");
        for k in 0..rows {
            text.push_str(&format!("{},{}\r\n", k, k as f64 * 0.5));
            if k % 1000 == 7 {
                text.push('\n');
            }
        }
        assert!(text.len() > 3 << 20);
        let d = read_csv_from(text.as_bytes(), "x", None).unwrap();
        assert_eq!(d.len(), rows);
        assert_eq!(d.values[(rows - 1, 0)], (rows - 1) as f64 * 0.5);
        // A bad field and a short row far into the file: the first one in the file, with its
        // line number in the file (header = line 1).
        let lines: Vec<&str> = text.split('\n').collect();
        let bad = |at: usize, with: &str| -> String {
            let mut l = lines.clone();
            l[at] = with;
            l.join("\n")
        };
        match read_csv_from(bad(250_000, "1,nope").as_bytes(), "x", None) {
            Err(CsvError::NotANumber { line, text, .. }) => {
                assert_eq!((line, text.as_str()), (250_001, "nope"));
            }
            other => panic!("{other:?}"),
        }
        let two = {
            let mut l = lines.clone();
            l[200_000] = "5";
            l[290_000] = "1,nope";
            l.join("\n")
        };
        assert!(matches!(
            read_csv_from(two.as_bytes(), "x", None),
            Err(CsvError::Ragged {
                line: 200_001,
                got: 1,
                ..
            })
        ));
    }

    #[test]
    fn units_round_trip_through_the_header() {
        let d = Dataset {
            sample_time: 0.02,
            start_time: 1.0,
            channels: vec![
                Channel {
                    name: "ATT.DesRoll".into(),
                    unit: "rad".into(),
                },
                Channel {
                    name: "vehicle_attitude.q[0]".into(),
                    unit: String::new(),
                },
                Channel {
                    name: "RATE.R".into(),
                    unit: "rad/s".into(),
                },
            ],
            values: DMatrix::from_row_slice(3, 3, &[0.1, 1.0, 2.0, 0.2, 1.0, 3.0, 0.3, 1.0, 4.0]),
            provenance: String::new(),
        };
        let mut buf = Vec::new();
        write_csv(&mut buf, &d).unwrap();
        let text = String::from_utf8(buf).unwrap();
        assert!(text.starts_with("t,ATT.DesRoll [rad],vehicle_attitude.q[0],RATE.R [rad/s]\n"));
        let back = read_csv_from(text.as_bytes(), "x", None).unwrap();
        assert_eq!(back.channels, d.channels);
        assert_eq!(back.values, d.values);
        assert_eq!(split_unit("q[0] [rad]").unit, "rad");
        assert_eq!(split_unit("q[0] [rad]").name, "q[0]");
        assert_eq!(split_unit("y[12]").name, "y[12]");
        assert_eq!(split_unit("y [12]").unit, "12");
    }

    #[test]
    fn reads_time_column_and_units() {
        let text = "t,u1,y1[rad]\n0,1,2\n0.01,3,4\n0.02,5,6\n";
        let d = read_csv_from(text.as_bytes(), "x", None).unwrap();
        assert!((d.sample_time - 0.01).abs() < 1e-12);
        assert_eq!(d.channel_names(), vec!["u1", "y1"]);
        assert_eq!(d.channels[1].unit, "rad");
        assert_eq!(d.values[(2, 1)], 6.0);
    }

    #[test]
    fn large_files_with_blank_and_crlf_lines_keep_line_numbers() {
        // 200,000 rows with a blank line and CRLF endings.
        let rows = 200_000;
        let mut text = String::from("t,u1,y1\n");
        for k in 0..rows {
            text.push_str(&format!("{},{},{}\r\n", k as f64 * 0.01, k, 2 * k));
            if k == 1000 {
                text.push('\n');
            }
        }
        let d = read_csv_from(text.as_bytes(), "x", None).unwrap();
        assert_eq!(d.len(), rows);
        for k in [0, 1000, 1001, rows / 2, rows - 1] {
            assert_eq!(d.values[(k, 0)], k as f64);
            assert_eq!(d.values[(k, 1)], 2.0 * k as f64);
        }
        // A bad field near the end: line = header + data lines before it + the blank line + 1.
        let bad = text.replacen(&format!(",{},", rows - 10), ",oops,", 1);
        match read_csv_from(bad.as_bytes(), "x", None) {
            Err(CsvError::NotANumber { line, .. }) => assert_eq!(line, 1 + (rows - 10) + 1 + 1),
            other => panic!("expected NotANumber, got {other:?}"),
        }
    }

    #[test]
    fn errors_are_specific() {
        assert!(matches!(
            read_csv_from("a,b\n1,2\n3\n".as_bytes(), "x", Some(1.0)),
            Err(CsvError::Ragged { line: 3, .. })
        ));
        assert!(matches!(
            read_csv_from("a,b\n1,2\n3,x\n".as_bytes(), "x", Some(1.0)),
            Err(CsvError::NotANumber { line: 3, .. })
        ));
        assert!(matches!(
            read_csv_from("a,b\n1,2\n3,4\n".as_bytes(), "x", None),
            Err(CsvError::NoSampleTime { .. })
        ));
        assert!(matches!(
            read_csv_from("t,b\n0,2\n1,4\n5,4\n".as_bytes(), "x", None),
            Err(CsvError::NonUniformTime { .. })
        ));
    }
}
