"""`SpatialTraces`, `track` and the drawing functions against the CLI on a real Bridge video."""


import numpy as np
import pytest
from PIL import Image

import spatial_traces as st
from conftest import read_json, run_cli, standin_depth, track_with_cli


def test_step_matches_stvla_trace(tmp_path, bridge_frames, stvla):
    frames = tmp_path / "frames"
    frames.mkdir()
    for i, f in enumerate(bridge_frames):
        Image.fromarray(f).save(frames / f"{i:04d}.png")
    out = tmp_path / "cli"
    run_cli(stvla, "trace", "--frames", str(frames), "--buffer", "15", "--out", str(out))

    pipeline = st.SpatialTraces(buffer=15)
    h, w = bridge_frames.shape[1:3]
    depth = standin_depth(h, w)
    with_traces = 0
    for i, rgb in enumerate(bridge_frames):
        r = pipeline.step(rgb, depth)
        cli = read_json(out / "traces" / f"{i:04d}.json")
        assert r.step == cli["step"] == i
        assert r.active == cli["active"] and r.eligible == cli["eligible"]
        assert len(r.traces) == len(cli["traces"])
        for ours, theirs in zip(r.traces, cli["traces"]):
            assert ours.track == theirs["track"]
            assert ours.frames == theirs["frames"]
            np.testing.assert_array_equal(ours.points, np.asarray(theirs["points"], np.float32))
        # The CLI's traced depth is a 16-bit PNG in millimetres.
        mm = np.asarray(Image.open(out / "depth_mm" / f"{i:04d}.png"), dtype=np.float64)
        assert np.isfinite(r.traced_depth).all()
        assert np.abs(r.traced_depth * 1000.0 - mm).max() <= 0.5 + 1e-3
        with_traces += bool(r.traces)
    assert with_traces > 0, "the video should give traces after the warm-up"
    assert pipeline.steps == len(bridge_frames)


def test_reset_and_seed_repeat_bit_identically(bridge_frames):
    depth = standin_depth(*bridge_frames.shape[1:3])
    p = st.SpatialTraces(buffer=7, seed=3)
    first = [p.step(f, depth).traced_depth for f in bridge_frames[:12]]
    p.reset()
    assert p.steps == 0
    again = [p.step(f, depth).traced_depth for f in bridge_frames[:12]]
    for a, b in zip(first, again):
        assert a.tobytes() == b.tobytes()
    drawn = [d for d in first if not np.array_equal(d, depth)]
    assert drawn, "some step should draw traces into the depth"


def test_track_matches_stvla_track(tmp_path, bridge_frames, stvla):
    video = bridge_frames[:10]
    queries = np.array([[320.0, 240.0], [100.5, 400.25], [600.0, 50.0]], np.float32)
    cli = track_with_cli(stvla, tmp_path, video, queries)
    tracks, visible = st.track(video, queries)
    assert tracks.shape == (3, 10, 2) and tracks.dtype == np.float32
    assert visible.shape == (3, 10) and visible.dtype == np.bool_
    np.testing.assert_array_equal(tracks, np.asarray(cli["tracks"], np.float32))
    np.testing.assert_array_equal(visible, np.asarray(cli["visible"]))
    np.testing.assert_array_equal(tracks[:, 0], queries)


def test_drawing_functions():
    rgb = np.zeros((64, 80, 3), np.uint8)
    line = np.array([[10.0, 10.0], [40.0, 10.0], [40.0, 50.0]], np.float32)
    drawn = st.draw_traces_rgb(rgb, [line])
    assert drawn.shape == rgb.shape and drawn.dtype == np.uint8
    assert drawn[10, 25].any() and not drawn[30, 10].any()
    assert not rgb.any(), "the input is not modified"

    depth = np.full((64, 80), 2.0, np.float32)
    depth[50:, :] = 0.5  # the nearest object
    c = st.draw_traces_into_depth(depth, [line], variant="c")
    assert c[10, 25] == pytest.approx(0.5, abs=0.05) and c[30, 10] == 2.0
    # Variant A reads each segment's own frame: a history of three maps, one per position.
    history = [np.full((64, 80), d, np.float32) for d in (1.0, 1.5)]
    a = st.draw_traces_into_depth(depth, [st.Trace(line, first_frame=0)], variant="a",
                                  depth_history=history)
    assert a[10, 25] == pytest.approx(1.0) and a[30, 40] == pytest.approx(1.5)
    with pytest.raises(ValueError, match="the depth history has 1 maps"):
        st.draw_traces_into_depth(depth, [st.Trace(line, first_frame=0)], variant="a")


def test_the_pytorch_dataset_example_runs(tmp_path, bridge_frames, capsys):
    import importlib.util
    from conftest import REPO

    folder = tmp_path / "episode"
    folder.mkdir()
    for i, f in enumerate(bridge_frames[:12]):
        Image.fromarray(f[::2, ::2].copy()).save(folder / f"{i:04d}.png")
    path = REPO / "crates/st-python/examples/torch_dataset.py"
    spec = importlib.util.spec_from_file_location("torch_dataset", path)
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    assert example.main([str(folder), "--buffer", "7"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("12 items, ")
    ds = example.TracedDepthDataset([folder], buffer=7)
    item = ds[11]
    assert item["rgb"].shape == (240, 320, 3) and item["depth"].shape == (240, 320)
