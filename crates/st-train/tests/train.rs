//! Training on tiny models: gradients reach every trainable tensor, over-fitting one episode,
//! determinism, resume, and throughput sanity.

#![allow(clippy::unwrap_used, reason = "tests")]

mod common;

use common::{same_bits, synthetic_store, synthetic_store_with_positions, tiny_config};
use st_traces::TraceMode;
use st_train::config::{LossKind, Schedule, TrainMode};
use st_train::{RunOptions, Trainer};

fn nonzero(t: &candle_core::Tensor) -> bool {
    t.abs()
        .unwrap()
        .sum_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap()
        > 0.0
}

#[test]
fn every_parameter_of_a_tiny_model_gets_a_gradient() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("store");
    synthetic_store(&data, 1, 6);
    for loss in [LossKind::Ce, LossKind::Mse] {
        let run = dir.path().join(format!("run-{loss:?}"));
        let cfg = st_train::TrainConfig {
            loss,
            ..tiny_config(&data)
        };
        let t = Trainer::create(cfg, &run).unwrap();
        assert!(t.model.vars.len() > 40, "{}", t.model.vars.len());
        let (l, grads) = t.loss_and_grads(&[0]).unwrap();
        assert!(l.is_finite() && l > 0.0);
        let missing: Vec<&String> = grads
            .iter()
            .filter(|(_, g)| !nonzero(g))
            .map(|(k, _)| k)
            .collect();
        assert!(
            missing.is_empty(),
            "{loss:?}: no gradient reaches {missing:?}"
        );
    }
}

#[test]
fn a_batched_forward_gives_the_per_sample_loss_and_gradients() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("store");
    synthetic_store(&data, 2, 6);
    for loss in [LossKind::Ce, LossKind::Mse] {
        let cfg = st_train::TrainConfig {
            loss,
            batch_size: 1,
            ..tiny_config(&data)
        };
        let mut t = Trainer::create(cfg, &dir.path().join(format!("run-{loss:?}"))).unwrap();
        // Samples of both episodes (their instructions differ in length: two batch groups).
        let picks = [0usize, 5, 1, 6];
        let (l1, g1) = t.loss_and_grads(&picks).unwrap();
        t.cfg.batch_size = 4;
        let (l4, g4) = t.loss_and_grads(&picks).unwrap();
        assert!(
            (l1 - l4).abs() < 1e-5 * l1.abs().max(1.0),
            "{loss:?}: {l1} vs {l4}"
        );
        for (k, g) in &g1 {
            let d = common::max_abs(g, &g4[k]);
            let m = g
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert!(d <= 1e-4 * m.max(1e-3), "{loss:?} `{k}`: {d} (max {m})");
        }
    }
}

#[test]
fn a_tiny_model_overfits_one_episode() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("store");
    synthetic_store(&data, 1, 8);
    let cfg = st_train::TrainConfig {
        epochs: 40,
        lr: 5e-3,
        batch_size: 2,
        warmup_steps: 3,
        max_grad_norm: 0.0,
        schedule: Schedule::Cosine,
        ..tiny_config(&data)
    };
    let run = dir.path().join("run");
    let mut t = Trainer::create(cfg, &run).unwrap();
    let s = t.train(RunOptions::default()).unwrap();
    assert!(s.finished);
    let first = s.history.first().unwrap().loss;
    let last = s.history.last().unwrap().loss;
    assert!(
        last < 0.1 * first,
        "loss fell only from {first} to {last}: {:?}",
        s.history.iter().map(|m| m.loss).collect::<Vec<_>>()
    );
    // The run directory has what a run needs.
    for f in ["config.json", "data.json", "metrics.jsonl", "loss.png"] {
        assert!(run.join(f).exists(), "{f}");
    }
    assert!(run.join("final/model.safetensors").exists());
    let lines = std::fs::read_to_string(run.join("metrics.jsonl")).unwrap();
    let first_line: serde_json::Value =
        serde_json::from_str(lines.lines().next().unwrap()).unwrap();
    for k in ["step", "epoch", "loss", "lr", "samples_per_s"] {
        assert!(first_line.get(k).is_some(), "{k} missing in {first_line}");
    }
    // Teacher-forced accuracy on the training episode itself is now high.
    let v = t.evaluate(&t.data.train.clone()).unwrap();
    assert!(v.token_accuracy > 0.5, "{v:?}");
    assert!(v.first_action_accuracy > 0.5, "{v:?}");
    assert!((0.0..=1.0).contains(&v.first_action_accuracy));
}

