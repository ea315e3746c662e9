//! `stvla serve`: an openpi-compatible websocket policy server.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context;
use st_policy::{Policy, PolicyFactory, ReplayPolicy};
use st_serve::server::{run_until_ctrl_c, ServerConfig, DEFAULT_MAX_MESSAGE_BYTES};

/// Which policy to serve.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum PolicyKind {
    /// Replays an action list (`--actions A.json`, `{"actions": [[7 floats], ...]}`).
    Replay,
}

/// Arguments of `stvla serve`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Protocol: openpi's websocket protocol. On connect the server sends a msgpack \
metadata frame; each binary msgpack request carries `observation/image` (uint8 [H, W, 3]), `prompt` \
(string), optionally `observation/depth` (float [H, W] metres), `observation/intrinsics` ([3, 3] or \
[4]), `observation/state` (float vector) and `reset` (bool: start a new episode). The reply carries \
`actions` (float32 [horizon, 7]) and `server_timing`. Errors come back as a text frame, then close \
1011. Each connection has its own policy state and starts a new episode. GET /healthz answers 200."
)]
pub struct Args {
    /// The policy to serve.
    #[arg(long, value_enum)]
    pub policy: PolicyKind,
    /// Actions file for `--policy replay`.
    #[arg(long)]
    pub actions: Option<PathBuf>,
    /// Actions per reply for `--policy replay`.
    #[arg(long, default_value_t = 1)]
    pub horizon: usize,
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1")]
    pub host: String,
    /// Port to listen on (0 picks a free one; the address is printed).
    #[arg(long, default_value_t = 8000)]
    pub port: u16,
    /// Largest accepted request in bytes; a larger frame closes that connection.
    #[arg(long, default_value_t = DEFAULT_MAX_MESSAGE_BYTES)]
    pub max_message_bytes: usize,
}

/// Runs `stvla serve`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let factory: PolicyFactory = match args.policy {
        PolicyKind::Replay => {
            let path = args
                .actions
                .context("--policy replay needs --actions A.json")?;
            let template = ReplayPolicy::from_json_file(&path, args.horizon)?;
            Arc::new(move || Ok(Box::new(template.clone()) as Box<dyn Policy>))
        }
    };
    let cfg = ServerConfig {
        max_message_bytes: args.max_message_bytes,
        log: true,
    };
    run_until_ctrl_c(&args.host, args.port, factory, cfg)?;
    Ok(())
}
