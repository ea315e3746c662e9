//! Training throughput of a tiny model (the PaliGemma-kind tiny config, so that transformers'
//! `PaliGemmaForConditionalGeneration` runs the very same network on the other side).
//!
//! ```text
//! bench_train write DIR [PRESET]     tiny (or small) PaliGemma2-style checkpoint +
//!                                    batch.safetensors
//! bench_train time DIR MODE STEPS    MODE full|lora: one JSON line with the per-step CPU time
//!                                    (min and mean over STEPS after 2 warm-up steps) split into
//!                                    forward+loss, backward, optimizer
//! bench_train adapter DIR OUT        seeded random LoRA adapters (B non-zero) saved in peft's
//!                                    format into OUT, with OUT/logits.safetensors: the adapted
//!                                    model's logits of example 0 (prefix = prompt), for
//!                                    `tools/bench/train_torch.py peft-check DIR OUT`
//! ```
//!
//! The step is the one `st-train` runs (suffix logits, cross-entropy on the 13 suffix ids,
//! backward, global-norm clip, AdamW at lr 5e-5). LoRA: r 32, alpha 32 on SpatialVLA's targets.
//! Driven, interleaved with PyTorch, by `tools/bench/train_torch.py drive`.

#![allow(clippy::unwrap_used, reason = "benchmark binary")]

use st_testutil::cpu::process_seconds;
use std::collections::BTreeMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use st_model::checkpoint::{read_tensors, write_tensors};
use st_model::Checkpoint;
use st_train::config::TrainMode;
use st_train::data::Example;
use st_train::loss::{cross_entropy, suffix_logits};
use st_train::model::TrainModel;
use st_train::optim::{clip_grad_norm, AdamW, AdamWParams};

const N_EXAMPLES: usize = 8;

/// The preset (`tiny` or `small`) as a PaliGemma-kind config.
fn config(preset: &str) -> st_model::SpatialVlaConfig {
    let mut c = st_model::SpatialVlaConfig::preset(preset).unwrap();
    c.model_type = "paligemma".into();
    c
}

fn write(dir: &Path, preset: &str) {
    let cfg = config(preset);
    st_model::init::write_random_checkpoint(dir, &cfg, 0, None).unwrap();
    let s = cfg.vision_config.image_size;
    let n_img = cfg.vision_config.num_patches();
    let text =
        st_model::prompt::byte_text_ids("put the spoon on the towel\n", cfg.image_token_index);
    let mut ids = Vec::new();
    for k in 0..N_EXAMPLES {
        let mut row = st_model::prompt::prompt_ids(
            st_model::prompt::InputMode::Single,
            cfg.image_token_index,
            n_img,
            cfg.bos_token_id,
            &text,
        );
        for j in 0..12u32 {
            row.push(cfg.action_token_begin_idx + (k as u32 * 977 + j * 331) % 8194);
        }
        row.push(cfg.eos_token_id);
        ids.extend(row.into_iter().map(i64::from));
    }
    let t = ids.len() / N_EXAMPLES;
    let px: Vec<f32> = (0..N_EXAMPLES * 3 * s * s)
        .map(|i| ((i * 7919) % 1000) as f32 / 1000.0)
        .collect();
    let mut m = BTreeMap::new();
    m.insert(
        "input_ids".to_string(),
        Tensor::from_vec(ids, (N_EXAMPLES, t), &Device::Cpu).unwrap(),
    );
    m.insert(
        "pixel_values".to_string(),
        Tensor::from_vec(px, (N_EXAMPLES, 3, s, s), &Device::Cpu).unwrap(),
    );
    m.insert(
        "prompt_len".to_string(),
        Tensor::new(&[(t - 13) as i64], &Device::Cpu).unwrap(),
    );
    write_tensors(&dir.join("batch.safetensors"), &m).unwrap();
    println!("wrote {} (T = {t})", dir.display());
}

