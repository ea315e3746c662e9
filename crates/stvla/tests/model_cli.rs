//! `stvla model info|init|forward|act` end to end on a random tiny checkpoint, and on the
//! upstream SpatialVLA checkpoint in `shared/data/spatialvla_tiny`.

#![allow(
    clippy::unwrap_used,
    reason = "integration-test helpers panic on failure"
)]

mod common;

use common::{p, stvla};

use std::collections::BTreeMap;
use std::path::Path;

use st_model::candle_core::{DType, Device, Tensor};
use st_model::checkpoint::{read_tensors, write_tensors};

fn init(dir: &Path) {
    let (ok, _, err) = stvla(&[
        "model",
        "init",
        "--preset",
        "tiny",
        "--out",
        p(dir),
        "--seed",
        "3",
    ]);
    assert!(ok, "{err}");
}

#[test]
fn init_then_info_forward_act() {
    let tmp = tempfile::tempdir().unwrap();
    let ck = tmp.path().join("ckpt");
    init(&ck);
    // The config in HF's types: an integer scalar, the untied head said at both levels.
    let cfg: serde_json::Value =
        serde_json::from_slice(&std::fs::read(ck.join("config.json")).unwrap()).unwrap();
    let text = &cfg["text_config"];
    assert!(text["query_pre_attn_scalar"].is_u64(), "{text}");
    assert_eq!(
        (&cfg["tie_word_embeddings"], &text["tie_word_embeddings"]),
        (&text["tie_word_embeddings"], &false.into()),
        "{cfg}"
    );
    let (ok, out, err) = stvla(&["model", "info", p(&ck)]);
    assert!(ok, "{err}");
    assert!(
        out.contains("spatial_embed_tokens") && out.contains("parameters:"),
        "{out}"
    );
    assert!(
        out.contains("vision_zoe_model (ZoeDepth)              no"),
        "{out}"
    );

    // forward: 16 image tokens + bos + 3 text ids.
    let dev = Device::Cpu;
    let mut ids = vec![299i64; 16];
    ids.extend([2, 17, 42, 108]);
    let mut m = BTreeMap::new();
    m.insert(
        "input_ids".to_string(),
        Tensor::from_vec(ids, (1, 20), &dev).unwrap(),
    );
    m.insert(
        "pixel_values".to_string(),
        Tensor::rand(0f32, 1.0, (1, 3, 56, 56), &dev).unwrap(),
    );
    m.insert(
        "depth".to_string(),
        (Tensor::ones((1, 56, 56), DType::F32, &dev).unwrap() * 1.5).unwrap(),
    );
    let k = [[54.56f32, 0.0, 27.96], [0.0, 72.75, 27.95], [0.0, 0.0, 1.0]];
    m.insert(
        "intrinsics".to_string(),
        Tensor::from_vec(
            k.iter().flatten().copied().collect::<Vec<_>>(),
            (1, 3, 3),
            &dev,
        )
        .unwrap(),
    );
    let inp = tmp.path().join("in.safetensors");
    write_tensors(&inp, &m).unwrap();
    let outp = tmp.path().join("out.safetensors");
    let (ok, _, err) = stvla(&[
        "model",
        "forward",
        p(&ck),
        "--inputs",
        p(&inp),
        "--out",
        p(&outp),
    ]);
    assert!(ok, "{err}");
    let o = read_tensors(&outp, &dev).unwrap();
    assert_eq!(o["logits"].dims(), &[1, 20, 8494]);
    assert_eq!(o["image_features"].dims(), &[1, 16, 64]);

    // More positions than the model has: refused before the forward pass.
    let mut long = m.clone();
    let mut ids = vec![299i64; 16];
    ids.extend(std::iter::repeat_n(17i64, 9000));
    long.insert(
        "input_ids".to_string(),
        Tensor::from_vec(ids, (1, 9016), &dev).unwrap(),
    );
    let long_in = tmp.path().join("long.safetensors");
    write_tensors(&long_in, &long).unwrap();
    let (ok, _, err) = stvla(&[
        "model",
        "forward",
        p(&ck),
        "--inputs",
        p(&long_in),
        "--out",
        p(&outp),
    ]);
    assert!(!ok && err.contains("max_position_embeddings"), "{err}");

    // Missing depth for a SpatialVLA checkpoint: a clear error naming the input.
    m.remove("depth");
    write_tensors(&inp, &m).unwrap();
    let (ok, _, err) = stvla(&[
        "model",
        "forward",
        p(&ck),
        "--inputs",
        p(&inp),
        "--out",
        p(&outp),
    ]);
    assert!(!ok);
    assert!(err.contains("input `depth`"), "{err}");

    // act on a PNG pair.
    let mut rgb = st_core::Rgb8Image::new(64, 48);
    rgb.set_pixel(3, 4, [200, 10, 10]);
    let depth = st_core::DepthMap::filled(64, 48, 1.2);
    let ip = tmp.path().join("rgb.png");
    let dp = tmp.path().join("depth.png");
    st_core::io::save_rgb_png(&ip, &rgb).unwrap();
    st_core::io::save_depth_mm(&dp, &depth).unwrap();
    let args = [
        "model",
        "act",
        p(&ck),
        "--image",
        p(&ip),
        "--depth",
        p(&dp),
        "--instruction",
        "put the spoon on the towel",
        "--text-ids",
        "17,42,108",
        "--json",
    ];
    let (ok, out, err) = stvla(&args);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["token_ids"].as_array().unwrap().len(), 12);
    assert_eq!(v["actions"].as_array().unwrap().len(), 4);
    assert_eq!(v["actions"][0].as_array().unwrap().len(), 7);
    let (ok2, out2, _) = stvla(&args);
    assert!(ok2);
    assert_eq!(out, out2, "deterministic");
    // `init` wrote a byte-level tokenizer.json, so the instruction itself is enough.
    let (ok, _, err) = stvla(&[
        "model",
        "act",
        p(&ck),
        "--image",
        p(&ip),
        "--depth",
        p(&dp),
        "--instruction",
        "put carrot on plate",
    ]);
    assert!(ok, "{err}");
    // Prompts past the limits are refused with clear errors, not an abort: an instruction of
    // 20k characters (the prompt-token limit), 20k text ids (the model's 8,192 positions),
    // and a depth map that does not match the image.
    let long = "put the spoon on the towel ".repeat(800);
    let base = ["model", "act", p(&ck), "--image", p(&ip), "--depth", p(&dp)];
    let (ok, _, err) = stvla(&[&base[..], &["--instruction", &long]].concat());
    assert!(
        !ok && err.contains("prompt") && err.contains("--max-prompt-tokens"),
        "{err}"
    );
    let many = vec!["17"; 20_000].join(",");
    let (ok, _, err) = stvla(&[&base[..], &["--instruction", "x", "--text-ids", &many]].concat());
    assert!(!ok && err.contains("max_position_embeddings"), "{err}");
    let small_depth = tmp.path().join("depth_small.png");
    st_core::io::save_depth_mm(&small_depth, &st_core::DepthMap::filled(16, 16, 1.0)).unwrap();
    let (ok, _, err) = stvla(&[
        "model",
        "act",
        p(&ck),
        "--image",
        p(&ip),
        "--depth",
        p(&small_depth),
        "--instruction",
        "put carrot on plate",
    ]);
    assert!(
        !ok && err.contains("depth") && err.contains("16x16") && err.contains("64x48"),
        "{err}"
    );
    // Without a tokenizer.json and without --text-ids: a clear error.
    std::fs::remove_file(ck.join("tokenizer.json")).unwrap();
    let (ok, _, err) = stvla(&[
        "model",
        "act",
        p(&ck),
        "--image",
        p(&ip),
        "--depth",
        p(&dp),
        "--instruction",
        "x",
    ]);
    assert!(!ok && err.contains("tokenizer.json"), "{err}");
}

