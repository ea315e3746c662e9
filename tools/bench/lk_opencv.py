#!/usr/bin/env python3
"""OpenCV peer of the Lucas-Kanade benchmark, and the Open3D accuracy fixture.

Benchmark (CPU time, one core, minimum of N, ours and OpenCV interleaved in one run):

    cargo build --release -p st-traces --example bench_lk
    python3 tools/bench/lk_opencv.py --bench target/release/examples/bench_lk [--rounds 5]

For each size (Bridge frames at 640x480 and resized to 256x256 with INTER_AREA, written once to
a temp folder that both trackers read), 900 grid points (30x30, CoTracker's margin W/64), window
21, maxLevel 3, 30 iterations, eps 0.01, min-eig 1e-4: OpenCV's calcOpticalFlowPyrLK chained
frame to frame (the Python binding cannot take prebuilt pyramid lists), then our
bench binary (window mode, checks off as in OpenCV; and streaming with the default checks), in
turn, N rounds. Reports time ratios and the median distance between the two trackers' tracks
over points both still track.

Fixture: `--open3d-fixture crates/st-traces/tests/fixtures/open3d_opencv_lk.json` scores OpenCV on
the Open3D RGB-D sequence exactly as `crates/st-traces/tests/tracker_open3d.rs` scores ours.
"""
import argparse
import glob
import json
import os
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np

cv2.setNumThreads(1)
SHARED = os.path.join(os.path.dirname(__file__), "..", "..", "..", "shared", "data")
LK = dict(winSize=(21, 21), maxLevel=3,
          criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01),
          minEigThreshold=1e-4)


def grid(w, h, size=30):
    m = np.float32(w / 64.0)
    xs = np.linspace(m, w - m, size, dtype=np.float32)
    ys = np.linspace(m, h - m, size, dtype=np.float32)
    return np.array([[x, y] for y in ys for x in xs], np.float32)


def track_cv(grays, pts, reuse_pyramids=False):
    """Chains calcOpticalFlowPyrLK; returns tracks [N,T,2], visible [N,T] (lost stays lost)."""
    n, T = len(pts), len(grays)
    tr = np.zeros((n, T, 2), np.float32)
    vis = np.zeros((n, T), bool)
    tr[:, 0] = pts
    vis[:, 0] = True
    p = pts.reshape(-1, 1, 2).copy()
    prev = grays[0]
    if reuse_pyramids:
        _, prev = cv2.buildOpticalFlowPyramid(grays[0], LK["winSize"], LK["maxLevel"])
    for t in range(1, T):
        nxt = grays[t]
        if reuse_pyramids:
            _, nxt = cv2.buildOpticalFlowPyramid(grays[t], LK["winSize"], LK["maxLevel"])
        q, st, _ = cv2.calcOpticalFlowPyrLK(prev, nxt, p, None, **LK)
        st = st.ravel() == 1
        vis[:, t] = vis[:, t - 1] & st
        tr[:, t] = np.where(vis[:, t, None], q.reshape(-1, 2), tr[:, t - 1])
        p = q
        prev = nxt
    return tr, vis


def time_cv(frames_rgb, pts, reuse):
    t0 = time.thread_time()
    grays = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in frames_rgb]
    out = track_cv(grays, pts, reuse)
    return time.thread_time() - t0, out


