"""What the Python layer costs over the Rust call it wraps (issue 25's speed targets).

For each call the binding also reports how long the Rust work itself took (`StepResult.compute_ms`,
`info["compute_ms"]`), measured inside the same call, so the two are interleaved by
construction. The overhead of a call is its time seen from Python minus that; reported as the
median and the minimum over N calls, after a warm-up.

    pip install ./crates/st-python     # a release build
    python crates/st-python/bench/overhead.py [--n 300] [--assets DIR (default: the bundled assets)]
"""

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

import spatial_traces as st


def traces_overhead(n: int, size: int = 256) -> dict:
    rng = np.random.default_rng(0)
    base = rng.integers(0, 256, (size + 64, size + 64, 3), dtype=np.uint8)
    depth = np.full((size, size), 1.0, np.float32)
    p = st.SpatialTraces(buffer=30)
    total, inner = [], []
    for i in range(n + 30):
        # A textured image sliding one pixel per step, so the tracks move and traces are drawn.
        rgb = np.ascontiguousarray(base[i % 64 : i % 64 + size, :size])
        t0 = time.perf_counter()
        r = p.step(rgb, depth)
        dt = (time.perf_counter() - t0) * 1e3
        if i >= 30:
            total.append(dt)
            inner.append(r.compute_ms)
    return summary(total, inner)


def env_overhead(n: int, assets) -> dict:
    env = st.Env("carrot", episode=0, assets=assets)
    env.reset()
    a = np.zeros(7, np.float32)
    a[6] = 1.0
    total, inner, done = [], [], 0
    while done < n:
        t0 = time.perf_counter()
        _, _, _, truncated, info = env.step(a)
        dt = (time.perf_counter() - t0) * 1e3
        total.append(dt)
        inner.append(info["compute_ms"])
        done += 1
        if truncated:
            env.reset()
    return summary(total, inner)


def summary(total, inner) -> dict:
    over = [t - c for t, c in zip(total, inner)]
    return {
        "calls": len(total),
        "python_ms_median": statistics.median(total),
        "rust_ms_median": statistics.median(inner),
        "overhead_ms_median": statistics.median(over),
        "overhead_ms_min": min(over),
        "overhead_ratio_median": statistics.median(o / c for o, c in zip(over, inner)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--assets", type=Path, default=None)
    args = ap.parse_args()
    out = {
        "SpatialTraces.step 256x256": traces_overhead(args.n),
        "Env.step 640x480": env_overhead(args.n // 3, args.assets),
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
