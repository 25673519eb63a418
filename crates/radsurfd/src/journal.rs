//! The record journal: every record a robot holds (its own and its peers'), appended to a
//! checksummed log in its data directory and replayed on restart.
//!
//! Each entry is `len: u32 LE`, `check: [u8; 4]` (the first bytes of the SHA-256 of the
//! payload), then `payload` (a `radsurf-proto` encoded `SignedRecord`: the record with its
//! origin's signature, so that it can be passed on verifiable after a restart). Replay stops at the
//! first entry that is torn or fails its check and cuts the file there.

#[cfg(test)]
use radsurf_proto::WireRecord;
use radsurf_proto::{decode, encode, SignedRecord};
use sha2::{Digest, Sha256};
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// An open journal.
#[derive(Debug)]
pub struct Journal {
    /// Where it lives.
    path: PathBuf,
    /// Buffered appends, flushed at least every second by the daemon.
    out: BufWriter<File>,
}

fn check(payload: &[u8]) -> [u8; 4] {
    let h = Sha256::digest(payload);
    [h[0], h[1], h[2], h[3]]
}

/// The records of a journal's bytes, up to the first torn or corrupt entry, and where that
/// entry starts (the length of the good part).
fn parse(bytes: &[u8]) -> (Vec<SignedRecord>, usize) {
    let mut records = Vec::new();
    let mut at = 0usize;
    while at + 8 <= bytes.len() {
        let len = u32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes")) as usize;
        let end = at + 8 + len;
        if len == 0 || end > bytes.len() {
            break;
        }
        let payload = &bytes[at + 8..end];
        if check(payload) != bytes[at + 4..at + 8] {
            break;
        }
        match decode::<SignedRecord>(payload) {
            Ok(r) => records.push(r),
            Err(_) => break,
        }
        at = end;
    }
    (records, at)
}

/// The records of the journal in `dir`, read without changing the file (a torn tail is left
/// where it is), for tools that export a robot's records.
pub fn read_records(dir: &Path) -> anyhow::Result<Vec<SignedRecord>> {
    let path = dir.join("records.journal");
    let bytes =
        std::fs::read(&path).map_err(|e| anyhow::anyhow!("cannot read {}: {e}", path.display()))?;
    Ok(parse(&bytes).0)
}

impl Journal {
    /// Opens (creating) the journal in `dir` and returns it with the records it holds. A torn
    /// or corrupt tail is cut off and reported as the number of bytes dropped.
    pub fn open(dir: &Path) -> anyhow::Result<(Self, Vec<SignedRecord>, u64)> {
        std::fs::create_dir_all(dir)?;
        let path = dir.join("records.journal");
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)?;
        let mut bytes = Vec::new();
        file.read_to_end(&mut bytes)?;
        let (records, at) = parse(&bytes);
        let dropped = (bytes.len() - at) as u64;
        if dropped > 0 {
            file.set_len(at as u64)?;
        }
        file.seek(SeekFrom::End(0))?;
        Ok((
            Self {
                path,
                out: BufWriter::new(file),
            },
            records,
            dropped,
        ))
    }

    /// Appends records (buffered).
    pub fn append(&mut self, records: &[SignedRecord]) -> std::io::Result<()> {
        for r in records {
            let payload = encode(r);
            self.out.write_all(&(payload.len() as u32).to_le_bytes())?;
            self.out.write_all(&check(&payload))?;
            self.out.write_all(&payload)?;
        }
        Ok(())
    }

    /// Flushes to the operating system and to disk.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()?;
        self.out.get_ref().sync_data()
    }

    /// The journal's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(seq: u64) -> SignedRecord {
        SignedRecord {
            sig: radsurf_proto::trust::Sig([seq as u8; 64]),
            record: rec_plain(seq),
        }
    }

    fn rec_plain(seq: u64) -> WireRecord {
        WireRecord {
            origin: 1,
            seq,
            t0: seq as f64,
            t1: seq as f64 + 1.0,
            p0: [0.0, 0.0],
            p1: [1.0, 0.0],
            counts: 3,
            chi: 1.0,
            standoff_m: 0.5,
            background_cps: 2.0,
        }
    }

    #[test]
    fn replays_what_was_written_and_cuts_a_torn_tail() {
        let dir = std::env::temp_dir().join(format!("radsurfd-journal-{}", std::process::id()));
        std::fs::remove_dir_all(&dir).ok();
        {
            let (mut j, rs, dropped) = Journal::open(&dir).unwrap();
            assert!(rs.is_empty() && dropped == 0);
            j.append(&[rec(0), rec(1), rec(2)]).unwrap();
            j.flush().unwrap();
        }
        // Tear the last entry and add garbage.
        let path = dir.join("records.journal");
        let mut bytes = std::fs::read(&path).unwrap();
        let full = bytes.len();
        bytes.truncate(full - 5);
        std::fs::write(&path, &bytes).unwrap();
        // A reader sees what precedes the tear and leaves the file as it is.
        assert_eq!(read_records(&dir).unwrap(), vec![rec(0), rec(1)]);
        assert_eq!(std::fs::read(&path).unwrap(), bytes);
        let (mut j, rs, dropped) = Journal::open(&dir).unwrap();
        assert_eq!(rs, vec![rec(0), rec(1)]);
        assert!(dropped > 0);
        j.append(&[rec(3)]).unwrap();
        j.flush().unwrap();
        drop(j);
        let (_, rs, dropped) = Journal::open(&dir).unwrap();
        assert_eq!(rs, vec![rec(0), rec(1), rec(3)]);
        assert_eq!(dropped, 0);
        // A flipped bit in the middle stops the replay there, not with a panic.
        let mut bytes = std::fs::read(&path).unwrap();
        bytes[20] ^= 0xff;
        std::fs::write(&path, &bytes).unwrap();
        let (_, rs, _) = Journal::open(&dir).unwrap();
        assert!(rs.is_empty());
        std::fs::remove_dir_all(&dir).ok();
    }
}
