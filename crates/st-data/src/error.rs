//! The error type of `st-data`: every variant names the file (and record or episode) it is about.

use std::path::PathBuf;

/// What failed while reading one TFRecord record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RecordFault {
    /// The file ended inside the 12-byte record header.
    TruncatedHeader,
    /// The masked CRC-32C of the length bytes did not match.
    LengthCrc {
        /// CRC stored in the file.
        stored: u32,
        /// CRC computed over the length bytes.
        computed: u32,
    },
    /// The file ended inside the record data or its CRC.
    TruncatedData {
        /// Bytes the header promised (data plus 4 CRC bytes).
        expected: u64,
    },
    /// The masked CRC-32C of the data did not match.
    DataCrc {
        /// CRC stored in the file.
        stored: u32,
        /// CRC computed over the data.
        computed: u32,
    },
    /// The data is not a valid `tf.train.Example`.
    Protobuf(String),
    /// The record decoded but lacks a feature or has one of the wrong kind or size.
    Feature(String),
    /// An image in the record is not a decodable JPEG/PNG.
    Jpeg(String),
}

impl std::fmt::Display for RecordFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RecordFault::TruncatedHeader => write!(f, "truncated record header (file ends early)"),
            RecordFault::LengthCrc { stored, computed } => write!(
                f,
                "length CRC mismatch (stored {stored:#010x}, computed {computed:#010x})"
            ),
            RecordFault::TruncatedData { expected } => write!(
                f,
                "truncated record data (file ends before the {expected} bytes the header promises)"
            ),
            RecordFault::DataCrc { stored, computed } => write!(
                f,
                "data CRC mismatch (stored {stored:#010x}, computed {computed:#010x})"
            ),
            RecordFault::Protobuf(m) => write!(f, "protobuf: not a tf.train.Example: {m}"),
            RecordFault::Feature(m) => write!(f, "feature: {m}"),
            RecordFault::Jpeg(m) => write!(f, "JPEG: {m}"),
        }
    }
}

/// What went wrong in `st-data`.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// A file or folder could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// One TFRecord record is bad.
    #[error("{path}: record {record} (byte offset {offset}): {fault}")]
    Record {
        /// The shard file.
        path: PathBuf,
        /// Index of the record within the shard (0-based).
        record: u64,
        /// Byte offset of the record header in the shard.
        offset: u64,
        /// What failed.
        fault: RecordFault,
    },
    /// A JSON file (metadata, episode, index, statistics) is missing a field or malformed.
    #[error("{path}: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        message: String,
    },
    /// A dataset folder holds no shards of the requested split, or is otherwise unusable.
    #[error("{path}: {message}")]
    Dataset {
        /// The folder or file.
        path: PathBuf,
        /// What was wrong.
        message: String,
    },
    /// An argument or value was outside what is allowed.
    #[error("{0}")]
    Invalid(String),
    /// An error from `st-core` (image files, buffer sizes).
    #[error(transparent)]
    Core(#[from] st_core::CoreError),
}

impl DataError {
    /// An [`DataError::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        DataError::Io {
            path: path.into(),
            source,
        }
    }

    /// A [`DataError::Json`] for `path`.
    pub fn json(path: impl Into<PathBuf>, message: impl std::fmt::Display) -> Self {
        DataError::Json {
            path: path.into(),
            message: message.to_string(),
        }
    }

    /// Whether the error is about one bad record (so `--skip-corrupt` may go on past it).
    #[must_use]
    pub fn is_record_fault(&self) -> bool {
        matches!(self, DataError::Record { .. })
    }
}

/// Result alias of `st-data`.
pub type Result<T, E = DataError> = std::result::Result<T, E>;
