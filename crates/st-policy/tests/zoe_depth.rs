//! The ST-VLA policy with `--depth zoe`: a tiny SpatialVLA checkpoint carrying ZoeDepth
//! (`tiny-zoe`) acts on observations without depth (the depth is estimated from RGB, traces are
//! drawn into it), while the observation-depth policy refuses them and names the way out.

#![allow(
    clippy::unwrap_used,
    reason = "integration-test helpers panic on failure"
)]

use std::sync::Arc;

use st_core::Rgb8Image;
use st_model::SpatialVlaConfig;
use st_policy::{DepthSource, Policy, PolicyObservation, StVlaConfig, StVlaModel, StVlaPolicy};
use st_traces::TraceMode;

fn obs(step: usize) -> PolicyObservation {
    let (w, h) = (64, 48);
    let data = (0..w * h * 3)
        .map(|i| ((i * 13 + step * 7) % 251) as u8)
        .collect();
    PolicyObservation {
        image: Rgb8Image::from_raw(w, h, data).unwrap(),
        depth: None,
        intrinsics: None,
        state: None,
        privileged: None,
        prompt: "put the carrot on the plate".into(),
    }
}

#[test]
fn zoe_depth_policy_acts_without_observation_depth() {
    let dir = tempfile::tempdir().unwrap();
    st_model::init::write_random_checkpoint(dir.path(), &SpatialVlaConfig::tiny_zoe(), 5, None)
        .unwrap();
    let cfg = StVlaConfig {
        traces: TraceMode::C,
        ..StVlaConfig::default()
    };
    let zoe = Arc::new(
        StVlaModel::load_with_depth(dir.path(), DepthSource::Zoe, &Default::default()).unwrap(),
    );
    assert_eq!(zoe.depth_name(), "zoedepth");
    let mut p = StVlaPolicy::new(zoe, cfg.clone()).unwrap();
    let meta = p.metadata();
    assert!(
        meta.policy.contains("depth=zoedepth") && !meta.uses_depth,
        "{meta:?}"
    );
    for step in 0..2 {
        let a = p.infer(&obs(step)).unwrap();
        assert_eq!(a.actions.len(), 1);
        assert!(a.actions[0].iter().all(|v| v.is_finite()));
    }

    let plain = Arc::new(StVlaModel::load(dir.path()).unwrap());
    let mut p = StVlaPolicy::new(plain, cfg).unwrap();
    let err = p.infer(&obs(0)).unwrap_err().to_string();
    assert!(err.contains("--depth zoe"), "{err}");
}
