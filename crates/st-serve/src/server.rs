//! The openpi-compatible websocket server: one policy per connection, a metadata frame on connect,
//! one reply per request, errors as a text frame followed by close 1011.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Instant;

use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::{ConnectInfo, State};
use axum::response::IntoResponse;
use axum::routing::get;
use axum::Router;
use st_policy::{Policy, PolicyFactory};

use crate::error::{Result, ServeError};
use crate::protocol::{decode_request, encode_metadata, encode_reply};

/// The default limit on one incoming message: a 640x480 RGB frame with float depth is 2.2 MB.
pub const DEFAULT_MAX_MESSAGE_BYTES: usize = 16 << 20;

/// How the server is set up.
#[derive(Clone, Debug)]
pub struct ServerConfig {
    /// Largest accepted incoming message, in bytes; larger frames close the connection.
    pub max_message_bytes: usize,
    /// Print one log line per connection to stderr.
    pub log: bool,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            max_message_bytes: DEFAULT_MAX_MESSAGE_BYTES,
            log: true,
        }
    }
}

#[derive(Clone)]
struct AppState {
    factory: PolicyFactory,
    cfg: ServerConfig,
    next_id: Arc<AtomicU64>,
}

/// Serves `factory`'s policies on `listener` until `shutdown` completes.
pub async fn serve(
    listener: tokio::net::TcpListener,
    factory: PolicyFactory,
    cfg: ServerConfig,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<()> {
    let state = AppState {
        factory,
        cfg,
        next_id: Arc::new(AtomicU64::new(0)),
    };
    let app = Router::new()
        .route("/healthz", get(|| async { "OK\n" }))
        .fallback(ws_handler)
        .with_state(state);
    axum::serve(
        listener,
        app.into_make_service_with_connect_info::<SocketAddr>(),
    )
    .with_graceful_shutdown(shutdown)
    .await
    .map_err(|e| ServeError::Connection(e.to_string()))
}

async fn ws_handler(
    ws: WebSocketUpgrade,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    State(state): State<AppState>,
) -> impl IntoResponse {
    let limit = state.cfg.max_message_bytes;
    ws.max_message_size(limit)
        .max_frame_size(limit)
        .on_upgrade(move |socket| connection(socket, peer, state))
}

/// What ended a connection, for its log line.
enum End {
    ClientClosed,
    Error(String),
}

async fn connection(mut socket: WebSocket, peer: SocketAddr, state: AppState) {
    let id = state.next_id.fetch_add(1, Ordering::Relaxed);
    let started = Instant::now();
    let factory = state.factory.clone();
    let (end, requests) = match tokio::task::spawn_blocking(move || factory()).await {
        Ok(Ok(policy)) => run_episode_loop(&mut socket, policy).await,
        Ok(Err(e)) => (fail(&mut socket, &e.to_string()).await, 0),
        Err(e) => (
            fail(&mut socket, &format!("policy set-up panicked: {e}")).await,
            0,
        ),
    };
    if state.cfg.log {
        let how = match end {
            End::ClientClosed => "closed by client".to_owned(),
            End::Error(e) => format!("error: {e}"),
        };
        eprintln!(
            "stvla serve: connection {id} from {peer}: {requests} requests in {:.1} s, {how}",
            started.elapsed().as_secs_f64()
        );
    }
}

async fn run_episode_loop(socket: &mut WebSocket, mut policy: Box<dyn Policy>) -> (End, u64) {
    policy.reset();
    let meta = encode_metadata(&policy.metadata());
    if let Err(e) = socket.send(Message::Binary(meta.into())).await {
        return (End::Error(e.to_string()), 0);
    }
    let mut requests = 0;
    let mut prev_total_ms = None;
    loop {
        let bytes = match socket.recv().await {
            None | Some(Ok(Message::Close(_))) => return (End::ClientClosed, requests),
            Some(Err(e)) => return (End::Error(e.to_string()), requests),
            Some(Ok(Message::Binary(b))) => b,
            Some(Ok(Message::Text(_))) => {
                let end = fail(socket, "expected a binary msgpack frame, got text").await;
                return (end, requests);
            }
            Some(Ok(_)) => continue, // ping/pong are answered by the websocket layer
        };
        let total = Instant::now();
        let outcome = tokio::task::spawn_blocking(move || {
            let r = infer_one(policy.as_mut(), &bytes);
            (policy, r)
        })
        .await;
        let (p, result) = match outcome {
            Ok(x) => x,
            Err(e) => {
                return (
                    fail(socket, &format!("policy panicked: {e}")).await,
                    requests,
                )
            }
        };
        policy = p;
        match result {
            Ok((chunk, infer_ms)) => {
                let reply = encode_reply(&chunk, infer_ms, prev_total_ms);
                if let Err(e) = socket.send(Message::Binary(reply.into())).await {
                    return (End::Error(e.to_string()), requests);
                }
                requests += 1;
                prev_total_ms = Some(total.elapsed().as_secs_f64() * 1e3);
            }
            Err(e) => return (fail(socket, &e.to_string()).await, requests),
        }
    }
}

fn infer_one(policy: &mut dyn Policy, bytes: &[u8]) -> Result<(st_policy::ActionChunk, f64)> {
    let req = decode_request(bytes)?;
    if req.reset {
        policy.reset();
    }
    let t = Instant::now();
    let chunk = policy.infer(&req.observation)?;
    Ok((chunk, t.elapsed().as_secs_f64() * 1e3))
}

/// Sends the error as a text frame, then closes with 1011, as openpi's server does.
async fn fail(socket: &mut WebSocket, msg: &str) -> End {
    let _ = socket.send(Message::Text(msg.to_owned().into())).await;
    let _ = socket
        .send(Message::Close(Some(CloseFrame {
            code: 1011,
            reason: "internal error".into(),
        })))
        .await;
    End::Error(msg.to_owned())
}

/// Binds `host:port`, prints `listening on ws://ADDR` to stdout, and serves until Ctrl-C.
pub fn run_until_ctrl_c(
    host: &str,
    port: u16,
    factory: PolicyFactory,
    cfg: ServerConfig,
) -> Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| ServeError::Connection(format!("cannot start the runtime: {e}")))?;
    rt.block_on(async move {
        let listener = tokio::net::TcpListener::bind((host, port))
            .await
            .map_err(|e| ServeError::Connection(format!("cannot bind {host}:{port}: {e}")))?;
        let addr = listener
            .local_addr()
            .map_err(|e| ServeError::Connection(e.to_string()))?;
        println!("listening on ws://{addr} (health: http://{addr}/healthz)");
        let shutdown = async {
            let _ = tokio::signal::ctrl_c().await;
            eprintln!("stvla serve: shutting down");
        };
        serve(listener, factory, cfg, shutdown).await
    })
}