#[test]
fn the_expected_action_loss_trains_too() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("store");
    synthetic_store(&data, 1, 8);
    let cfg = st_train::TrainConfig {
        loss: LossKind::Mse,
        epochs: 20,
        lr: 1e-2,
        batch_size: 2,
        max_grad_norm: 0.0,
        ..tiny_config(&data)
    };
    let mut t = Trainer::create(cfg, &dir.path().join("run")).unwrap();
    let before = t.evaluate(&t.data.train.clone()).unwrap();
    let s = t.train(RunOptions::default()).unwrap();
    let after = t.evaluate(&t.data.train.clone()).unwrap();
    assert!(s.history.iter().all(|m| m.loss.is_finite()));
    assert!(after.loss < 0.5 * before.loss, "{before:?} {after:?}");
}

/// The losses of a run resumed after `resumed_at` steps against the straight run's: the steps
/// after the resume are computed again, so bit-identical; the earlier ones come back from
/// metrics.jsonl, and serde_json's default float parser may be 1 ulp off.
fn same_losses(
    straight: &[st_train::trainer::StepMetrics],
    resumed: &[st_train::trainer::StepMetrics],
    resumed_at: usize,
    what: &str,
) {
    assert_eq!(straight.len(), resumed.len(), "{what}");
    for (k, (x, y)) in straight.iter().zip(resumed).enumerate() {
        if k >= resumed_at {
            assert_eq!(
                x.loss.to_bits(),
                y.loss.to_bits(),
                "{what}: step {}",
                x.step
            );
        } else {
            assert!(
                (x.loss - y.loss).abs() <= 1e-12 * x.loss.abs(),
                "{what}: logged loss of step {} read back as {} instead of {}",
                x.step,
                y.loss,
                x.loss
            );
        }
    }
}

