//! Training samples with traces: the same pipeline as at inference over the episode's own
//! frames, SpatialVLA's chunk padding, and the on-disk cache keyed by the trace settings.
#![allow(clippy::unwrap_used, reason = "test helpers panic on bad fixtures")]

use st_core::{Action, Episode, EpisodeMeta, Step};
use st_data::store::EpisodeStore;
use st_traces::{demo_sequence, DemoConfig, SpatialTraces};
use st_train::samples::{SampleConfig, SampleIter, TrainingSample};

fn demo_store(dir: &std::path::Path, frames: usize) -> EpisodeStore {
    let cfg = DemoConfig {
        width: 96,
        height: 96,
        frames,
        ..DemoConfig::default()
    };
    let mut ep = Episode::new("push the block", EpisodeMeta::default());
    for (t, f) in demo_sequence(&cfg).unwrap().into_iter().enumerate() {
        let x = t as f32 * 0.01;
        let mut step = Step::new(
            f.rgb,
            Action::from_array([x, 0.0, 0.0, 0.0, 0.0, 0.0, if t < 6 { 1.0 } else { 0.0 }]),
            [x * x, 0.0, 0.1, 0.0, 0.0, 0.0, 1.0],
        );
        step.depth = Some(f.depth);
        ep.push(step);
    }
    let mut store = EpisodeStore::create(dir).unwrap();
    store.write_episode(&ep).unwrap();
    store
}

fn collect(store: &EpisodeStore, cfg: &SampleConfig) -> Vec<TrainingSample> {
    SampleIter::new(store, vec![0], cfg.clone())
        .unwrap()
        .map(|s| s.unwrap())
        .collect()
}

/// Buffer 7, cached below `dir/cache`.
fn cached_config(dir: &std::path::Path) -> SampleConfig {
    SampleConfig {
        traces: st_traces::SpatialTracesConfig {
            buffer: 7,
            ..Default::default()
        },
        cache_dir: Some(dir.join("cache")),
        ..SampleConfig::default()
    }
}

/// The inference pipeline's output on the first `n` frames of episode 0.
fn direct_steps(store: &EpisodeStore, cfg: &SampleConfig, n: usize) -> Vec<st_traces::StepOutput> {
    let ep = store.read_episode(0).unwrap();
    let mut p = SpatialTraces::new(cfg.traces.clone(), cfg.lk).unwrap();
    ep.steps[..n]
        .iter()
        .map(|s| p.step(s.rgb.clone(), s.depth.clone().unwrap()).unwrap())
        .collect()
}

#[test]
fn samples_follow_the_inference_pipeline_and_pad_chunks() {
    let dir = tempfile::tempdir().unwrap();
    let store = demo_store(&dir.path().join("store"), 14);
    let cfg = cached_config(dir.path());
    let samples = collect(&store, &cfg);
    // 14 steps: first and last dropped.
    assert_eq!(samples.len(), 12);
    assert_eq!(samples[0].step, 1);
    assert_eq!(samples[11].step, 12);
    // Chunks of 4; the last ones repeat the last target and are marked as padding.
    assert_eq!(samples[0].action_pad, vec![false; 4]);
    assert_eq!(samples[10].action_pad, vec![false, false, true, true]);
    assert_eq!(samples[11].action_pad, vec![false, true, true, true]);
    assert_eq!(samples[11].actions[3], samples[11].actions[0]);
    assert_eq!(samples[0].actions[1], samples[1].actions[0]);
    // State deltas: s[t+1] - s[t] on x.
    let dx = (0.02f32 * 0.02) - (0.01 * 0.01);
    assert!((samples[0].actions[0][0] - dx).abs() < 1e-9);

    // The traced depth is what the inference pipeline gives on the same frames.
    let direct = direct_steps(&store, &cfg, 13);
    for s in &samples {
        assert_eq!(
            s.traced_depth, direct[s.step].traced_depth,
            "step {}",
            s.step
        );
        assert_eq!(s.num_traces, direct[s.step].traces.len());
    }
    assert!(
        samples.iter().any(|s| s.num_traces > 0),
        "the moving block should give traces after the warm-up"
    );

    // The cache: one folder per settings key; a second run reads it back identically.
    let key_dir = dir
        .path()
        .join("cache")
        .join(format!("traces-{}", cfg.cache_key()));
    assert!(key_dir.join("episode_000000/0012.depth").is_file());
    assert!(key_dir.join("settings.txt").is_file());
    assert_eq!(collect(&store, &cfg), samples);
    let other = SampleConfig {
        traces: st_traces::SpatialTracesConfig {
            buffer: 5,
            ..Default::default()
        },
        ..cfg.clone()
    };
    assert_ne!(other.cache_key(), cfg.cache_key());
}

#[test]
fn episode_without_depth_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let mut store = EpisodeStore::create(dir.path()).unwrap();
    let mut ep = Episode::new("x", EpisodeMeta::default());
    for _ in 0..4 {
        ep.push(Step::new(
            st_core::Rgb8Image::new(32, 32),
            Action::default(),
            [0.0; 7],
        ));
    }
    store.write_episode(&ep).unwrap();
    let e = SampleIter::new(&store, vec![0], SampleConfig::default())
        .unwrap()
        .next()
        .unwrap()
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("episode_000000") && e.contains("no depth"),
        "{e}"
    );
}

/// The TraceVLA-style samples: the frame with the traces drawn as the policy draws them, the
/// depth untouched, and both read back from the cache bit-identical.
#[test]
fn overlay_samples_draw_the_traces_into_the_frame_and_keep_the_depth() {
    let dir = tempfile::tempdir().unwrap();
    let store = demo_store(&dir.path().join("store"), 14);
    let cfg = SampleConfig {
        overlay: true,
        ..cached_config(dir.path())
    };
    assert_ne!(
        cfg.cache_key(),
        SampleConfig {
            overlay: false,
            ..cfg.clone()
        }
        .cache_key()
    );
    let samples = collect(&store, &cfg);
    let ep = store.read_episode(0).unwrap();
    let direct = direct_steps(&store, &cfg, 13);
    let mut drawn = 0;
    for s in &samples {
        let frame = &ep.steps[s.step];
        assert_eq!(
            &s.traced_depth,
            frame.depth.as_ref().unwrap(),
            "step {}",
            s.step
        );
        let want = st_traces::draw_traces_rgb(
            &frame.rgb,
            &direct[s.step].traces,
            &st_traces::RgbRenderConfig::default(),
        )
        .unwrap();
        assert_eq!(s.traced_rgb.as_ref(), Some(&want), "step {}", s.step);
        if s.num_traces > 0 {
            assert_ne!(want, frame.rgb);
            drawn += 1;
        }
    }
    assert!(drawn > 0, "no step had a trace");
    // Read back from the cache.
    let again = collect(&store, &cfg);
    for (a, b) in samples.iter().zip(&again) {
        assert_eq!(a.traced_rgb, b.traced_rgb);
        assert_eq!(a.traced_depth, b.traced_depth);
    }
}
