//! The openpi wire format: msgpack maps whose numpy arrays travel as
//! `{b"__ndarray__": true, b"data": <bytes>, b"dtype": "<f4", b"shape": [..]}` (keys msgpack *bin*),
//! numpy scalars as `{b"__npgeneric__": true, b"data", b"dtype"}`.
//!
//! Observation keys this runtime reads (anything else is ignored):
//! - `observation/image`: uint8 `[H, W, 3]` RGB (required);
//! - `observation/depth`: float32/float64 `[H, W]` metres, aligned with the image (optional);
//! - `observation/intrinsics`: `[3, 3]` K or `[4]` `(fx, fy, cx, cy)` of the image (optional);
//! - `observation/state`: float vector (optional);
//! - `observation/privileged`: float64 `[28]`, our simulator's expert state, read only by the
//!   scripted policy (optional);
//! - `prompt`: the instruction string (required);
//! - `reset`: bool, `true` starts a new episode before this observation is used (optional).
//!
//! The reply: `actions` float32 `[horizon, 7]`, `server_timing: {infer_ms, prev_total_ms}`.

use std::borrow::Cow;

use rmpv::{Value, ValueRef};
use st_core::{DepthMap, Intrinsics, Rgb8Image};
use st_policy::{ActionChunk, PolicyMetadata, PolicyObservation};

use crate::error::{Result, ServeError};

fn perr(msg: impl Into<String>) -> ServeError {
    ServeError::Protocol(msg.into())
}

/// A numpy array as it travels: dtype string, shape and raw little-endian bytes (borrowed from
/// the frame when decoded, so a 640x480 image is copied once, into its [`Rgb8Image`]).
#[derive(Clone, Debug, PartialEq)]
pub struct NdArray<'a> {
    /// numpy dtype string (`"|u1"`, `"<f4"`, ...).
    pub dtype: String,
    /// Shape.
    pub shape: Vec<usize>,
    /// Raw bytes, C order.
    pub data: Cow<'a, [u8]>,
}