#[test]
fn same_seed_gives_bit_identical_runs_and_resume_reproduces_them() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("store");
    synthetic_store(&data, 2, 6);
    let cfg = st_train::TrainConfig {
        epochs: 2,
        mode: TrainMode::Lora,
        lora: st_train::config::LoraSettings {
            r: 4,
            alpha: 8.0,
            dropout: 0.1,
            gaussian_init: false,
        },
        lr: 1e-2,
        grad_accum: 2,
        val_episodes: 1,
        checkpoint_every: 2,
        ..tiny_config(&data)
    };
    let run_a = dir.path().join("a");
    let mut a = Trainer::create(cfg.clone(), &run_a).unwrap();
    let sa = a.train(RunOptions::default()).unwrap();
    assert_eq!(sa.steps, sa.total_steps);
    assert!(sa.total_steps >= 4, "{}", sa.total_steps);
    let run_b = dir.path().join("b");
    let mut b = Trainer::create(cfg.clone(), &run_b).unwrap();
    let sb = b.train(RunOptions::default()).unwrap();
    let la: Vec<u64> = sa.history.iter().map(|m| m.loss.to_bits()).collect();
    let lb: Vec<u64> = sb.history.iter().map(|m| m.loss.to_bits()).collect();
    assert_eq!(la, lb, "losses differ between two runs with the same seed");
    let (wa, wb) = (a.model.snapshot().unwrap(), b.model.snapshot().unwrap());
    for (k, v) in &wa {
        assert!(same_bits(v, &wb[k]), "`{k}` differs");
    }
    // Interrupted after 3 steps (a checkpoint is written at the stop), then resumed.
    let run_c = dir.path().join("c");
    let mut c = Trainer::create(cfg, &run_c).unwrap();
    let part = c
        .train(RunOptions {
            progress: false,
            stop_after: Some(3),
        })
        .unwrap();
    assert!(!part.finished);
    assert_eq!(part.steps, 3);
    drop(c);
    let mut c = Trainer::resume(&run_c).unwrap();
    assert_eq!(c.step, 3);
    let sc = c.train(RunOptions::default()).unwrap();
    same_losses(&sa.history, &sc.history, 3, "resumed run");
    let wc = c.model.snapshot().unwrap();
    for (k, v) in &wa {
        assert!(same_bits(v, &wc[k]), "`{k}` differs after resume");
    }
    assert_eq!(sa.last_val, sc.last_val);
    assert!(sa.last_val.is_some());
    // A crash after step 3 was logged but before its checkpoint: the latest checkpoint is
    // step 2 and metrics.jsonl already has step 3; resuming redoes step 3 and gives the same.
    let run_e = dir.path().join("e");
    let cfg_e: st_train::TrainConfig =
        serde_json::from_slice(&std::fs::read(run_c.join("config.json")).unwrap()).unwrap();
    let mut e = Trainer::create(cfg_e, &run_e).unwrap();
    e.train(RunOptions {
        progress: false,
        stop_after: Some(3),
    })
    .unwrap();
    drop(e);
    let ck = run_e.join("checkpoints");
    std::fs::remove_dir_all(ck.join("step-00000003")).unwrap();
    std::fs::write(ck.join("latest"), "step-00000002").unwrap();
    let mut e = Trainer::resume(&run_e).unwrap();
    assert_eq!(e.step, 2);
    let se = e.train(RunOptions::default()).unwrap();
    same_losses(
        &sa.history,
        &se.history,
        2,
        "resumed from an older checkpoint",
    );
    let logged = std::fs::read_to_string(run_e.join("metrics.jsonl")).unwrap();
    assert_eq!(logged.lines().count(), la.len(), "{logged}");
    let we = e.model.snapshot().unwrap();
    for (k, v) in &wa {
        assert!(
            same_bits(v, &we[k]),
            "`{k}` differs after resume from step 2"
        );
    }
    // Resuming a finished run does nothing more.
    let mut d = Trainer::resume(&run_c).unwrap();
    assert_eq!(
        d.train(RunOptions::default()).unwrap().steps,
        sa.total_steps
    );
    // A store that changed under a run is refused on resume.
    let mut store = st_data::EpisodeStore::open(&data).unwrap();
    let ep = store.read_episode(0).unwrap();
    store.write_episode(&ep).unwrap();
    let e = Trainer::resume(&run_c).unwrap_err();
    assert!(e.to_string().contains("data changed"), "{e}");
    // A second create in the same folder is refused.
    let e = Trainer::create(tiny_config(&data), &run_c).unwrap_err();
    assert!(e.to_string().contains("already holds a run"), "{e}");
}

#[test]
fn a_damaged_checkpoint_is_refused_naming_the_intact_one_before_it() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("store");
    synthetic_store(&data, 2, 6);
    let cfg = st_train::TrainConfig {
        epochs: 2,
        checkpoint_every: 2,
        ..tiny_config(&data)
    };
    let run = dir.path().join("run");
    let mut whole = Trainer::create(cfg.clone(), &dir.path().join("whole")).unwrap();
    let full = whole.train(RunOptions::default()).unwrap();
    let mut t = Trainer::create(cfg, &run).unwrap();
    t.train(RunOptions {
        progress: false,
        stop_after: Some(4),
    })
    .unwrap();
    drop(t);
    let ck = run.join("checkpoints");
    // 4 KB of flipped bytes in the latest checkpoint's optimizer state (finite values: only the
    // digest recorded at write time can tell).
    let opt = ck.join("step-00000004/optimizer.safetensors");
    let mut bytes = std::fs::read(&opt).unwrap();
    let n = bytes.len();
    for b in &mut bytes[n - 4096..] {
        *b ^= 0x01;
    }
    std::fs::write(&opt, bytes).unwrap();
    // A partial write left by a killed run.
    std::fs::create_dir_all(ck.join(".tmp-step-00000006-99999")).unwrap();
    let e = Trainer::resume(&run).unwrap_err().to_string();
    assert!(
        e.contains("step-00000004")
            && e.contains("optimizer.safetensors")
            && e.contains("--from step-00000002"),
        "{e}"
    );
    let e = Trainer::resume_from(&run, Some("step-9"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("step-00000002"), "{e}");
    let mut t = Trainer::resume_from(&run, Some("step-00000002")).unwrap();
    assert!(!ck.join(".tmp-step-00000006-99999").exists());
    assert_eq!(t.step, 2);
    let s = t.train(RunOptions::default()).unwrap();
    same_losses(
        &full.history,
        &s.history,
        2,
        "resumed from the intact checkpoint",
    );
}

