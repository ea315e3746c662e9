//! `stvla depth` and `stvla model forward|init` with ZoeDepth: a standalone random ZoeDepth and
//! the ZoeDepth inside a tiny SpatialVLA checkpoint write 16-bit millimetre PNGs and previews
//! at the image's size; `model forward` on the committed transformers fixture reproduces its
//! `predicted_depth`; a checkpoint without ZoeDepth is refused with the reason.

#![allow(
    clippy::unwrap_used,
    reason = "integration-test helpers panic on failure"
)]

mod common;

use common::{p, stvla};

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use st_core::Rgb8Image;
use st_model::candle_core::{Device, Tensor};
use st_model::checkpoint::{read_tensors, write_tensors};

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../st-model/tests/fixtures")
}

fn write_image(path: &Path, w: usize, h: usize) {
    let data = (0..w * h * 3).map(|i| ((i * 31) % 253) as u8).collect();
    st_core::io::save_rgb_png(path, &Rgb8Image::from_raw(w, h, data).unwrap()).unwrap();
}

fn init(preset: &str, dir: &Path) {
    let (ok, _, err) = stvla(&["model", "init", "--preset", preset, "--out", p(dir)]);
    assert!(ok, "{err}");
}

#[test]
fn depth_writes_millimetre_png_and_preview_for_both_checkpoint_kinds() {
    let tmp = tempfile::tempdir().unwrap();
    let img = tmp.path().join("rgb.png");
    write_image(&img, 80, 60);
    for preset in ["zoedepth-tiny", "tiny-zoe"] {
        let ck = tmp.path().join(preset);
        init(preset, &ck);
        let out = tmp.path().join(format!("{preset}.png"));
        let (ok, stdout, err) =
            stvla(&["depth", p(&img), "--checkpoint", p(&ck), "--out", p(&out)]);
        assert!(ok, "{preset}: {err}");
        assert!(stdout.contains("depth 80x60"), "{stdout}");
        let d = st_core::io::load_depth_mm(&out).unwrap();
        assert_eq!((d.width, d.height), (80, 60));
        assert!(d.data.iter().all(|&m| m > 0.0 && m < 80.0), "{preset}");
        let prev = tmp.path().join(format!("{preset}_preview.png"));
        let pv = st_core::io::load_rgb(&prev).unwrap();
        assert_eq!((pv.width, pv.height), (80, 60));
    }
    // A SpatialVLA checkpoint without ZoeDepth weights is refused with the reason.
    let ck = tmp.path().join("tiny");
    init("tiny", &ck);
    let out = tmp.path().join("x.png");
    let (ok, _, err) = stvla(&["depth", p(&img), "--checkpoint", p(&ck), "--out", p(&out)]);
    assert!(!ok && err.contains("use_vision_zoe"), "{err}");
}

#[test]
fn model_forward_on_a_zoedepth_checkpoint_matches_transformers() {
    let tmp = tempfile::tempdir().unwrap();
    let io = read_tensors(&fixtures().join("zoedepth_io.safetensors"), &Device::Cpu).unwrap();
    let inputs = tmp.path().join("in.safetensors");
    let mut t = BTreeMap::new();
    t.insert("pixel_values".to_string(), io["pixel_values_rect"].clone());
    write_tensors(&inputs, &t).unwrap();
    let out = tmp.path().join("out.safetensors");
    let ck = fixtures().join("zoedepth");
    let (ok, stdout, err) = stvla(&[
        "model",
        "forward",
        p(&ck),
        "--inputs",
        p(&inputs),
        "--out",
        p(&out),
    ]);
    assert!(ok, "{err}");
    assert!(stdout.contains("predicted_depth [2, 64, 96]"), "{stdout}");
    let got = read_tensors(&out, &Device::Cpu).unwrap();
    let want: &Tensor = &io["predicted_depth_rect"];
    let diff = common::max_abs(&got["predicted_depth"], want);
    let scale = want.abs().unwrap().flatten_all().unwrap().max(0).unwrap();
    let rel = diff / scale.to_scalar::<f32>().unwrap();
    assert!(rel <= 1e-4, "{rel}");
    assert_eq!(got["domain_logits"].dims(), &[2, 2]);
}
