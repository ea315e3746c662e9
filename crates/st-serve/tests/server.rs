//! The server against real websocket clients on loopback: protocol, per-connection state,
//! robustness. Every loop is bounded in count and time.

#![allow(
    clippy::unwrap_used,
    reason = "test code: a failed unwrap is a failed test"
)]

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::Arc;
use std::time::{Duration, Instant};

use st_core::Rgb8Image;
use st_policy::{Policy, PolicyFactory, PolicyObservation, ReplayPolicy};
use st_serve::protocol::{decode_metadata, decode_reply, encode_request};
use st_serve::{RemotePolicy, ServerConfig};
use tungstenite::Message;

/// A server on a free loopback port, stopped when dropped.
struct TestServer {
    addr: SocketAddr,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl TestServer {
    fn start(max_message_bytes: usize) -> Self {
        Self::start_with(
            ServerConfig {
                max_message_bytes,
                log: false,
                ..ServerConfig::default()
            },
            replay_factory(),
        )
    }

    fn start_with(cfg: ServerConfig, factory: PolicyFactory) -> Self {
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let (addr_tx, addr_rx) = std::sync::mpsc::channel();
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(2)
                .enable_all()
                .build()
                .unwrap();
            rt.block_on(async move {
                let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
                addr_tx.send(l.local_addr().unwrap()).unwrap();
                st_serve::serve(l, factory, cfg, async {
                    let _ = rx.await;
                })
                .await
                .unwrap();
            });
        });
        let addr = addr_rx.recv_timeout(Duration::from_secs(10)).unwrap();
        Self {
            addr,
            stop: Some(tx),
            thread: Some(thread),
        }
    }

    fn url(&self) -> String {
        format!("ws://{}", self.addr)
    }
}

/// Action i of every episode has x = i, so each client can check its own sequence.
fn replay_factory() -> PolicyFactory {
    let actions: Vec<[f32; 7]> = (0..1000)
        .map(|i| [i as f32, 0., 0., 0., 0., 0., 1.])
        .collect();
    Arc::new(move || Ok(Box::new(ReplayPolicy::new(actions.clone(), 1)?) as Box<dyn Policy>))
}

