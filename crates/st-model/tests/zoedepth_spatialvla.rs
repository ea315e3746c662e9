//! ZoeDepth inside a SpatialVLA checkpoint (`vision_zoe_model.*`, the `tiny-zoe` preset): it
//! loads next to the VLA, gives the same depth as the same weights saved standalone, runs as a
//! `DepthEstimator` on images of any size, and a missing tensor is named with its prefix.

#![allow(
    clippy::unwrap_used,
    reason = "integration-test helpers panic on failure"
)]

use std::collections::BTreeMap;

use st_core::{DepthEstimator, Rgb8Image};
use st_model::candle_core::{Device, Tensor};
use st_model::checkpoint::{read_tensors, write_tensors};
use st_model::init::{write_random_checkpoint, write_random_zoedepth};
use st_model::models::zoedepth::{ZoeDepth, ZoeDepthConfig};
use st_model::{Checkpoint, LoadOptions, SpatialVlaConfig, ZoeDepthEstimator};

fn image(w: usize, h: usize) -> Rgb8Image {
    let data = (0..w * h * 3).map(|i| ((i * 37) % 251) as u8).collect();
    Rgb8Image::from_raw(w, h, data).unwrap()
}

#[test]
fn spatialvla_checkpoint_with_zoedepth_loads_and_estimates_depth() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = SpatialVlaConfig::tiny_zoe();
    write_random_checkpoint(dir.path(), &cfg, 3, None).unwrap();
    let ck = Checkpoint::open(dir.path()).unwrap();
    assert_eq!(ck.config.vision_zoe_config, Some(ZoeDepthConfig::tiny()));
    ck.load_model(&LoadOptions::default()).unwrap();
    let zoe = ck.load_zoedepth(&LoadOptions::default()).unwrap();
    let est = ZoeDepthEstimator::new(zoe, cfg.vision_config.image_size);
    for (w, h) in [(56, 56), (80, 60)] {
        let d = est.estimate(&image(w, h), None).unwrap();
        assert_eq!((d.width, d.height), (w, h));
        assert!(d.data.iter().all(|v| v.is_finite() && *v > 0.0));
    }

    // The same weights as a standalone ZoeDepth checkpoint give the same depth.
    let solo = tempfile::tempdir().unwrap();
    let all = read_tensors(&dir.path().join("model.safetensors"), &Device::Cpu).unwrap();
    let zoe_only: BTreeMap<String, Tensor> = all
        .iter()
        .filter_map(|(k, v)| {
            k.strip_prefix("vision_zoe_model.")
                .map(|k| (k.to_string(), v.clone()))
        })
        .collect();
    write_random_zoedepth(solo.path(), &ZoeDepthConfig::tiny(), 1).unwrap();
    write_tensors(&solo.path().join("model.safetensors"), &zoe_only).unwrap();
    let a = est.estimate_square(&image(56, 56)).unwrap();
    let solo_est = ZoeDepthEstimator::load(solo.path(), 56, &LoadOptions::default()).unwrap();
    let b = solo_est.estimate_square(&image(56, 56)).unwrap();
    assert_eq!(a.data, b.data);
    // ZoeDepth::load on the SpatialVLA directory finds the embedded model too.
    let c = ZoeDepthEstimator::new(
        ZoeDepth::load(dir.path(), &LoadOptions::default()).unwrap(),
        56,
    )
    .estimate_square(&image(56, 56))
    .unwrap();
    assert_eq!(a.data, c.data);

    // A missing ZoeDepth tensor is named with its full checkpoint name.
    let name = "vision_zoe_model.neck.fusion_stage.layers.2.projection.weight";
    let mut t: BTreeMap<String, Tensor> = all.into_iter().collect();
    assert!(t.remove(name).is_some());
    write_tensors(&dir.path().join("model.safetensors"), &t).unwrap();
    let err = Checkpoint::open(dir.path())
        .unwrap()
        .load_zoedepth(&LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains(name), "{err}");
}

#[test]
fn a_checkpoint_without_zoedepth_says_so() {
    let dir = tempfile::tempdir().unwrap();
    write_random_checkpoint(dir.path(), &SpatialVlaConfig::tiny(), 3, None).unwrap();
    let err = ZoeDepth::load(dir.path(), &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("use_vision_zoe"), "{err}");
}