impl NdArray<'_> {
    /// A float32 array.
    #[must_use]
    pub fn from_f32(shape: Vec<usize>, values: &[f32]) -> Self {
        Self {
            dtype: "<f4".into(),
            shape,
            data: Cow::Owned(values.iter().flat_map(|v| v.to_le_bytes()).collect()),
        }
    }

    /// A float64 array.
    #[must_use]
    pub fn from_f64(shape: Vec<usize>, values: &[f64]) -> Self {
        Self {
            dtype: "<f8".into(),
            shape,
            data: Cow::Owned(values.iter().flat_map(|v| v.to_le_bytes()).collect()),
        }
    }

    /// The values of a float64 array (float32 is widened); other dtypes are an error.
    pub fn to_f64(&self, name: &str) -> Result<Vec<f64>> {
        match self.dtype.as_str() {
            "<f8" if self.data.len() == self.numel() * 8 => Ok(self
                .data
                .chunks_exact(8)
                .map(|b| f64::from_le_bytes(arr8(b)))
                .collect()),
            "<f4" => Ok(self.to_f32(name)?.into_iter().map(f64::from).collect()),
            d => Err(perr(format!(
                "{name}: expected float64 with {} values, got dtype {d} with {} bytes",
                self.numel(),
                self.data.len()
            ))),
        }
    }

    /// A uint8 array.
    #[must_use]
    pub fn from_u8(shape: Vec<usize>, data: Vec<u8>) -> Self {
        Self {
            dtype: "|u1".into(),
            shape,
            data: Cow::Owned(data),
        }
    }

    fn numel(&self) -> usize {
        self.shape.iter().product()
    }

    /// The values as `f32`, converting from any numeric dtype.
    pub fn to_f32(&self, name: &str) -> Result<Vec<f32>> {
        let n = self.numel();
        let width = match self.dtype.as_str() {
            "|u1" | "|i1" | "|b1" => 1,
            "<u2" | "<i2" | "<f2" => 2,
            "<f4" | "<i4" | "<u4" => 4,
            "<f8" | "<i8" | "<u8" => 8,
            d => return Err(perr(format!("{name}: unsupported dtype {d:?}"))),
        };
        if self.data.len() != n * width {
            return Err(perr(format!(
                "{name}: shape {:?} of {} needs {} bytes, got {}",
                self.shape,
                self.dtype,
                n * width,
                self.data.len()
            )));
        }
        let c = self.data.chunks_exact(width);
        #[allow(
            clippy::cast_precision_loss,
            reason = "numpy values become f32 on purpose"
        )]
        let v = match self.dtype.as_str() {
            "|u1" | "|b1" => self.data.iter().map(|&b| f32::from(b)).collect(),
            "|i1" => self.data.iter().map(|&b| f32::from(b as i8)).collect(),
            "<u2" => c
                .map(|b| f32::from(u16::from_le_bytes([b[0], b[1]])))
                .collect(),
            "<i2" => c
                .map(|b| f32::from(i16::from_le_bytes([b[0], b[1]])))
                .collect(),
            "<f2" => c
                .map(|b| f16_to_f32(u16::from_le_bytes([b[0], b[1]])))
                .collect(),
            "<f4" => c
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect(),
            "<i4" => c
                .map(|b| i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32)
                .collect(),
            "<u4" => c
                .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32)
                .collect(),
            "<f8" => c.map(|b| f64::from_le_bytes(arr8(b)) as f32).collect(),
            "<i8" => c.map(|b| i64::from_le_bytes(arr8(b)) as f32).collect(),
            _ => c.map(|b| u64::from_le_bytes(arr8(b)) as f32).collect(),
        };
        Ok(v)
    }

    fn to_value(&self) -> Value {
        Value::Map(vec![
            (bin("__ndarray__"), Value::Boolean(true)),
            (bin("data"), Value::Binary(self.data.to_vec())),
            (bin("dtype"), Value::String(self.dtype.clone().into())),
            (
                bin("shape"),
                Value::Array(self.shape.iter().map(|&d| Value::from(d as u64)).collect()),
            ),
        ])
    }

    /// Writes the array as numpy's msgpack map, the data copied once into `out`.
    fn write(&self, out: &mut Vec<u8>) {
        write_ndarray(out, &self.dtype, &self.shape, &self.data);
    }
}

impl<'a> NdArray<'a> {
    fn from_value(v: &ValueRef<'a>, name: &str) -> Result<Self> {
        let ValueRef::Map(entries) = v else {
            return Err(perr(format!("{name}: expected a numpy array, got {v}")));
        };
        if lookup(entries, "__ndarray__").is_none() {
            return Err(perr(format!(
                "{name}: expected a numpy array (__ndarray__ map)"
            )));
        }
        let data = match lookup(entries, "data") {
            Some(ValueRef::Binary(b)) => Cow::Borrowed(*b),
            _ => return Err(perr(format!("{name}: array without binary `data`"))),
        };
        let dtype = match lookup(entries, "dtype") {
            Some(ValueRef::String(s)) => s.as_str().unwrap_or_default().to_owned(),
            Some(ValueRef::Binary(b)) => String::from_utf8_lossy(b).into_owned(),
            _ => return Err(perr(format!("{name}: array without `dtype`"))),
        };
        let shape = match lookup(entries, "shape") {
            Some(ValueRef::Array(dims)) => dims
                .iter()
                .map(|d| {
                    d.as_u64()
                        .and_then(|d| usize::try_from(d).ok())
                        .ok_or_else(|| perr(format!("{name}: bad shape entry {d}")))
                })
                .collect::<Result<Vec<_>>>()?,
            _ => return Err(perr(format!("{name}: array without `shape`"))),
        };
        Ok(Self { dtype, shape, data })
    }
}

