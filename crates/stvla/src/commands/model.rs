//! `stvla model`: inspect, create, run and act with ST-VLA / SpatialVLA / PaliGemma checkpoints.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{bail, Context};
use st_model::candle_core::{DType, Device};
use st_model::checkpoint::{read_tensors, write_tensors};
use st_model::config::ModelKind;
use st_model::prompt::InputMode;
use st_model::{Checkpoint, LoadOptions, SpatialVlaConfig};

use super::compute::ComputeArgs;

/// Arguments of `stvla model`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Subcommand, Debug)]
enum Command {
    /// Print the config, parameter counts, dtypes and which weights are present.
    Info {
        /// Checkpoint directory.
        dir: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Write a random checkpoint in the HF layout.
    Init {
        /// Preset: tiny, small, tiny-zoe (with a tiny ZoeDepth), spatialvla_4b, a standalone
        /// ZoeDepth: zoedepth-tiny, zoedepth-nyu-kitti; or a SpatialVLA `config.json` (a path
        /// ending in `.json`).
        #[arg(long, default_value = "tiny")]
        preset: String,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// Seed of the random weights.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// A processor_config.json whose grids, intrinsics and statistics to copy (default:
        /// uniform placeholder grids).
        #[arg(long)]
        processor: Option<PathBuf>,
    },
    /// Run a forward pass on a safetensors file of inputs; write logits and image features.
    Forward {
        /// Checkpoint directory.
        dir: PathBuf,
        /// Inputs: pixel_values [B,3,S,S] in [0,1], input_ids int64 [B,T], optional depth
        /// [B,S,S] metres, intrinsics [B,3,3], attention_mask [B,T], prefix_len. For a ZoeDepth
        /// checkpoint (model_type zoedepth): pixel_values [B,3,H,W] normalised as HF receives
        /// them.
        #[arg(long)]
        inputs: PathBuf,
        /// Output safetensors: logits [B,T,V], image_features [B,N,D] (and siglip/ego3d); for
        /// ZoeDepth predicted_depth [B,H',W'] (and domain_logits [B,2]).
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        compute: ComputeArgs,
    },
    /// Predict and print the 4x7 action chunk for one observation.
    Act {
        /// Checkpoint directory.
        dir: PathBuf,
        /// RGB image (PNG/JPEG).
        #[arg(long)]
        image: PathBuf,
        /// Depth PNG, 16-bit millimetres (raw or traced); without it the depth is the
        /// checkpoint's ZoeDepth estimate from the image (SpatialVLA's path, then timed too).
        #[arg(long)]
        depth: Option<PathBuf>,
        /// The instruction.
        #[arg(long)]
        instruction: String,
        /// TraceVLA-style: the image with traces drawn, given beside the original.
        #[arg(long)]
        traced_image: Option<PathBuf>,
        /// Separator id between the two images in TraceVLA mode.
        #[arg(long, default_value_t = 108)]
        separator: u32,
        /// Dataset statistics key for un-normalisation (default: the only one, or bridge_orig/1.0.0).
        #[arg(long)]
        unnorm_key: Option<String>,
        /// Intrinsics key of processor_config (default: unnorm key, then `default`).
        #[arg(long)]
        intrinsics_key: Option<String>,
        /// Instruction token ids (comma-separated, including the trailing "\n" id) when the
        /// checkpoint has no tokenizer.json.
        #[arg(long)]
        text_ids: Option<String>,
        /// Refuse an instruction of more tokens than this.
        #[arg(long, default_value_t = st_model::prompt::DEFAULT_MAX_TEXT_TOKENS)]
        max_prompt_tokens: usize,
        /// Print JSON.
        #[arg(long)]
        json: bool,
        /// Time N more steps after the first (warm-up) one and print the median and p90
        /// latency (and the GPU memory in use, on a GPU).
        #[arg(long, default_value_t = 0)]
        repeat: usize,
        #[command(flatten)]
        compute: ComputeArgs,
    },
    /// Convert an upstream CoTracker3 checkpoint (`scaled_offline.pth`) to safetensors for
    /// `--tracker cotracker3`, checking every tensor against the offline model's layout (read
    /// with candle's PyTorch pickle reader; no Python needed).
    ConvertCotracker {
        /// The upstream .pth file.
        input: PathBuf,
        /// The safetensors file to write.
        output: PathBuf,
    },
}

/// `stvla model convert-cotracker`.
fn convert_cotracker(input: &std::path::Path, output: &std::path::Path) -> anyhow::Result<()> {
    if !input.is_file() {
        bail!("{}: no such checkpoint file", input.display());
    }
    let cfg = st_model::models::cotracker3::CoTrackerConfig::offline();
    let n = st_model::models::cotracker3::convert_pth(input, output, &cfg)?;
    println!(
        "{}: {n} CoTracker3 tensors checked against the offline model's layout",
        output.display()
    );
    Ok(())
}

/// Runs `stvla model`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Command::Info { dir, json } => info(&dir, json),
        Command::ConvertCotracker { input, output } => convert_cotracker(&input, &output),
        Command::Init {
            preset,
            out,
            seed,
            processor,
        } => {
            if let Some(z) = preset.strip_prefix("zoedepth-") {
                let cfg = st_model::models::zoedepth::ZoeDepthConfig::preset(z)?;
                st_model::init::write_random_zoedepth(&out, &cfg, seed)?;
                println!(
                    "wrote random {preset} checkpoint (seed {seed}) to {}",
                    out.display()
                );
                return Ok(());
            }
            let cfg = SpatialVlaConfig::preset_or_file(&preset)?;
            let proc = match processor {
                Some(p) => Some(st_model::processor::ProcessorConfig::from_file(&p)?),
                None => None,
            };
            st_model::init::write_random_checkpoint(&out, &cfg, seed, proc.as_ref())?;
            println!(
                "wrote random {preset} checkpoint (seed {seed}) to {}",
                out.display()
            );
            Ok(())
        }
        Command::Forward {
            dir,
            inputs,
            out,
            compute,
        } => forward(&dir, &inputs, &out, &compute.load_options()?),
        Command::Act {
            dir,
            image,
            depth,
            instruction,
            traced_image,
            separator,
            unnorm_key,
            intrinsics_key,
            text_ids,
            max_prompt_tokens,
            json,
            repeat,
            compute,
        } => {
            let opts = compute.load_options()?;
            let ckpt = Checkpoint::open(&dir)?;
            let Some(processor) = ckpt.processor.clone() else {
                bail!(
                    "{}: no processor_config.json (needed for the action grids)",
                    dir.display()
                );
            };
            let unnorm_key = unnorm_key.unwrap_or_else(|| processor.default_unnorm_key());
            let text_ids = match text_ids {
                Some(s) => s
                    .split(',')
                    .map(|x| x.trim().parse::<u32>())
                    .collect::<Result<Vec<_>, _>>()
                    .with_context(|| format!("--text-ids `{s}`: expected comma-separated ids"))?,
                None => st_model::prompt::instruction_ids(
                    &ckpt.tokenizer()?,
                    &instruction,
                    max_prompt_tokens,
                )?,
            };
            let model = ckpt.load_model(&opts)?;
            let rgb = st_core::io::load_rgb(&image)?;
            let (zoe, d) = match &depth {
                Some(p) => (None, st_core::io::load_depth_mm(p)?),
                None => {
                    let z = st_model::ZoeDepthEstimator::new(
                        ckpt.load_zoedepth(&opts)?,
                        ckpt.config.vision_config.image_size,
                    );
                    let d = z.estimate_rgb(&rgb)?;
                    (Some(z), d)
                }
            };
            let traced = match &traced_image {
                Some(p) => Some(st_core::io::load_rgb(p)?),
                None => None,
            };
            let req = st_model::act::ActRequest {
                rgb: &rgb,
                depth: &d,
                traced_rgb: traced.as_ref(),
                text_ids,
                intrinsics_key: intrinsics_key.unwrap_or_else(|| unnorm_key.clone()),
                unnorm_key,
                mode: if traced.is_some() {
                    InputMode::TraceVla { separator }
                } else {
                    InputMode::Single
                },
                cancel: None,
            };
            let out = st_model::act::act(&model, &processor, &req)?;
            let timing = time_steps(repeat, &opts.device, || {
                if let Some(z) = &zoe {
                    z.estimate_rgb(&rgb)?;
                }
                st_model::act::act(&model, &processor, &req).map(drop)
            })?;
            if json {
                let v = serde_json::json!({"token_ids": out.token_ids, "normalized": out.normalized,
                    "actions": out.actions, "clipped_ids": out.clipped, "timing": timing});
                println!("{}", serde_json::to_string_pretty(&v)?);
            } else {
                println!("tokens: {:?}", out.token_ids);
                if out.clipped > 0 {
                    println!(
                        "warning: {} generated ids were outside their slot and were clipped",
                        out.clipped
                    );
                }
                println!(
                    "step        x         y         z      roll     pitch       yaw   gripper"
                );
                for (i, a) in out.actions.iter().enumerate() {
                    let cells: Vec<String> = a.iter().map(|v| format!("{v:9.5}")).collect();
                    println!("{i:4} {}", cells.join(" "));
                }
                if let Some(t) = &timing {
                    println!("{t}");
                }
            }
            Ok(())
        }
    }
}

