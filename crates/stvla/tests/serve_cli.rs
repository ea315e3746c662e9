//! `stvla serve` as a user runs it: the binary on a free loopback port, driven by our Rust client
//! and, where Python with `openpi-client` and `./python` is installed, by the real openpi client
//! and the SimplerEnv adapter (`STVLA_PYTHON` names the interpreter; `STVLA_REQUIRE_PYTHON=1`, as
//! CI sets, makes a missing one a failure instead of a skip).

#![allow(
    clippy::unwrap_used,
    reason = "test code: a failed unwrap is a failed test"
)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use st_core::Rgb8Image;
use st_policy::{Policy, PolicyObservation};
use st_serve::RemotePolicy;

struct Server {
    child: Child,
    port: u16,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start_replay_server(dir: &Path, steps: usize) -> Server {
    let actions: Vec<[f32; 7]> = (0..steps)
        .map(|i| [i as f32, 0.0, 0.0, 0.1, -0.1, 0.2, 1.0])
        .collect();
    let path = dir.join("actions.json");
    std::fs::write(&path, serde_json::json!({ "actions": actions }).to_string()).unwrap();
    start_server(&["--policy", "replay", "--actions", path.to_str().unwrap()])
}

/// Starts `stvla serve ARGS --port 0` and reads the port from its first line.
fn start_server(args: &[&str]) -> Server {
    let mut child = Command::new(env!("CARGO_BIN_EXE_stvla"))
        .arg("serve")
        .args(args)
        .args(["--port", "0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    // "listening on ws://127.0.0.1:PORT (health: ...)"
    let port = line
        .split("ws://")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|a| a.rsplit(':').next())
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("no address in {line:?}"));
    Server { child, port }
}

#[test]
fn rust_client_drives_a_whole_episode() {
    let dir = tempfile::tempdir().unwrap();
    let server = start_replay_server(dir.path(), 30);
    let mut p = RemotePolicy::connect(&format!("ws://127.0.0.1:{}", server.port)).unwrap();
    let obs = PolicyObservation::new(Rgb8Image::new(640, 480), "put carrot on plate");
    for i in 0..30 {
        assert_eq!(p.infer(&obs).unwrap().actions[0][0], i as f32);
    }
}

#[test]
fn bad_arguments_fail_clearly() {
    let out = Command::new(env!("CARGO_BIN_EXE_stvla"))
        .args([
            "serve",
            "--policy",
            "replay",
            "--actions",
            "/nonexistent/a.json",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/a.json"), "{err}");
}

#[test]
fn a_long_prompt_is_refused_and_other_clients_keep_being_served() {
    let dir = tempfile::tempdir().unwrap();
    let ckpt = tiny_checkpoint(dir.path());
    let server = start_server(&["--checkpoint", ckpt.to_str().unwrap(), "--traces", "none"]);
    let url = format!("ws://127.0.0.1:{}", server.port);
    let obs = |prompt: &str| {
        let mut o = PolicyObservation::new(Rgb8Image::new(64, 48), prompt);
        o.depth = Some(st_core::DepthMap::filled(64, 48, 1.0));
        o
    };
    let mut good = RemotePolicy::connect(&url).unwrap();
    good.infer(&obs("put carrot on plate")).unwrap();
    // 11 KB and 1 MB prompts (the first crashed the server before): an error reply each.
    for n in [11 << 10, 1 << 20] {
        let mut bad = RemotePolicy::connect(&url).unwrap();
        let err = bad.infer(&obs(&"a".repeat(n))).unwrap_err().to_string();
        assert!(
            err.contains("prompt") && err.contains("--max-prompt-tokens"),
            "{n}: {err}"
        );
    }
    good.infer(&obs("put carrot on plate")).unwrap();
    // A raised limit lets a 2 KB prompt through (the byte tokenizer: one token per byte), and
    // the model's own limit (8,192 positions) still refuses 11 KB.
    drop(server);
    let server = start_server(&[
        "--checkpoint",
        ckpt.to_str().unwrap(),
        "--traces",
        "none",
        "--max-prompt-tokens",
        "20000",
    ]);
    let url = format!("ws://127.0.0.1:{}", server.port);
    let mut p = RemotePolicy::connect(&url).unwrap();
    p.infer(&obs(&"a".repeat(2 << 10))).unwrap();
    let err = p
        .infer(&obs(&"a".repeat(11 << 10)))
        .unwrap_err()
        .to_string();
    assert!(err.contains("max_position_embeddings"), "{err}");
    RemotePolicy::connect(&url)
        .unwrap()
        .infer(&obs("put carrot on plate"))
        .unwrap();
}

#[test]
fn unusable_limits_are_refused_at_start() {
    let dir = tempfile::tempdir().unwrap();
    let ckpt = tiny_checkpoint(dir.path());
    let ck = ckpt.to_str().unwrap();
    for (args, needle) in [
        (["--max-message-bytes", "0"], "max_message_bytes"),
        (["--max-connections", "0"], "max_connections"),
        (["--buffer", "100000"], "buffer"),
    ] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_stvla"))
            .args(["serve", "--checkpoint", ck, "--port", "0"])
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
        let status = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break s;
            }
            if std::time::Instant::now() > deadline {
                let _ = child.kill();
                panic!("{args:?}: the server started instead of refusing");
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        };
        let mut err = String::new();
        std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
        assert!(!status.success() && err.contains(needle), "{args:?}: {err}");
    }
}

/// The resident set of process `pid` in bytes (Linux), when readable.
fn rss_bytes(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// The soak bound: the server's resident memory never passes this (measured peak: 156 MB).
const SOAK_RSS_BOUND: u64 = 1 << 30;

#[test]
fn soak_16_clients_with_bad_frames_and_long_prompts() {
    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
    use std::sync::Arc;
    use std::time::{Duration, Instant};
    let dir = tempfile::tempdir().unwrap();
    let ckpt = tiny_checkpoint(dir.path());
    let mut server = start_server(&[
        "--checkpoint",
        ckpt.to_str().unwrap(),
        "--traces",
        "c",
        "--buffer",
        "15",
    ]);
    let url = format!("ws://127.0.0.1:{}", server.port);
    let pid = server.child.id();
    let done = Arc::new(AtomicBool::new(false));
    let peak = Arc::new(AtomicU64::new(0));
    let sampler = {
        let (done, peak) = (done.clone(), peak.clone());
        std::thread::spawn(move || {
            while !done.load(Ordering::Relaxed) {
                if let Some(r) = rss_bytes(pid) {
                    peak.fetch_max(r, Ordering::Relaxed);
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        })
    };
    let deadline = Instant::now() + Duration::from_secs(600);
    let obs = |prompt: &str, step: usize| {
        let (w, h) = (160, 120);
        let data = (0..w * h * 3)
            .map(|i| ((i * 7 + (i / (3 * w)) * 13 + step * 5) % 251) as u8)
            .collect();
        let mut o = PolicyObservation::new(Rgb8Image::from_raw(w, h, data).unwrap(), prompt);
        o.depth = Some(st_core::DepthMap::filled(w, h, 1.2));
        o
    };
    let workers: Vec<_> = (0..16)
        .map(|c| {
            let url = url.clone();
            std::thread::spawn(move || {
                let mut p = RemotePolicy::connect(&url).unwrap();
                let (mut sent, mut answered) = (0usize, 0usize);
                for k in 0..100 {
                    assert!(
                        Instant::now() < deadline,
                        "client {c}: the soak took too long"
                    );
                    match (k + c) % 10 {
                        3 => {
                            // A 20 KB prompt: an error reply, then this connection is closed.
                            let err = p.infer(&obs(&"x".repeat(20 << 10), k)).unwrap_err();
                            assert!(err.to_string().contains("prompt"), "{err}");
                            p = RemotePolicy::connect(&url).unwrap();
                        }
                        7 => {
                            // Not msgpack, on a connection of its own.
                            let (mut ws, _) = tungstenite::connect(url.as_str()).unwrap();
                            let _meta = ws.read().unwrap();
                            ws.send(tungstenite::Message::Binary(vec![0xc1, 0x00].into()))
                                .unwrap();
                            match ws.read().unwrap() {
                                tungstenite::Message::Text(t) => {
                                    assert!(t.contains("msgpack"), "{t}");
                                }
                                m => panic!("client {c}: expected a text error, got {m:?}"),
                            }
                        }
                        _ => {
                            sent += 1;
                            let a = p.infer(&obs("put carrot on plate", k)).unwrap();
                            assert!(a.actions[0].iter().all(|v| v.is_finite()));
                            answered += 1;
                        }
                    }
                }
                (sent, answered)
            })
        })
        .collect();
    let mut totals = (0, 0);
    for w in workers {
        let (s, a) = w.join().unwrap();
        totals = (totals.0 + s, totals.1 + a);
    }
    done.store(true, Ordering::Relaxed);
    sampler.join().unwrap();
    assert_eq!(totals, (1280, 1280), "every good request is answered");
    assert!(
        server.child.try_wait().unwrap().is_none(),
        "the server died"
    );
    let mut p = RemotePolicy::connect(&url).unwrap();
    p.infer(&obs("put carrot on plate", 0)).unwrap();
    let peak = peak.load(Ordering::Relaxed);
    eprintln!("soak: server peak RSS {} MB", peak >> 20);
    if rss_bytes(pid).is_some() {
        assert!(peak > 0 && peak < SOAK_RSS_BOUND, "peak RSS {peak} bytes");
    }
}

fn python() -> Option<PathBuf> {
    st_testutil::python_with(
        "openpi_client, stvla_client, pytest",
        "pip install openpi-client pytest ./python",
    )
}

fn python_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../python")
}

#[test]
fn openpi_client_and_simpler_adapter_drive_the_server() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let server = start_replay_server(dir.path(), 40);
    run_python(&py, "drive_server.py", server.port, 12);
}

#[test]
fn run_simpler_eval_follows_simplerenvs_protocol_against_the_server() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let server = start_replay_server(dir.path(), 40);
    run_python(&py, "drive_evaluator.py", server.port, 40);
}

fn tiny_checkpoint(dir: &Path) -> PathBuf {
    let ckpt = dir.join("tiny");
    let st = Command::new(env!("CARGO_BIN_EXE_stvla"))
        .args(["model", "init", "--preset", "tiny", "--seed", "3", "--out"])
        .arg(&ckpt)
        .status()
        .unwrap();
    assert!(st.success());
    ckpt
}

fn run_python(py: &Path, script: &str, port: u16, steps: usize) {
    let out = Command::new(py)
        .arg(python_dir().join("tests").join(script))
        .args(["127.0.0.1", &port.to_string(), &steps.to_string()])
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success() && text.contains("ok"), "{text}");
}

