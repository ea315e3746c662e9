"""Traced depth inside a PyTorch data pipeline: a `Dataset` over episodes of frames whose items
carry the Spatial Traces drawn into each step's depth map, as ST-VLA trains on them.

Spatial Traces depend on the frames before a step, so each episode is traced once, in order,
when first read (and cached); items are then random-access like any map-style dataset.

    pip install ./crates/st-python torch pillow
    python crates/st-python/examples/torch_dataset.py ../shared/data/bridge_videos/bridge_real_1
"""

import argparse
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np
from PIL import Image

import spatial_traces as st

try:  # A plain class without PyTorch, so the example also runs where torch is not installed.
    from torch.utils.data import DataLoader, Dataset
except ImportError:  # pragma: no cover - depends on the environment
    DataLoader, Dataset = None, object


class TracedDepthDataset(Dataset):
    """Items `{"rgb": uint8 [H, W, 3], "depth": float32 [H, W] with traces, "traces": int}`
    for every frame of every episode folder (PNG frames, optional `depth/` 16-bit mm PNGs)."""

    def __init__(self, episodes: List[Path], buffer: int = 30, variant: str = "c", seed: int = 0):
        self.episodes = episodes
        self.buffer, self.variant, self.seed = buffer, variant, seed
        self.index = []
        for e, folder in enumerate(episodes):
            frames = sorted(Path(folder).glob("*.png"))
            self.index += [(e, i) for i in range(len(frames))]
        self._cache: Dict[int, List[dict]] = {}

    def __len__(self) -> int:
        return len(self.index)

    def _episode(self, e: int) -> List[dict]:
        if e not in self._cache:
            folder = Path(self.episodes[e])
            pipeline = st.SpatialTraces(buffer=self.buffer, variant=self.variant, seed=self.seed)
            items = []
            for f in sorted(folder.glob("*.png")):
                rgb = np.asarray(Image.open(f).convert("RGB"))
                depth = load_depth(folder / "depth" / f.name, rgb.shape[:2])
                r = pipeline.step(rgb, depth)
                items.append({"rgb": rgb, "depth": r.traced_depth, "traces": len(r.traces)})
            self._cache[e] = items
        return self._cache[e]

    def __getitem__(self, i: int) -> dict:
        e, k = self.index[i]
        return self._episode(e)[k]


def load_depth(path: Path, shape) -> np.ndarray:
    """A 16-bit millimetre PNG in metres, or a flat table 1 m away when there is none."""
    if path.exists():
        return np.asarray(Image.open(path), dtype=np.float32) / 1000.0
    return np.ones(shape, np.float32)


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("episodes", nargs="+", type=Path, help="folders of PNG frames")
    ap.add_argument("--buffer", type=int, default=30)
    args = ap.parse_args(argv)
    ds = TracedDepthDataset(args.episodes, buffer=args.buffer)
    with_traces = sum(ds[i]["traces"] > 0 for i in range(len(ds)))
    print(f"{len(ds)} items, {with_traces} with traces drawn into their depth")
    if DataLoader is not None:
        batch = next(iter(DataLoader(ds, batch_size=4, shuffle=True)))
        print("batch:", {k: tuple(v.shape) for k, v in batch.items()})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