/// Latency of repeated steps (`model act --repeat`).
#[derive(Debug, serde::Serialize)]
struct Timing {
    /// Timed steps.
    steps: usize,
    /// Median milliseconds per step.
    median_ms: f64,
    /// 90th percentile.
    p90_ms: f64,
    /// GPU memory in use (total minus free) after the steps, bytes; `None` on the CPU.
    gpu_memory_used: Option<usize>,
}

impl std::fmt::Display for Timing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "latency over {} steps: median {:.2} ms, p90 {:.2} ms",
            self.steps, self.median_ms, self.p90_ms
        )?;
        if let Some(b) = self.gpu_memory_used {
            #[allow(clippy::cast_precision_loss)]
            let gib = b as f64 / f64::from(1u32 << 30);
            write!(f, ", GPU memory in use {gib:.2} GiB")?;
        }
        Ok(())
    }
}

/// Times `n` calls of `step` (wall clock; each step ends with its tokens on the host, so GPU
/// work is complete); `None` when `n` is 0.
fn time_steps(
    n: usize,
    device: &Device,
    mut step: impl FnMut() -> st_model::Result<()>,
) -> anyhow::Result<Option<Timing>> {
    if n == 0 {
        return Ok(None);
    }
    let mut ms = Vec::with_capacity(n);
    for _ in 0..n {
        let t0 = std::time::Instant::now();
        step()?;
        ms.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    ms.sort_by(f64::total_cmp);
    let at = |q: f64| {
        #[allow(
            clippy::cast_possible_truncation,
            clippy::cast_sign_loss,
            clippy::cast_precision_loss
        )]
        let i = ((q * (n - 1) as f64).round() as usize).min(n - 1);
        ms[i]
    };
    let gpu_memory_used = st_model::device::memory_info(device)?.map(|(free, total)| total - free);
    Ok(Some(Timing {
        steps: n,
        median_ms: at(0.5),
        p90_ms: at(0.9),
        gpu_memory_used,
    }))
}

