//! `stvla data` end to end on the Bridge debug shard: info (text and JSON), stats, export,
//! sample, and corrupted / truncated copies with and without `--skip-corrupt`.
#![allow(clippy::unwrap_used, reason = "test helpers panic on bad fixtures")]

mod common;

use common::{p, stvla};

use std::path::{Path, PathBuf};

use serde_json::Value;
use st_data::example::{feature, Example};
use st_data::tfrecord::{encode_record, masked_crc, TfRecordReader};

const SHARD: &str = "bridge_dataset-train.tfrecord-00000-of-00001";

fn dataset() -> Option<PathBuf> {
    st_testutil::shared_data("bridge_rlds_debug/bridge_dataset/1.0.0")
}

fn fixture() -> Value {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../st-data/tests/fixtures/bridge_debug_tf.json");
    serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
}

/// A copy of the dataset folder with the shard bytes replaced by `edit(bytes)`.
fn copy_with(src: &Path, edit: impl FnOnce(Vec<u8>) -> Vec<u8>) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for f in ["dataset_info.json", "features.json"] {
        std::fs::copy(src.join(f), dir.path().join(f)).unwrap();
    }
    let bytes = std::fs::read(src.join(SHARD)).unwrap();
    std::fs::write(dir.path().join(SHARD), edit(bytes)).unwrap();
    dir
}

/// Rewrites the train split's `shardLengths` in `dir/dataset_info.json`.
fn set_train_shard_lengths(dir: &Path, lengths: &[&str]) {
    let path = dir.join("dataset_info.json");
    let mut v: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    for split in v["splits"].as_array_mut().unwrap() {
        if split["name"] == "train" {
            split["shardLengths"] = serde_json::json!(lengths);
        }
    }
    std::fs::write(&path, v.to_string()).unwrap();
}

fn offsets(src: &Path) -> Vec<(u64, usize)> {
    TfRecordReader::open(src.join(SHARD))
        .unwrap()
        .map(|r| {
            let r = r.unwrap();
            (r.offset, r.data.len())
        })
        .collect()
}

fn info_json(path: &Path, extra: &[&str]) -> Value {
    let mut args = vec!["data", "info", p(path), "--json"];
    args.extend_from_slice(extra);
    let (ok, out, err) = stvla(&args);
    assert!(ok, "{err}");
    serde_json::from_str(&out).unwrap()
}

#[test]
fn info_matches_tensorflow() {
    let Some(src) = dataset() else { return };
    let fx = fixture();
    let v = info_json(&src, &[]);
    assert_eq!(v["total_episodes"], 25);
    assert_eq!(v["total_steps"], 250);
    assert_eq!(v["skipped_records"], 0);
    let eps = v["episodes"].as_array().unwrap();
    for (i, (e, w)) in eps
        .iter()
        .zip(fx["episodes"].as_array().unwrap())
        .enumerate()
    {
        assert_eq!(e["index"], i);
        assert_eq!(e["file_path"], w["file_path"]);
        assert_eq!(e["episode_id"], w["episode_id"]);
        assert_eq!(e["length"], 10);
        assert_eq!(e["instruction"], w["instruction"]);
        assert_eq!(e["image_size"], serde_json::json!([64, 64]));
        for d in 0..7 {
            let (a, b) = (
                e["action_sum"][d].as_f64().unwrap(),
                w["action_sum"][d].as_f64().unwrap(),
            );
            assert!(
                (a - b).abs() < 1e-9,
                "episode {i} action_sum[{d}] {a} vs {b}"
            );
            assert_eq!(
                e["state_last"][d].as_f64().unwrap() as f32,
                w["states"][9][d].as_f64().unwrap() as f32
            );
        }
    }
    let (ok, text, _) = stvla(&["data", "info", p(&src)]);
    assert!(ok);
    assert!(text.contains("put carrot on plate"));
    assert!(text.contains("total: 25 episodes, 250 steps, 0 episodes skipped or lost"));
}

#[test]
fn corrupted_byte_named_and_skipped() {
    let Some(src) = dataset() else { return };
    let recs = offsets(&src);
    let (off, len) = recs[3];
    let dir = copy_with(&src, |mut b| {
        b[off as usize + 12 + len / 2] ^= 0x10;
        b
    });
    let (ok, _, err) = stvla(&["data", "info", p(dir.path())]);
    assert!(!ok);
    assert!(
        err.contains(SHARD) && err.contains("record 3") && err.contains("data CRC"),
        "{err}"
    );
    let v = info_json(dir.path(), &["--skip-corrupt"]);
    assert_eq!(v["total_episodes"], 24);
    assert_eq!(v["skipped_records"], 1);
    assert!(!err.contains("panicked"));

    // A bad length: the header CRC fails and the reader resyncs on the next record.
    let (off, _) = recs[5];
    let dir = copy_with(&src, |mut b| {
        b[off as usize + 1] ^= 0x01;
        b
    });
    let (ok, _, err) = stvla(&["data", "info", p(dir.path())]);
    assert!(
        !ok && err.contains("record 5") && err.contains("length CRC"),
        "{err}"
    );
    let v = info_json(dir.path(), &["--skip-corrupt"]);
    assert_eq!(v["total_episodes"], 24);
    assert_eq!(v["skipped_records"], 1);
}

