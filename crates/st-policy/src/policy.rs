//! The `Policy` trait and what flows through it.

use serde::Serialize;
use st_core::{DepthMap, Intrinsics, Rgb8Image};

use crate::error::Result;

/// What a policy receives at one control step.
#[derive(Clone, Debug)]
pub struct PolicyObservation {
    /// Camera image (any size; the policy resizes as it needs).
    pub image: Rgb8Image,
    /// Metric depth aligned with `image`, when the caller has it.
    pub depth: Option<DepthMap>,
    /// Intrinsics of `image`, when known.
    pub intrinsics: Option<Intrinsics>,
    /// Proprioceptive state, when the caller sends it.
    pub state: Option<Vec<f32>>,
    /// The simulator's expert state (`st_sim::expert::ExpertState::to_vec`), sent by our
    /// simulator for the scripted policy; other policies ignore it.
    pub privileged: Option<Vec<f64>>,
    /// The instruction.
    pub prompt: String,
}

impl PolicyObservation {
    /// An observation with just an image and an instruction.
    #[must_use]
    pub fn new(image: Rgb8Image, prompt: &str) -> Self {
        Self {
            image,
            depth: None,
            intrinsics: None,
            state: None,
            privileged: None,
            prompt: prompt.to_owned(),
        }
    }
}

/// A chunk of 7-D actions `[x, y, z, rx, ry, rz, gripper]`, to be executed in order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ActionChunk {
    /// The actions, first to execute first.
    pub actions: Vec<[f32; 7]>,
}

/// What a policy says about itself (sent as the server's metadata frame).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct PolicyMetadata {
    /// Policy kind and name.
    pub policy: String,
    /// Actions per chunk.
    pub action_horizon: usize,
    /// Values per action.
    pub action_dim: usize,
    /// The image size the policy works at internally `[height, width]`, when fixed.
    pub image_size: Option<[usize; 2]>,
    /// Whether the policy uses `observation/depth` when it is sent.
    pub uses_depth: bool,
}

/// A control policy with explicit episodes.
pub trait Policy: Send {
    /// What the policy is.
    fn metadata(&self) -> PolicyMetadata;
    /// Starts a new episode: clears every per-episode state.
    fn reset(&mut self);
    /// Maps the current observation to an action chunk.
    fn infer(&mut self, obs: &PolicyObservation) -> Result<ActionChunk>;
    /// Gives the policy a flag that, once set, asks a running [`Policy::infer`] to stop early
    /// with an error (a server sets it when the client leaves). Policies whose inference is
    /// quick ignore it.
    fn set_cancel(&mut self, _cancel: CancelFlag) {}
    /// The Spatial Traces the last [`Policy::infer`] used, in its image's pixels (none for
    /// policies without traces); evaluations draw them into the episode videos.
    fn last_traces(&self) -> &[st_traces::Trace] {
        &[]
    }
}

/// A flag shared between a server connection and its policy: set when the client left.
pub type CancelFlag = std::sync::Arc<std::sync::atomic::AtomicBool>;

/// Builds a fresh policy (one per server connection, so per-connection state stays apart).
pub type PolicyFactory = std::sync::Arc<dyn Fn() -> Result<Box<dyn Policy>> + Send + Sync>;