fn time(dir: &Path, mode: &str, steps: usize) {
    let ckpt = Checkpoint::open(dir).unwrap();
    let (mode, lora) = match mode {
        "full" => (TrainMode::Full, None),
        _ => (
            TrainMode::Lora,
            Some(st_model::lora::LoraConfig::spatialvla(32, 32.0)),
        ),
    };
    let tm = TrainModel::from_checkpoint(&ckpt, mode, lora, &candle_core::Device::Cpu).unwrap();
    let b = read_tensors(&dir.join("batch.safetensors"), &Device::Cpu).unwrap();
    let ids = b["input_ids"].to_dtype(DType::U32).unwrap();
    let plen = b["prompt_len"].to_vec1::<i64>().unwrap()[0] as usize;
    let s = ckpt.config.vision_config.image_size;
    let examples: Vec<Example> = (0..N_EXAMPLES)
        .map(|k| Example {
            episode: 0,
            step: k,
            pixel_values: b["pixel_values"].narrow(0, k, 1).unwrap(),
            depth: Tensor::ones((1, s, s), DType::F32, &Device::Cpu).unwrap(),
            input_ids: ids.get(k).unwrap().to_vec1::<u32>().unwrap(),
            prompt_len: plen,
            action_ids: Vec::new(),
            actions: Vec::new(),
            aux: None,
        })
        .collect();
    let k = Tensor::eye(3, DType::F32, &Device::Cpu)
        .unwrap()
        .unsqueeze(0)
        .unwrap();
    let mut opt = AdamW::new(
        &tm.vars,
        AdamWParams {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
        },
    )
    .unwrap();
    let (mut fw, mut bw, mut op) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..steps + 2 {
        let ex = &examples[i % N_EXAMPLES];
        let t0 = process_seconds();
        let logits = suffix_logits(&tm.model, ex, &k).unwrap();
        let loss = cross_entropy(&logits, &ex.input_ids[ex.prompt_len..]).unwrap();
        let _ = loss.to_scalar::<f32>().unwrap();
        let t1 = process_seconds();
        let grads = loss.backward().unwrap();
        let t2 = process_seconds();
        let mut g: BTreeMap<String, Tensor> = tm
            .vars
            .iter()
            .map(|(n, v)| {
                (
                    n.clone(),
                    grads
                        .get(v.as_tensor())
                        .cloned()
                        .unwrap_or_else(|| v.zeros_like().unwrap()),
                )
            })
            .collect();
        clip_grad_norm(&mut g, 1.0).unwrap();
        opt.step(&tm.vars, &g, 5e-5).unwrap();
        let t3 = process_seconds();
        if i >= 2 {
            fw.push(t1 - t0);
            bw.push(t2 - t1);
            op.push(t3 - t2);
        }
    }
    let tot: Vec<f64> = (0..fw.len()).map(|i| fw[i] + bw[i] + op[i]).collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let min = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
    println!(
        "{}",
        serde_json::json!({
            "step_cpu_s_min": min(&tot), "step_cpu_s_mean": mean(&tot),
            "forward_cpu_s_mean": mean(&fw), "backward_cpu_s_mean": mean(&bw),
            "optimizer_cpu_s_mean": mean(&op),
            "trainable_params": tm.trainable_params(), "steps": steps,
        })
    );
}

fn adapter(dir: &Path, out: &Path) {
    let ckpt = Checkpoint::open(dir).unwrap();
    let mut model = ckpt.load_model(&st_model::LoadOptions::default()).unwrap();
    let mut cfg = st_model::lora::LoraConfig::spatialvla(8, 16.0);
    cfg.seed = 7;
    let ad = st_model::lora::Adapters::attach(&mut model, cfg).unwrap();
    for (i, (k, v)) in ad.vars.iter().enumerate() {
        if k.ends_with("lora_B.weight") {
            let r = Tensor::randn(0f32, 0.05, v.shape(), &Device::Cpu).unwrap();
            v.set(&(r + 0.001 * i as f64).unwrap()).unwrap();
        }
    }
    ad.save(out, None).unwrap();
    let b = read_tensors(&dir.join("batch.safetensors"), &Device::Cpu).unwrap();
    let plen = b["prompt_len"].to_vec1::<i64>().unwrap()[0] as usize;
    let inputs = st_model::ModelInputs {
        input_ids: b["input_ids"]
            .narrow(0, 0, 1)
            .unwrap()
            .to_dtype(DType::U32)
            .unwrap(),
        pixel_values: b["pixel_values"].narrow(0, 0, 1).unwrap(),
        depth: None,
        intrinsics: None,
        attention_mask: None,
        prefix_len: Some(plen),
    };
    let logits = model.forward(&inputs).unwrap().logits;
    let mut m = BTreeMap::new();
    m.insert("logits".to_string(), logits);
    write_tensors(&out.join("logits.safetensors"), &m).unwrap();
    println!(
        "wrote {} ({} adapter tensors)",
        out.display(),
        ad.vars.len()
    );
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    match a.get(1).map(String::as_str) {
        Some("write") => write(Path::new(&a[2]), a.get(3).map_or("tiny", String::as_str)),
        Some("adapter") => adapter(Path::new(&a[2]), Path::new(&a[3])),
        Some("time") => time(
            Path::new(&a[2]),
            &a[3],
            a.get(4).and_then(|s| s.parse().ok()).unwrap_or(20),
        ),
        _ => eprintln!("usage: bench_train write DIR [tiny|small] | time DIR full|lora STEPS"),
    }
}
