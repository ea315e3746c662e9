#!/usr/bin/env python3
"""Reading speed of the Bridge debug shard: our Rust reader against TensorFlow, on one core.

For each mode (records: framing + CRCs; episodes: + tf.train.Example parsing of every feature;
frames: + JPEG decoding of every image_0 frame) and each of N rounds, runs the Rust example
`bench_read` (a subprocess, its own minimum of REPS passes) and then TensorFlow's
`tf.data.TFRecordDataset` + `tf.io.parse_single_example` (+ `tf.io.decode_jpeg`) in this process,
alternately. Times are CPU seconds (both CLOCK_PROCESS_CPUTIME_ID: all threads of the process;
each timing covers 10 passes), minimum over rounds. TF runs with one intra-op and one inter-op thread; run the whole
script under `taskset -c 0` to pin both to one core.

    cargo build --release -p st-data --example bench_read
    taskset -c 0 python3 tools/bench/tfrecord_tf.py \
        ../shared/data/bridge_rlds_debug/bridge_dataset/1.0.0 target/release/examples/bench_read 7
"""
import glob
import json
import os
import subprocess
import sys
import time

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
import tensorflow as tf  # noqa: E402

tf.config.threading.set_intra_op_parallelism_threads(1)
tf.config.threading.set_inter_op_parallelism_threads(1)

SPEC = {
    "steps/action": tf.io.VarLenFeature(tf.float32),
    "steps/observation/state": tf.io.VarLenFeature(tf.float32),
    "steps/language_embedding": tf.io.VarLenFeature(tf.float32),
    "steps/reward": tf.io.VarLenFeature(tf.float32),
    "steps/discount": tf.io.VarLenFeature(tf.float32),
    "steps/is_first": tf.io.VarLenFeature(tf.int64),
    "steps/is_last": tf.io.VarLenFeature(tf.int64),
    "steps/is_terminal": tf.io.VarLenFeature(tf.int64),
    "steps/language_instruction": tf.io.VarLenFeature(tf.string),
    "steps/observation/image_0": tf.io.VarLenFeature(tf.string),
    "steps/observation/image_1": tf.io.VarLenFeature(tf.string),
    "steps/observation/image_2": tf.io.VarLenFeature(tf.string),
    "steps/observation/image_3": tf.io.VarLenFeature(tf.string),
    "episode_metadata/file_path": tf.io.VarLenFeature(tf.string),
    "episode_metadata/episode_id": tf.io.VarLenFeature(tf.int64),
}


PASSES = 10  # passes per timed repetition, as bench_read does


def tf_pass(shards, mode):
    ds = tf.data.TFRecordDataset(shards)
    opts = tf.data.Options()
    opts.threading.private_threadpool_size = 1
    opts.threading.max_intra_op_parallelism = 1
    ds = ds.with_options(opts)
    if mode != "records":
        def parse(rec):
            ex = tf.io.parse_single_example(rec, SPEC)
            if mode == "frames":
                jpegs = tf.sparse.to_dense(ex["steps/observation/image_0"])
                return tf.map_fn(tf.io.decode_jpeg, jpegs, fn_output_signature=tf.uint8)
            return ex["steps/action"].values
        ds = ds.map(parse)
    n = frames = 0
    t0 = time.process_time()
    for _ in range(PASSES):
        n = frames = 0
        for x in ds:
            n += 1
            if mode == "frames":
                frames += int(x.shape[0])
    return (time.process_time() - t0) / PASSES, n, frames


def main():
    src, exe = sys.argv[1], sys.argv[2]
    rounds = int(sys.argv[3]) if len(sys.argv) > 3 else 7
    shards = sorted(glob.glob(os.path.join(src, "*.tfrecord-*")))
    results = {}
    for mode in ["records", "episodes", "frames"]:
        tf_pass(shards, mode)  # warm-up (graph tracing)
        ours, theirs = [], []
        for _ in range(rounds):
            out = subprocess.run([exe, src, mode, "3"], check=True, capture_output=True, text=True)
            r = json.loads(out.stdout)
            ours.append(r["cpu_s"])
            t, n, frames = tf_pass(shards, mode)
            theirs.append(t)
        results[mode] = {
            "ours_cpu_s": min(ours), "tf_cpu_s": min(theirs),
            "records": r["records"], "frames": r["frames"], "tf_records": n, "tf_frames": frames,
        }
    print(f"| what | ours /s | TensorFlow /s | ours / TF |")
    print(f"|---|---:|---:|---:|")
    for mode, r in results.items():
        count = r["frames"] if mode == "frames" else r["records"]
        unit = {"records": "records", "episodes": "episodes (parsed)", "frames": "decoded frames"}[mode]
        a, b = count / r["ours_cpu_s"], count / r["tf_cpu_s"]
        print(f"| {unit} | {a:,.0f} | {b:,.0f} | {a / b:.2f}x |")
    print(json.dumps(results))


if __name__ == "__main__":
    main()
