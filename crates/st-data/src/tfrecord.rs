//! TFRecord framing, read record by record.
//!
//! Each record is `u64` little-endian length, `u32` masked CRC-32C of those 8 bytes, the data,
//! `u32` masked CRC-32C of the data, with `mask(c) = ((c >> 15) | (c << 17)) + 0xa282ead8`.
//! [`TfRecordReader`] streams records from any [`Read`], verifying both CRCs, so a shard never
//! has to fit in memory.
//!
//! After a bad record the reader goes on where it can: past a data-CRC mismatch it continues
//! with the next record (the framing is intact); past a length-CRC mismatch it scans forward
//! byte by byte for the next header whose length CRC holds (a false match has odds of 2^-32)
//! and counts the records it finds from there on; a truncated record ends the file.
//!
//! ```
//! use st_data::tfrecord::{encode_record, TfRecordReader};
//! let mut bytes = encode_record(b"hello");
//! bytes.extend(encode_record(b"world"));
//! let recs: Vec<_> = TfRecordReader::new(&bytes[..], "mem").map(|r| r.unwrap().data).collect();
//! assert_eq!(recs, vec![b"hello".to_vec(), b"world".to_vec()]);
//! ```

use std::fs::File;
use std::io::{BufReader, ErrorKind, Read};
use std::path::{Path, PathBuf};

use crate::error::{DataError, RecordFault, Result};

const MASK_DELTA: u32 = 0xa282_ead8;

/// The masked CRC-32C that TFRecord stores.
#[must_use]
pub fn masked_crc(bytes: &[u8]) -> u32 {
    let c = crc32c::crc32c(bytes);
    c.rotate_right(15).wrapping_add(MASK_DELTA)
}

/// Frames `data` as one TFRecord record (for tests and writers).
#[must_use]
pub fn encode_record(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc(data).to_le_bytes());
    out
}

/// One record read from a shard.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Record {
    /// Index of the record in the shard (0-based; after a resync, counted from what was found).
    pub index: u64,
    /// Byte offset of its header in the shard.
    pub offset: u64,
    /// The record data (a serialised `tf.train.Example` for TFDS).
    pub data: Vec<u8>,
}

/// Streams the records of one TFRecord file; see the module doc for what happens after errors.
pub struct TfRecordReader<R> {
    inner: R,
    path: PathBuf,
    record: u64,
    offset: u64,
    /// Header bytes kept after a length-CRC failure, to resync from.
    resync: Option<[u8; 12]>,
    done: bool,
}

impl TfRecordReader<BufReader<File>> {
    /// Opens a TFRecord file.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let f = File::open(path).map_err(|e| DataError::io(path, e))?;
        Ok(Self::new(BufReader::with_capacity(1 << 20, f), path))
    }
}

