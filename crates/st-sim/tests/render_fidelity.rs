//! The renderer draws the scenes as SimplerEnv does: on every reference first frame
//! (`shared/data/simpler_reference/initial`), the mean absolute RGB error inside the reference's
//! robot/source/target masks and the whole-frame PSNR meet the bars of issue 23 item 0
//! (<= 10 of 255, >= 30 dB), with the margins measured on 2026-12-22 kept as tighter bars.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

mod common;

use st_sim::render::{mask_errors, psnr};
use st_sim::Task;

/// Per task: the largest masked error and the smallest PSNR allowed on any episode (measured worst
/// episode 2026-12-22: spoon 4.2 / 36.2 dB, carrot 3.3 / 39.9, stack 1.6 / 44.2, eggplant
/// 2.6 / 33.2).
fn bars(task: Task) -> (f64, f64) {
    match task {
        Task::Spoon => (6.0, 34.0),
        Task::Carrot => (5.0, 37.0),
        Task::Stack => (3.0, 41.0),
        Task::Eggplant => (4.0, 31.0),
    }
}

#[test]
fn first_frames_match_simplerenv_colours() {
    let Some(root) = st_testutil::shared_data("simpler_reference/initial") else {
        return;
    };
    let mut env = common::env(true);
    let mut failures = Vec::new();
    let mut n = 0;
    for task in Task::ALL {
        let (max_err, min_psnr) = bars(task);
        assert!(
            max_err <= 10.0 && min_psnr >= 30.0,
            "bars looser than the issue's"
        );
        for ep in 0.. {
            let dir = root.join(task.simpler_name()).join(format!("ep{ep:02}"));
            if !dir.is_dir() {
                break;
            }
            let obs = env.reset(task, ep, 0).unwrap();
            let reference = st_core::io::load_rgb(&dir.join("rgb.png")).unwrap();
            let (_, _, seg) = common::load_gray(&dir.join("seg.png"));
            let e = mask_errors(&obs.rgb, &reference, &seg);
            let p = psnr(&obs.rgb, &reference);
            eprintln!(
                "{} ep{ep:02}: masked error {:.2} (robot {:.1}, source {:.1}, target {:.1}), PSNR {p:.2} dB",
                task.alias(),
                e.all,
                e.per_label[1],
                e.per_label[2],
                e.per_label[3]
            );
            if e.all > max_err || p < min_psnr {
                failures.push(format!(
                    "{} ep{ep:02}: masked error {:.2} (bar {max_err}), PSNR {p:.2} dB (bar {min_psnr})",
                    task.alias(),
                    e.all
                ));
            }
            n += 1;
        }
    }
    assert!(n >= 4, "no reference first frames under {}", root.display());
    assert!(failures.is_empty(), "{failures:#?}");
}
