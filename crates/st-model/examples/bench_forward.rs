//! Forward + greedy-decoding benchmark of the candle model (see BENCHMARKS.md, `## Model`).
//!
//! `cargo run --release -p st-model --example bench_forward -- write DIR` writes the mid-size
//! PaliGemma2-style checkpoint (SigLIP-B/16 at 224 + 6-layer Gemma2 of width 1024) that both
//! sides load; `... -- time DIR REPS` prints the minimum CPU seconds of one forward and of a
//! 13-token greedy decode; `... -- layers REPS` times one real-size SigLIP-so400m layer and one
//! Gemma2-2B layer; `... -- load DIR` loads the checkpoint and prints the load's CPU time and
//! the process's peak and current resident memory. `tools/bench/forward_torch.py` runs the
//! transformers side and interleaves.

use st_testutil::cpu::process_seconds;
use std::path::Path;

use st_model::candle_core::{DType, Device, Tensor};
use st_model::config::{Gemma2Config, SiglipVisionConfig, SpatialVlaConfig};
use st_model::models::gemma2::Gemma2;
use st_model::models::siglip::VisionModel;
use st_model::ops::OpsMode;
use st_model::{Checkpoint, LoadOptions, ModelInputs};

/// The `stvla` binary's allocator, so the benchmark measures what users run.
#[global_allocator]
static GLOBAL: tikv_jemallocator::Jemalloc = tikv_jemallocator::Jemalloc;

fn min_cpu<F: FnMut()>(reps: usize, mut f: F) -> f64 {
    f(); // warm-up
    (0..reps)
        .map(|_| {
            let t0 = process_seconds();
            f();
            process_seconds() - t0
        })
        .fold(f64::INFINITY, f64::min)
}

/// The mid-size benchmark configuration.
fn mid_config() -> SpatialVlaConfig {
    let mut cfg = SpatialVlaConfig::tiny();
    cfg.model_type = "paligemma".into();
    cfg.vision_config = SiglipVisionConfig {
        hidden_size: 768,
        intermediate_size: 3072,
        num_hidden_layers: 12,
        num_attention_heads: 12,
        num_channels: 3,
        image_size: 224,
        patch_size: 16,
        hidden_act: "gelu_pytorch_tanh".into(),
        layer_norm_eps: 1e-6,
        vision_use_head: false,
    };
    cfg.text_config = Gemma2Config {
        vocab_size: 16_384,
        hidden_size: 1024,
        intermediate_size: 4096,
        num_hidden_layers: 6,
        num_attention_heads: 8,
        num_key_value_heads: 4,
        head_dim: 128,
        query_pre_attn_scalar: 128.0,
        tie_word_embeddings: false,
        ..Gemma2Config::spatialvla_4b()
    };
    cfg.projection_dim = 1024;
    cfg.image_token_index = 16_383;
    cfg.use_spatial_token = false;
    cfg
}

fn inputs(cfg: &SpatialVlaConfig) -> ModelInputs {
    let dev = Device::Cpu;
    let n = cfg.vision_config.num_patches();
    let mut ids = vec![cfg.image_token_index; n];
    ids.extend([2u32, 651, 2004, 611, 573, 14651, 611, 573, 10239, 108]);
    let t = ids.len();
    let s = cfg.vision_config.image_size;
    let px: Vec<f32> = (0..3 * s * s)
        .map(|i| ((i * 7919) % 1000) as f32 / 1000.0)
        .collect();
    ModelInputs {
        input_ids: Tensor::from_vec(ids, (1, t), &dev).unwrap_or_else(|e| panic!("{e}")),
        pixel_values: Tensor::from_vec(px, (1, 3, s, s), &dev).unwrap_or_else(|e| panic!("{e}")),
        depth: None,
        intrinsics: None,
        attention_mask: None,
        prefix_len: None,
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    match args.get(1).map(String::as_str) {
        Some("write") => {
            let dir = Path::new(args.get(2).ok_or("write DIR")?);
            st_model::init::write_random_checkpoint(dir, &mid_config(), 0, None)?;
        }
        Some("time") => {
            let dir = Path::new(args.get(2).ok_or("time DIR REPS")?);
            let reps: usize = args.get(3).map_or(Ok(3), |s| s.parse())?;
            let m = Checkpoint::open(dir)?.load_model(&LoadOptions::default())?;
            let inp = inputs(m.config());
            let fwd = min_cpu(reps, || {
                m.forward(&inp).unwrap_or_else(|e| panic!("{e}"));
            });
            let mut toks = Vec::new();
            let gen = min_cpu(reps, || {
                toks = m
                    .generate_greedy(&inp, 13, false)
                    .unwrap_or_else(|e| panic!("{e}"))
                    .0;
            });
            println!(
                "{{\"forward_cpu_s\": {fwd:.4}, \"generate13_cpu_s\": {gen:.4}, \"tokens\": {:?}}}",
                toks[0]
            );
        }
        Some("load") => {
            let dir = Path::new(args.get(2).ok_or("load DIR")?);
            let t0 = process_seconds();
            let ck = Checkpoint::open(dir)?;
            let m = ck.load_model(&LoadOptions::default())?;
            let load = process_seconds() - t0;
            let bytes: usize = ck
                .store
                .files
                .iter()
                .map(|f| f.metadata().map_or(0, |m| m.len() as usize))
                .sum();
            let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
            let kb = |key: &str| -> u64 {
                status
                    .lines()
                    .find_map(|l| l.strip_prefix(key))
                    .and_then(|v| v.split_whitespace().next()?.parse().ok())
                    .unwrap_or(0)
            };
            println!(
                "{{\"load_cpu_s\": {load:.3}, \"weights_mb\": {:.1}, \"peak_rss_mb\": {:.1}, \"rss_anon_mb\": {:.1}, \"rss_file_mb\": {:.1}, \"layers\": {}}}",
                bytes as f64 / 1e6,
                kb("VmHWM:") as f64 / 1e3,
                kb("RssAnon:") as f64 / 1e3,
                kb("RssFile:") as f64 / 1e3,
                m.config().text_config.num_hidden_layers,
            );
        }
        Some("layers") => {
            let reps: usize = args.get(2).map_or(Ok(3), |s| s.parse())?;
            let dev = Device::Cpu;
            let vcfg = SiglipVisionConfig {
                num_hidden_layers: 1,
                ..SiglipVisionConfig::so400m_224()
            };
            let vb = st_model::candle_nn::VarBuilder::zeros(DType::F32, &dev);
            let v = VisionModel::new(&vcfg, OpsMode::Fused, vb.clone())?;
            let x = Tensor::randn(0f32, 1.0, (1, 256, 1152), &dev)?;
            let sig = min_cpu(reps, || {
                v.forward_layer(0, &x).unwrap_or_else(|e| panic!("{e}"));
            });
            let tcfg = Gemma2Config {
                num_hidden_layers: 1,
                vocab_size: 8,
                ..Gemma2Config::spatialvla_4b()
            };
            let g = Gemma2::new(&tcfg, OpsMode::Fused, vb)?;
            let h = Tensor::randn(0f32, 1.0, (1, 267, 2304), &dev)?;
            let gem = min_cpu(reps, || {
                g.forward_layer(0, &h).unwrap_or_else(|e| panic!("{e}"));
            });
            println!("{{\"siglip_so400m_layer_cpu_s\": {sig:.4}, \"gemma2_2b_layer_t267_cpu_s\": {gem:.4}}}");
        }
        _ => {
            return Err(
                "usage: bench_forward write DIR | time DIR REPS | load DIR | layers REPS".into(),
            )
        }
    }
    Ok(())
}
