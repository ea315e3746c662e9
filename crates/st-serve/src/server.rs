//! The openpi-compatible websocket server: one policy per connection, a metadata frame on connect,
//! one reply per request, errors as a text frame followed by close 1011, an oversized message
//! closed with 1009; a connection cap, an `Origin` check against cross-site pages, and an
//! inference cancelled when its client leaves.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Instant;

use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::{ConnectInfo, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use st_policy::{CancelFlag, Policy, PolicyFactory};

use crate::error::{Result, ServeError};
use crate::protocol::{decode_request, encode_metadata, encode_reply};

/// The default limit on one incoming message: a 640x480 RGB frame with float depth is 2.2 MB.
pub const DEFAULT_MAX_MESSAGE_BYTES: usize = 16 << 20;

/// The smallest accepted `max_message_bytes` (a request carries at least an image).
pub const MIN_MAX_MESSAGE_BYTES: usize = 1 << 10;

/// The default cap on open connections (each holds a policy: ~120 MB at 640x480 with traces).
pub const DEFAULT_MAX_CONNECTIONS: usize = 32;

/// How the server is set up.
#[derive(Clone, Debug)]
pub struct ServerConfig {
    /// Largest accepted incoming message, in bytes; a larger one closes the connection with 1009.
    pub max_message_bytes: usize,
    /// Open connections beyond this are answered 503 before the websocket upgrade.
    pub max_connections: usize,
    /// Browser origins (`Origin` header, e.g. `http://lab-pc:3000`) allowed besides pages of
    /// the server's own host; `*` allows any. Clients that send no `Origin` (openpi_client,
    /// websockets, tungstenite) are not browsers and are always accepted.
    pub allowed_origins: Vec<String>,
    /// Print one log line per connection to stderr.
    pub log: bool,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            max_message_bytes: DEFAULT_MAX_MESSAGE_BYTES,
            max_connections: DEFAULT_MAX_CONNECTIONS,
            allowed_origins: Vec::new(),
            log: true,
        }
    }
}

impl ServerConfig {
    /// Refuses limits that would make the server unusable.
    pub fn validate(&self) -> Result<()> {
        if self.max_message_bytes < MIN_MAX_MESSAGE_BYTES {
            return Err(ServeError::Config(format!(
                "max_message_bytes {} is below {MIN_MAX_MESSAGE_BYTES}: no request would fit",
                self.max_message_bytes
            )));
        }
        if self.max_connections == 0 {
            return Err(ServeError::Config(
                "max_connections 0 would refuse every client".into(),
            ));
        }
        Ok(())
    }
}

#[derive(Clone)]
struct AppState {
    factory: PolicyFactory,
    cfg: ServerConfig,
    next_id: Arc<AtomicU64>,
    open: Arc<AtomicUsize>,
}

