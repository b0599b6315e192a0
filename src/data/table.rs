//! CSV logs with a header row: one column of time in seconds (`time`, `t`, `time_s`,
//! `timestamp_s`, or the column named by the caller) or, without one, a fixed sample time given
//! by the caller. Every other column must be numeric (empty cells and `nan` become NaN).
//! The uniform dataset CSV that `mavid import` writes is such a file, so it reads back, units
//! included: a header `name [unit]` is the channel `name` with unit `unit`.

use crate::data::csv::split_unit;
use crate::data::log::{Column, FlightSignals, Format, Log, ReadStats, Topic};
use crate::data::{Channel, DataError};

/// Names recognised as the time column (seconds), in order of preference.
pub const TIME_COLUMNS: &[&str] = &["time", "t", "time_s", "timestamp_s", "k"];

/// Read a CSV log. `time_column` overrides the recognised names; `sample_time` (s) is used when
/// no time column exists (sample `k` is at `k · sample_time`). The column `k` (a sample index,
/// as in the DaISy files) counts as time only together with `sample_time`.
pub fn read_csv_log(
    data: &[u8],
    time_column: Option<&str>,
    sample_time: Option<f64>,
) -> Result<Log, DataError> {
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(true)
        .trim(csv::Trim::All)
        .from_reader(data);
    let headers = rdr
        .headers()
        .map_err(|e| DataError::Csv {
            line: 1,
            reason: format!("cannot read the header row: {e}"),
        })?
        .clone();
    if headers.is_empty() {
        return Err(DataError::Csv {
            line: 1,
            reason: "the header row is empty".into(),
        });
    }
    // `name [unit]` headers (as mavid writes dataset CSVs) give the channel's name and unit
    let cells: Vec<Channel> = headers.iter().map(split_unit).collect();
    let names: Vec<String> = cells.iter().map(|c| c.name.clone()).collect();
    let time_idx = time_column_index(&names, time_column, sample_time)?;
    let clock = RowClock {
        time_idx,
        index_is_k: time_idx.map(|i| names[i] == "k").unwrap_or(false),
        sample_time,
    };
    let (times, cols) = read_rows(&mut rdr, &names, &clock)?;
    let mut log = assemble_log(data.len(), &names, cols, times, time_idx);
    let units = (0..cells.len()).filter(|j| Some(*j) != time_idx);
    for (c, j) in log.topics[0].columns.iter_mut().zip(units) {
        c.unit = cells[j].unit.clone();
    }
    Ok(log)
}

/// Index of the time column: `time_column` when given (an error if absent), else the first of
/// [`TIME_COLUMNS`] present (`k` only with `sample_time`). Without a time column a valid
/// `sample_time` is needed.
fn time_column_index(
    names: &[String],
    time_column: Option<&str>,
    sample_time: Option<f64>,
) -> Result<Option<usize>, DataError> {
    let time_idx = match time_column {
        Some(tc) => Some(
            names
                .iter()
                .position(|n| n == tc)
                .ok_or_else(|| DataError::Csv {
                    line: 1,
                    reason: format!(
                        "no column named `{tc}` for the time (columns: {})",
                        names.join(", ")
                    ),
                })?,
        ),
        None => TIME_COLUMNS
            .iter()
            .filter(|c| **c != "k" || sample_time.is_some())
            .find_map(|c| names.iter().position(|n| n == c)),
    };
    if time_idx.is_none() && sample_time.is_none() {
        return Err(DataError::Csv {
            line: 1,
            reason: format!(
                "no time column (one of {}) and no fixed sample time; add a time column in seconds or pass --sample-time",
                TIME_COLUMNS[..4].join(", ")
            ),
        });
    }
    if let Some(ts) = sample_time {
        if !(ts.is_finite() && ts > 0.0) {
            return Err(DataError::Csv {
                line: 1,
                reason: format!("sample time must be > 0 s, got {ts}"),
            });
        }
    }
    Ok(time_idx)
}

/// How a row's time is found: its time column (a sample index `k` scaled by `sample_time`)
/// or, without one, the row number times `sample_time`.
struct RowClock {
    time_idx: Option<usize>,
    index_is_k: bool,
    sample_time: Option<f64>,
}

/// Every data row: the row times (finite and increasing) and one column of values per header
/// name (empty cells are NaN).
fn read_rows(
    rdr: &mut csv::Reader<&[u8]>,
    names: &[String],
    clock: &RowClock,
) -> Result<(Vec<f64>, Vec<Vec<f64>>), DataError> {
    let mut times = Vec::new();
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    let mut record = csv::StringRecord::new();
    let mut k = 0usize;
    loop {
        let line = rdr.position().line();
        match rdr.read_record(&mut record) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => {
                return Err(DataError::Csv {
                    line,
                    reason: e.to_string(),
                })
            }
        }
        if record.len() != names.len() {
            return Err(DataError::Csv {
                line,
                reason: format!("{} fields, the header has {}", record.len(), names.len()),
            });
        }
        for (j, cell) in record.iter().enumerate() {
            let v = if cell.is_empty() {
                f64::NAN
            } else {
                cell.parse::<f64>().map_err(|_| DataError::Csv {
                    line,
                    reason: format!("`{cell}` in column `{}` is not a number", names[j]),
                })?
            };
            cols[j].push(v);
        }
        let t = match (clock.time_idx, clock.sample_time) {
            (Some(i), Some(ts)) if clock.index_is_k => cols[i][k] * ts,
            (Some(i), _) => cols[i][k],
            (None, Some(ts)) => k as f64 * ts,
            (None, None) => f64::NAN,
        };
        if !t.is_finite() {
            return Err(DataError::Csv {
                line,
                reason: "the time is not a finite number".into(),
            });
        }
        if let Some(&prev) = times.last() {
            if t <= prev {
                return Err(DataError::Csv {
                    line,
                    reason: format!("time {t} s does not increase (previous {prev} s)"),
                });
            }
        }
        times.push(t);
        k += 1;
    }
    Ok((times, cols))
}

/// The [`Log`] of one unnamed topic holding every column but the time column.
fn assemble_log(
    bytes: usize,
    names: &[String],
    cols: Vec<Vec<f64>>,
    times: Vec<f64>,
    time_idx: Option<usize>,
) -> Log {
    let columns: Vec<Column> = names
        .iter()
        .zip(cols)
        .enumerate()
        .filter(|(j, _)| Some(*j) != time_idx)
        .map(|(_, (n, values))| Column {
            name: n.clone(),
            unit: String::new(),
            values,
            to_si: 1.0,
        })
        .collect();
    let topic = Topic {
        name: String::new(),
        count: times.len() as u64,
        first_time: times.first().copied().unwrap_or(f64::NAN),
        last_time: times.last().copied().unwrap_or(f64::NAN),
        times,
        columns,
    };
    Log {
        format: Format::Csv,
        stats: ReadStats {
            bytes: bytes as u64,
            messages: topic.count,
            ..ReadStats::default()
        },
        topics: vec![topic],
        modes: Vec::new(),
        clock: "the CSV time column (s)",
        origin: f64::NAN,
        flight: FlightSignals::default(),
    }
}
