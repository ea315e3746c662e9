//! The input preprocessing against the peer SimplerEnv's SpatialVLA evaluation uses: a real
//! 640x480 SimplerEnv frame resized to the model's square input with OpenCV's `INTER_AREA`
//! (`cv2.resize` on the uint8 image), and its depth (float32) likewise; the intrinsics scaled as
//! SpatialVLAProcessor does (the upstream fixture's reference matrix). Needs Python with
//! `opencv-python-headless` (`STVLA_PYTHON`; `STVLA_REQUIRE_PYTHON=1`, as CI sets, makes a
//! missing one a failure instead of a skip).

#![allow(
    clippy::unwrap_used,
    reason = "integration-test helpers panic on failure"
)]

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use st_model::candle_core::{DType, Device};
use st_model::checkpoint::read_tensors;
use st_model::preprocess::{depth_to_tensor, rgb_to_pixels};

const RESIZE: &str = r#"
import sys, cv2, numpy as np
src, depth, out, size = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
img = cv2.cvtColor(cv2.imread(src, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
rgb = cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
d = cv2.imread(depth, cv2.IMREAD_UNCHANGED).astype(np.float32) / 1000.0
dr = cv2.resize(d, (size, size), interpolation=cv2.INTER_AREA)
with open(out, "wb") as f:
    f.write(np.ascontiguousarray(rgb).tobytes())
    f.write(np.ascontiguousarray(dr, dtype="<f4").tobytes())
"#;

fn frame(root: &Path) -> (PathBuf, PathBuf) {
    let ep = root.join("simpler_reference/initial/widowx_carrot_on_plate/ep00");
    (ep.join("rgb.png"), ep.join("depth_mm.png"))
}

#[test]
fn area_resize_matches_opencv_on_a_simpler_frame() {
    let Some(root) = st_testutil::shared_data("") else {
        return;
    };
    let Some(py) = st_testutil::python_with("cv2, numpy", "pip install opencv-python-headless")
    else {
        return;
    };
    let (rgb_path, depth_path) = frame(&root);
    let img = st_core::io::load_rgb(&rgb_path).unwrap();
    let depth = st_core::io::load_depth_mm(&depth_path).unwrap();
    assert_eq!((img.width, img.height), (640, 480));
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("cv2.bin");
    for size in [224usize, 112, 160] {
        let st = Command::new(&py)
            .args(["-c", RESIZE])
            .args([&rgb_path, &depth_path, &out])
            .arg(size.to_string())
            .status()
            .unwrap();
        assert!(st.success());
        let bytes = std::fs::read(&out).unwrap();
        let n = size * size;
        let (want_rgb, want_depth) = bytes.split_at(3 * n);
        let ours = rgb_to_pixels(&img, size, &Device::Cpu).unwrap();
        let ours: Vec<f32> = ours.flatten_all().unwrap().to_vec1().unwrap();
        // cv2 gives HWC uint8; ours CHW in [0, 1].
        let mut worst = 0f32;
        let mut off = 0usize;
        for c in 0..3 {
            for i in 0..n {
                let d = (ours[c * n + i] * 255.0 - f32::from(want_rgb[i * 3 + c])).abs();
                worst = worst.max(if d.is_nan() { f32::INFINITY } else { d });
                off += usize::from(d > 0.0);
            }
        }
        eprintln!(
            "{size}: rgb max diff {worst} (of 255), {off} of {} values differ",
            3 * n
        );
        assert!(
            worst <= 0.0,
            "{size}: rgb differs from cv2 INTER_AREA by up to {worst}"
        );
        let want: Vec<f32> = want_depth
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let ours = depth_to_tensor(&depth, size, &Device::Cpu).unwrap();
        let want =
            st_model::candle_core::Tensor::from_vec(want, (1, size, size), &Device::Cpu).unwrap();
        let d = common::max_abs(&ours, &want);
        eprintln!("{size}: depth max diff {d:e} m");
        assert!(
            d <= 1e-5,
            "{size}: depth differs from cv2 INTER_AREA by {d} m"
        );
    }
}

#[test]
fn intrinsics_are_scaled_as_the_processor_does() {
    let Some(dir) = st_testutil::shared_data("spatialvla_tiny") else {
        return;
    };
    let ckpt = st_model::Checkpoint::open(&dir.join("ckpt")).unwrap();
    let k = ckpt.processor.as_ref().unwrap().intrinsic_config["default"].scaled(56, 56);
    let inp = read_tensors(&dir.join("inputs.safetensors"), &Device::Cpu).unwrap();
    let want: Vec<f32> = inp["intrinsic"]
        .to_dtype(DType::F32)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    for (i, (a, b)) in k.iter().flatten().zip(&want).enumerate() {
        assert!(
            (*a as f32 - b).abs() <= 1e-5,
            "K[{i}]: ours {a}, the processor's {b}"
        );
    }
}