#[test]
fn traced_samples_train_and_bad_settings_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("store");
    synthetic_store(&data, 1, 8);
    let cfg = st_train::TrainConfig {
        traces: TraceMode::C,
        buffer: 4,
        ..tiny_config(&data)
    };
    let mut t = Trainer::create(cfg.clone(), &dir.path().join("run")).unwrap();
    assert_eq!(t.data.train.len(), 6);
    let s = t.train(RunOptions::default()).unwrap();
    assert!(s.history.iter().all(|m| m.loss.is_finite()));
    let bad = st_train::TrainConfig {
        episodes: Some(5),
        ..cfg.clone()
    };
    let e = Trainer::create(bad, &dir.path().join("run2")).unwrap_err();
    assert!(e.to_string().contains("1 episodes"), "{e}");
    let bad = st_train::TrainConfig {
        batch_size: 0,
        ..cfg
    };
    let e = Trainer::create(bad, &dir.path().join("run3")).unwrap_err();
    assert!(e.to_string().contains("batch_size"), "{e}");
}

/// Grids equal up to JSON's float round trip (serde_json parses to within an ulp).
fn same_grids(a: &st_model::processor::BinPolicy, b: &st_model::processor::BinPolicy) -> bool {
    let flat = |p: &st_model::processor::BinPolicy| -> Vec<f64> {
        let (t, r) = (&p.translation, &p.rotation);
        [
            &t.theta_bins,
            &t.phi_bins,
            &t.r_bins,
            &r.roll_bins,
            &r.pitch_bins,
            &r.yaw_bins,
        ]
        .into_iter()
        .flat_map(|v| v.iter().copied())
        .collect()
    };
    let (a, b) = (flat(a), flat(b));
    a.len() == b.len() && a.iter().zip(&b).all(|(x, y)| (x - y).abs() <= 1e-12)
}

#[test]
fn fitted_grids_come_from_the_targets_and_travel_with_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("store");
    synthetic_store(&data, 2, 8);
    let uniform = Trainer::create(tiny_config(&data), &dir.path().join("uniform")).unwrap();
    let run = dir.path().join("fit");
    let cfg = st_train::TrainConfig {
        fit_grids: true,
        ..tiny_config(&data)
    };
    let mut t = Trainer::create(cfg.clone(), &run).unwrap();
    assert!(same_grids(
        &uniform.data.bin_policy,
        &st_model::init::uniform_bin_policy()
    ));
    assert!(!same_grids(&t.data.bin_policy, &uniform.data.bin_policy));
    // SpatialVLA's Gaussian fit of the normalised training targets (the first of each chunk).
    let targets: Vec<[f64; 7]> = t.data.train.iter().map(|e| e.actions[0]).collect();
    let want = st_model::bins::fit_bin_policy(&targets, &uniform.data.bin_policy).unwrap();
    assert_eq!(t.data.bin_policy, want);
    // The run's base, its export and a resumed run all carry the fitted grids.
    let base = st_model::processor::ProcessorConfig::from_file(
        &run.join("base").join("processor_config.json"),
    )
    .unwrap();
    assert!(same_grids(&base.bin_policy, &t.data.bin_policy));
    t.train(RunOptions::default()).unwrap();
    let out = dir.path().join("export");
    st_train::export::export(&run, &out).unwrap();
    let exported =
        st_model::processor::ProcessorConfig::from_file(&out.join("processor_config.json"))
            .unwrap();
    assert!(same_grids(&exported.bin_policy, &t.data.bin_policy));
    // Resuming refits the same grids from the same data, bit for bit.
    assert_eq!(
        Trainer::resume(&run).unwrap().data.bin_policy,
        t.data.bin_policy
    );
    // Fine-tuning with the base's statistics encodes every target as the base run did.
    let ft = Trainer::create(
        st_train::TrainConfig {
            base: Some(out.clone()),
            preset: None,
            mode: st_train::config::TrainMode::Lora,
            base_stats: true,
            ..tiny_config(&data)
        },
        &dir.path().join("ft"),
    )
    .unwrap();
    let close = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-12);
    let (fs, ts) = (&ft.data.stats.action, &t.data.stats.action);
    assert!(
        close(&fs.q01, &ts.q01) && close(&fs.q99, &ts.q99),
        "{fs:?} vs {ts:?}"
    );
    let ids = |t: &Trainer| -> Vec<Vec<u32>> {
        t.data.train.iter().map(|e| e.action_ids.clone()).collect()
    };
    assert_eq!(ids(&ft), ids(&t));
    // A trained base's tokens mean its own grids: refitting them is refused; a preset has no
    // statistics to reuse.
    let bad = st_train::TrainConfig {
        base: Some(out),
        preset: None,
        ..cfg.clone()
    };
    let e = Trainer::create(bad, &dir.path().join("bad")).unwrap_err();
    assert!(e.to_string().contains("fit_grids needs `preset`"), "{e}");
    let bad = st_train::TrainConfig {
        base_stats: true,
        ..cfg
    };
    let e = Trainer::create(bad, &dir.path().join("bad2")).unwrap_err();
    assert!(e.to_string().contains("base_stats needs `base`"), "{e}");
}