/// Serves `factory`'s policies on `listener` until `shutdown` completes.
pub async fn serve(
    listener: tokio::net::TcpListener,
    factory: PolicyFactory,
    cfg: ServerConfig,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<()> {
    cfg.validate()?;
    let state = AppState {
        factory,
        cfg,
        next_id: Arc::new(AtomicU64::new(0)),
        open: Arc::new(AtomicUsize::new(0)),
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

/// One of the `max_connections` slots, given back when dropped.
struct Slot(Arc<AtomicUsize>);

impl Slot {
    fn take(open: &Arc<AtomicUsize>, max: usize) -> Option<Self> {
        open.fetch_update(Ordering::SeqCst, Ordering::SeqCst, |n| {
            (n < max).then_some(n + 1)
        })
        .ok()
        .map(|_| Self(open.clone()))
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

/// The host of a `Host` header value or of an origin's authority, without port or brackets.
fn host_name(authority: &str) -> &str {
    let a = authority.rsplit('@').next().unwrap_or(authority);
    if let Some(rest) = a.strip_prefix('[') {
        return rest.split(']').next().unwrap_or(rest);
    }
    a.split(':').next().unwrap_or(a)
}

/// Accepts requests without `Origin` (not a browser), from a page of the server's own host, or
/// from an allowed origin; otherwise says why not.
fn check_origin(headers: &HeaderMap, allowed: &[String]) -> std::result::Result<(), String> {
    let Some(origin) = headers.get(header::ORIGIN) else {
        return Ok(());
    };
    let origin = origin
        .to_str()
        .map_err(|_| "the Origin header is not text".to_owned())?;
    if allowed
        .iter()
        .any(|a| a == "*" || a.trim_end_matches('/').eq_ignore_ascii_case(origin))
    {
        return Ok(());
    }
    let host = headers
        .get(header::HOST)
        .and_then(|h| h.to_str().ok())
        .map(host_name);
    let page_host = origin.split_once("://").map(|(_, rest)| host_name(rest));
    match (host, page_host) {
        (Some(h), Some(p)) if !h.is_empty() && h.eq_ignore_ascii_case(p) => Ok(()),
        _ => Err(format!(
            "websocket from a page of origin {origin} refused: only pages of the server's own \
             host may connect (allow others with --allow-origin ORIGIN)"
        )),
    }
}

async fn ws_handler(
    ws: WebSocketUpgrade,
    headers: HeaderMap,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    State(state): State<AppState>,
) -> Response {
    if let Err(why) = check_origin(&headers, &state.cfg.allowed_origins) {
        if state.cfg.log {
            tracing::warn!("stvla serve: {peer}: {why}");
        }
        return (StatusCode::FORBIDDEN, why).into_response();
    }
    let Some(slot) = Slot::take(&state.open, state.cfg.max_connections) else {
        let why = format!(
            "the server holds its limit of {} connections (--max-connections); try again later",
            state.cfg.max_connections
        );
        if state.cfg.log {
            tracing::warn!("stvla serve: {peer}: refused: {why}");
        }
        return (StatusCode::SERVICE_UNAVAILABLE, why).into_response();
    };
    let limit = state.cfg.max_message_bytes;
    ws.max_message_size(limit)
        .max_frame_size(limit)
        .on_upgrade(move |socket| async move {
            connection(socket, peer, state).await;
            drop(slot);
        })
}

/// What ended a connection, for its log line.
enum End {
    ClientClosed,
    ClientGone,
    Cancelled,
    TooBig(String),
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
            End::ClientGone => "the client left without a closing handshake".to_owned(),
            End::Cancelled => "the client left during an inference, which was cancelled".to_owned(),
            End::TooBig(e) => format!("closed with 1009: {e}"),
            End::Error(e) => format!("error: {e}"),
        };
        tracing::info!(
            "stvla serve: connection {id} from {peer}: {requests} requests in {:.1} s, {how}",
            started.elapsed().as_secs_f64()
        );
    }
}

/// How a receive error ends the connection: an oversized message gets close 1009, a client
/// that vanished is not an error of ours.
async fn receive_error(socket: &mut WebSocket, e: axum::Error) -> End {
    let inner = e.into_inner();
    match inner.downcast_ref::<tungstenite::Error>() {
        Some(tungstenite::Error::Capacity(c)) => {
            let reason = format!("message too big: {c}");
            let _ = socket
                .send(Message::Close(Some(CloseFrame {
                    code: 1009,
                    reason: reason.clone().into(),
                })))
                .await;
            End::TooBig(reason)
        }
        Some(
            tungstenite::Error::Protocol(
                tungstenite::error::ProtocolError::ResetWithoutClosingHandshake,
            )
            | tungstenite::Error::ConnectionClosed
            | tungstenite::Error::AlreadyClosed,
        ) => End::ClientGone,
        Some(tungstenite::Error::Io(io))
            if matches!(
                io.kind(),
                std::io::ErrorKind::ConnectionReset
                    | std::io::ErrorKind::BrokenPipe
                    | std::io::ErrorKind::UnexpectedEof
            ) =>
        {
            End::ClientGone
        }
        _ => End::Error(inner.to_string()),
    }
}

async fn run_episode_loop(socket: &mut WebSocket, mut policy: Box<dyn Policy>) -> (End, u64) {
    let cancel: CancelFlag = Arc::new(AtomicBool::new(false));
    policy.set_cancel(cancel.clone());
    policy.reset();
    let meta = encode_metadata(&policy.metadata());
    if let Err(e) = socket.send(Message::Binary(meta.into())).await {
        return (receive_error(socket, e).await, 0);
    }
    let mut requests = 0;
    let mut prev_total_ms = None;
    // A message that arrived while an inference ran (a client that does not wait for replies).
    let mut pending: Option<Message> = None;
    loop {
        let next = match pending.take() {
            Some(m) => Some(Ok(m)),
            None => socket.recv().await,
        };
        let bytes = match next {
            None | Some(Ok(Message::Close(_))) => return (End::ClientClosed, requests),
            Some(Err(e)) => return (receive_error(socket, e).await, requests),
            Some(Ok(Message::Binary(b))) => b,
            Some(Ok(Message::Text(_))) => {
                let end = fail(socket, "expected a binary msgpack frame, got text").await;
                return (end, requests);
            }
            Some(Ok(_)) => continue, // ping/pong are answered by the websocket layer
        };
        let total = Instant::now();
        let mut job = tokio::task::spawn_blocking(move || {
            let r = infer_one(policy.as_mut(), &bytes);
            (policy, r)
        });
        // Watch the socket while the policy runs: a client that leaves cancels its inference.
        let outcome = loop {
            tokio::select! {
                r = &mut job => break r,
                m = socket.recv(), if pending.is_none() => match m {
                    Some(Ok(Message::Binary(b))) => pending = Some(Message::Binary(b)),
                    Some(Ok(Message::Text(t))) => pending = Some(Message::Text(t)),
                    Some(Ok(Message::Ping(_) | Message::Pong(_))) => {}
                    None | Some(Ok(Message::Close(_)) | Err(_)) => {
                        cancel.store(true, Ordering::Relaxed);
                        return (End::Cancelled, requests);
                    }
                },
            }
        };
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
                    return (receive_error(socket, e).await, requests);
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
            tracing::info!("stvla serve: shutting down");
        };
        serve(listener, factory, cfg, shutdown).await
    })
}
