//! ZoeDepth benchmark of the candle model against transformers (see BENCHMARKS.md, `## ZoeDepth`).
//!
//! `cargo run --profile test -p st-model --example bench_zoedepth -- write DIR` writes the
//! mid-size checkpoint (BEiT width 512, 8 layers at 256 px, neck 128..512, fusion 128, the real
//! two 64-bin heads and router) that both sides load; `... -- time DIR REPS` prints the minimum
//! CPU seconds of one forward (and the stages: backbone, neck, heads); `... -- layer REPS` times
//! one real-size BEiT-L layer at 384 (1024 wide, 16 heads, 577 tokens, relative position bias).
//! `tools/bench/zoedepth_torch.py drive` runs the transformers side and interleaves.

use st_testutil::cpu::process_seconds;
use std::path::Path;

use st_model::candle_core::{DType, Device, Tensor};
use st_model::models::zoedepth::beit::Beit;
use st_model::models::zoedepth::{BeitConfig, ZoeDepth, ZoeDepthConfig};
use st_model::LoadOptions;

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
fn mid_config() -> ZoeDepthConfig {
    let mut c = ZoeDepthConfig::nyu_kitti();
    c.backbone_config = BeitConfig {
        hidden_size: 512,
        num_hidden_layers: 8,
        num_attention_heads: 8,
        intermediate_size: 2048,
        image_size: 256,
        out_indices: Some(vec![2, 4, 6, 8]),
        ..BeitConfig::large_384()
    };
    c.neck_hidden_sizes = vec![128, 256, 512, 512];
    c.fusion_hidden_size = 128;
    c.bottleneck_features = 128;
    c
}

fn pixels(s: usize) -> Tensor {
    let px: Vec<f32> = (0..3 * s * s)
        .map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0)
        .collect();
    Tensor::from_vec(px, (1, 3, s, s), &Device::Cpu).unwrap_or_else(|e| panic!("{e}"))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    match args.get(1).map(String::as_str) {
        Some("write") => {
            let dir = Path::new(args.get(2).ok_or("write DIR")?);
            st_model::init::write_random_zoedepth(dir, &mid_config(), 0)?;
        }
        Some("time") => {
            let dir = Path::new(args.get(2).ok_or("time DIR REPS")?);
            let reps: usize = args.get(3).map_or(Ok(3), |s| s.parse())?;
            let m = ZoeDepth::load(dir, &LoadOptions::default())?;
            let x = pixels(m.config().backbone_config.image_size);
            let mut mean = 0f32;
            let fwd = min_cpu(reps, || {
                let d = m.forward(&x).unwrap_or_else(|e| panic!("{e}"));
                mean = d
                    .predicted_depth
                    .mean_all()
                    .and_then(|t| t.to_scalar::<f32>())
                    .unwrap_or(f32::NAN);
            });
            let mut feats = None;
            let bb = min_cpu(reps, || {
                feats = Some(m.backbone().forward(&x).unwrap_or_else(|e| panic!("{e}")));
            });
            let (f, grid) = feats.ok_or("no features")?;
            let mut neck = None;
            let nk = min_cpu(reps, || {
                neck = Some(m.neck().forward(&f, grid).unwrap_or_else(|e| panic!("{e}")));
            });
            let neck = neck.ok_or("no neck")?;
            let mut rel = None;
            let rh = min_cpu(reps, || {
                rel = Some(
                    m.relative_head()
                        .forward(&neck.fused)
                        .unwrap_or_else(|e| panic!("{e}")),
                );
            });
            let (r, feat) = rel.ok_or("no relative head")?;
            let mh = min_cpu(reps, || {
                m.metric_head()
                    .forward(&feat, &neck.bottleneck, &neck.fused, &r)
                    .unwrap_or_else(|e| panic!("{e}"));
            });
            println!(
                "{{\"forward_cpu_s\": {fwd:.4}, \"backbone_cpu_s\": {bb:.4}, \"neck_cpu_s\": \
                 {nk:.4}, \"relative_head_cpu_s\": {rh:.4}, \"metric_head_cpu_s\": {mh:.4}, \
                 \"mean_depth\": {mean:.6}}}"
            );
        }
        Some("layer") => {
            let reps: usize = args.get(2).map_or(Ok(3), |s| s.parse())?;
            let dev = Device::Cpu;
            let cfg = BeitConfig {
                num_hidden_layers: 1,
                out_indices: Some(vec![1]),
                ..BeitConfig::large_384()
            };
            let vb = st_model::candle_nn::VarBuilder::zeros(DType::F32, &dev);
            let b = Beit::new(&cfg, vb)?;
            let x = Tensor::randn(0f32, 1.0, (1, 577, 1024), &dev)?;
            let t = min_cpu(reps, || {
                b.forward_layer(0, &x, (24, 24))
                    .unwrap_or_else(|e| panic!("{e}"));
            });
            println!("{{\"beit_l_layer_384_cpu_s\": {t:.4}}}");
        }
        _ => return Err("usage: bench_zoedepth write DIR | time DIR REPS | layer REPS".into()),
    }
    Ok(())
}