fn info(dir: &std::path::Path, json: bool) -> anyhow::Result<()> {
    let ckpt = Checkpoint::open(dir)?;
    let s = ckpt.summary();
    let cfg = &ckpt.config;
    let present = |p: &str| s.by_prefix.contains_key(p);
    let lm_head = ckpt.store.contains("language_model.lm_head.weight");
    let weights: BTreeMap<&str, bool> = [
        ("vision_tower", present("vision_tower")),
        ("multi_modal_projector", present("multi_modal_projector")),
        ("language_model", present("language_model")),
        ("language_model.lm_head (untied)", lm_head),
        (
            "position_embedding_3d (Ego3D)",
            present("position_embedding_3d"),
        ),
        ("spatial_embed_tokens", present("spatial_embed_tokens")),
        ("vision_zoe_model (ZoeDepth)", present("vision_zoe_model")),
    ]
    .into_iter()
    .collect();
    let total: u64 = s.by_prefix.values().sum();
    if json {
        let v = serde_json::json!({"dir": dir, "model_type": cfg.model_type, "config": cfg,
            "parameters": s.by_prefix, "total_parameters": total, "dtypes": s.by_dtype,
            "tensors": s.tensors, "weights_present": weights,
            "processor_config": ckpt.processor.is_some(), "tokenizer": ckpt.tokenizer_path.is_some(),
            "devices": st_model::device::supported_devices()});
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    let (v, t) = (&cfg.vision_config, &cfg.text_config);
    println!("checkpoint: {}", dir.display());
    println!(
        "model_type: {} ({})",
        cfg.model_type,
        match cfg.kind() {
            ModelKind::SpatialVla => "SigLIP + Ego3D + projector + Gemma2, spatial action tokens",
            ModelKind::PaliGemma => "SigLIP + projector + Gemma2, no Ego3D term",
        }
    );
    println!(
        "vision: SigLIP {}px patch {} -> {} tokens, hidden {}, {} layers, {} heads, mlp {}",
        v.image_size,
        v.patch_size,
        v.num_patches(),
        v.hidden_size,
        v.num_hidden_layers,
        v.num_attention_heads,
        v.intermediate_size
    );
    println!(
        "text: Gemma2 hidden {}, {} layers, {} heads x {} (kv {}), mlp {}, vocab {}, softcaps {:?}/{:?}, tied head {}",
        t.hidden_size,
        t.num_hidden_layers,
        t.num_attention_heads,
        t.head_dim,
        t.num_key_value_heads,
        t.intermediate_size,
        t.vocab_size,
        t.attn_logit_softcapping,
        t.final_logit_softcapping,
        t.tie_word_embeddings
    );
    println!(
        "tokens: <image> {}, bos {}, eos {}, actions [{}, {}) spatial_token {}",
        cfg.image_token_index,
        cfg.bos_token_id,
        cfg.eos_token_id,
        cfg.action_token_begin_idx,
        cfg.action_token_begin_idx as usize + cfg.spatial_token_num,
        cfg.use_spatial_token
    );
    println!(
        "runs on: {} (this binary)",
        st_model::device::supported_devices()
    );
    println!("files: {}", ckpt.store.files.len());
    println!("tensors: {} ({:?})", s.tensors, s.by_dtype);
    println!("parameters: {total}");
    for (p, n) in &s.by_prefix {
        println!("  {p:<24} {n:>14}");
    }
    println!("weights present:");
    for (w, p) in &weights {
        println!("  {w:<40} {}", if *p { "yes" } else { "no" });
    }
    println!(
        "processor_config.json: {}, tokenizer.json: {}",
        if ckpt.processor.is_some() {
            "yes"
        } else {
            "no"
        },
        if ckpt.tokenizer_path.is_some() {
            "yes"
        } else {
            "no"
        }
    );
    Ok(())
}

fn forward(
    dir: &std::path::Path,
    inputs: &std::path::Path,
    out: &std::path::Path,
    opts: &LoadOptions,
) -> anyhow::Result<()> {
    if is_zoedepth(dir)? {
        return zoedepth_forward(dir, inputs, out, opts);
    }
    let ckpt = Checkpoint::open(dir)?;
    let tensors = read_tensors(inputs, &opts.device)?;
    let mi = st_model::inputs::inputs_from_tensors(&tensors, &ckpt.config)
        .with_context(|| format!("inputs {}", inputs.display()))?;
    let model = ckpt.load_model(opts)?;
    let f = model.forward(&mi)?;
    let mut o = BTreeMap::new();
    o.insert("logits".to_string(), f.logits.to_dtype(DType::F32)?);
    o.insert(
        "image_features".to_string(),
        f.image.image_features.to_dtype(DType::F32)?,
    );
    o.insert(
        "siglip_last_hidden_state".to_string(),
        f.image.siglip.to_dtype(DType::F32)?,
    );
    o.insert(
        "projector_out".to_string(),
        f.image.projector_out.to_dtype(DType::F32)?,
    );
    if let Some(e) = &f.image.ego3d {
        o.insert("ego3d_pos_embed".to_string(), e.to_dtype(DType::F32)?);
    }
    if let Some(x) = &f.image.ego3d_xyz {
        o.insert("ego3d_xyz".to_string(), x.to_dtype(DType::F32)?);
    }
    write_tensors(out, &o)?;
    let dims = f.logits.dims().to_vec();
    println!("wrote {} (logits {dims:?})", out.display());
    Ok(())
}

/// Whether `dir/config.json` says `model_type: zoedepth`.
fn is_zoedepth(dir: &std::path::Path) -> anyhow::Result<bool> {
    let path = dir.join("config.json");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    Ok(v.get("model_type").and_then(serde_json::Value::as_str) == Some("zoedepth"))
}

/// `model forward` on a ZoeDepth checkpoint: `pixel_values` in, `predicted_depth` out.
fn zoedepth_forward(
    dir: &std::path::Path,
    inputs: &std::path::Path,
    out: &std::path::Path,
    opts: &LoadOptions,
) -> anyhow::Result<()> {
    let tensors = read_tensors(inputs, &opts.device)?;
    let px = tensors.get("pixel_values").with_context(|| {
        format!(
            "inputs {}: no `pixel_values` [B,3,H,W] (normalised as HF receives them)",
            inputs.display()
        )
    })?;
    let model = st_model::models::zoedepth::ZoeDepth::load(dir, opts)?;
    let f = model.forward(&px.to_dtype(opts.dtype)?)?;
    let mut o = BTreeMap::new();
    o.insert(
        "predicted_depth".to_string(),
        f.predicted_depth.to_dtype(DType::F32)?,
    );
    if let Some(l) = &f.domain_logits {
        o.insert("domain_logits".to_string(), l.to_dtype(DType::F32)?);
    }
    write_tensors(out, &o)?;
    let dims = f.predicted_depth.dims().to_vec();
    println!("wrote {} (predicted_depth {dims:?})", out.display());
    Ok(())
}
