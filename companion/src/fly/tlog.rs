//! `.tlog` files: every MAVLink frame with an 8-byte big-endian microsecond Unix timestamp in
//! front, the format pymavlink's mavlogdump and ground stations read.

use anyhow::{Context, Result};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

pub struct Tlog {
    out: BufWriter<File>,
    frames: u64,
}

impl Tlog {
    pub fn create(path: &Path) -> Result<Self> {
        let f = File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
        Ok(Self {
            out: BufWriter::with_capacity(1 << 16, f),
            frames: 0,
        })
    }

    /// Appends one raw frame received or sent at `unix_us`.
    pub fn record(&mut self, unix_us: u64, frame: &[u8]) -> Result<()> {
        self.out.write_all(&unix_us.to_be_bytes())?;
        self.out.write_all(frame)?;
        self.frames += 1;
        Ok(())
    }

    pub fn frames(&self) -> u64 {
        self.frames
    }

    pub fn flush(&mut self) -> Result<()> {
        self.out.flush().context("cannot write the .tlog")
    }
}
