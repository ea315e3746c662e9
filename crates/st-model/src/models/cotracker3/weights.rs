//! The checkpoint layout of CoTracker3 (every `state_dict` name and shape, as upstream), the
//! conversion of the upstream `.pth`, loading a converted safetensors file with errors that name
//! the tensor, and the deterministic
//! formula weights of the parity fixture (`shared/data/cotracker3_parity/README.md`).

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use candle_core::{DType, Device, Tensor};

use super::CoTrackerConfig;
use crate::error::{ModelError, Result};

/// Every tensor of the upstream `state_dict` (parameters and the `time_emb` buffer) with its shape.
#[must_use]
pub fn tensor_shapes(cfg: &CoTrackerConfig) -> BTreeMap<String, Vec<usize>> {
    let mut m = BTreeMap::new();
    m.insert("time_emb".into(), vec![1, cfg.window_len, cfg.input_dim()]);
    let l = cfg.latent_dim;
    let half = l / 2;
    conv(&mut m, "fnet.conv1", half, 3, 7);
    let dims = [(half, 1), (l / 4 * 3, 2), (l, 2), (l, 2)];
    let mut cin = half;
    for (k, (dim, stride)) in dims.iter().enumerate() {
        for b in 0..2 {
            let p = format!("fnet.layer{}.{b}", k + 1);
            let bin = if b == 0 { cin } else { *dim };
            conv(&mut m, &format!("{p}.conv1"), *dim, bin, 3);
            conv(&mut m, &format!("{p}.conv2"), *dim, *dim, 3);
            if b == 0 && *stride != 1 {
                conv(&mut m, &format!("{p}.downsample.0"), *dim, bin, 1);
            }
        }
        cin = *dim;
    }
    conv(&mut m, "fnet.conv2", 2 * l, half + l / 4 * 3 + 2 * l, 3);
    conv(&mut m, "fnet.conv3", l, 2 * l, 1);
    let d = cfg.hidden_size;
    let hid = d * cfg.mlp_ratio;
    let r = 2 * cfg.corr_radius + 1;
    lin(&mut m, "corr_mlp.fc1", 384, r * r * r * r);
    lin(&mut m, "corr_mlp.fc2", 256, 384);
    let u = "updateformer";
    lin(&mut m, &format!("{u}.input_transform"), d, cfg.input_dim());
    lin(&mut m, &format!("{u}.flow_head"), 2, d);
    lin(&mut m, &format!("{u}.vis_conf_head"), 2, d);
    let blocks = [
        ("time_blocks", cfg.time_depth, "attn", false),
        ("space_virtual_blocks", cfg.space_depth, "attn", false),
        (
            "space_point2virtual_blocks",
            cfg.space_depth,
            "cross_attn",
            true,
        ),
        (
            "space_virtual2point_blocks",
            cfg.space_depth,
            "cross_attn",
            true,
        ),
    ];
    for (name, depth, attn, cross) in blocks {
        for i in 0..depth {
            let p = format!("{u}.{name}.{i}");
            lin(&mut m, &format!("{p}.{attn}.to_q"), d, d);
            lin(&mut m, &format!("{p}.{attn}.to_kv"), 2 * d, d);
            lin(&mut m, &format!("{p}.{attn}.to_out"), d, d);
            lin(&mut m, &format!("{p}.mlp.fc1"), hid, d);
            lin(&mut m, &format!("{p}.mlp.fc2"), d, hid);
            if cross {
                m.insert(format!("{p}.norm_context.weight"), vec![d]);
                m.insert(format!("{p}.norm_context.bias"), vec![d]);
            }
        }
    }
    m.insert(
        format!("{u}.virual_tracks"),
        vec![1, cfg.num_virtual_tracks, 1, d],
    );
    m
}

fn conv(m: &mut BTreeMap<String, Vec<usize>>, name: &str, cout: usize, cin: usize, k: usize) {
    m.insert(format!("{name}.weight"), vec![cout, cin, k, k]);
    m.insert(format!("{name}.bias"), vec![cout]);
}

fn lin(m: &mut BTreeMap<String, Vec<usize>>, name: &str, out: usize, inp: usize) {
    m.insert(format!("{name}.weight"), vec![out, inp]);
    m.insert(format!("{name}.bias"), vec![out]);
}

/// Reads a converted checkpoint (safetensors with the upstream names) and checks every tensor
/// of [`tensor_shapes`]: a missing or misshaped tensor is an error naming it. Returns the
/// tensors as f32 on `dev`.
pub fn load_weights(
    path: &Path,
    cfg: &CoTrackerConfig,
    dev: &Device,
) -> Result<HashMap<String, Tensor>> {
    let raw = crate::checkpoint::read_tensors(path, dev)?;
    check_weights(path, cfg, raw)
}

