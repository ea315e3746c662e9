"""Bad input raises a Python exception naming the argument; the interpreter never crashes."""

import numpy as np
import pytest

import spatial_traces as st

RGB = np.zeros((32, 48, 3), np.uint8)
DEPTH = np.ones((32, 48), np.float32)


@pytest.mark.parametrize(
    "rgb, depth, error, match",
    [
        (RGB.astype(np.float32), DEPTH, ValueError, "rgb: expected dtype uint8"),
        (RGB[..., :2], DEPTH, ValueError, r"rgb: expected shape \[H, W, 3\]"),
        (np.zeros((0, 48, 3), np.uint8), DEPTH, ValueError, "rgb: expected shape"),
        ([[0, 0, 0]], DEPTH, TypeError, "rgb: expected a numpy array"),
        (RGB, DEPTH.astype(np.uint16), ValueError, "depth: expected float32 metres"),
        (RGB, DEPTH[:, :40], ValueError, r"does not match the image \[32, 48\]"),
        (RGB, np.zeros((0, 0), np.float32), ValueError, "depth: expected shape"),
        (RGB, np.where(np.eye(32, 48) > 0, np.nan, 1.0).astype(np.float32), ValueError,
         r"depth: pixel \(row 0, column 0\) is NaN"),
        (RGB, -DEPTH, ValueError, "must be finite and >= 0"),
    ],
)
def test_step_refuses(rgb, depth, error, match):
    p = st.SpatialTraces(buffer=7)
    with pytest.raises(error, match=match):
        p.step(rgb, depth)
    # The pipeline is still usable after a refused step.
    assert p.step(RGB, DEPTH).step == 0


def test_non_contiguous_inputs_are_copied_once_and_give_the_same_result():
    rng = np.random.default_rng(1)
    frames = [rng.integers(0, 256, (32, 48, 3), dtype=np.uint8) for _ in range(8)]
    a, b = st.SpatialTraces(buffer=7), st.SpatialTraces(buffer=7)
    for f in frames:
        wide = np.zeros((32, 96, 3), np.uint8)
        wide[:, ::2] = f
        view = wide[:, ::2]
        assert not view.flags["C_CONTIGUOUS"]
        depth_t = np.ascontiguousarray(DEPTH.T).T  # Fortran order
        ra, rb = a.step(f, DEPTH), b.step(view, depth_t)
        assert ra.traced_depth.tobytes() == rb.traced_depth.tobytes()


def test_frame_size_change_within_an_episode():
    p = st.SpatialTraces(buffer=7)
    p.step(RGB, DEPTH)
    with pytest.raises(ValueError, match="the episode's frame size"):
        p.step(np.zeros((16, 16, 3), np.uint8), np.ones((16, 16), np.float32))


def test_bad_settings():
    with pytest.raises(ValueError, match="variant"):
        st.SpatialTraces(variant="d")
    with pytest.raises(ValueError, match="buffer"):
        st.SpatialTraces(buffer=1)
    with pytest.raises(ValueError, match="needs weights"):
        st.SpatialTraces(tracker="cotracker3")
    with pytest.raises(FileNotFoundError, match="no such file"):
        st.SpatialTraces(tracker="cotracker3", weights="/nonexistent.safetensors")
    with pytest.raises(ValueError, match="tracker"):
        st.track(np.zeros((2, 8, 8, 3), np.uint8), np.zeros((1, 2), np.float32), tracker="sift")
    with pytest.raises(ValueError, match="at least 2 frames"):
        st.track(np.zeros((1, 8, 8, 3), np.uint8), np.zeros((1, 2), np.float32))
    with pytest.raises(ValueError, match="queries: expected shape"):
        st.track(np.zeros((2, 8, 8, 3), np.uint8), np.zeros((3,), np.float32))


def test_failed_loads_raise_and_leave_the_interpreter_working(tmp_path):
    with pytest.raises(FileNotFoundError, match="Policy.load"):
        st.Policy.load(tmp_path / "missing")
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "config.json").write_text("{not json")
    with pytest.raises((ValueError, RuntimeError)):
        st.Policy.load(tmp_path / "broken")
    with pytest.raises(FileNotFoundError, match="ZoeDepth.load"):
        st.ZoeDepth.load(tmp_path / "missing")
    # A folder without its config.json: the file is named.
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="config.json"):
        st.ZoeDepth.load(tmp_path / "empty", size=224)
    with pytest.raises(ValueError, match="device: --device cuda:0: this stvla was built without CUDA"):
        st.Policy.load(tmp_path, device="cuda")
    with pytest.raises(ValueError, match="device: device `gpu`"):
        st.ZoeDepth.load(tmp_path, device="gpu")
    with pytest.raises(ValueError, match="dtype: --dtype bf16 needs a GPU"):
        st.ZoeDepth.load(tmp_path, dtype="bf16")
    # A policy that was never loaded cannot be stepped; the scripted one still works.
    p = st.Policy.scripted()
    with pytest.raises(KeyError, match="observation/image"):
        p.infer({"prompt": "put carrot on plate"})
    with pytest.raises(ValueError, match="observation/privileged"):
        p.infer({"observation/image": RGB, "prompt": "put carrot on plate"})
    with pytest.raises(TypeError, match="prompt"):
        p.infer({"observation/image": RGB, "prompt": 3})


def test_env_refuses_bad_input(tmp_path):
    with pytest.raises(ValueError, match="unknown task"):
        st.Env("laundry")
    with pytest.raises(ValueError, match="episode"):
        st.Env("carrot", episode=24)
    with pytest.raises(FileNotFoundError, match="assets"):
        st.Env("carrot", assets=tmp_path / "missing")
    env = st.Env("carrot", width=64, height=48)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(7, np.float32))
    env.reset()
    with pytest.raises(ValueError, match=r"action: expected shape \[7\]"):
        env.step(np.zeros(6, np.float32))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.full(7, np.nan, np.float32))
    obs, *_ = env.step(np.zeros(7, np.float32))
    assert obs["observation/image"].shape == (48, 64, 3)
