//! `.tlog` files: every MAVLink frame with an 8-byte big-endian microsecond Unix timestamp in
//! front, the format pymavlink's mavlogdump and ground stations read. The records themselves
//! are made by the flight core (`outbox::TlogBuffer`); this is only the files: `NAME.tlog`,
//! then, past the size limit, `NAME-0001.tlog`, `NAME-0002.tlog`..., the oldest deleted beyond
//! the number kept, so a day-long soak stays within its disk budget.

use anyhow::{Context, Result};
use std::collections::VecDeque;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

pub struct Tlog {
    dir: PathBuf,
    name: String,
    max_bytes: u64,
    keep: usize,
    out: BufWriter<File>,
    written: u64,
    /// Files on disk, oldest first.
    files: VecDeque<PathBuf>,
    serial: u32,
}

impl Tlog {
    /// `max_bytes`: a file is closed once it holds this much (at a record boundary); `keep`:
    /// files kept.
    pub fn create(dir: &Path, name: &str, max_bytes: u64, keep: usize) -> Result<Self> {
        let path = dir.join(format!("{name}.tlog"));
        Ok(Self {
            out: open(&path)?,
            dir: dir.to_owned(),
            name: name.to_owned(),
            max_bytes,
            keep: keep.max(1),
            written: 0,
            files: VecDeque::from([path]),
            serial: 0,
        })
    }

    /// Appends already stamped records (whole records: a file never ends inside one).
    pub fn write(&mut self, records: &[u8]) -> Result<()> {
        if self.written >= self.max_bytes {
            self.rotate()?;
        }
        self.written += records.len() as u64;
        self.out
            .write_all(records)
            .context("cannot write the .tlog")
    }

    fn rotate(&mut self) -> Result<()> {
        self.flush()?;
        self.serial += 1;
        let path = self
            .dir
            .join(format!("{}-{:04}.tlog", self.name, self.serial));
        self.out = open(&path)?;
        self.written = 0;
        self.files.push_back(path);
        while self.files.len() > self.keep {
            if let Some(old) = self.files.pop_front() {
                std::fs::remove_file(&old)
                    .with_context(|| format!("cannot delete {}", old.display()))?;
            }
        }
        Ok(())
    }

    /// The files on disk, oldest first (names only).
    pub fn files(&self) -> Vec<String> {
        self.files
            .iter()
            .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
            .collect()
    }

    pub fn flush(&mut self) -> Result<()> {
        self.out.flush().context("cannot write the .tlog")
    }
}

fn open(path: &Path) -> Result<BufWriter<File>> {
    let f = File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    Ok(BufWriter::with_capacity(1 << 16, f))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotates_at_record_boundaries_and_keeps_the_newest() {
        let dir = std::env::temp_dir().join(format!("tlog-rotate-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut t = Tlog::create(&dir, "f", 100, 2).unwrap();
        for k in 0..10u8 {
            t.write(&[k; 60]).unwrap();
        }
        t.flush().unwrap();
        // 60 B records into 100 B files: two records per file, five files, two kept.
        assert_eq!(t.files(), vec!["f-0003.tlog", "f-0004.tlog"]);
        assert!(!dir.join("f.tlog").exists());
        let last = std::fs::read(dir.join("f-0004.tlog")).unwrap();
        assert_eq!(last, [[8u8; 60], [9u8; 60]].concat());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
