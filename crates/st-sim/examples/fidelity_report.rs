//! Fidelity figures against `shared/data/simpler_reference` for BENCHMARKS.md: per task, the
//! first-frame mask IoU and median depth error of source and target over the 12 reference
//! episodes, replayed-rollout TCP error and final-success agreement, and side-by-side pictures
//! (ours left, reference right) written to `docs/sim/`; per episode, on stderr, how far our
//! settled source lies from the reference's.
//!
//! `cargo run --release -p st-sim --example fidelity_report -- [OUT_DIR]` (assets from `STVLA_ASSETS`
//! or the bundled `assets/simpler_bridge`)
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    missing_docs,
    clippy::needless_range_loop
)]

use std::path::PathBuf;

use st_sim::rollout::{load_actions, replay};
use st_sim::{AssetSource, Env, EnvConfig, Task};

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Distance (m) and angle (degrees) of our settled source pose from the reference's.
fn settle_error(ours: &st_sim::math::Iso, dir: &std::path::Path) -> (f64, f64) {
    let text = std::fs::read_to_string(dir.join("state.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let pose = &v["source"]["pose_world"];
    let f = |k: &str, i: usize| pose[k][i].as_f64().unwrap();
    let p = nalgebra::Vector3::new(f("p", 0), f("p", 1), f("p", 2));
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        f("q_wxyz", 0),
        f("q_wxyz", 1),
        f("q_wxyz", 2),
        f("q_wxyz", 3),
    ));
    (
        (ours.translation.vector - p).norm(),
        ours.rotation.angle_to(&q).to_degrees(),
    )
}

fn main() {
    let out = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "docs/sim".into()));
    std::fs::create_dir_all(&out).unwrap();
    let shared = st_testutil::shared_root();
    let reference = shared.join("data/simpler_reference");
    let assets = AssetSource::default_source();
    let mut env = Env::new(EnvConfig {
        assets,
        width: 640,
        height: 480,
        render: true,
        layouts: st_sim::LayoutSet::Canonical,
    })
    .unwrap();
    println!("| task | src IoU (median, min) | tgt IoU (median, min) | src depth err median | tgt depth err median | replay TCP err median (worst ep) | final success agrees |");
    println!("|---|---|---|---|---|---|---|");
    for task in Task::ALL {
        let (mut siou, mut tiou, mut sd, mut td) = (vec![], vec![], vec![], vec![]);
        for ep in 0..12 {
            let dir = reference
                .join("initial")
                .join(task.simpler_name())
                .join(format!("ep{ep:02}"));
            env.set_render(true);
            let obs = env.reset(task, ep, 0).unwrap();
            let seg = image::open(dir.join("seg.png"))
                .unwrap()
                .into_luma8()
                .into_raw();
            let depth = st_core::io::load_depth_mm(&dir.join("depth_mm.png")).unwrap();
            for (l, iou_v, d_v) in [(2u8, &mut siou, &mut sd), (3u8, &mut tiou, &mut td)] {
                let (mut i, mut u) = (0usize, 0usize);
                let mut errs = vec![];
                for k in 0..seg.len() {
                    let a = seg[k] == l;
                    let b = obs.seg[k] == l;
                    i += usize::from(a && b);
                    u += usize::from(a || b);
                    if a && obs.depth.data[k] > 0.0 && depth.data[k] > 0.0 {
                        errs.push(f64::from((obs.depth.data[k] - depth.data[k]).abs()));
                    }
                }
                iou_v.push(i as f64 / u.max(1) as f64);
                d_v.push(median(errs));
            }
            let (dp, da) = settle_error(&env.state().unwrap().source, &dir);
            eprintln!(
                "{} ep{ep:02}: source IoU {:.3}, settled {:.1} mm / {:.1} deg from the reference",
                task.alias(),
                siou[ep],
                dp * 1e3,
                da
            );
            if ep == 0 {
                let r = st_core::io::load_rgb(&dir.join("rgb.png")).unwrap();
                let (w, h) = (320usize, 240usize);
                let mut pic = st_core::Rgb8Image::new(2 * w, h);
                for y in 0..h {
                    for x in 0..w {
                        pic.set_pixel(x, y, obs.rgb.pixel(x * 2, y * 2));
                        pic.set_pixel(x + w, y, r.pixel(x * 2, y * 2));
                    }
                }
                st_core::io::save_rgb_png(
                    &out.join(format!("{}_ours_vs_reference.png", task.alias())),
                    &pic,
                )
                .unwrap();
            }
        }
        env.set_render(false);
        let mut tcp = vec![];
        let mut agree = 0;
        for ep in 0..12 {
            let path = reference
                .join("rollouts")
                .join(task.simpler_name())
                .join(format!("ep{ep:02}.json"));
            let r: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
            let actions = load_actions(&path).unwrap();
            let (_, rec) = replay(&mut env, task, ep, 0, &actions).unwrap();
            let errs: Vec<f64> = rec
                .steps
                .iter()
                .zip(r["steps"].as_array().unwrap())
                .map(|(s, rs)| {
                    let rt: Vec<f64> = rs["tcp_base"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|v| v.as_f64().unwrap())
                        .collect();
                    ((s.tcp_base[0] - rt[0]).powi(2)
                        + (s.tcp_base[1] - rt[1]).powi(2)
                        + (s.tcp_base[2] - rt[2]).powi(2))
                    .sqrt()
                })
                .collect();
            tcp.push(median(errs));
            let ref_success = r["final"]["success"].as_bool().unwrap();
            if rec.score.success == ref_success {
                agree += 1;
            } else {
                eprintln!(
                    "{} ep{ep}: final success ours {} reference {ref_success}",
                    task.alias(),
                    rec.score.success
                );
            }
        }
        let minf = |v: &Vec<f64>| v.iter().copied().fold(f64::INFINITY, f64::min);
        let maxf = |v: &Vec<f64>| v.iter().copied().fold(0.0, f64::max);
        println!(
            "| {} | {:.3}, {:.3} | {:.3}, {:.3} | {:.1} mm | {:.1} mm | {:.1} mm ({:.1} mm) | {agree}/12 |",
            task.alias(),
            median(siou.clone()),
            minf(&siou),
            median(tiou.clone()),
            minf(&tiou),
            median(sd) * 1e3,
            median(td) * 1e3,
            median(tcp.clone()) * 1e3,
            maxf(&tcp) * 1e3
        );
    }
}
