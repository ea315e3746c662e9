//! The protocol's overhead per request: a 640x480 RGB observation sent to an in-process server on
//! loopback and its 7-D reply, against calling the same policy directly. Prints p50/p99 of the
//! wall time per request (the overhead is mostly encode/copy/syscalls, so wall time on an idle
//! core is what a user feels).
//!
//! `cargo run --release -p st-serve --example bench_protocol -- [REQUESTS]`

use std::sync::Arc;
use std::time::{Duration, Instant};

use st_core::Rgb8Image;
use st_policy::{Policy, PolicyFactory, PolicyObservation, ReplayPolicy};
use st_serve::{RemotePolicy, ServerConfig};

fn percentile(sorted: &[Duration], q: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * q).round() as usize;
    sorted[i].as_secs_f64() * 1e3
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n: usize = std::env::args().nth(1).map_or(Ok(500), |s| s.parse())?;
    let actions = vec![[0.0f32; 7]; n + 1];
    let template = ReplayPolicy::new(actions, 1)?;
    let t2 = template.clone();
    let factory: PolicyFactory = Arc::new(move || Ok(Box::new(t2.clone()) as Box<dyn Policy>));
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    let listener = rt.block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))?;
    let addr = listener.local_addr()?;
    let cfg = ServerConfig {
        log: false,
        ..ServerConfig::default()
    };
    rt.spawn(st_serve::serve(
        listener,
        factory,
        cfg,
        std::future::pending(),
    ));

    let mut img = Rgb8Image::new(640, 480);
    for (i, b) in img.data.iter_mut().enumerate() {
        *b = (i % 251) as u8;
    }
    let obs = PolicyObservation::new(img, "put carrot on plate");
    let mut remote = RemotePolicy::connect(&format!("ws://{addr}"))?;
    let mut local = template;
    for _ in 0..20 {
        remote.infer(&obs)?; // warm-up
    }
    let (mut over_ws, mut direct) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for _ in 0..n {
        let t = Instant::now();
        remote.infer(&obs)?;
        over_ws.push(t.elapsed());
        let t = Instant::now();
        local.infer(&obs)?;
        direct.push(t.elapsed());
    }
    over_ws.sort();
    direct.sort();
    println!("requests: {n}, observation 640x480x3 uint8 + prompt");
    println!(
        "websocket round trip: p50 {:.3} ms, p99 {:.3} ms",
        percentile(&over_ws, 0.5),
        percentile(&over_ws, 0.99)
    );
    println!(
        "in-process call:      p50 {:.4} ms, p99 {:.4} ms",
        percentile(&direct, 0.5),
        percentile(&direct, 0.99)
    );
    Ok(())
}