/// The TraceVLA-style baseline trains in the same runtime: each example holds the frame and the
/// frame with the traces drawn (st-data's `overlay` samples, tested there), behind one prompt
/// with two image blocks, and batches of such examples give the per-example loss.
#[test]
fn tracevla_style_examples_carry_two_images_and_train() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("store");
    synthetic_store(&data, 2, 10);
    let cfg = st_train::TrainConfig {
        traces: TraceMode::TraceVla,
        buffer: 4,
        batch_size: 1,
        ..tiny_config(&data)
    };
    let mut t = Trainer::create(cfg, &dir.path().join("run")).unwrap();
    let mcfg = st_model::Checkpoint::open(&t.base_dir).unwrap().config;
    let patches = mcfg.vision_config.num_patches();
    let s = mcfg.vision_config.image_size;
    for ex in &t.data.train {
        assert_eq!(ex.pixel_values.dims(), &[2, 3, s, s]);
        assert_eq!(ex.depth.dims(), &[2, s, s]);
        let images = ex
            .input_ids
            .iter()
            .filter(|&&i| i == mcfg.image_token_index)
            .count();
        assert_eq!(images, 2 * patches);
        assert_eq!(ex.input_ids[patches], st_model::prompt::TRACEVLA_SEPARATOR);
    }
    let picks = [0usize, 1];
    let (l1, _) = t.loss_and_grads(&picks).unwrap();
    t.cfg.batch_size = 2;
    let (l2, _) = t.loss_and_grads(&picks).unwrap();
    assert!((l1 - l2).abs() < 1e-5 * l1.abs().max(1.0), "{l1} vs {l2}");
    let summary = t.train(RunOptions::default()).unwrap();
    assert!(summary.history.iter().all(|m| m.loss.is_finite()));
}

/// Recorded actions as the targets (`targets = actions`): only the first step is dropped, so each
/// episode gives one more example than with state deltas, and each example's target is the
/// recorded action of its own frame, normalised (the synthetic store records the state as the
/// action, so the two kinds differ everywhere).
#[test]
fn recorded_actions_can_be_the_targets() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("store");
    synthetic_store(&data, 2, 8);
    let deltas = Trainer::create(tiny_config(&data), &dir.path().join("d")).unwrap();
    let cfg = st_train::TrainConfig {
        targets: st_train::config::TargetKind::Actions,
        ..tiny_config(&data)
    };
    let acts = Trainer::create(cfg, &dir.path().join("a")).unwrap();
    assert_eq!(acts.data.train.len(), deltas.data.train.len() + 2);
    let store = st_data::store::EpisodeStore::open(&data).unwrap();
    let s = &acts.data.stats.action;
    let mut checked = 0;
    for e in &acts.data.train {
        assert!(e.step >= 1, "the first step is dropped");
        let recorded = store.read_episode(e.episode).unwrap().actions()[e.step];
        for (d, &r) in recorded.iter().enumerate().take(6) {
            let (lo, hi) = (s.q01[d], s.q99[d]);
            let v = f64::from(r);
            let want = (2.0 * (v - lo) / (hi - lo + 1e-8) - 1.0).clamp(-1.0, 1.0);
            assert!((e.actions[0][d] - want).abs() < 1e-6, "{e:?} dim {d}");
            checked += 1;
        }
        assert_eq!(e.actions[0][6], f64::from(recorded[6]), "the gripper");
    }
    assert!(checked > 0);
    assert_ne!(
        deltas.data.stats.action.q99, acts.data.stats.action.q99,
        "state deltas are other targets"
    );
}