/// Reads as many bytes as are there, up to `buf.len()`; returns how many.
fn read_full(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

fn header_ok(h: &[u8; 12]) -> bool {
    let stored = u32::from_le_bytes([h[8], h[9], h[10], h[11]]);
    masked_crc(&h[..8]) == stored
}

impl<R: Read> TfRecordReader<R> {
    /// Wraps a reader; `path` names the source in errors.
    pub fn new(inner: R, path: impl Into<PathBuf>) -> Self {
        Self {
            inner,
            path: path.into(),
            record: 0,
            offset: 0,
            resync: None,
            done: false,
        }
    }

    /// The file this reader reads.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn fault(&self, record: u64, offset: u64, fault: RecordFault) -> DataError {
        DataError::Record {
            path: self.path.clone(),
            record,
            offset,
            fault,
        }
    }

    /// Slides the kept header forward byte by byte until its length CRC holds; `None` at EOF.
    fn resync_header(&mut self, mut h: [u8; 12]) -> Result<Option<[u8; 12]>> {
        loop {
            h.copy_within(1.., 0);
            let mut b = [0u8; 1];
            let n = read_full(&mut self.inner, &mut b).map_err(|e| DataError::io(&self.path, e))?;
            if n == 0 {
                return Ok(None);
            }
            h[11] = b[0];
            self.offset += 1;
            if header_ok(&h) {
                return Ok(Some(h));
            }
        }
    }

    fn next_record(&mut self) -> Result<Option<Record>> {
        let index = self.record;
        let header = if let Some(h) = self.resync.take() {
            match self.resync_header(h)? {
                Some(h) => h,
                None => return Ok(None),
            }
        } else {
            let mut h = [0u8; 12];
            let n = read_full(&mut self.inner, &mut h).map_err(|e| DataError::io(&self.path, e))?;
            if n == 0 {
                return Ok(None);
            }
            if n < 12 {
                self.done = true;
                return Err(self.fault(index, self.offset, RecordFault::TruncatedHeader));
            }
            self.offset += 12;
            h
        };
        let start = self.offset - 12;
        self.record += 1;
        let stored = u32::from_le_bytes([header[8], header[9], header[10], header[11]]);
        let computed = masked_crc(&header[..8]);
        if stored != computed {
            self.resync = Some(header);
            return Err(self.fault(index, start, RecordFault::LengthCrc { stored, computed }));
        }
        let len = u64::from_le_bytes([
            header[0], header[1], header[2], header[3], header[4], header[5], header[6], header[7],
        ]);
        // Read in bounded pieces so a corrupt-but-CRC-valid huge length cannot allocate wildly.
        let mut data = Vec::with_capacity(usize::try_from(len.min(1 << 26)).unwrap_or(0));
        let got = (&mut self.inner)
            .take(len)
            .read_to_end(&mut data)
            .map_err(|e| DataError::io(&self.path, e))?;
        let mut crc = [0u8; 4];
        let n = read_full(&mut self.inner, &mut crc).map_err(|e| DataError::io(&self.path, e))?;
        self.offset += got as u64 + n as u64;
        if (got as u64) < len || n < 4 {
            self.done = true;
            return Err(self.fault(
                index,
                start,
                RecordFault::TruncatedData { expected: len + 4 },
            ));
        }
        let stored = u32::from_le_bytes(crc);
        let computed = masked_crc(&data);
        if stored != computed {
            return Err(self.fault(index, start, RecordFault::DataCrc { stored, computed }));
        }
        Ok(Some(Record {
            index,
            offset: start,
            data,
        }))
    }
}

impl<R: Read> Iterator for TfRecordReader<R> {
    type Item = Result<Record>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        match self.next_record() {
            Ok(Some(r)) => Some(Ok(r)),
            Ok(None) => {
                self.done = true;
                None
            }
            Err(e) => {
                if !e.is_record_fault() {
                    self.done = true;
                }
                Some(Err(e))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn three() -> Vec<u8> {
        let mut b = encode_record(b"first record");
        b.extend(encode_record(b"second"));
        b.extend(encode_record(b"third one"));
        b
    }

    fn faults(bytes: &[u8]) -> Vec<std::result::Result<Vec<u8>, String>> {
        TfRecordReader::new(bytes, "x.tfrecord")
            .map(|r| r.map(|r| r.data).map_err(|e| e.to_string()))
            .collect()
    }

    #[test]
    fn known_masked_crc() {
        // crc32c("123456789") = 0xe3069283 (RFC 3720 check value).
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        assert_eq!(
            masked_crc(b"123456789"),
            0xe306_9283_u32.rotate_right(15).wrapping_add(MASK_DELTA)
        );
    }

    #[test]
    fn data_crc_error_then_goes_on() {
        let mut b = three();
        b[12 + 2] ^= 0x40; // inside the data of record 0
        let r = faults(&b);
        assert_eq!(r.len(), 3);
        let e = r[0].clone().unwrap_err();
        assert!(
            e.contains("x.tfrecord") && e.contains("record 0") && e.contains("data CRC"),
            "{e}"
        );
        assert_eq!(r[1].clone().unwrap(), b"second");
        assert_eq!(r[2].clone().unwrap(), b"third one");
    }

    #[test]
    fn length_crc_error_resyncs() {
        let mut b = three();
        let second = encode_record(b"first record").len();
        b[second] ^= 0x01; // length byte of record 1
        let r = faults(&b);
        let e = r[1].clone().unwrap_err();
        assert!(e.contains("record 1") && e.contains("length CRC"), "{e}");
        assert_eq!(r.last().unwrap().clone().unwrap(), b"third one");
        assert_eq!(r.len(), 3);
    }

    #[test]
    fn truncation_named() {
        let b = three();
        let r = faults(&b[..b.len() - 3]);
        assert_eq!(r.len(), 3);
        let e = r[2].clone().unwrap_err();
        assert!(
            e.contains("record 2") && e.contains("truncated record data"),
            "{e}"
        );
        let r = faults(&b[..5]);
        assert!(r[0]
            .clone()
            .unwrap_err()
            .contains("truncated record header"));
        assert!(faults(&[]).is_empty());
    }
}