#[test]
fn forward_on_upstream_checkpoint_matches_reference() {
    let Some(dir) = st_testutil::shared_data("spatialvla_tiny") else {
        return;
    };
    let dev = Device::Cpu;
    let inp = read_tensors(&dir.join("inputs.safetensors"), &dev).unwrap();
    let mut m = BTreeMap::new();
    for (from, to) in [
        ("input_ids", "input_ids"),
        ("pixel_values", "pixel_values"),
        ("given_depth", "depth"),
        ("intrinsic", "intrinsics"),
        ("attention_mask", "attention_mask"),
    ] {
        m.insert(to.to_string(), inp[from].clone());
    }
    let tmp = tempfile::tempdir().unwrap();
    let ip = tmp.path().join("in.safetensors");
    let op = tmp.path().join("out.safetensors");
    write_tensors(&ip, &m).unwrap();
    let (ok, _, err) = stvla(&[
        "model",
        "forward",
        p(&dir.join("ckpt")),
        "--inputs",
        p(&ip),
        "--out",
        p(&op),
    ]);
    assert!(ok, "{err}");
    let o = read_tensors(&op, &dev).unwrap();
    let want = read_tensors(&dir.join("outputs.safetensors"), &dev).unwrap();
    for (ours, theirs) in [
        ("logits", "logits_given_depth"),
        ("image_features", "image_features_given"),
        ("siglip_last_hidden_state", "siglip_last_hidden_state"),
        ("ego3d_pos_embed", "ego3d_pos_embed_given"),
    ] {
        let d = common::max_abs(&o[ours], &want[theirs]);
        assert!(d <= 1e-4, "{ours}: {d}");
    }
    let (ok, out, err) = stvla(&["model", "info", p(&dir.join("ckpt"))]);
    assert!(ok, "{err}");
    assert!(out.contains("2242503"), "{out}");
}