// Writing into a Vec cannot fail, so the results of the `rmp` writers below are ignored.
fn write_key(out: &mut Vec<u8>, key: &str) {
    let _ = rmp::encode::write_str(out, key);
}

fn write_ndarray(out: &mut Vec<u8>, dtype: &str, shape: &[usize], data: &[u8]) {
    let _ = rmp::encode::write_map_len(out, 4);
    let _ = rmp::encode::write_bin(out, b"__ndarray__");
    let _ = rmp::encode::write_bool(out, true);
    let _ = rmp::encode::write_bin(out, b"data");
    let _ = rmp::encode::write_bin(out, data);
    let _ = rmp::encode::write_bin(out, b"dtype");
    let _ = rmp::encode::write_str(out, dtype);
    let _ = rmp::encode::write_bin(out, b"shape");
    let _ = rmp::encode::write_array_len(out, shape.len() as u32);
    for &d in shape {
        let _ = rmp::encode::write_uint(out, d as u64);
    }
}

fn arr8(b: &[u8]) -> [u8; 8] {
    let mut a = [0; 8];
    a.copy_from_slice(b);
    a
}

fn f16_to_f32(h: u16) -> f32 {
    let sign = if h & 0x8000 == 0 { 1.0 } else { -1.0 };
    let exp = i32::from((h >> 10) & 0x1f);
    let frac = f32::from(h & 0x3ff);
    match exp {
        0 => sign * frac * 2f32.powi(-24),
        31 if frac == 0.0 => sign * f32::INFINITY,
        31 => f32::NAN,
        e => sign * (1.0 + frac / 1024.0) * 2f32.powi(e - 15),
    }
}

fn bin(s: &str) -> Value {
    Value::Binary(s.as_bytes().to_vec())
}

/// A map entry by key, whether the key travels as msgpack str or bin.
fn lookup<'v, 'a>(
    entries: &'v [(ValueRef<'a>, ValueRef<'a>)],
    key: &str,
) -> Option<&'v ValueRef<'a>> {
    entries.iter().find_map(|(k, v)| {
        let hit = match k {
            ValueRef::String(s) => s.as_str() == Some(key),
            ValueRef::Binary(b) => *b == key.as_bytes(),
            _ => false,
        };
        hit.then_some(v)
    })
}

/// A decoded request: the observation and whether it starts a new episode.
#[derive(Clone, Debug)]
pub struct Request {
    /// The observation.
    pub observation: PolicyObservation,
    /// `reset: true` was sent.
    pub reset: bool,
}

/// Decodes one request frame.
pub fn decode_request(bytes: &[u8]) -> Result<Request> {
    let v = rmpv::decode::read_value_ref(&mut &bytes[..])
        .map_err(|e| perr(format!("request is not valid msgpack: {e}")))?;
    let ValueRef::Map(entries) = &v else {
        return Err(perr("request must be a msgpack map of observation keys"));
    };
    let image_v = lookup(entries, "observation/image")
        .ok_or_else(|| perr("missing `observation/image` (uint8 [H, W, 3])"))?;
    let image = decode_image(NdArray::from_value(image_v, "observation/image")?)?;
    let prompt = match lookup(entries, "prompt") {
        Some(ValueRef::String(s)) => s
            .as_str()
            .ok_or_else(|| perr("`prompt` is not valid UTF-8"))?
            .to_owned(),
        Some(other) => return Err(perr(format!("`prompt` must be a string, got {other}"))),
        None => return Err(perr("missing `prompt` (the instruction string)")),
    };
    let depth = match lookup(entries, "observation/depth") {
        Some(d) => Some(decode_depth(
            &NdArray::from_value(d, "observation/depth")?,
            &image,
        )?),
        None => None,
    };
    let intrinsics = match lookup(entries, "observation/intrinsics") {
        Some(k) => Some(decode_intrinsics(&NdArray::from_value(
            k,
            "observation/intrinsics",
        )?)?),
        None => None,
    };
    let state = match lookup(entries, "observation/state") {
        Some(s) => Some(NdArray::from_value(s, "observation/state")?.to_f32("observation/state")?),
        None => None,
    };
    let privileged = match lookup(entries, "observation/privileged") {
        Some(s) => Some(
            NdArray::from_value(s, "observation/privileged")?.to_f64("observation/privileged")?,
        ),
        None => None,
    };
    let reset = match lookup(entries, "reset") {
        Some(ValueRef::Boolean(b)) => *b,
        Some(ValueRef::Nil) | None => false,
        Some(other) => return Err(perr(format!("`reset` must be a bool, got {other}"))),
    };
    Ok(Request {
        observation: PolicyObservation {
            image,
            depth,
            intrinsics,
            state,
            privileged,
            prompt,
        },
        reset,
    })
}