def run_ours(bench, frames_dir, mode, checks, tracks_out=None):
    cmd = [bench, "--frames", frames_dir, "--mode", mode, "--reps", "1"]
    if checks:
        cmd.append("--checks")
    if tracks_out:
        cmd += ["--tracks-out", tracks_out]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def bench(args):
    src = sorted(glob.glob(os.path.join(SHARED, "bridge_videos", "bridge_real_1", "*.png")))
    rgb640 = [cv2.cvtColor(cv2.imread(f), cv2.COLOR_BGR2RGB) for f in src]
    tmp = tempfile.mkdtemp(prefix="lk_bench_")
    sizes = {}
    d256 = os.path.join(tmp, "256")
    os.makedirs(d256)
    rgb256 = []
    for i, f in enumerate(rgb640):
        r = cv2.resize(f, (256, 256), interpolation=cv2.INTER_AREA)
        cv2.imwrite(os.path.join(d256, "%04d.png" % i), cv2.cvtColor(r, cv2.COLOR_RGB2BGR))
        rgb256.append(r)
    sizes["640x480"] = (os.path.dirname(src[0]), rgb640)
    sizes["256x256"] = (d256, rgb256)
    report = {"frames": len(src), "rounds": args.rounds, "cpu": "thread CPU time, min of rounds"}
    for name, (d, rgb) in sizes.items():
        h, w = rgb[0].shape[:2]
        pts = grid(w, h)
        best = {k: float("inf") for k in ["cv", "ours", "ours_checks", "ours_stream"]}
        stream_max = float("inf")
        tracks_file = os.path.join(tmp, "ours_%s.json" % name)
        for r in range(args.rounds):
            t, cv_out = time_cv(rgb, pts, False)
            best["cv"] = min(best["cv"], t)
            o = run_ours(args.bench, d, "window", False, tracks_file if r == 0 else None)
            best["ours"] = min(best["ours"], o["cpu_s_min"])
            o = run_ours(args.bench, d, "window", True)
            best["ours_checks"] = min(best["ours_checks"], o["cpu_s_min"])
            o = run_ours(args.bench, d, "streaming", True)
            best["ours_stream"] = min(best["ours_stream"], o["cpu_s_min"])
            stream_max = min(stream_max, o["streaming_step_max_s"])
        ours = json.load(open(tracks_file))
        otr = np.array(ours["tracks"], np.float32)
        ovis = np.array(ours["visible"], bool)
        ctr, cvis = cv_out
        both = ovis & cvis
        dist = np.linalg.norm(otr - ctr, axis=2)[both]
        steps = len(rgb) - 1
        res = {k + "_ms_per_step": 1e3 * v / steps for k, v in best.items()}
        res["ours_stream_step_max_ms"] = 1e3 * stream_max
        res["ratio_ours_over_cv"] = best["ours"] / best["cv"]
        res["median_track_distance_px"] = float(np.median(dist))
        res["p90_track_distance_px"] = float(np.percentile(dist, 90))
        res["visible_last_ours"] = float(ovis[:, -1].mean())
        res["visible_last_cv"] = float(cvis[:, -1].mean())
        report[name] = res
    print(json.dumps(report, indent=2))


def open3d_fixture(path):
    d = os.path.join(SHARED, "open3d_rgbd")
    lines = [l for l in open(os.path.join(d, "trajectory.log")).read().split("\n") if l.strip()]
    poses = [np.array([[float(v) for v in lines[5 * i + 1 + r].split()] for r in range(4)])
             for i in range(5)]
    rgb = [cv2.cvtColor(cv2.imread(os.path.join(d, "color/%05d.jpg" % i)), cv2.COLOR_BGR2RGB)
           for i in range(5)]
    depth = [cv2.imread(os.path.join(d, "depth/%05d.png" % i), cv2.IMREAD_UNCHANGED)
             .astype(np.float32) / 1000.0 for i in range(5)]
    grays = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in rgb]
    q = np.round(grid(640, 480)).astype(np.float32)
    tr, vis = track_cv(grays, q)
    fx, cx, cy = 525.0, 319.5, 239.5
    med = []
    for t in range(1, 5):
        pinv = np.linalg.inv(poses[t])
        errs = []
        for i, (u, v) in enumerate(q):
            z = float(depth[0][int(v), int(u)])
            if not z > 0:
                continue
            X = np.array([(u - cx) / fx * z, (v - cy) / fx * z, z, 1.0])
            c = pinv @ (poses[0] @ X)
            if c[2] <= 0:
                continue
            x, y = fx * c[0] / c[2] + cx, fx * c[1] / c[2] + cy
            if x < 0 or y < 0 or x > 639 or y > 479:
                continue
            zt = float(depth[t][int(round(y)), int(round(x))])
            if not zt > 0 or abs(zt - c[2]) > 0.03 * c[2]:
                continue
            if vis[i, t]:
                errs.append(float(np.hypot(tr[i, t, 0] - x, tr[i, t, 1] - y)))
        errs.sort()
        med.append(errs[len(errs) // 2])
    out = {"what": "OpenCV calcOpticalFlowPyrLK on open3d_rgbd, 30x30 grid rounded, window 21, "
                   "maxLevel 3; median endpoint error per frame 1..4 (see tracker_open3d.rs)",
           "opencv": cv2.__version__, "median_error_px": med}
    with open(path, "w") as f:
        json.dump(out, f, indent=2)
        f.write("\n")
    print(json.dumps(out))


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bench", help="path to the bench_lk binary")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--open3d-fixture", help="write the OpenCV Open3D accuracy fixture here")
    a = ap.parse_args()
    if a.open3d_fixture:
        open3d_fixture(a.open3d_fixture)
    if a.bench:
        bench(a)
    if not a.open3d_fixture and not a.bench:
        ap.print_help()
        sys.exit(2)