/// Checks named tensors against [`tensor_shapes`] (see [`load_weights`]); `path` is only named in errors.
pub fn check_weights(
    path: &Path,
    cfg: &CoTrackerConfig,
    mut raw: HashMap<String, Tensor>,
) -> Result<HashMap<String, Tensor>> {
    let err = |message: String| ModelError::Checkpoint {
        dir: path.to_path_buf(),
        message,
    };
    let mut out = HashMap::new();
    for (name, shape) in tensor_shapes(cfg) {
        let t = raw.remove(&name).ok_or_else(|| {
            err(format!(
                "tensor `{name}` is missing (expected shape {shape:?})"
            ))
        })?;
        if t.dims() != shape.as_slice() {
            return Err(err(format!(
                "tensor `{name}` has shape {:?}, expected {shape:?}",
                t.dims()
            )));
        }
        if !t.dtype().is_float() {
            return Err(err(format!(
                "tensor `{name}` has dtype {:?}, expected a float type",
                t.dtype()
            )));
        }
        out.insert(name, t.to_dtype(DType::F32)?);
    }
    Ok(out)
}

/// Converts an upstream CoTracker3 PyTorch checkpoint (`scaled_offline.pth`: the zip that
/// `torch.save` writes, holding the `state_dict` itself or under `"model"`, names optionally
/// prefixed `module.` as DataParallel saves them) into a safetensors file with the upstream
/// names in f32, after checking every tensor against [`tensor_shapes`] (extra entries are left
/// out). Read with candle's pickle reader: no Python. Returns the number of tensors written.
///
/// # Errors
/// [`ModelError::Checkpoint`] naming the input and what is wrong (not a PyTorch zip, no tensors,
/// a missing or misshaped tensor); write errors naming the output.
pub fn convert_pth(input: &Path, output: &Path, cfg: &CoTrackerConfig) -> Result<usize> {
    let err = |message: String| ModelError::Checkpoint {
        dir: input.to_path_buf(),
        message,
    };
    let read = |key: Option<&str>| {
        candle_core::pickle::read_all_with_key(input, key).map_err(|e| {
            err(format!(
                "not a PyTorch checkpoint (the zip torch.save writes) with a state_dict: {e}"
            ))
        })
    };
    let mut tensors = read(None)?;
    if tensors.is_empty() {
        tensors = read(Some("model"))?;
    }
    if tensors.is_empty() {
        return Err(err(
            "no tensors: expected a state_dict, or a dict holding one under \"model\"".into(),
        ));
    }
    let raw: HashMap<String, Tensor> = tensors
        .into_iter()
        .map(|(k, v)| match k.strip_prefix("module.") {
            Some(rest) => (rest.to_string(), v),
            None => (k, v),
        })
        .collect();
    let checked: BTreeMap<String, Tensor> = check_weights(input, cfg, raw)?.into_iter().collect();
    crate::checkpoint::write_tensors(output, &checked)?;
    Ok(checked.len())
}

/// FNV-1a 64-bit hash of `bytes`.
#[must_use]
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// `splitmix64(z)` (one step of the standard generator, state `z`).
#[must_use]
pub fn splitmix64(z: u64) -> u64 {
    let mut z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The fixture's deterministic value of every element of tensor `name` with `shape`.
#[must_use]
pub fn formula_values(name: &str, shape: &[usize]) -> Vec<f32> {
    let h = fnv1a64(name.as_bytes());
    let numel: usize = shape.iter().product();
    let fan_in = if shape.len() >= 2 {
        numel / shape[0]
    } else {
        1
    };
    let inv_sqrt = 1.0 / (fan_in as f64).sqrt();
    (0..numel)
        .map(|i| {
            let z = splitmix64(h.wrapping_add(i as u64));
            let u = (z >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0);
            let v = 2.0 * u - 1.0;
            let w = if shape.len() >= 2 {
                v * inv_sqrt
            } else if shape.len() == 1 && name.ends_with("weight") {
                1.0 + 0.1 * v
            } else {
                0.1 * v
            };
            w as f32
        })
        .collect()
}

/// The fixture's formula weights for every tensor of `cfg` (for tests and benchmarks when the
/// real checkpoint is absent).
pub fn formula_weights(cfg: &CoTrackerConfig, dev: &Device) -> Result<HashMap<String, Tensor>> {
    tensor_shapes(cfg)
        .into_iter()
        .map(|(name, shape)| {
            let t = Tensor::from_vec(formula_values(&name, &shape), shape, dev)?;
            Ok((name, t))
        })
        .collect()
}