fn decode_image(a: NdArray<'_>) -> Result<Rgb8Image> {
    if a.dtype != "|u1" {
        return Err(perr(format!(
            "observation/image: expected dtype uint8 (|u1), got {}",
            a.dtype
        )));
    }
    match a.shape.as_slice() {
        [h, w, 3] if *h > 0 && *w > 0 => Rgb8Image::from_raw(*w, *h, a.data.into_owned())
            .map_err(|e| perr(format!("observation/image: {e}"))),
        s => Err(perr(format!(
            "observation/image: expected shape [H, W, 3], got {s:?}"
        ))),
    }
}

fn decode_depth(a: &NdArray<'_>, image: &Rgb8Image) -> Result<DepthMap> {
    let [h, w] = a.shape.as_slice() else {
        return Err(perr(format!(
            "observation/depth: expected shape [H, W], got {:?}",
            a.shape
        )));
    };
    if (*h, *w) != (image.height, image.width) {
        return Err(perr(format!(
            "observation/depth: shape [{h}, {w}] does not match the image [{}, {}]",
            image.height, image.width
        )));
    }
    if !a.dtype.starts_with("<f") {
        return Err(perr(format!(
            "observation/depth: expected float metres, got dtype {}",
            a.dtype
        )));
    }
    DepthMap::from_raw(*w, *h, a.to_f32("observation/depth")?)
        .map_err(|e| perr(format!("observation/depth: {e}")))
}

fn decode_intrinsics(a: &NdArray<'_>) -> Result<Intrinsics> {
    let v = a.to_f32("observation/intrinsics")?;
    match (a.shape.as_slice(), v.as_slice()) {
        ([3, 3], k) => Ok(Intrinsics::new(k[0], k[4], k[2], k[5])),
        ([4], k) => Ok(Intrinsics::new(k[0], k[1], k[2], k[3])),
        (s, _) => Err(perr(format!(
            "observation/intrinsics: expected [3, 3] or [4], got {s:?}"
        ))),
    }
}

/// Encodes the reply to one request.
#[must_use]
pub fn encode_reply(chunk: &ActionChunk, infer_ms: f64, prev_total_ms: Option<f64>) -> Vec<u8> {
    let flat: Vec<f32> = chunk.actions.iter().flatten().copied().collect();
    let actions = NdArray::from_f32(vec![chunk.actions.len(), 7], &flat);
    let mut timing = vec![(Value::from("infer_ms"), Value::F64(infer_ms))];
    if let Some(t) = prev_total_ms {
        timing.push((Value::from("prev_total_ms"), Value::F64(t)));
    }
    let v = Value::Map(vec![
        (Value::from("actions"), actions.to_value()),
        (Value::from("server_timing"), Value::Map(timing)),
    ]);
    to_bytes(&v)
}

