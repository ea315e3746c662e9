//! A blocking client of the openpi protocol that is itself a [`Policy`], so anything that takes a
//! policy can take a server.

use std::net::TcpStream;

use st_policy::{ActionChunk, Policy, PolicyError, PolicyMetadata, PolicyObservation};
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

use crate::error::{Result, ServeError};
use crate::protocol::{decode_metadata, decode_reply, encode_request};

/// A policy served elsewhere: `reset` makes the next request carry `reset: true`.
pub struct RemotePolicy {
    socket: WebSocket<MaybeTlsStream<TcpStream>>,
    metadata: serde_json::Value,
    pending_reset: bool,
    url: String,
}

impl RemotePolicy {
    /// Connects to `ws://HOST:PORT` and reads the metadata frame.
    pub fn connect(url: &str) -> Result<Self> {
        let (mut socket, _) =
            tungstenite::connect(url).map_err(|e| ServeError::Connection(format!("{url}: {e}")))?;
        let metadata = match socket.read() {
            Ok(Message::Binary(b)) => decode_metadata(&b)?,
            Ok(Message::Text(t)) => return Err(ServeError::Remote(t.to_string())),
            Ok(other) => {
                return Err(ServeError::Protocol(format!(
                    "{url}: expected the metadata frame, got {other:?}"
                )))
            }
            Err(e) => return Err(ServeError::Connection(format!("{url}: {e}"))),
        };
        Ok(Self {
            socket,
            metadata,
            pending_reset: true,
            url: url.to_owned(),
        })
    }

    /// The server's metadata frame, as JSON.
    #[must_use]
    pub fn server_metadata(&self) -> &serde_json::Value {
        &self.metadata
    }

    /// Sends one observation and waits for its action chunk.
    pub fn request(&mut self, obs: &PolicyObservation) -> Result<ActionChunk> {
        let frame = encode_request(obs, self.pending_reset);
        self.socket
            .send(Message::Binary(frame.into()))
            .map_err(|e| ServeError::Connection(format!("{}: {e}", self.url)))?;
        self.pending_reset = false;
        loop {
            match self.socket.read() {
                Ok(Message::Binary(b)) => return decode_reply(&b),
                Ok(Message::Text(t)) => return Err(ServeError::Remote(t.to_string())),
                Ok(Message::Close(c)) => {
                    return Err(ServeError::Connection(format!(
                        "{}: server closed the connection: {c:?}",
                        self.url
                    )))
                }
                Ok(_) => {}
                Err(e) => return Err(ServeError::Connection(format!("{}: {e}", self.url))),
            }
        }
    }
}

impl Policy for RemotePolicy {
    fn metadata(&self) -> PolicyMetadata {
        let m = &self.metadata;
        let get = |k: &str| m.get(k).and_then(serde_json::Value::as_u64);
        PolicyMetadata {
            policy: format!(
                "remote:{}",
                m.get("policy").and_then(|v| v.as_str()).unwrap_or("?")
            ),
            action_horizon: get("action_horizon").map_or(1, |v| v as usize),
            action_dim: get("action_dim").map_or(7, |v| v as usize),
            image_size: None,
            uses_depth: m.get("uses_depth").and_then(serde_json::Value::as_bool) == Some(true),
        }
    }

    fn reset(&mut self) {
        self.pending_reset = true;
    }

    fn infer(&mut self, obs: &PolicyObservation) -> std::result::Result<ActionChunk, PolicyError> {
        self.request(obs)
            .map_err(|e| PolicyError::Inference(e.to_string()))
    }
}