impl Drop for TestServer {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn obs() -> PolicyObservation {
    PolicyObservation::new(Rgb8Image::new(640, 480), "put carrot on plate")
}

type Ws = tungstenite::WebSocket<tungstenite::stream::MaybeTlsStream<TcpStream>>;

fn raw_client(url: &str) -> Ws {
    let (mut ws, _) = tungstenite::connect(url).unwrap();
    match ws.read().unwrap() {
        Message::Binary(b) => {
            let meta = decode_metadata(&b).unwrap();
            assert_eq!(meta["policy"], "replay");
        }
        m => panic!("expected metadata, got {m:?}"),
    }
    ws
}

/// Sends `frame` and expects a text error frame followed by a close with code 1011.
fn expect_error(ws: &mut Ws, frame: Vec<u8>, needle: &str) {
    ws.send(Message::Binary(frame.into())).unwrap();
    match ws.read().unwrap() {
        Message::Text(t) => assert!(t.contains(needle), "{t}"),
        m => panic!("expected a text error, got {m:?}"),
    }
    match ws.read() {
        Ok(Message::Close(Some(c))) => assert_eq!(u16::from(c.code), 1011),
        other => panic!("expected close 1011, got {other:?}"),
    }
}

#[test]
fn metadata_replies_and_reset() {
    let server = TestServer::start(16 << 20);
    let mut p = RemotePolicy::connect(&server.url()).unwrap();
    assert_eq!(p.server_metadata()["action_horizon"], 1);
    assert_eq!(p.infer(&obs()).unwrap().actions[0][0], 0.0);
    assert_eq!(p.infer(&obs()).unwrap().actions[0][0], 1.0);
    p.reset();
    assert_eq!(p.infer(&obs()).unwrap().actions[0][0], 0.0);

    let mut ws = raw_client(&server.url());
    ws.send(Message::Binary(encode_request(&obs(), false).into()))
        .unwrap();
    let Message::Binary(b) = ws.read().unwrap() else {
        panic!("expected a binary reply")
    };
    let v = rmpv::decode::read_value(&mut &b[..]).unwrap();
    let text = v.to_string();
    assert!(
        text.contains("server_timing") && text.contains("infer_ms"),
        "{text}"
    );
    assert_eq!(decode_reply(&b).unwrap().actions.len(), 1);
}

#[test]
fn healthz_answers_200() {
    let server = TestServer::start(1 << 20);
    let mut s = TcpStream::connect(server.addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    write!(
        s,
        "GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut out = String::new();
    let _ = s.read_to_string(&mut out);
    assert!(out.starts_with("HTTP/1.1 200"), "{out}");
}

#[test]
fn bad_requests_get_text_errors_and_others_keep_being_served() {
    let server = TestServer::start(1 << 20);
    let mut good = RemotePolicy::connect(&server.url()).unwrap();
    assert_eq!(good.infer(&obs()).unwrap().actions[0][0], 0.0);

    expect_error(&mut raw_client(&server.url()), vec![0xc1, 0x00], "msgpack");
    let no_image = {
        let mut out = Vec::new();
        rmpv::encode::write_value(
            &mut out,
            &rmpv::Value::Map(vec![("prompt".into(), "x".into())]),
        )
        .unwrap();
        out
    };
    expect_error(
        &mut raw_client(&server.url()),
        no_image,
        "observation/image",
    );
    // A float image where uint8 is expected.
    let mut bad = encode_request(&PolicyObservation::new(Rgb8Image::new(2, 2), "x"), false);
    let pos = bad.windows(3).position(|w| w == b"|u1").unwrap();
    bad[pos..pos + 3].copy_from_slice(b"<f4");
    expect_error(&mut raw_client(&server.url()), bad, "uint8");

    // An oversized frame (limit 1 MiB; 640x480x3 is 0.9 MB, so send 2 MB) closes that connection.
    let mut big = raw_client(&server.url());
    let huge = encode_request(
        &PolicyObservation::new(Rgb8Image::new(1000, 700), "x"),
        false,
    );
    let _ = big.send(Message::Binary(huge.into()));
    match big.read() {
        Ok(Message::Close(Some(c))) => {
            assert_eq!(u16::from(c.code), 1009, "{c:?}");
            assert!(c.reason.contains("too"), "{c:?}");
        }
        other => panic!("expected close 1009, got {other:?}"),
    }

    // A client that vanishes mid-episode.
    let mut gone = raw_client(&server.url());
    gone.send(Message::Binary(encode_request(&obs(), false).into()))
        .unwrap();
    drop(gone);

    // The first client is still served, with its own state.
    assert_eq!(good.infer(&obs()).unwrap().actions[0][0], 1.0);
}

#[test]
fn concurrent_clients_keep_their_own_state() {
    let server = TestServer::start(16 << 20);
    let url = server.url();
    let deadline = Instant::now() + Duration::from_secs(120);
    let workers: Vec<_> = (0..8)
        .map(|_| {
            let url = url.clone();
            std::thread::spawn(move || {
                let mut p = RemotePolicy::connect(&url).unwrap();
                let small = PolicyObservation::new(Rgb8Image::new(64, 48), "x");
                for i in 0..200 {
                    assert!(Instant::now() < deadline, "took too long");
                    let a = p.infer(&small).unwrap();
                    assert_eq!(a.actions[0][0], i as f32);
                }
            })
        })
        .collect();
    for w in workers {
        w.join().unwrap();
    }
}

/// A client request with extra handshake headers; the HTTP status when refused.
fn connect_with(url: &str, headers: &[(&str, &str)]) -> Result<Ws, u16> {
    use tungstenite::client::IntoClientRequest;
    let mut req = url.into_client_request().unwrap();
    for (k, v) in headers {
        req.headers_mut().insert(
            tungstenite::http::HeaderName::from_bytes(k.as_bytes()).unwrap(),
            v.parse().unwrap(),
        );
    }
    match tungstenite::connect(req) {
        Ok((ws, _)) => Ok(ws),
        Err(tungstenite::Error::Http(r)) => Err(r.status().as_u16()),
        Err(e) => panic!("unexpected handshake error {e}"),
    }
}

#[test]
fn cross_origin_pages_are_refused_unless_allowed() {
    let server = TestServer::start(1 << 20);
    let url = server.url();
    // No Origin (not a browser) and a page of the same host: accepted.
    assert!(connect_with(&url, &[]).is_ok());
    assert!(connect_with(&url, &[("Origin", "http://127.0.0.1:3000")]).is_ok());
    // Any other page: 403.
    assert_eq!(
        connect_with(&url, &[("Origin", "http://evil.example")]).err(),
        Some(403)
    );
    assert_eq!(connect_with(&url, &[("Origin", "null")]).err(), Some(403));
    let open = TestServer::start_with(
        ServerConfig {
            allowed_origins: vec!["http://lab-pc:3000".into()],
            log: false,
            ..ServerConfig::default()
        },
        replay_factory(),
    );
    assert!(connect_with(&open.url(), &[("Origin", "http://lab-pc:3000")]).is_ok());
    assert_eq!(
        connect_with(&open.url(), &[("Origin", "http://lab-pc:4000")]).err(),
        Some(403)
    );
}

#[test]
fn connections_beyond_the_cap_get_503_and_slots_come_back() {
    let server = TestServer::start_with(
        ServerConfig {
            max_connections: 2,
            log: false,
            ..ServerConfig::default()
        },
        replay_factory(),
    );
    let url = server.url();
    let a = raw_client(&url);
    let mut b = RemotePolicy::connect(&url).unwrap();
    assert_eq!(connect_with(&url, &[]).err(), Some(503));
    drop(a);
    // The slot comes back once the server has seen the connection end.
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut c = loop {
        match connect_with(&url, &[]) {
            Ok(ws) => break ws,
            Err(503) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(20)),
            Err(s) => panic!("status {s}"),
        }
    };
    assert!(matches!(c.read().unwrap(), Message::Binary(_)));
    assert_eq!(b.infer(&obs()).unwrap().actions[0][0], 0.0);
    assert!(ServerConfig {
        max_connections: 0,
        ..ServerConfig::default()
    }
    .validate()
    .is_err());
    assert!(ServerConfig {
        max_message_bytes: 0,
        ..ServerConfig::default()
    }
    .validate()
    .is_err());
}

/// A policy whose inference runs until it is cancelled (or 60 s), recording that it was.
struct Slow {
    cancel: Option<st_policy::CancelFlag>,
    cancelled: Arc<std::sync::atomic::AtomicBool>,
}

impl Policy for Slow {
    fn metadata(&self) -> st_policy::PolicyMetadata {
        st_policy::PolicyMetadata {
            policy: "replay".into(),
            action_horizon: 1,
            action_dim: 7,
            image_size: None,
            uses_depth: false,
        }
    }
    fn reset(&mut self) {}
    fn set_cancel(&mut self, cancel: st_policy::CancelFlag) {
        self.cancel = Some(cancel);
    }
    fn infer(
        &mut self,
        _: &PolicyObservation,
    ) -> Result<st_policy::ActionChunk, st_policy::PolicyError> {
        use std::sync::atomic::Ordering;
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(60) {
            if self
                .cancel
                .as_ref()
                .is_some_and(|c| c.load(Ordering::Relaxed))
            {
                self.cancelled.store(true, Ordering::Relaxed);
                return Err(st_policy::PolicyError::Inference("cancelled".into()));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        Ok(st_policy::ActionChunk {
            actions: vec![[0.0; 7]],
        })
    }
}

#[test]
fn an_inference_stops_when_its_client_leaves() {
    let cancelled = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = cancelled.clone();
    let factory: PolicyFactory = Arc::new(move || {
        Ok(Box::new(Slow {
            cancel: None,
            cancelled: flag.clone(),
        }) as Box<dyn Policy>)
    });
    let server = TestServer::start_with(
        ServerConfig {
            log: false,
            ..ServerConfig::default()
        },
        factory,
    );
    let mut ws = raw_client(&server.url());
    ws.send(Message::Binary(encode_request(&obs(), false).into()))
        .unwrap();
    std::thread::sleep(Duration::from_millis(200));
    ws.close(None).unwrap();
    let _ = ws.flush();
    drop(ws);
    let deadline = Instant::now() + Duration::from_secs(10);
    while !cancelled.load(std::sync::atomic::Ordering::Relaxed) {
        assert!(
            Instant::now() < deadline,
            "the inference went on after its client left"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}