#[test]
fn the_auxiliary_head_learns_resumes_and_stays_out_of_the_export() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("store");
    synthetic_store_with_positions(&data, 3, 8);
    let cfg = st_train::TrainConfig {
        epochs: 6,
        aux_weight: 1.0,
        batch_size: 2,
        checkpoint_every: 5,
        ..tiny_config(&data)
    };
    let mut a = Trainer::create(cfg.clone(), &dir.path().join("a")).unwrap();
    let sa = a.train(RunOptions::default()).unwrap();
    let aux: Vec<f64> = sa.history.iter().map(|m| m.aux_loss.unwrap()).collect();
    let (first, last) = (aux[0], aux[aux.len() - 1]);
    assert!(first.is_finite() && last.is_finite(), "{aux:?}");
    assert!(
        last < 0.5 * first,
        "the auxiliary loss did not fall: {aux:?}"
    );
    assert!(dir.path().join("a/final/aux_head.safetensors").exists());
    // Validation reports the head's error too (held out: the image tokens must locate objects).
    let val = a.evaluate(&a.data.train).unwrap();
    let v = val.aux_loss.expect("validation aux_loss with the head on");
    assert!(
        v.is_finite() && v < first,
        "{v} vs the first training aux loss {first}"
    );
    // Stopped and resumed: the same losses (the head's weights and moments come back).
    let run_b = dir.path().join("b");
    let mut b = Trainer::create(cfg.clone(), &run_b).unwrap();
    b.train(RunOptions {
        progress: false,
        stop_after: Some(7),
    })
    .unwrap();
    drop(b);
    let mut b = Trainer::resume(&run_b).unwrap();
    let sb = b.train(RunOptions::default()).unwrap();
    same_losses(
        &sa.history,
        &sb.history,
        7,
        "resumed run with the auxiliary head",
    );
    let bits = |h: &[st_train::trainer::StepMetrics]| -> Vec<u64> {
        h.iter().map(|m| m.aux_loss.unwrap().to_bits()).collect()
    };
    assert_eq!(bits(&sa.history)[7..], bits(&sb.history)[7..]);
    // The export is a plain model: the head is left out, the checkpoint loads.
    let out = dir.path().join("ck");
    st_train::export::export(&run_b, &out).unwrap();
    let ck = st_model::Checkpoint::open(&out).unwrap();
    assert!(ck.store.entries.keys().all(|k| !k.starts_with("aux_head")));
    ck.load_model(&st_model::LoadOptions::default()).unwrap();
    // Without the auxiliary weight the head is absent, so the loss is the action loss alone.
    let mut c = Trainer::create(
        st_train::TrainConfig {
            aux_weight: 0.0,
            ..cfg.clone()
        },
        &dir.path().join("c"),
    )
    .unwrap();
    let sc = c.train(RunOptions::default()).unwrap();
    assert!(sc.history.iter().all(|m| m.aux_loss.is_none()));
    assert_ne!(sc.history[0].loss.to_bits(), sa.history[0].loss.to_bits());
    // A store without recorded positions is refused before training, naming the episode.
    let plain = dir.path().join("plain");
    synthetic_store(&plain, 2, 6);
    let e = Trainer::create(
        st_train::TrainConfig { data: plain, ..cfg },
        &dir.path().join("d"),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("episode 0") && e.contains("--aux-weight"), "{e}");
    assert!(!dir.path().join("d/config.json").exists());
}
