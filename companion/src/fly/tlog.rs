//! `.tlog` files: every MAVLink frame with an 8-byte big-endian microsecond Unix timestamp in
//! front, the format pymavlink's mavlogdump and ground stations read. The records themselves
//! are made by the flight core (`outbox::TlogBuffer`); this is only the file.

use anyhow::{Context, Result};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

pub struct Tlog {
    out: BufWriter<File>,
}

impl Tlog {
    pub fn create(path: &Path) -> Result<Self> {
        let f = File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
        Ok(Self {
            out: BufWriter::with_capacity(1 << 16, f),
        })
    }

    /// Appends already stamped records.
    pub fn write(&mut self, records: &[u8]) -> Result<()> {
        self.out
            .write_all(records)
            .context("cannot write the .tlog")
    }

    pub fn flush(&mut self) -> Result<()> {
        self.out.flush().context("cannot write the .tlog")
    }
}
