//! The policy options shared by `serve`, `sim run` and `eval`: which policy, and the ST-VLA
//! settings (traces, buffer, ensembling) when it is a checkpoint.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context;
use st_policy::{
    ActionGrid, DepthSource, Policy, PolicyFactory, QuantizedPolicy, ReplayPolicy, StVlaConfig,
    StVlaModel, StVlaPolicy,
};
use st_serve::client::RemotePolicy;
use st_traces::TraceMode;

/// ST-VLA settings, for a checkpoint policy.
#[derive(clap::Args, Debug, Clone)]
pub struct StVlaArgs {
    /// How traces reach the model: none (untouched depth), a, b, c (drawn into depth; c is the
    /// paper's best) or tracevla (drawn on a second RGB image).
    #[arg(long, default_value = "c", value_parser = parse_traces)]
    pub traces: TraceMode,
    /// Frames in the observation buffer (the paper: 30; 7 and 15 in its ablation).
    #[arg(long, default_value_t = 30)]
    pub buffer: usize,
    /// Keep only the latest N positions of each trace (TraceVLA's overlay: 10); by default a
    /// trace runs through the whole buffer.
    #[arg(long)]
    pub trace_window: Option<usize>,
    /// Return the whole predicted chunk instead of SimplerEnv's ensembled single action.
    #[arg(long)]
    pub no_ensemble: bool,
    /// Statistics key of processor_config.json for un-normalisation (default: the only one,
    /// else bridge_orig/1.0.0).
    #[arg(long)]
    pub unnorm_key: Option<String>,
    /// Where the depth comes from: observation (the simulator's or dataset's depth sent with
    /// each observation) or zoe (ZoeDepth estimated from RGB with the checkpoint's
    /// vision_zoe_model weights, as SpatialVLA does).
    #[arg(long, default_value = "observation", value_parser = parse_depth)]
    pub depth: DepthSource,
    /// Seed of the trace sampling (set by `stvla eval --seed`).
    #[arg(skip)]
    pub seed: u64,
    /// The point tracker of the Spatial Traces.
    #[command(flatten)]
    pub tracker: super::tracker::TrackerArgs,
    /// Pass every action of the policy (any kind) through this checkpoint's action grid: its
    /// statistics and bins, as its model's own predictions are. With `--policy scripted` this
    /// measures the success the grid allows.
    #[arg(long, value_name = "CHECKPOINT")]
    pub quantize: Option<PathBuf>,
    /// Refuse (with an error reply) prompts of more tokens than this.
    #[arg(long, default_value_t = st_model::prompt::DEFAULT_MAX_TEXT_TOKENS)]
    pub max_prompt_tokens: usize,
    /// Where and in what precision the checkpoint runs.
    #[command(flatten)]
    pub compute: super::compute::ComputeArgs,
}

impl Default for StVlaArgs {
    /// The command-line defaults.
    fn default() -> Self {
        Self {
            traces: TraceMode::C,
            buffer: 30,
            trace_window: None,
            no_ensemble: false,
            unnorm_key: None,
            depth: DepthSource::Observation,
            seed: 0,
            tracker: super::tracker::TrackerArgs::default(),
            quantize: None,
            max_prompt_tokens: st_model::prompt::DEFAULT_MAX_TEXT_TOKENS,
            compute: super::compute::ComputeArgs::default(),
        }
    }
}

fn parse_traces(s: &str) -> Result<TraceMode, String> {
    s.parse().map_err(|e: st_traces::TraceError| e.to_string())
}

/// Parses `--depth`.
pub(crate) fn parse_depth(s: &str) -> Result<DepthSource, String> {
    s.parse().map_err(|e: st_core::CoreError| e.to_string())
}

impl StVlaArgs {
    /// The policy configuration (loads the CoTracker3 weights when that tracker is chosen).
    pub fn config(&self) -> anyhow::Result<StVlaConfig> {
        let mut cfg = StVlaConfig {
            traces: self.traces,
            ensemble: !self.no_ensemble,
            unnorm_key: self.unnorm_key.clone(),
            max_prompt_tokens: self.max_prompt_tokens,
            ..StVlaConfig::default()
        };
        cfg.pipeline.buffer = self.buffer;
        cfg.pipeline.select.window = self.trace_window;
        cfg.pipeline.select.seed = self.seed;
        cfg.tracker = self.tracker.cotracker()?;
        if cfg.traces != TraceMode::None {
            cfg.pipeline
                .validate()
                .map_err(|e| anyhow::anyhow!("spatial traces: {e}"))?;
        }
        Ok(cfg)
    }
}