#[test]
fn truncated_file_named_and_skipped() {
    let Some(src) = dataset() else { return };
    let (off, len) = *offsets(&src).last().unwrap();
    let dir = copy_with(&src, |b| b[..off as usize + 12 + len / 3].to_vec());
    let (ok, _, err) = stvla(&["data", "info", p(dir.path())]);
    assert!(!ok);
    assert!(
        err.contains(SHARD) && err.contains("record 24") && err.contains("truncated"),
        "{err}"
    );
    let v = info_json(dir.path(), &["--skip-corrupt"]);
    assert_eq!(v["total_episodes"], 24);
    assert_eq!(v["skipped_records"], 1);
}

#[test]
fn partial_datasets_are_refused_or_counted() {
    let Some(src) = dataset() else { return };
    // dataset_info.json declares two shards (12 + 13 episodes); only the first is here.
    let dir = copy_with(&src, |b| b);
    let two = SHARD.replace("-of-00001", "-of-00002");
    std::fs::rename(dir.path().join(SHARD), dir.path().join(&two)).unwrap();
    set_train_shard_lengths(dir.path(), &["12", "13"]);
    let (ok, _, err) = stvla(&["data", "info", p(dir.path())]);
    let missing = SHARD.replace("00000-of-00001", "00001-of-00002");
    assert!(
        !ok && err.contains(&missing) && err.contains("missing"),
        "{err}"
    );
    // An empty shard file.
    let dir = copy_with(&src, |_| Vec::new());
    let (ok, _, err) = stvla(&["data", "info", p(dir.path()), "--skip-corrupt"]);
    assert!(
        !ok && err.contains(SHARD) && err.contains("empty") && err.contains("25"),
        "{err}"
    );
    // Record 2's header claims 2^40 bytes (with a valid header CRC): the rest of the shard is
    // unreadable, so 23 episodes are lost, not "1 skipped record".
    let (off, _) = offsets(&src)[2];
    let dir = copy_with(&src, |mut b| {
        let o = off as usize;
        let len = (1u64 << 40).to_le_bytes();
        b[o..o + 8].copy_from_slice(&len);
        b[o + 8..o + 12].copy_from_slice(&masked_crc(&len).to_le_bytes());
        b
    });
    let v = info_json(dir.path(), &["--skip-corrupt"]);
    assert_eq!(v["total_episodes"], 2);
    assert_eq!(v["skipped_records"], 23);
    let (ok, _, err) = stvla(&["data", "info", p(dir.path())]);
    assert!(!ok && err.contains("record 2"), "{err}");
}

#[test]
fn protobuf_and_jpeg_faults_named() {
    let Some(src) = dataset() else { return };
    let first = TfRecordReader::open(src.join(SHARD))
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .data;
    let mut ex = Example::decode_bytes(&first).unwrap();
    let f = ex
        .features
        .as_mut()
        .unwrap()
        .feature
        .get_mut("steps/observation/image_0")
        .unwrap();
    if let Some(feature::Kind::BytesList(l)) = &mut f.kind {
        l.value[0] = b"\xff\xd8 not a jpeg".to_vec();
    }
    let dir = copy_with(&src, |_| {
        let mut b = encode_record(&first);
        b.extend(encode_record(&[0x0a, 0xff, 0xff, 0x01]));
        b.extend(encode_record(&ex.to_bytes()));
        b
    });
    set_train_shard_lengths(dir.path(), &["3"]);
    let (ok, _, err) = stvla(&["data", "info", p(dir.path())]);
    assert!(
        !ok && err.contains("record 1") && err.contains("protobuf"),
        "{err}"
    );
    let (ok, out, err) = stvla(&["data", "info", p(dir.path()), "--json", "--skip-corrupt"]);
    assert!(ok, "{err}");
    let v: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["total_episodes"], 1);
    assert_eq!(v["skipped_records"], 2);
    let store = dir.path().join("out");
    let (ok, _, err) = stvla(&["data", "export", p(dir.path()), "--out", p(&store)]);
    assert!(!ok && err.contains("record 1"), "{err}");
}

