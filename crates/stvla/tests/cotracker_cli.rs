//! `stvla track` and `stvla trace` with `--tracker cotracker3`, on the parity fixture's formula
//! weights at a small model resolution (the values are not trained; the test checks the wiring:
//! the CLI gives what the library tracker gives, and bad weights are named).
#![allow(clippy::unwrap_used, reason = "tests")]

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use common::{p, stvla};
use st_core::{io, Rgb8Image};
use st_model::candle_core::{Device, Tensor};
use st_model::cotracker::CoTrackerTracker;
use st_model::models::cotracker3::{formula_weights, CoTrackerConfig};
use st_traces::PointTracker;

fn frame(w: usize, h: usize, t: usize) -> Rgb8Image {
    let mut img = Rgb8Image::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let (sx, sy) = (x as f32 - 1.5 * t as f32, y as f32 + 0.75 * t as f32);
            let v =
                60.0 * (0.31 * sx + 0.12 * sy).sin() + 40.0 * (-0.17 * sx + 0.41 * sy + 1.9).sin();
            let g = (128.0 + v).clamp(0.0, 255.0) as u8;
            img.set_pixel(x, y, [g, g / 2 + 40, 255 - g]);
        }
    }
    img
}

fn write_weights(path: &Path, drop: Option<&str>) {
    let cfg = CoTrackerConfig::fixture();
    let mut w: BTreeMap<String, Tensor> = formula_weights(&cfg, &Device::Cpu)
        .unwrap()
        .into_iter()
        .collect();
    if let Some(name) = drop {
        w.remove(name);
    }
    st_model::checkpoint::write_tensors(path, &w).unwrap();
}

