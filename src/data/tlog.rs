//! MAVLink telemetry logs (`.tlog`): records of an 8-byte big-endian UNIX time in
//! microseconds followed by one raw MAVLink 1 or 2 frame; no file header.

use std::fs::File;
use std::io::{self, Write};
use std::path::Path;

/// Writes a `.tlog` record by record. Each record goes to the operating system in a single
/// `write_all` as soon as it is written (no user-space buffering), so a file cut by a crash or
/// `kill -9` holds every record written before it, at most the last one torn.
#[derive(Debug)]
pub struct TlogWriter {
    file: File,
    records: u64,
    buf: Vec<u8>,
}

impl TlogWriter {
    /// Create a new tlog at `path`; fails if the file already exists (runs are never overwritten).
    pub fn create(path: &Path) -> io::Result<Self> {
        let file = File::options().write(true).create_new(true).open(path)?;
        Ok(Self {
            file,
            records: 0,
            buf: Vec::with_capacity(300),
        })
    }

    /// Append one record: `unix_time_us` (microseconds since 1970-01-01 UTC) and the raw frame
    /// bytes exactly as they crossed the wire (STX through checksum and signature).
    pub fn write_record(&mut self, unix_time_us: u64, frame: &[u8]) -> io::Result<()> {
        self.buf.clear();
        self.buf.extend_from_slice(&unix_time_us.to_be_bytes());
        self.buf.extend_from_slice(frame);
        self.file.write_all(&self.buf)?;
        self.records += 1;
        Ok(())
    }

    /// Number of records written so far.
    pub fn records(&self) -> u64 {
        self.records
    }

    /// Ask the operating system to put the data on disk (fsync).
    pub fn sync(&mut self) -> io::Result<()> {
        self.file.sync_data()
    }
}
