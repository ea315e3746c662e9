//! `stvla serve`: an openpi-compatible websocket policy server.

use std::path::PathBuf;

use anyhow::bail;
use st_serve::server::{
    run_until_ctrl_c, ServerConfig, DEFAULT_MAX_CONNECTIONS, DEFAULT_MAX_MESSAGE_BYTES,
};

use super::policy::{PolicySource, StVlaArgs};

/// Which built-in policy to serve.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum PolicyKind {
    /// The simulator's scripted expert (needs `observation/privileged`, sent by `stvla sim run`
    /// and `stvla eval`).
    Scripted,
    /// Replays an action list (`--actions A.json`, `{"actions": [[7 floats], ...]}`).
    Replay,
}

/// Arguments of `stvla serve`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Protocol: openpi's websocket protocol. On connect the server sends a msgpack \
metadata frame; each binary msgpack request carries `observation/image` (uint8 [H, W, 3]), `prompt` \
(string), optionally `observation/depth` (float [H, W] metres; the ST-VLA policy needs it), \
`observation/intrinsics` ([3, 3] or [4]), `observation/state` (float vector), \
`observation/privileged` (float64 [28], our simulator's expert state, for --policy scripted) and \
`reset` (bool: start a new episode). The reply carries `actions` (float32 [horizon, 7], Bridge's \
raw action space: dx, dy, dz, roll, pitch, yaw, gripper openness 0..1) and `server_timing`. Errors \
come back as a text frame, then close 1011. Each connection has its own policy state and starts a \
new episode. GET /healthz answers 200."
)]
pub struct Args {
    /// A checkpoint to serve as the ST-VLA policy: a directory, or a hub id `org/name[@revision]`
    /// found in the local Hugging Face cache.
    #[arg(long, conflicts_with = "policy")]
    pub checkpoint: Option<PathBuf>,
    /// A built-in policy to serve instead of a checkpoint.
    #[arg(long, value_enum)]
    pub policy: Option<PolicyKind>,
    /// Actions file for `--policy replay`.
    #[arg(long)]
    pub actions: Option<PathBuf>,
    /// Actions per reply for `--policy replay`.
    #[arg(long, default_value_t = 1)]
    pub horizon: usize,
    /// ST-VLA settings.
    #[command(flatten)]
    pub stvla: StVlaArgs,
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1")]
    pub host: String,
    /// Port to listen on (0 picks a free one; the address is printed).
    #[arg(long, default_value_t = 8000)]
    pub port: u16,
    /// Largest accepted request in bytes; a larger one closes that connection with code 1009.
    #[arg(long, default_value_t = DEFAULT_MAX_MESSAGE_BYTES)]
    pub max_message_bytes: usize,
    /// Open connections beyond this are answered HTTP 503 (each holds its own policy state).
    #[arg(long, default_value_t = DEFAULT_MAX_CONNECTIONS)]
    pub max_connections: usize,
    /// A browser origin (e.g. http://lab-pc:3000) allowed to connect besides pages of the
    /// server's own host; repeatable; `*` allows any page. Clients that are not browsers send
    /// no Origin and are always accepted.
    #[arg(long = "allow-origin", value_name = "ORIGIN")]
    pub allow_origins: Vec<String>,
}

/// Runs `stvla serve`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let source = match (&args.checkpoint, args.policy) {
        (Some(dir), _) => PolicySource::Checkpoint(st_model::hub::resolve_checkpoint(dir)?),
        (None, Some(PolicyKind::Scripted)) => PolicySource::Scripted,
        (None, Some(PolicyKind::Replay)) => {
            let Some(actions) = args.actions.clone() else {
                bail!("--policy replay needs --actions A.json");
            };
            PolicySource::Replay {
                actions,
                horizon: args.horizon,
            }
        }
        (None, None) => bail!("name what to serve: --checkpoint DIR or --policy scripted|replay"),
    };
    let cfg = ServerConfig {
        max_message_bytes: args.max_message_bytes,
        max_connections: args.max_connections,
        allowed_origins: args.allow_origins.clone(),
        log: true,
    };
    cfg.validate()?;
    let factory = source.factory(&args.stvla)?;
    run_until_ctrl_c(&args.host, args.port, factory, cfg)?;
    Ok(())
}