/// Encodes the metadata frame sent on connect.
#[must_use]
pub fn encode_metadata(meta: &PolicyMetadata) -> Vec<u8> {
    let mut entries = vec![
        (Value::from("policy"), Value::from(meta.policy.as_str())),
        (
            Value::from("action_horizon"),
            Value::from(meta.action_horizon as u64),
        ),
        (
            Value::from("action_dim"),
            Value::from(meta.action_dim as u64),
        ),
        (Value::from("uses_depth"), Value::Boolean(meta.uses_depth)),
    ];
    if let Some([h, w]) = meta.image_size {
        entries.push((
            Value::from("image_size"),
            Value::Array(vec![Value::from(h as u64), Value::from(w as u64)]),
        ));
    }
    to_bytes(&Value::Map(entries))
}

/// Encodes a request (what a client sends).
#[must_use]
pub fn encode_request(obs: &PolicyObservation, reset: bool) -> Vec<u8> {
    let img = &obs.image;
    let mut arrays: Vec<(&str, NdArray<'_>)> = Vec::new();
    if let Some(d) = &obs.depth {
        arrays.push((
            "observation/depth",
            NdArray::from_f32(vec![d.height, d.width], &d.data),
        ));
    }
    if let Some(k) = &obs.intrinsics {
        arrays.push((
            "observation/intrinsics",
            NdArray::from_f32(vec![4], &[k.fx, k.fy, k.cx, k.cy]),
        ));
    }
    if let Some(s) = &obs.state {
        arrays.push(("observation/state", NdArray::from_f32(vec![s.len()], s)));
    }
    if let Some(p) = &obs.privileged {
        arrays.push((
            "observation/privileged",
            NdArray::from_f64(vec![p.len()], p),
        ));
    }
    let depth_bytes = obs.depth.as_ref().map_or(0, |d| d.data.len() * 4);
    let mut out = Vec::with_capacity(img.data.len() + depth_bytes + 512);
    let entries = 2 + arrays.len() + usize::from(reset);
    let _ = rmp::encode::write_map_len(&mut out, entries as u32);
    write_key(&mut out, "observation/image");
    write_ndarray(&mut out, "|u1", &[img.height, img.width, 3], &img.data);
    write_key(&mut out, "prompt");
    write_key(&mut out, &obs.prompt);
    for (key, a) in &arrays {
        write_key(&mut out, key);
        a.write(&mut out);
    }
    if reset {
        write_key(&mut out, "reset");
        let _ = rmp::encode::write_bool(&mut out, true);
    }
    out
}

/// Decodes a reply (what a client receives) into its action chunk.
pub fn decode_reply(bytes: &[u8]) -> Result<ActionChunk> {
    let v = rmpv::decode::read_value_ref(&mut &bytes[..])
        .map_err(|e| perr(format!("reply is not valid msgpack: {e}")))?;
    let ValueRef::Map(entries) = &v else {
        return Err(perr("reply must be a msgpack map"));
    };
    let a = NdArray::from_value(
        lookup(entries, "actions").ok_or_else(|| perr("reply without `actions`"))?,
        "actions",
    )?;
    let values = a.to_f32("actions")?;
    match a.shape.as_slice() {
        [_, 7] => Ok(ActionChunk {
            actions: values
                .chunks_exact(7)
                .map(|c| {
                    let mut x = [0.0; 7];
                    x.copy_from_slice(c);
                    x
                })
                .collect(),
        }),
        s => Err(perr(format!("actions: expected shape [H, 7], got {s:?}"))),
    }
}

/// Decodes the metadata frame into a JSON value (it is free-form).
pub fn decode_metadata(bytes: &[u8]) -> Result<serde_json::Value> {
    let v = rmpv::decode::read_value(&mut &bytes[..])
        .map_err(|e| perr(format!("metadata is not valid msgpack: {e}")))?;
    Ok(to_json(&v))
}

fn to_json(v: &Value) -> serde_json::Value {
    use serde_json::Value as J;
    match v {
        Value::Nil => J::Null,
        Value::Boolean(b) => J::Bool(*b),
        Value::Integer(i) => i
            .as_i64()
            .map(J::from)
            .or_else(|| i.as_u64().map(J::from))
            .unwrap_or(J::Null),
        Value::F32(f) => J::from(f64::from(*f)),
        Value::F64(f) => J::from(*f),
        Value::String(s) => J::from(s.as_str().unwrap_or_default()),
        Value::Binary(b) => J::from(String::from_utf8_lossy(b).into_owned()),
        Value::Array(a) => J::Array(a.iter().map(to_json).collect()),
        Value::Map(m) => J::Object(
            m.iter()
                .map(|(k, v)| {
                    let key = match k {
                        Value::String(s) => s.as_str().unwrap_or_default().to_owned(),
                        Value::Binary(b) => String::from_utf8_lossy(b).into_owned(),
                        other => other.to_string(),
                    };
                    (key, to_json(v))
                })
                .collect(),
        ),
        Value::Ext(_, _) => J::Null,
    }
}

fn to_bytes(v: &Value) -> Vec<u8> {
    let mut out = Vec::new();
    // Writing into a Vec cannot fail.
    let _ = rmpv::encode::write_value(&mut out, v);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs() -> PolicyObservation {
        let mut o = PolicyObservation::new(Rgb8Image::new(4, 3), "put the spoon on the towel");
        o.depth = Some(DepthMap::filled(4, 3, 0.75));
        o.state = Some(vec![1.0, 2.0]);
        o.privileged = Some(vec![0.1, -1e-300]);
        o.intrinsics = Some(Intrinsics::new(1.0, 2.0, 3.0, 4.0));
        o
    }

    #[test]
    fn request_round_trip() {
        let r = decode_request(&encode_request(&obs(), true)).unwrap();
        assert!(r.reset);
        assert_eq!(r.observation.prompt, "put the spoon on the towel");
        assert_eq!(r.observation.image.width, 4);
        assert_eq!(r.observation.depth.unwrap().get(3, 2), 0.75);
        assert_eq!(r.observation.state.unwrap(), vec![1.0, 2.0]);
        assert_eq!(r.observation.privileged.unwrap(), vec![0.1, -1e-300]);
        assert_eq!(r.observation.intrinsics.unwrap().cy, 4.0);
    }

    #[test]
    fn reply_round_trip() {
        let c = ActionChunk {
            actions: vec![[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]; 2],
        };
        assert_eq!(decode_reply(&encode_reply(&c, 1.0, Some(2.0))).unwrap(), c);
    }

    #[test]
    fn bad_requests_say_what_is_wrong() {
        assert!(decode_request(b"\xc1")
            .unwrap_err()
            .to_string()
            .contains("msgpack"));
        let no_image = to_bytes(&Value::Map(vec![(Value::from("prompt"), Value::from("x"))]));
        assert!(decode_request(&no_image)
            .unwrap_err()
            .to_string()
            .contains("observation/image"));
        let float_img = Value::Map(vec![
            (
                Value::from("observation/image"),
                NdArray::from_f32(vec![1, 1, 3], &[0.0; 3]).to_value(),
            ),
            (Value::from("prompt"), Value::from("x")),
        ]);
        let e = decode_request(&to_bytes(&float_img))
            .unwrap_err()
            .to_string();
        assert!(e.contains("uint8"), "{e}");
        let bad_shape = Value::Map(vec![
            (
                Value::from("observation/image"),
                NdArray::from_u8(vec![2, 2], vec![0; 4]).to_value(),
            ),
            (Value::from("prompt"), Value::from("x")),
        ]);
        let e = decode_request(&to_bytes(&bad_shape))
            .unwrap_err()
            .to_string();
        assert!(e.contains("[H, W, 3]"), "{e}");
        let short = Value::Map(vec![
            (
                Value::from("observation/image"),
                NdArray::from_u8(vec![2, 2, 3], vec![0; 5]).to_value(),
            ),
            (Value::from("prompt"), Value::from("x")),
        ]);
        assert!(decode_request(&to_bytes(&short)).is_err());
    }

    #[test]
    fn f16_values() {
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x0000), 0.0);
    }
}
