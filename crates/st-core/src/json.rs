//! JSON files, read into a type with errors that name the file and the key of a bad value, and
//! written atomically.

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::error::{CoreError, Result};

/// Reads the JSON file at `path` into `T`.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|source| CoreError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_json(path, &text)
}

/// Parses JSON `text` (read from `path`, which the errors name) into `T`; a value of the wrong
/// type is named by its dotted key path (`text_config.hidden_size`).
pub fn parse_json<T: DeserializeOwned>(path: &Path, text: &str) -> Result<T> {
    let de = &mut serde_json::Deserializer::from_str(text);
    serde_path_to_error::deserialize(de).map_err(|e| CoreError::Json {
        path: path.to_path_buf(),
        // serde_path_to_error names the root `.` and an unknown position `?`.
        key: match e.path().to_string() {
            k if k == "." || k == "?" => String::new(),
            k => k,
        },
        message: e.inner().to_string(),
    })
}

/// Writes `value` to `path` as pretty-printed JSON with a final newline, atomically (a reader
/// sees the old file or the new one, never a part).
pub fn write_json<T: Serialize + ?Sized>(path: &Path, value: &T) -> Result<()> {
    let mut bytes = serde_json::to_vec_pretty(value).map_err(|e| CoreError::Json {
        path: path.to_path_buf(),
        key: String::new(),
        message: e.to_string(),
    })?;
    bytes.push(b'\n');
    crate::io::write_atomic(path, &bytes)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests")]
    use super::*;

    #[derive(Debug, PartialEq, serde::Serialize, serde::Deserialize)]
    struct Inner {
        size: usize,
    }

    #[derive(Debug, PartialEq, serde::Serialize, serde::Deserialize)]
    struct Outer {
        name: String,
        inner: Inner,
    }

    #[test]
    fn round_trip_and_errors_name_file_and_key() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.json");
        let v = Outer {
            name: "x".into(),
            inner: Inner { size: 3 },
        };
        write_json(&p, &v).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.ends_with("}\n"), "{text:?}");
        assert_eq!(read_json::<Outer>(&p).unwrap(), v);

        let e = parse_json::<Outer>(&p, r#"{"name": "x", "inner": {"size": -1}}"#)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with(&format!("{}: key `inner.size`: ", p.display())),
            "{e}"
        );
        let e = parse_json::<Outer>(&p, "{").unwrap_err().to_string();
        assert!(e.starts_with(&format!("{}: EOF", p.display())), "{e}");
        let missing = dir.path().join("missing.json");
        let e = read_json::<Outer>(&missing).unwrap_err().to_string();
        assert!(e.starts_with(&missing.display().to_string()), "{e}");
    }
}
