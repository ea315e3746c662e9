//! Reading speed of the RLDS reader on one core: records, episodes (parsed) or decoded frames
//! per second of CPU time (per pass, each repetition timing 10 passes), the minimum over
//! repetitions. `tools/bench/tfrecord_tf.py` runs this
//! interleaved with TensorFlow doing the same work and writes the comparison.
//!
//! ```text
//! cargo run --release -p st-data --example bench_read -- DATASET_DIR MODE REPS
//! ```
//! `MODE` is `records` (framing and CRCs only), `episodes` (plus `tf.train.Example` parsing into
//! episodes) or `frames` (plus JPEG decoding of every `image_0` frame). Prints one JSON line.

use st_testutil::cpu::process_seconds;
use std::path::PathBuf;

use st_data::rlds::{DecodeImages, RldsOptions, RldsReader};
use st_data::tfrecord::TfRecordReader;
use st_data::TfdsDataset;

/// Passes over the data per timed repetition (the time reported is per pass).
const PASSES: u32 = 10;

fn one_pass(ds: &TfdsDataset, mode: &str) -> Result<(u64, u64, u64), String> {
    let (mut records, mut episodes, mut frames) = (0u64, 0u64, 0u64);
    if mode == "records" {
        for shard in &ds.shards {
            for r in TfRecordReader::open(shard).map_err(|e| e.to_string())? {
                let r = r.map_err(|e| e.to_string())?;
                std::hint::black_box(&r.data);
                records += 1;
            }
        }
        return Ok((records, 0, 0));
    }
    let decode = if mode == "frames" {
        DecodeImages::All
    } else {
        DecodeImages::None
    };
    let opts = RldsOptions {
        decode,
        ..RldsOptions::default()
    };
    for e in RldsReader::new(ds, opts) {
        let e = e.map_err(|e| e.to_string())?;
        records += 1;
        episodes += 1;
        frames += e.images.len() as u64;
        std::hint::black_box(&e);
    }
    Ok((records, episodes, frames))
}

fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() != 3 || !["records", "episodes", "frames"].contains(&args[1].as_str()) {
        eprintln!("usage: bench_read DATASET_DIR records|episodes|frames REPS");
        return std::process::ExitCode::FAILURE;
    }
    let reps: usize = args[2].parse().unwrap_or(5).max(1);
    let ds = match TfdsDataset::open(PathBuf::from(&args[0]), "train") {
        Ok(d) => d,
        Err(e) => {
            eprintln!("bench_read: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    let mut best = f64::INFINITY;
    let mut counts = (0, 0, 0);
    for _ in 0..reps {
        let t0 = process_seconds();
        for _ in 0..PASSES {
            match one_pass(&ds, &args[1]) {
                Ok(c) => counts = c,
                Err(e) => {
                    eprintln!("bench_read: {e}");
                    return std::process::ExitCode::FAILURE;
                }
            }
        }
        best = best.min((process_seconds() - t0) / f64::from(PASSES));
    }
    println!(
        "{{\"mode\":\"{}\",\"cpu_s\":{best},\"records\":{},\"episodes\":{},\"frames\":{}}}",
        args[1], counts.0, counts.1, counts.2
    );
    std::process::ExitCode::SUCCESS
}
