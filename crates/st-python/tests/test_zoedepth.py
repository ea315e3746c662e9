"""`ZoeDepth` on the upstream tiny SpatialVLA checkpoint (its ZoeDepth inside) against
`stvla depth` on a real Bridge frame."""

import numpy as np
from PIL import Image

import spatial_traces as st
from conftest import _need, run_cli


def test_predict_matches_stvla_depth(tmp_path, shared, bridge_frames, stvla):
    ckpt = _need(shared / "data/spatialvla_tiny/ckpt", "the upstream tiny SpatialVLA checkpoint")
    rgb = bridge_frames[0][::2, ::2].copy()  # 320x240
    Image.fromarray(rgb).save(tmp_path / "frame.png")
    run_cli(stvla, "depth", str(tmp_path / "frame.png"), "--checkpoint", str(ckpt),
            "--out", str(tmp_path / "depth.png"))
    cli_mm = np.asarray(Image.open(tmp_path / "depth.png"), dtype=np.float64)
    depth = st.ZoeDepth.load(ckpt).predict(rgb)
    assert depth.shape == (240, 320) and depth.dtype == np.float32
    assert np.isfinite(depth).all() and (depth > 0).all()
    assert np.abs(depth * 1000.0 - cli_mm).max() <= 0.5 + 1e-3
    assert depth.std() > 0, "a depth map of a real scene is not constant"