#[test]
fn track_with_cotracker3_matches_the_library() {
    let tmp = tempfile::tempdir().unwrap();
    let weights = tmp.path().join("cotracker3.safetensors");
    write_weights(&weights, None);
    let dir = tmp.path().join("frames");
    std::fs::create_dir_all(&dir).unwrap();
    let frames: Vec<Rgb8Image> = (0..5).map(|t| frame(80, 64, t)).collect();
    for (t, f) in frames.iter().enumerate() {
        io::save_rgb_png(&dir.join(format!("{t:04}.png")), f).unwrap();
    }
    let q = tmp.path().join("q.json");
    std::fs::write(&q, r#"{"points": [[20, 20], [50.5, 30.25], [70, 55]]}"#).unwrap();
    let out = tmp.path().join("t.json");
    let (ok, _, err) = stvla(&[
        "track",
        "--frames",
        p(&dir),
        "--queries",
        p(&q),
        "--out",
        p(&out),
        "--tracker",
        "cotracker3",
        "--tracker-weights",
        p(&weights),
        "--tracker-resolution",
        "96x128",
    ]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let tracks = v["tracks"].as_array().unwrap();
    let visible = v["visible"].as_array().unwrap();
    assert_eq!(tracks.len(), 3);

    let mut lib = CoTrackerTracker::load(&weights, &CoTrackerConfig::fixture()).unwrap();
    let refs: Vec<&Rgb8Image> = frames.iter().collect();
    let want = lib
        .track(&refs, &[[20.0, 20.0], [50.5, 30.25], [70.0, 55.0]])
        .unwrap();
    for i in 0..3 {
        let tr = tracks[i].as_array().unwrap();
        assert_eq!(tr.len(), 5);
        for (t, pt) in tr.iter().enumerate() {
            for k in 0..2 {
                let got = pt[k].as_f64().unwrap();
                let exp = f64::from(want.points[i][t][k]);
                assert!(
                    (got - exp).abs() < 1e-4,
                    "point {i} frame {t}: {got} vs {exp}"
                );
            }
            assert_eq!(visible[i][t].as_bool().unwrap(), want.visible[i][t]);
        }
        // The query point itself is the query position, visible.
        assert!(visible[i][0].as_bool().unwrap());
    }
    assert_eq!(tracks[1][0][0].as_f64().unwrap(), 50.5);
    // The model moved the points on later frames (not the identity).
    let moved = (0..3).any(|i| {
        (tracks[i][4][0].as_f64().unwrap() - tracks[i][0][0].as_f64().unwrap()).abs() > 1e-3
    });
    assert!(moved, "{v}");

    // The trace pipeline runs in window mode over CoTracker3.
    let tout = tmp.path().join("trace");
    let (ok, stdout, err) = stvla(&[
        "trace",
        "--frames",
        p(&dir),
        "--out",
        p(&tout),
        "--buffer",
        "4",
        "--grid-size",
        "4",
        "--tracker",
        "cotracker3",
        "--tracker-weights",
        p(&weights),
        "--tracker-resolution",
        "96x128",
    ]);
    assert!(ok, "{err}");
    assert!(stdout.contains("contact_sheet.png"), "{stdout}");
}

#[test]
fn bad_tracker_settings_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("frames");
    std::fs::create_dir_all(&dir).unwrap();
    for t in 0..2 {
        io::save_rgb_png(&dir.join(format!("{t:04}.png")), &frame(32, 32, t)).unwrap();
    }
    let q = tmp.path().join("q.json");
    std::fs::write(&q, r#"{"points": [[10, 10]]}"#).unwrap();
    let out = tmp.path().join("t.json");
    let base = [
        "track",
        "--frames",
        p(&dir),
        "--queries",
        p(&q),
        "--out",
        p(&out),
    ];

    let mut args = base.to_vec();
    args.extend(["--tracker", "cotracker3"]);
    let (ok, _, err) = stvla(&args);
    assert!(!ok);
    assert!(err.contains("--tracker-weights"), "{err}");

    let weights = tmp.path().join("broken.safetensors");
    write_weights(&weights, Some("updateformer.vis_conf_head.weight"));
    let mut args = base.to_vec();
    args.extend([
        "--tracker",
        "cotracker3",
        "--tracker-weights",
        p(&weights),
        "--tracker-resolution",
        "96x128",
    ]);
    let (ok, _, err) = stvla(&args);
    assert!(!ok);
    assert!(err.contains("updateformer.vis_conf_head.weight"), "{err}");

    let mut args = base.to_vec();
    args.extend(["--tracker-resolution", "100x128", "--tracker", "cotracker3"]);
    let (ok, _, err) = stvla(&args);
    assert!(!ok);
    assert!(err.contains("HxW"), "{err}");
}

/// A PyTorch checkpoint as `torch.save` writes it, without torch: a stored zip holding
/// `archive/data.pkl` (pickle protocol 2, each tensor a `torch._utils._rebuild_tensor_v2` call on
/// a persistent `FloatStorage`) and one little-endian storage file per tensor; the state_dict is
/// the top-level dict, or under `wrap`.
fn write_pth(path: &Path, tensors: &BTreeMap<String, Tensor>, wrap: Option<&str>) {
    use std::io::Write;
    fn text(p: &mut Vec<u8>, t: &str) {
        p.push(b'X');
        p.extend((t.len() as u32).to_le_bytes());
        p.extend(t.as_bytes());
    }
    fn int(p: &mut Vec<u8>, v: usize) {
        p.push(b'J');
        p.extend(i32::try_from(v).unwrap().to_le_bytes());
    }
    fn ints(p: &mut Vec<u8>, vs: &[usize]) {
        p.push(b'(');
        for &v in vs {
            int(p, v);
        }
        p.push(b't');
    }
    let mut pkl = vec![0x80, 2, b'}'];
    if let Some(w) = wrap {
        text(&mut pkl, w);
        pkl.push(b'}');
    }
    pkl.push(b'(');
    let mut storages = Vec::new();
    for (i, (name, t)) in tensors.iter().enumerate() {
        let dims = t.dims().to_vec();
        let strides: Vec<usize> = (0..dims.len())
            .map(|d| dims[d + 1..].iter().product())
            .collect();
        text(&mut pkl, name);
        pkl.extend(b"ctorch._utils\n_rebuild_tensor_v2\n(");
        pkl.push(b'(');
        text(&mut pkl, "storage");
        pkl.extend(b"ctorch\nFloatStorage\n");
        text(&mut pkl, &i.to_string());
        text(&mut pkl, "cpu");
        int(&mut pkl, t.elem_count());
        pkl.extend([b't', b'Q']);
        int(&mut pkl, 0);
        ints(&mut pkl, &dims);
        ints(&mut pkl, &strides);
        pkl.push(0x89);
        pkl.extend(b"ccollections\nOrderedDict\n)R");
        pkl.extend([b't', b'R']);
        let values = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        storages.push(
            values
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect::<Vec<u8>>(),
        );
    }
    pkl.push(b'u');
    if wrap.is_some() {
        pkl.push(b's');
    }
    pkl.push(b'.');
    let mut zip = zip::ZipWriter::new(std::fs::File::create(path).unwrap());
    let opts = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Stored)
        .large_file(true);
    let mut put = |name: &str, bytes: &[u8]| {
        zip.start_file(name, opts).unwrap();
        zip.write_all(bytes).unwrap();
    };
    put("archive/data.pkl", &pkl);
    put("archive/version", b"3\n");
    for (i, bytes) in storages.iter().enumerate() {
        put(&format!("archive/data/{i}"), bytes);
    }
    zip.finish().unwrap();
}

#[test]
fn convert_cotracker_reads_the_upstream_pth_without_python() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = CoTrackerConfig::fixture();
    let weights: BTreeMap<String, Tensor> = formula_weights(&cfg, &Device::Cpu)
        .unwrap()
        .into_iter()
        .collect();
    // As upstream ships it: {"model": state_dict}, here with DataParallel's `module.` prefix;
    // and a bare state_dict.
    let prefixed: BTreeMap<String, Tensor> = weights
        .iter()
        .map(|(k, v)| (format!("module.{k}"), v.clone()))
        .collect();
    for (name, tensors, wrap) in [
        ("wrapped", &prefixed, Some("model")),
        ("bare", &weights, None),
    ] {
        let pth = tmp.path().join(format!("{name}.pth"));
        write_pth(&pth, tensors, wrap);
        let out = tmp.path().join(format!("{name}.safetensors"));
        let (ok, stdout, err) = stvla(&["model", "convert-cotracker", p(&pth), p(&out)]);
        assert!(ok, "{name}: {err}");
        assert!(stdout.contains("188 CoTracker3 tensors"), "{stdout}");
        let back = st_model::checkpoint::read_tensors(&out, &Device::Cpu).unwrap();
        assert_eq!(back.len(), weights.len());
        for (k, v) in &weights {
            let w = &back[k];
            assert_eq!(v.dims(), w.dims(), "{k}");
            assert_eq!(common::max_abs(v, w), 0.0, "{k}");
        }
    }
    // A tensor missing from the checkpoint is named; nothing is written.
    let mut short = weights.clone();
    short.remove("fnet.conv1.weight");
    let pth = tmp.path().join("short.pth");
    write_pth(&pth, &short, None);
    let out = tmp.path().join("short.safetensors");
    let (ok, _, err) = stvla(&["model", "convert-cotracker", p(&pth), p(&out)]);
    assert!(
        !ok && err.contains("fnet.conv1.weight") && err.contains("missing"),
        "{err}"
    );
    assert!(!out.exists());
    // Not a PyTorch zip; a missing input: named.
    let junk = tmp.path().join("junk.pth");
    std::fs::write(&junk, b"not a zip").unwrap();
    let (ok, _, err) = stvla(&["model", "convert-cotracker", p(&junk), p(&out)]);
    assert!(
        !ok && err.contains("junk.pth") && err.contains("PyTorch checkpoint"),
        "{err}"
    );
    let (ok, _, err) = stvla(&["model", "convert-cotracker", "/nonexistent.pth", p(&out)]);
    assert!(!ok);
    assert!(err.contains("/nonexistent.pth"), "{err}");
}
