//! Colour fidelity of the renderer against the real SimplerEnv's first frames
//! (`shared/data/simpler_reference/initial`): per task and episode, the mean absolute RGB error
//! inside the reference's robot/source/target masks (labels 1-3) and the whole-frame PSNR.
//!
//! `cargo run --release -p st-sim --example render_fidelity -- [EPISODES] [PICTURE_DIR]`
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use st_sim::render::{mask_errors, psnr};
use st_sim::{AssetSource, Env, EnvConfig, Task};

fn main() {
    let mut args = std::env::args().skip(1);
    let n_eps: usize = args.next().map_or(12, |s| s.parse().unwrap());
    let pics = args.next().map(std::path::PathBuf::from);
    let root = st_testutil::shared_root().join("data/simpler_reference/initial");
    let mut env = Env::new(EnvConfig {
        assets: AssetSource::default_source(),
        render: true,
        ..EnvConfig::default()
    })
    .unwrap();
    for task in Task::ALL {
        let (mut worst_err, mut worst_psnr) = (0.0f64, f64::INFINITY);
        for ep in 0..n_eps {
            let dir = root.join(task.simpler_name()).join(format!("ep{ep:02}"));
            if !dir.is_dir() {
                break;
            }
            let obs = env.reset(task, ep, 0).unwrap();
            let reference = st_core::io::load_rgb(&dir.join("rgb.png")).unwrap();
            let seg = image::open(dir.join("seg.png"))
                .unwrap()
                .into_luma8()
                .into_raw();
            let e = mask_errors(&obs.rgb, &reference, &seg);
            let p = psnr(&obs.rgb, &reference);
            worst_err = worst_err.max(e.all);
            worst_psnr = worst_psnr.min(p);
            println!(
                "{:9} ep{ep:02}: mask err {:5.1} (robot {:5.1} src {:5.1} tgt {:5.1})  PSNR {:5.2} dB",
                task.alias(),
                e.all,
                e.per_label[1],
                e.per_label[2],
                e.per_label[3],
                p
            );
            if std::env::var_os("PROBE").is_some() {
                // Mean colour per label, ours and reference.
                for l in 1..5u8 {
                    let (mut a, mut b, mut n) = ([0f64; 3], [0f64; 3], 0usize);
                    for (i, &s) in seg.iter().enumerate() {
                        if s == l {
                            for k in 0..3 {
                                a[k] += f64::from(obs.rgb.data[3 * i + k]);
                                b[k] += f64::from(reference.data[3 * i + k]);
                            }
                            n += 1;
                        }
                    }
                    if n > 0 {
                        let f = |v: [f64; 3]| v.map(|x| (x / n as f64).round());
                        println!("   label {l}: {n} px, ours {:?} ref {:?}", f(a), f(b));
                    }
                }
            }
            if let Some(out) = &pics {
                std::fs::create_dir_all(out).unwrap();
                let (w, h) = (640usize, 480usize);
                let mut pic = st_core::Rgb8Image::new(2 * w, h);
                for y in 0..h {
                    for x in 0..w {
                        pic.set_pixel(x, y, obs.rgb.pixel(x, y));
                        pic.set_pixel(x + w, y, reference.pixel(x, y));
                    }
                }
                st_core::io::save_rgb_png(
                    &out.join(format!("{}_ep{ep:02}.png", task.alias())),
                    &pic,
                )
                .unwrap();
            }
        }
        println!(
            "{:9} worst: mask err {worst_err:.1}, PSNR {worst_psnr:.2} dB",
            task.alias()
        );
    }
}
