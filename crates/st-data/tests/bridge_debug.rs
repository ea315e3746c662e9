//! The Bridge debug shard read by our reader, compared with what TensorFlow reads
//! (`tests/fixtures/bridge_debug_tf.json`, made by `tools/fixtures/bridge_debug_tf.py`).
#![allow(clippy::unwrap_used, reason = "test helpers panic on bad fixtures")]

use std::path::PathBuf;

use serde_json::Value;
use st_data::rlds::{DecodeImages, RldsEpisode, RldsOptions, RldsReader};
use st_data::stats::StatsAccumulator;
use st_data::targets::{build_targets, TargetConfig};
use st_data::TfdsDataset;

fn dataset() -> Option<PathBuf> {
    st_testutil::shared_data("bridge_rlds_debug/bridge_dataset/1.0.0")
}

fn fixture() -> Value {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/bridge_debug_tf.json");
    serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
}

fn read_all(dir: &PathBuf) -> Vec<RldsEpisode> {
    let ds = TfdsDataset::open(dir, "train").unwrap();
    RldsReader::new(&ds, RldsOptions::default())
        .map(|e| e.unwrap())
        .collect()
}

fn f32s(v: &Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect()
}

#[test]
fn metadata_and_shards() {
    let Some(dir) = dataset() else { return };
    let ds = TfdsDataset::open(&dir, "train").unwrap();
    assert_eq!(ds.name, "bridge_dataset");
    assert_eq!(ds.version, "1.0.0");
    assert_eq!(ds.shards.len(), 1);
    assert_eq!(ds.expected_shards, Some(1));
    assert_eq!(ds.expected_episodes(), Some(25));
    let img = ds.feature("steps/observation/image_0").unwrap();
    assert_eq!(
        (img.shape.as_slice(), img.encoding.as_str()),
        (&[64, 64, 3][..], "jpeg")
    );
    assert!(img.per_step);
    assert_eq!(ds.feature("steps/action").unwrap().shape, vec![7]);
    assert!(!ds.feature("episode_metadata/file_path").unwrap().per_step);
    // The folder above NAME/VERSION is found too.
    let above = dir.parent().unwrap().parent().unwrap();
    assert_eq!(TfdsDataset::open(above, "train").unwrap().shards, ds.shards);
}

#[test]
fn episodes_match_tensorflow() {
    let Some(dir) = dataset() else { return };
    let fx = fixture();
    let eps = read_all(&dir);
    let want = fx["episodes"].as_array().unwrap();
    assert_eq!(eps.len(), 25);
    assert_eq!(want.len(), 25);
    assert!(eps.iter().any(|e| e.instruction == "put carrot on plate"));
    for (i, (e, w)) in eps.iter().zip(want).enumerate() {
        assert_eq!(e.record, i as u64);
        assert_eq!(e.len(), 10);
        assert_eq!(e.image_size, [64, 64]);
        assert_eq!(e.images.len(), 10);
        assert_eq!(e.instruction, w["instruction"].as_str().unwrap());
        assert_eq!(e.file_path, w["file_path"].as_str().unwrap());
        assert_eq!(e.episode_id, w["episode_id"].as_i64());
        let acts: Vec<f32> = e.actions.iter().flatten().copied().collect();
        let want_acts: Vec<f32> = w["actions"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(f32s)
            .collect();
        assert_eq!(acts, want_acts, "episode {i} actions");
        let states: Vec<f32> = e.states.iter().flatten().copied().collect();
        let want_states: Vec<f32> = w["states"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(f32s)
            .collect();
        assert_eq!(states, want_states, "episode {i} states");
        let flags = |k: &str| -> Vec<bool> {
            w[k].as_array()
                .unwrap()
                .iter()
                .map(|b| b.as_bool().unwrap())
                .collect()
        };
        assert_eq!(e.is_first, flags("is_first"));
        assert_eq!(e.is_last, flags("is_last"));
        assert_eq!(e.is_terminal, flags("is_terminal"));
        assert_eq!(e.reward, f32s(&w["reward"]));
        // The first action's motion part is the (near) zero placeholder.
        assert!(
            e.actions[0][..6].iter().all(|v| v.abs() < 1e-6),
            "{:?}",
            e.actions[0]
        );
        // Decoded pixels: our JPEG decoder against TF's libjpeg, per-step mean within 0.5.
        for (t, (im, m)) in e
            .images
            .iter()
            .zip(w["image_mean"].as_array().unwrap())
            .enumerate()
        {
            let ours = im.data.iter().map(|&v| f64::from(v)).sum::<f64>() / im.data.len() as f64;
            let theirs = m.as_f64().unwrap();
            assert!(
                (ours - theirs).abs() < 0.3,
                "episode {i} step {t}: mean {ours} vs TF {theirs}"
            );
        }
    }
    // Step 0 of episode 0 pixel by pixel: IDCT rounding may differ by a little, never more.
    let tf_px: Vec<i64> = fx["first_image_episode0_step0"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_i64().unwrap())
        .collect();
    let ours = &eps[0].images[0].data;
    assert_eq!(ours.len(), tf_px.len());
    let max_diff = ours
        .iter()
        .zip(&tf_px)
        .map(|(&a, &b)| (i64::from(a) - b).abs())
        .max()
        .unwrap();
    // Measured: 3 (zune-jpeg inside `image` against libjpeg-turbo ISLOW, chroma rounding).
    assert!(max_diff <= 3, "max pixel difference to TF {max_diff}");
}

#[test]
fn targets_and_statistics_match_numpy() {
    let Some(dir) = dataset() else { return };
    let fx = fixture();
    let ds = TfdsDataset::open(&dir, "train").unwrap();
    let opts = RldsOptions {
        decode: DecodeImages::None,
        ..RldsOptions::default()
    };
    let mut acc = StatsAccumulator::new();
    for (e, w) in RldsReader::new(&ds, opts).zip(fx["episodes"].as_array().unwrap()) {
        let e = e.unwrap();
        let t = build_targets(&e.actions, &e.states, &TargetConfig::spatialvla()).unwrap();
        let got: Vec<f32> = t.actions.iter().flatten().copied().collect();
        let want: Vec<f32> = w["targets"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(f32s)
            .collect();
        assert_eq!(got, want);
        assert_eq!(t.frames, (1..9).collect::<Vec<_>>());
        acc.add_episode(&t.actions);
    }
    let s = acc.finish(None).unwrap();
    let ws = &fx["target_stats"];
    assert_eq!(s.num_transitions, ws["num_transitions"].as_u64().unwrap());
    assert_eq!(s.num_trajectories, 25);
    for key in ["mean", "std", "max", "min", "q01", "q99"] {
        let ours = match key {
            "mean" => &s.action.mean,
            "std" => &s.action.std,
            "max" => &s.action.max,
            "min" => &s.action.min,
            "q01" => &s.action.q01,
            _ => &s.action.q99,
        };
        for (d, (a, b)) in ours.iter().zip(ws[key].as_array().unwrap()).enumerate() {
            let b = b.as_f64().unwrap();
            assert!(
                (a - b).abs() <= 1e-9 * (1.0 + b.abs()),
                "{key}[{d}]: {a} vs numpy {b}"
            );
        }
    }
}
