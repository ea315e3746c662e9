//! `tf.train.Example` as prost-derived message structs (no protoc, no build script), with typed
//! accessors that say which feature was missing or of the wrong kind.
//!
//! The messages mirror `tensorflow/core/example/{example,feature}.proto`:
//! `Example { Features features = 1 }`, `Features { map<string, Feature> feature = 1 }`,
//! `Feature { oneof kind { BytesList bytes_list = 1; FloatList float_list = 2; Int64List
//! int64_list = 3 } }`.

use std::collections::BTreeMap;

use prost::Message;

use crate::error::RecordFault;

/// `tf.train.BytesList`.
#[derive(Clone, PartialEq, Message)]
pub struct BytesList {
    /// The values.
    #[prost(bytes = "vec", repeated, tag = "1")]
    pub value: Vec<Vec<u8>>,
}

/// `tf.train.FloatList`.
#[derive(Clone, PartialEq, Message)]
pub struct FloatList {
    /// The values.
    #[prost(float, repeated, tag = "1")]
    pub value: Vec<f32>,
}

/// `tf.train.Int64List`.
#[derive(Clone, PartialEq, Message)]
pub struct Int64List {
    /// The values.
    #[prost(int64, repeated, tag = "1")]
    pub value: Vec<i64>,
}

/// The kinds a `tf.train.Feature` holds.
pub mod feature {
    /// `oneof kind`.
    #[derive(Clone, PartialEq, prost::Oneof)]
    pub enum Kind {
        /// Byte strings (text, encoded images).
        #[prost(message, tag = "1")]
        BytesList(super::BytesList),
        /// Floats.
        #[prost(message, tag = "2")]
        FloatList(super::FloatList),
        /// Integers (also bools).
        #[prost(message, tag = "3")]
        Int64List(super::Int64List),
    }
}

/// `tf.train.Feature`.
#[derive(Clone, PartialEq, Message)]
pub struct Feature {
    /// The values; `None` for an empty feature.
    #[prost(oneof = "feature::Kind", tags = "1, 2, 3")]
    pub kind: Option<feature::Kind>,
}

/// `tf.train.Features`.
#[derive(Clone, PartialEq, Message)]
pub struct Features {
    /// Feature name to values, sorted by name.
    #[prost(btree_map = "string, message", tag = "1")]
    pub feature: BTreeMap<String, Feature>,
}

/// `tf.train.Example`.
#[derive(Clone, PartialEq, Message)]
pub struct Example {
    /// The features.
    #[prost(message, optional, tag = "1")]
    pub features: Option<Features>,
}

impl Example {
    /// Decodes a serialised `tf.train.Example`.
    pub fn decode_bytes(data: &[u8]) -> Result<Self, RecordFault> {
        Example::decode(data).map_err(|e| RecordFault::Protobuf(e.to_string()))
    }

    /// Serialises the example (for writers and tests).
    #[must_use]
    pub fn to_bytes(&self) -> Vec<u8> {
        self.encode_to_vec()
    }

    /// All features, sorted by name (empty when the example has none).
    #[must_use]
    pub fn features(&self) -> Option<&BTreeMap<String, Feature>> {
        self.features.as_ref().map(|f| &f.feature)
    }

    fn get(&self, name: &str) -> Result<&Feature, RecordFault> {
        self.features()
            .and_then(|f| f.get(name))
            .ok_or_else(|| RecordFault::Feature(format!("`{name}` is missing")))
    }

    /// Whether the feature exists.
    #[must_use]
    pub fn has(&self, name: &str) -> bool {
        self.features().is_some_and(|f| f.contains_key(name))
    }

    /// The float values of `name` (an empty feature reads as no values).
    pub fn floats(&self, name: &str) -> Result<&[f32], RecordFault> {
        match &self.get(name)?.kind {
            Some(feature::Kind::FloatList(l)) => Ok(&l.value),
            None => Ok(&[]),
            Some(k) => Err(wrong_kind(name, "float_list", k)),
        }
    }

    /// The int64 values of `name`.
    pub fn ints(&self, name: &str) -> Result<&[i64], RecordFault> {
        match &self.get(name)?.kind {
            Some(feature::Kind::Int64List(l)) => Ok(&l.value),
            None => Ok(&[]),
            Some(k) => Err(wrong_kind(name, "int64_list", k)),
        }
    }

    /// The byte-string values of `name`.
    pub fn bytes(&self, name: &str) -> Result<&[Vec<u8>], RecordFault> {
        match &self.get(name)?.kind {
            Some(feature::Kind::BytesList(l)) => Ok(&l.value),
            None => Ok(&[]),
            Some(k) => Err(wrong_kind(name, "bytes_list", k)),
        }
    }

    /// The byte strings of `name` as UTF-8 text (invalid bytes replaced).
    pub fn texts(&self, name: &str) -> Result<Vec<String>, RecordFault> {
        Ok(self
            .bytes(name)?
            .iter()
            .map(|b| String::from_utf8_lossy(b).into_owned())
            .collect())
    }
}

fn wrong_kind(name: &str, expected: &str, got: &feature::Kind) -> RecordFault {
    let got = match got {
        feature::Kind::BytesList(_) => "bytes_list",
        feature::Kind::FloatList(_) => "float_list",
        feature::Kind::Int64List(_) => "int64_list",
    };
    RecordFault::Feature(format!("`{name}` is a {got}, expected a {expected}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_kind_errors() {
        let mut f = BTreeMap::new();
        f.insert(
            "a".to_string(),
            Feature {
                kind: Some(feature::Kind::FloatList(FloatList {
                    value: vec![1.0, -2.5],
                })),
            },
        );
        f.insert(
            "t".to_string(),
            Feature {
                kind: Some(feature::Kind::BytesList(BytesList {
                    value: vec![b"hi".to_vec()],
                })),
            },
        );
        let ex = Example {
            features: Some(Features { feature: f }),
        };
        let back = Example::decode_bytes(&ex.encode_to_vec()).unwrap();
        assert_eq!(back.floats("a").unwrap(), &[1.0, -2.5]);
        assert_eq!(back.texts("t").unwrap(), vec!["hi".to_string()]);
        let e = back.ints("a").unwrap_err().to_string();
        assert!(e.contains("`a` is a float_list"), "{e}");
        assert!(back
            .floats("zz")
            .unwrap_err()
            .to_string()
            .contains("`zz` is missing"));
        assert!(Example::decode_bytes(&[0xff, 0xff, 0xff]).is_err());
    }
}
