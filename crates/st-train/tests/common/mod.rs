//! Shared helpers of the st-train integration tests: a small synthetic episode store (a block
//! moving over a textured table, with depth) and tiny-model run configs.

#![allow(dead_code, reason = "each test file uses a different subset")]

use std::path::Path;

use st_core::episode::{Episode, EpisodeMeta, Step};
use st_core::{Action, DepthMap, Rgb8Image};
use st_data::EpisodeStore;
use st_traces::TraceMode;
use st_train::config::{TrainConfig, TrainMode};

/// Writes `episodes` episodes of `steps` steps (64 x 48 frames with depth) into `dir`.
pub fn synthetic_store(dir: &Path, episodes: usize, steps: usize) {
    write_synthetic_store(dir, episodes, steps, false);
}

/// [`synthetic_store`] whose steps also record the objects' positions (the auxiliary targets):
/// the block's, which the frames show, as the source, and a fixed target.
pub fn synthetic_store_with_positions(dir: &Path, episodes: usize, steps: usize) {
    write_synthetic_store(dir, episodes, steps, true);
}

fn write_synthetic_store(dir: &Path, episodes: usize, steps: usize, positions: bool) {
    let mut store = EpisodeStore::create(dir).unwrap();
    let (w, h) = (64usize, 48usize);
    for e in 0..episodes {
        let instr = if e % 2 == 0 {
            "put the spoon on the towel"
        } else {
            "put carrot on plate"
        };
        let mut ep = Episode::new(instr, EpisodeMeta::default());
        for t in 0..steps {
            let ph = t as f32 * 0.7 + e as f32 * 1.3;
            let state = [
                0.05 * ph.sin(),
                0.04 * (1.1 * ph).cos(),
                0.03 * (0.5 * ph).sin(),
                0.1 * (0.3 * ph).sin(),
                0.1 * (0.2 * ph).cos(),
                0.1 * (0.4 * ph).sin(),
                if (t / 3) % 2 == 0 { 1.0 } else { 0.0 },
            ];
            let (bx, by) = (
                (32.0 + 400.0 * state[0]) as usize,
                (24.0 + 300.0 * state[1]) as usize,
            );
            let mut rgb = Rgb8Image::new(w, h);
            let mut depth = vec![0f32; w * h];
            for y in 0..h {
                for x in 0..w {
                    let i = y * w + x;
                    let block = x.abs_diff(bx) < 6 && y.abs_diff(by) < 6;
                    let tex = ((x * 7 + y * 13 + e * 5) % 31) as u8;
                    let px = if block {
                        [200, 40 + tex, 40]
                    } else {
                        [90 + tex, 90 + tex, 120]
                    };
                    rgb.data[3 * i..3 * i + 3].copy_from_slice(&px);
                    depth[i] = if block { 0.6 } else { 0.8 + 0.002 * y as f32 };
                }
            }
            let mut step = Step::new(rgb, Action::from_array(state), state);
            step.depth = Some(DepthMap::from_raw(w, h, depth).unwrap());
            if positions {
                let block = [(bx as f64 - 32.0) / 400.0, (by as f64 - 24.0) / 300.0, 0.0];
                st_data::privileged::record_object_positions(
                    &mut step.metrics,
                    block,
                    [0.3, -0.1, 0.02],
                );
            }
            ep.push(step);
        }
        store.write_episode(&ep).unwrap();
    }
}

/// A tiny-preset full-training config over `data`.
pub fn tiny_config(data: &Path) -> TrainConfig {
    TrainConfig {
        preset: Some("tiny".into()),
        data: data.to_path_buf(),
        traces: TraceMode::None,
        mode: TrainMode::Full,
        lr: 2e-3,
        epochs: 1,
        log_every: 1,
        ..TrainConfig::default()
    }
}

/// Max |a - b| of two tensors.
pub fn max_abs(a: &candle_core::Tensor, b: &candle_core::Tensor) -> f32 {
    st_model::ops::max_abs_diff(a, b).unwrap()
}

/// Whether two tensors hold the same bits.
pub fn same_bits(a: &candle_core::Tensor, b: &candle_core::Tensor) -> bool {
    let x: Vec<u32> = a
        .flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap()
        .iter()
        .map(|v| v.to_bits())
        .collect();
    let y: Vec<u32> = b
        .flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap()
        .iter()
        .map(|v| v.to_bits())
        .collect();
    x == y
}
