//! The ST-VLA policy's glue on a tiny random checkpoint: the traced depth of the Spatial Traces
//! pipeline is what reaches the model (the policy's chunk equals `act` on a separately computed
//! traced depth, and differs from `act` on the raw depth), and `reset` clears the traces and the
//! ensembler (a replay after `reset` repeats the first episode exactly; without it, it does not).

#![allow(
    clippy::unwrap_used,
    reason = "integration-test helpers panic on failure"
)]

use std::sync::Arc;

use st_core::{DepthMap, Rgb8Image};
use st_model::act::{act, ActRequest};
use st_model::prompt::{InputMode, DEFAULT_MAX_TEXT_TOKENS};
use st_model::SpatialVlaConfig;
use st_policy::{Policy, PolicyObservation, StVlaConfig, StVlaModel, StVlaPolicy};
use st_traces::SpatialTraces;
use st_traces::TraceMode;

const PROMPT: &str = "put the carrot on the plate";

/// A textured frame whose pattern slides 2 px per step; its depth (stripes 0.3 m apart) slides
/// with it, so a trace drawn from earlier frames' depths differs from the current depth.
fn obs(step: usize) -> PolicyObservation {
    let (w, h) = (64, 48);
    let mut img = Rgb8Image::new(w, h);
    let mut depth = DepthMap::filled(w, h, 1.0);
    for y in 0..h {
        for x in 0..w {
            let u = x + 2 * step;
            let v = ((u * 37 + y * 91) % 97 * 2 + (u / 6 + y / 6) % 2 * 60) as u8;
            img.set_pixel(x, y, [v, v / 2 + 40, 255 - v]);
            depth.set(x, y, 0.8 + 0.3 * ((u / 8) % 2) as f32 + 0.002 * y as f32);
        }
    }
    let mut o = PolicyObservation::new(img, PROMPT);
    o.depth = Some(depth);
    o
}

/// A tiny random checkpoint whose Ego3D output is scaled up 400x, so that the depth (and the
/// traces in it) decides the greedy tokens of this untrained model.
fn setup() -> (tempfile::TempDir, Arc<StVlaModel>) {
    use st_model::checkpoint::{read_tensors, write_tensors};
    let dir = tempfile::tempdir().unwrap();
    st_model::init::write_random_checkpoint(dir.path(), &SpatialVlaConfig::tiny(), 11, None)
        .unwrap();
    let file = dir.path().join("model.safetensors");
    let mut w: std::collections::BTreeMap<_, _> =
        read_tensors(&file, &st_model::candle_core::Device::Cpu)
            .unwrap()
            .into_iter()
            .collect();
    for k in ["weight", "bias"] {
        let name = format!("position_embedding_3d.position_embedding_head.3.{k}");
        let t = (w[&name].clone() * 400.0).unwrap();
        w.insert(name, t);
    }
    write_tensors(&file, &w).unwrap();
    let model = Arc::new(StVlaModel::load(dir.path()).unwrap());
    (dir, model)
}

fn chunk_of(model: &StVlaModel, o: &PolicyObservation, depth: &DepthMap) -> Vec<[f32; 7]> {
    let key = model.processor().default_unnorm_key();
    let req = ActRequest {
        rgb: &o.image,
        depth,
        traced_rgb: None,
        text_ids: model.text_ids(PROMPT, DEFAULT_MAX_TEXT_TOKENS).unwrap(),
        intrinsics_key: key.clone(),
        unnorm_key: key,
        mode: InputMode::Single,
        cancel: None,
    };
    act(model.model(), model.processor(), &req)
        .unwrap()
        .actions
        .iter()
        .map(|a| a.map(|v| v as f32))
        .collect()
}

#[test]
fn the_traced_depth_is_what_reaches_the_model() {
    let (_dir, model) = setup();
    let cfg = StVlaConfig {
        traces: TraceMode::C,
        ensemble: false,
        ..StVlaConfig::default()
    };
    let mut policy = StVlaPolicy::new(model.clone(), cfg.clone()).unwrap();
    let mut pc = cfg.pipeline.clone();
    pc.depth.variant = st_traces::DepthVariant::C;
    let mut pipeline = SpatialTraces::new(pc, cfg.lk).unwrap();
    let mut differs_from_raw = 0;
    // 24 steps: traces appear from step 5 and change ~100-400 of the 3,072 depth pixels.
    for step in 0..24 {
        let o = obs(step);
        let got = policy.infer(&o).unwrap().actions;
        let raw = o.depth.clone().unwrap();
        let out = pipeline.step(o.image.clone(), raw.clone()).unwrap();
        assert_eq!(policy.last_traces(), out.traces.as_slice(), "step {step}");
        assert_eq!(got, chunk_of(&model, &o, &out.traced_depth), "step {step}");
        if got != chunk_of(&model, &o, &raw) {
            differs_from_raw += 1;
        }
    }
    assert!(
        differs_from_raw > 0,
        "the traces never changed the chunk: this test could not tell them from raw depth"
    );
}

#[test]
fn reset_clears_the_traces_and_the_ensembler() {
    let (_dir, model) = setup();
    let mut p = StVlaPolicy::new(model, StVlaConfig::default()).unwrap();
    let run = |p: &mut StVlaPolicy| -> Vec<Vec<[f32; 7]>> {
        (0..10).map(|s| p.infer(&obs(s)).unwrap().actions).collect()
    };
    let first = run(&mut p);
    assert!(!p.last_traces().is_empty(), "no traces were drawn");
    let continued = run(&mut p);
    assert_ne!(first, continued, "without reset the state carries over");
    p.reset();
    assert!(p.last_traces().is_empty());
    assert_eq!(first, run(&mut p), "reset must give a fresh episode");
}
