"""`track(..., tracker="cotracker3")` against `stvla track --tracker cotracker3` on a real Bridge
video, with the CoTracker3 parity fixture's formula weights (the real ones cannot be downloaded
here: the values are not trained, the test checks that Python reaches the same tracker)."""

import json
import struct
from pathlib import Path

import numpy as np
import pytest
import spatial_traces as st

from conftest import read_json, track_with_cli

M64 = (1 << 64) - 1


def fnv1a64(data: bytes) -> int:
    h = 0xCBF29CE484222325
    for b in data:
        h = ((h ^ b) * 0x100000001B3) & M64
    return h


def formula_values(name: str, shape) -> np.ndarray:
    """`st_model::models::cotracker3::formula_values` (the fixture README's formula)."""
    numel = int(np.prod(shape))
    z = np.uint64(fnv1a64(name.encode())) + np.arange(numel, dtype=np.uint64)
    with np.errstate(over="ignore"):
        z = z + np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    v = 2.0 * ((z >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)) - 1.0
    if len(shape) >= 2:
        w = v * (1.0 / np.sqrt(numel // shape[0]))
    elif len(shape) == 1 and name.endswith("weight"):
        w = 1.0 + 0.1 * v
    else:
        w = 0.1 * v
    return w.astype(np.float32).reshape(shape)


def write_safetensors(path: Path, tensors: dict) -> None:
    header, blobs, offset = {}, [], 0
    for name, arr in tensors.items():
        data = np.ascontiguousarray(arr, "<f4").tobytes()
        header[name] = {"dtype": "F32", "shape": list(arr.shape), "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    head = json.dumps(header).encode()
    head += b" " * (-len(head) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(head)) + head)
        for b in blobs:
            f.write(b)


@pytest.fixture(scope="module")
def formula_weights(shared: Path, tmp_path_factory) -> Path:
    names = read_json(shared / "data/cotracker3_parity/param_names.json")["tensors"]
    first = {t["name"]: t["first"] for t in names}
    tensors = {t["name"]: formula_values(t["name"], t["shape"]) for t in names}
    # The formula as upstream's fixture applied it (its first value of every tensor).
    for name, arr in tensors.items():
        assert arr.flat[0] == np.float32(first[name]), name
    path = tmp_path_factory.mktemp("cotracker") / "cotracker3.safetensors"
    write_safetensors(path, tensors)
    return path


def test_cotracker3_matches_stvla_track(tmp_path, bridge_frames, stvla, formula_weights):
    video = bridge_frames[:6]
    queries = np.array([[320.0, 240.0], [100.5, 400.25], [600.0, 50.0]], np.float32)
    cli = track_with_cli(stvla, tmp_path, video, queries, "--tracker", "cotracker3",
                         "--tracker-weights", str(formula_weights), "--tracker-resolution", "96x128")
    tracks, visible = st.track(video, queries, tracker="cotracker3", weights=formula_weights,
                               resolution=(96, 128))
    assert tracks.shape == (3, 6, 2) and visible.shape == (3, 6)
    np.testing.assert_array_equal(tracks, np.asarray(cli["tracks"], np.float32))
    np.testing.assert_array_equal(visible, np.asarray(cli["visible"]))
    # The tracker moved the points: not the query repeated (what a tracker that did nothing gives).
    assert np.abs(tracks[:, 1:] - tracks[:, :1]).max() > 0.01
    lk, _ = st.track(video, queries)
    assert not np.array_equal(tracks, lk), "cotracker3 must not fall back to Lucas-Kanade"


def test_cotracker3_weights_are_checked(tmp_path, bridge_frames, formula_weights):
    with pytest.raises(ValueError, match="weights"):
        st.track(bridge_frames[:2], np.zeros((1, 2), np.float32), tracker="cotracker3")
    with pytest.raises(FileNotFoundError):
        st.track(bridge_frames[:2], np.zeros((1, 2), np.float32), tracker="cotracker3",
                 weights=tmp_path / "missing.safetensors")
    with pytest.raises(ValueError, match="resolution"):
        st.track(bridge_frames[:2], np.zeros((1, 2), np.float32), tracker="cotracker3",
                 weights=formula_weights, resolution=(100, 100))