#[test]
fn stats_match_numpy() {
    let Some(src) = dataset() else { return };
    let fx = fixture();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("stats.json");
    let (ok, text, err) = stvla(&["data", "stats", p(&src), "--out", p(&out), "--json"]);
    assert!(ok, "{err}");
    let v: Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let e = &v["bridge_dataset/1.0.0"];
    assert_eq!(e["num_transitions"], 200);
    assert_eq!(e["num_trajectories"], 25);
    // `--json`: the summary, and nothing else, on stdout.
    let summary: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(
        (
            &summary["key"],
            &summary["num_transitions"],
            &summary["skipped_records"]
        ),
        (&"bridge_dataset/1.0.0".into(), &200.into(), &0.into())
    );
    assert_eq!(
        e["action"]["mask"],
        serde_json::json!([true, true, true, true, true, true, false])
    );
    for key in ["mean", "std", "min", "max", "q01", "q99"] {
        for d in 0..7 {
            let a = e["action"][key][d].as_f64().unwrap();
            let b = fx["target_stats"][key][d].as_f64().unwrap();
            assert!(
                (a - b).abs() <= 1e-9 * (1.0 + b.abs()),
                "{key}[{d}] {a} vs {b}"
            );
        }
    }
    // Raw statistics differ (the gripper mean of raw actions is not the binarised one).
    let raw = dir.path().join("raw.json");
    let (ok, _, _) = stvla(&[
        "data",
        "stats",
        p(&src),
        "--raw",
        "--out",
        p(&raw),
        "--name",
        "r",
    ]);
    assert!(ok);
    let r: Value = serde_json::from_slice(&std::fs::read(&raw).unwrap()).unwrap();
    assert_eq!(r["r"]["num_transitions"], 250);
    // An existing output is kept unless --force.
    let before = std::fs::read(&out).unwrap();
    let again = ["data", "stats", p(&src), "--raw", "--out", p(&out)];
    let (ok, _, err) = stvla(&again);
    assert!(
        !ok && err.contains("--force") && err.contains("stats.json"),
        "{err}"
    );
    assert_eq!(std::fs::read(&out).unwrap(), before);
    let (ok, _, err) = stvla(&[&again[..], &["--force"]].concat());
    assert!(ok, "{err}");
    assert_ne!(std::fs::read(&out).unwrap(), before);
}

#[test]
fn export_and_seeded_sample() {
    let Some(src) = dataset() else { return };
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("store");
    let (ok, _, err) = stvla(&[
        "data",
        "export",
        p(&src),
        "--out",
        p(&store),
        "--limit",
        "6",
    ]);
    assert!(ok, "{err}");
    let st = st_data::EpisodeStore::open(&store).unwrap();
    assert_eq!(st.len(), 6);
    let ep = st.read_episode(4).unwrap();
    assert_eq!(ep.len(), 10);
    assert_eq!((ep.steps[0].rgb.width, ep.steps[0].rgb.height), (64, 64));
    assert_eq!(ep.instruction, fixture()["episodes"][4]["instruction"]);
    assert!(store.join("episode_000004/rgb/0009.png").is_file());
    // info reads the store too.
    let v = info_json(&store, &[]);
    assert_eq!(v["total_steps"], 60);
    // Exporting into an existing store is refused.
    let (ok, _, err) = stvla(&["data", "export", p(&src), "--out", p(&store)]);
    assert!(!ok && err.contains("already an episode store"), "{err}");

    let sample = |seed: &str, name: &str| {
        let out = dir.path().join(name);
        let (ok, text, err) = stvla(&[
            "data",
            "sample",
            p(&src),
            "--episodes",
            "5",
            "--seed",
            seed,
            "--out",
            p(&out),
            "--json",
        ]);
        assert!(ok, "{err}");
        let st = st_data::EpisodeStore::open(&out).unwrap();
        assert_eq!(st.len(), 5);
        let summary: Value = serde_json::from_str(&text).unwrap();
        assert_eq!(summary["written"], 5);
        // The records the episodes came from, as the exported metadata names them, and the
        // positions the summary says were picked.
        (0..5)
            .map(|i| st.read_episode(i).unwrap().meta.extra["record"].clone())
            .chain(std::iter::once(summary["picked"].to_string()))
            .collect::<Vec<_>>()
    };
    let a = sample("0", "a");
    assert_eq!(a.len(), 6);
    assert_eq!(a, sample("0", "b"));
    assert_ne!(a, sample("1", "c"));
    let (ok, _, err) = stvla(&[
        "data",
        "sample",
        p(&src),
        "--episodes",
        "26",
        "--out",
        p(&dir.path().join("d")),
    ]);
    assert!(!ok && err.contains("only 25"), "{err}");
}