#[test]
fn openpi_client_drives_an_stvla_checkpoint_for_whole_episodes() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let ckpt = tiny_checkpoint(dir.path());
    let server = start_server(&["--checkpoint", ckpt.to_str().unwrap(), "--buffer", "15"]);
    // The carrot task's horizon.
    run_python(&py, "drive_stvla.py", server.port, 60);
}

#[test]
fn openpi_client_drives_the_scripted_policy_for_a_whole_episode() {
    let Some(py) = python() else { return };
    let server = start_server(&["--policy", "scripted"]);
    run_python(&py, "drive_scripted.py", server.port, 60);
}

fn sim_run(policy: &str, out: &Path) -> serde_json::Value {
    let st = Command::new(env!("CARGO_BIN_EXE_stvla"))
        .args([
            "sim",
            "run",
            "--task",
            "carrot",
            "--episode",
            "2",
            "--gif-width",
            "0",
        ])
        .args(["--policy", policy, "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap()
}

#[test]
fn sim_run_over_the_protocol_matches_the_in_process_scripted_policy() {
    let dir = tempfile::tempdir().unwrap();
    let server = start_server(&["--policy", "scripted"]);
    let local = sim_run("scripted", &dir.path().join("local"));
    let remote = sim_run(
        &format!("ws://127.0.0.1:{}", server.port),
        &dir.path().join("remote"),
    );
    assert_eq!(local["steps"], remote["steps"]);
    assert_eq!(local["score"], remote["score"]);
    assert_eq!(local["steps"].as_array().unwrap().len(), 60);
}

#[test]
fn python_unit_tests_pass() {
    let Some(py) = python() else { return };
    let out = Command::new(&py)
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider"])
        .arg(python_dir().join("tests"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
}
