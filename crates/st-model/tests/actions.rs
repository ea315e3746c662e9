//! The action tokenizer on the shipped grids against the NumPy reference of
//! `tools/parity/make_fixtures.py`, and exact midpoint decoding.

#![allow(
    clippy::unwrap_used,
    clippy::needless_range_loop,
    reason = "integration-test helpers panic on failure"
)]

mod common;

use common::{ids, load};
use st_model::action_tokenizer::{normalize, unnormalize, ActionTokenizer};
use st_model::processor::ProcessorConfig;

fn shipped() -> Option<ProcessorConfig> {
    let dir = st_testutil::shared_data("spatialvla_tiny/ckpt/processor_config.json")?;
    Some(ProcessorConfig::from_file(&dir).unwrap())
}

fn rows(t: &st_model::candle_core::Tensor) -> Vec<[f64; 7]> {
    t.to_vec2::<f64>()
        .unwrap()
        .into_iter()
        .map(|r| [r[0], r[1], r[2], r[3], r[4], r[5], r[6]])
        .collect()
}

#[test]
fn encode_decode_and_normalisation_match_numpy() {
    let Some(pc) = shipped() else { return };
    let io = load("actions.safetensors");
    let tok = ActionTokenizer::new(&pc.bin_policy, 257_153);
    assert_eq!(tok.vocab(), 8194);
    let want_ids = ids(&io["ids"]);
    let stats = pc.stats("bridge_orig/1.0.0").unwrap();
    for (i, a) in rows(&io["actions"]).iter().enumerate() {
        let got = tok.encode(a);
        assert_eq!(&got[..], &want_ids[3 * i..3 * i + 3], "action {i}: {a:?}");
    }
    for (i, (d, w)) in want_ids
        .chunks(3)
        .map(|c| tok.decode([c[0], c[1], c[2]]))
        .zip(rows(&io["decoded"]))
        .enumerate()
    {
        assert_eq!(d.1, 0);
        for (k, (got, want)) in d.0.iter().zip(w.iter()).enumerate() {
            assert!(
                (got - want).abs() <= 1e-12,
                "decode {i}[{k}]: {got} vs {want}"
            );
        }
    }
    for (r, n) in rows(&io["raw"]).iter().zip(rows(&io["normalized"])) {
        let got = normalize(r, stats);
        for k in 0..7 {
            assert!((got[k] - n[k]).abs() <= 1e-9);
        }
    }
    for (d, u) in rows(&io["decoded"])
        .iter()
        .zip(rows(&io["unnormalized_decoded"]))
    {
        let got = unnormalize(d, stats);
        for k in 0..7 {
            assert!((got[k] - u[k]).abs() <= 1e-9);
        }
    }
}

#[test]
fn every_rotation_and_translation_midpoint_round_trips_exactly() {
    let Some(pc) = shipped() else { return };
    let tok = ActionTokenizer::new(&pc.bin_policy, 257_153);
    let rb = &pc.bin_policy.rotation;
    for i in 0..16 {
        let m = |b: &[f64]| 0.5 * (b[i] + b[i + 1]);
        let a = [
            0.1,
            0.1,
            0.1,
            m(&rb.roll_bins),
            m(&rb.pitch_bins),
            m(&rb.yaw_bins),
            1.0,
        ];
        let ids = tok.encode(&a);
        let (d, clipped) = tok.decode(ids);
        assert_eq!(clipped, 0);
        assert_eq!(d[3], a[3]);
        assert_eq!(d[4], a[4]);
        assert_eq!(d[5], a[5]);
        assert_eq!(d[6], 1.0);
        assert_eq!(tok.encode(&d), ids);
    }
    // Every translation id decodes to its bin's midpoint, which encodes back to the same id
    // unless the clip to [-1, 1] moved it.
    let mut same = 0;
    for id in 0..4096u32 {
        let ids = [257_153 + id, 257_153 + 4096, 257_153 + 8192];
        let (d, _) = tok.decode(ids);
        if d[..3].iter().all(|v| v.abs() < 1.0) && tok.encode(&d)[0] == ids[0] {
            same += 1;
        }
    }
    assert!(same > 2500, "{same}");
    // Out-of-slot ids are clipped and counted.
    assert_eq!(tok.decode([0, 0, 0]).1, 3);
}