#[test]
fn bad_checkpoint_reports_tensor() {
    let tmp = tempfile::tempdir().unwrap();
    let ck = tmp.path().join("ckpt");
    init(&ck);
    let f = ck.join("model.safetensors");
    let bytes = std::fs::read(&f).unwrap();
    std::fs::write(&f, &bytes[..bytes.len() / 2]).unwrap();
    let (ok, _, err) = stvla(&["model", "info", p(&ck)]);
    assert!(!ok);
    assert!(
        err.starts_with("stvla: ") && err.contains("model.safetensors"),
        "{err}"
    );
}

#[test]
fn hub_ids_resolve_in_the_local_cache() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("hub");
    let snap = cache.join("models--org--tiny/snapshots/0123abcd");
    init(&snap);
    std::fs::create_dir_all(cache.join("models--org--tiny/refs")).unwrap();
    std::fs::write(cache.join("models--org--tiny/refs/main"), "0123abcd").unwrap();
    let run = |args: &[&str]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_stvla"))
            .args(args)
            .env("HF_HUB_CACHE", &cache)
            .output()
            .unwrap();
        (
            o.status.success(),
            String::from_utf8_lossy(&o.stdout).into_owned(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    for id in ["org/tiny", "org/tiny@main", "org/tiny@0123abcd"] {
        let (ok, out, err) = run(&["model", "info", id]);
        assert!(ok && out.contains("parameters:"), "{id}: {err}");
    }
    let (ok, _, err) = run(&["model", "info", "org/absent"]);
    assert!(
        !ok && err.contains("models--org--absent") && err.contains("huggingface-cli"),
        "{err}"
    );
    let (ok, _, err) = run(&[
        "eval",
        "--policy",
        "org/tiny@v9",
        "--episodes",
        "0",
        "--out",
        "x",
    ]);
    assert!(!ok && err.contains("refs/v9"), "{err}");
}

/// `--device` and `--dtype` on `model act`: the CPU build names the fix for a GPU request, bf16
/// is refused on the CPU, f16 runs the whole path (ZoeDepth, SigLIP, Ego3D, Gemma2) in half
/// precision, and `--repeat` times the step.
#[test]
fn devices_and_precisions() {
    let (ok, out, _) = stvla(&["--version"]);
    assert!(ok && out.contains("devices: cpu"), "{out}");
    let tmp = tempfile::tempdir().unwrap();
    let ck = tmp.path().join("ck");
    let (ok, _, err) = stvla(&["model", "init", "--preset", "tiny-zoe", "--out", p(&ck)]);
    assert!(ok, "{err}");
    let (ok, out, err) = stvla(&["model", "info", p(&ck)]);
    assert!(ok && out.contains("runs on: cpu"), "{out}{err}");
    let mut rgb = st_core::Rgb8Image::new(64, 48);
    for (i, px) in rgb.data.chunks_mut(3).enumerate() {
        px.copy_from_slice(&[(i * 7 % 251) as u8, (i * 13 % 241) as u8, (i % 199) as u8]);
    }
    let ip = tmp.path().join("rgb.png");
    st_core::io::save_rgb_png(&ip, &rgb).unwrap();
    // No --depth: the checkpoint's ZoeDepth estimates it.
    let act = |extra: &[&str]| {
        let base = [
            "model",
            "act",
            p(&ck),
            "--image",
            p(&ip),
            "--instruction",
            "x",
        ];
        let args = [&base[..], &["--text-ids", "17,42,108", "--json"], extra].concat();
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_stvla"))
            .args(&args)
            .env("RUST_BACKTRACE", "0")
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    if !cfg!(feature = "cuda") {
        let (code, _, err) = act(&["--device", "cuda:1"]);
        assert_eq!(code, Some(1), "{err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(
            err.contains("--device cuda:1") && err.contains("--features cuda"),
            "{err}"
        );
    }
    let (code, _, err) = act(&["--device", "gpu"]);
    assert!(code != Some(0) && err.contains("cuda:N"), "{err}");
    let (code, _, err) = act(&["--dtype", "bf16"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("--dtype bf16") && err.contains("f16"), "{err}");
    let (code, f32_out, err) = act(&["--device", "cpu"]);
    assert_eq!(code, Some(0), "{err}");
    let (code, f16_out, err) = act(&["--dtype", "f16", "--repeat", "2"]);
    assert_eq!(code, Some(0), "{err}");
    let (a, b): (serde_json::Value, serde_json::Value) = (
        serde_json::from_str(&f32_out).unwrap(),
        serde_json::from_str(&f16_out).unwrap(),
    );
    assert!(a["timing"].is_null(), "{a}");
    assert_eq!(b["timing"]["steps"], 2, "{b}");
    assert!(b["timing"]["median_ms"].as_f64().unwrap() > 0.0, "{b}");
    assert_eq!(a["token_ids"].as_array().unwrap().len(), 12);
    assert_eq!(a["token_ids"], b["token_ids"], "f16 against f32");
}
