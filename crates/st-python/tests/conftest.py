"""Where the tests find the shared real data, the `stvla` binary and the shipped checkpoint.

Tests that need `../shared/data` (or `$STVLA_SHARED`) or the CLI skip with a reason when they
are absent, and fail instead when `STVLA_REQUIRE_SHARED=1` (as `.ci/run` sets).
"""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[3]
REQUIRED = os.environ.get("STVLA_REQUIRE_SHARED") == "1"


def _need(path: Path, what: str) -> Path:
    if path.exists():
        return path
    if REQUIRED:
        pytest.fail(f"STVLA_REQUIRE_SHARED=1 but {what} ({path}) is missing")
    pytest.skip(f"{what} ({path}) is missing")


@pytest.fixture(scope="session")
def shared() -> Path:
    root = Path(os.environ.get("STVLA_SHARED", REPO.parent / "shared"))
    return _need(root, "the shared folder")


@pytest.fixture(scope="session")
def bridge_frames(shared: Path) -> np.ndarray:
    """The first 20 frames of a real Bridge video, uint8 [T, 480, 640, 3]."""
    from PIL import Image

    folder = _need(shared / "data/bridge_videos/bridge_real_1", "the Bridge video frames")
    files = sorted(folder.glob("*.png"))[:20]
    return np.stack([np.asarray(Image.open(f).convert("RGB")) for f in files])


@pytest.fixture(scope="session")
def assets() -> Path:
    """The SimplerEnv asset subset shipped in the repository (the package's default)."""
    return REPO / "assets/simpler_bridge"


@pytest.fixture(scope="session")
def stvla() -> Path:
    """The CLI: `$STVLA_BIN`, else the newest of target/{release,debug}/stvla."""
    if "STVLA_BIN" in os.environ:
        return _need(Path(os.environ["STVLA_BIN"]), "$STVLA_BIN")
    target = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    found = [p for p in (target / "release/stvla", target / "debug/stvla") if p.exists()]
    if not found:
        return _need(target / "debug/stvla", "the stvla binary (cargo build -p stvla)")
    return max(found, key=lambda p: p.stat().st_mtime)


@pytest.fixture(scope="session")
def default_checkpoint() -> Path:
    return _need(REPO / "checkpoints/default", "the shipped default checkpoint")


def run_cli(stvla: Path, *args: str, env=None) -> str:
    full = dict(os.environ, **(env or {}))
    r = subprocess.run([str(stvla), *args], capture_output=True, text=True, env=full)
    assert r.returncode == 0, f"stvla {' '.join(args)} failed:\n{r.stderr}"
    return r.stdout


def track_with_cli(stvla: Path, tmp_path: Path, video: np.ndarray, queries: np.ndarray, *extra: str):
    """`stvla track` on `video` (uint8 [T, H, W, 3], written as PNG frames) from `queries`
    (float [N, 2]) with the `extra` arguments: its JSON output."""
    from PIL import Image

    frames = tmp_path / "frames"
    frames.mkdir()
    for i, f in enumerate(video):
        Image.fromarray(f).save(frames / f"{i:04d}.png")
    (tmp_path / "q.json").write_text(json.dumps({"points": np.asarray(queries).tolist()}))
    run_cli(stvla, "track", "--frames", str(frames), "--queries", str(tmp_path / "q.json"),
            "--out", str(tmp_path / "t.json"), *extra)
    return read_json(tmp_path / "t.json")


def read_json(path: Path):
    return json.loads(Path(path).read_text())


def standin_depth(h: int, w: int) -> np.ndarray:
    """`stvla trace`'s stand-in depth without --depth: 1.2 m at the top row to 0.8 m at the
    bottom, computed in float32 as the CLI does."""
    y = np.arange(h, dtype=np.float32) / np.float32(max(h, 2) - 1)
    col = np.float32(1.2) - np.float32(0.4) * y
    return np.repeat(col[:, None], w, axis=1).astype(np.float32)