/// The checkpoint used when no policy is named: `$STVLA_DEFAULT_CHECKPOINT`, else the one shipped
/// in the repository's `checkpoints/default` (found from any working directory).
pub fn default_checkpoint() -> anyhow::Result<PathBuf> {
    let dir = std::env::var_os("STVLA_DEFAULT_CHECKPOINT").map_or_else(
        || {
            PathBuf::from(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../../checkpoints/default"
            ))
        },
        PathBuf::from,
    );
    anyhow::ensure!(
        dir.join("config.json").is_file(),
        "no policy named and no default checkpoint at {} (set STVLA_DEFAULT_CHECKPOINT or pass \
         --policy)",
        dir.display()
    );
    Ok(dir)
}

/// Where a policy comes from.
#[derive(Debug, Clone)]
pub enum PolicySource {
    /// The simulator's scripted expert.
    Scripted,
    /// A recorded action list.
    Replay {
        /// `{"actions": [[7 floats], ...]}`.
        actions: PathBuf,
        /// Actions per reply.
        horizon: usize,
    },
    /// An openpi-protocol server.
    Remote(String),
    /// A checkpoint directory.
    Checkpoint(PathBuf),
}

impl PolicySource {
    /// Parses `scripted`, `ws://HOST:PORT` or a checkpoint directory.
    pub fn parse(s: &str) -> anyhow::Result<Self> {
        if s == "scripted" {
            return Ok(Self::Scripted);
        }
        if s.starts_with("ws://") || s.starts_with("wss://") {
            return Ok(Self::Remote(s.to_owned()));
        }
        let dir = st_model::hub::resolve_checkpoint(std::path::Path::new(s))?;
        anyhow::ensure!(
            dir.join("config.json").is_file(),
            "--policy {s:?}: expected `scripted`, `ws://HOST:PORT`, a checkpoint directory \
             (with config.json) or a hub id org/name[@revision] in the local hub cache"
        );
        Ok(Self::Checkpoint(dir))
    }

    /// A short name for logs and reports.
    pub fn name(&self) -> String {
        match self {
            Self::Scripted => "scripted".into(),
            Self::Replay { actions, .. } => format!("replay:{}", actions.display()),
            Self::Remote(url) => url.clone(),
            Self::Checkpoint(dir) => dir.display().to_string(),
        }
    }

    /// A factory of fresh policies (a checkpoint is loaded once and shared), quantised by
    /// `st.quantize`'s grid when it is set.
    pub fn factory(&self, st: &StVlaArgs) -> anyhow::Result<PolicyFactory> {
        let plain = self.plain_factory(st)?;
        let Some(dir) = &st.quantize else {
            return Ok(plain);
        };
        let grid = ActionGrid::from_checkpoint(dir, st.unnorm_key.as_deref())
            .with_context(|| format!("--quantize {}", dir.display()))?;
        Ok(Arc::new(move || {
            Ok(Box::new(QuantizedPolicy::new(plain()?, grid.clone())) as Box<dyn Policy>)
        }))
    }

    fn plain_factory(&self, st: &StVlaArgs) -> anyhow::Result<PolicyFactory> {
        Ok(match self {
            Self::Scripted => {
                Arc::new(|| Ok(Box::new(st_eval::ScriptedPolicy::new()) as Box<dyn Policy>))
            }
            Self::Replay { actions, horizon } => {
                let template = ReplayPolicy::from_json_file(actions, *horizon)?;
                Arc::new(move || Ok(Box::new(template.clone()) as Box<dyn Policy>))
            }
            Self::Remote(url) => {
                let url = url.clone();
                Arc::new(move || {
                    RemotePolicy::connect(&url)
                        .map(|p| Box::new(p) as Box<dyn Policy>)
                        .map_err(|e| st_policy::PolicyError::Setup(e.to_string()))
                })
            }
            Self::Checkpoint(dir) => {
                let model = Arc::new(
                    StVlaModel::load_with_depth(dir, st.depth, &st.compute.load_options()?)
                        .with_context(|| format!("loading checkpoint {}", dir.display()))?,
                );
                let cfg = st.config()?;
                // Fail now, not at the first connection, when the settings are wrong.
                StVlaPolicy::new(model.clone(), cfg.clone())?;
                Arc::new(move || {
                    Ok(Box::new(StVlaPolicy::new(model.clone(), cfg.clone())?) as Box<dyn Policy>)
                })
            }
        })
    }
}
