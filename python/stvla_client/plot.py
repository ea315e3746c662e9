"""The per-episode action plot SimplerEnv's policies write (``visualize_epoch``), drawn with Pillow:
a strip of frames, then one panel per action dimension over the episode's steps."""

from pathlib import Path
from typing import Dict, List, Sequence

import numpy as np

LABELS = ["x", "y", "z", "roll", "pitch", "yaw", "grasp"]


def raw_actions_to_array(predicted_raw_actions: Sequence[Dict[str, np.ndarray]]) -> np.ndarray:
    """``[steps, 7]``: world_vector, rotation_delta, open_gripper of each raw action."""
    if not predicted_raw_actions:
        return np.zeros((0, 7))
    return np.stack(
        [
            np.concatenate([a["world_vector"], a["rotation_delta"], a["open_gripper"]]).astype(np.float64)
            for a in predicted_raw_actions
        ]
    )


def plot_actions(predicted_raw_actions: Sequence[Dict[str, np.ndarray]], images: List[np.ndarray], save_path: str) -> None:
    """Writes the plot as PNG (parent folders created)."""
    from PIL import Image, ImageDraw  # noqa: PLC0415

    acts = raw_actions_to_array(predicted_raw_actions)
    panel_w, panel_h, margin = 260, 150, 36
    cols = 4
    rows = (len(LABELS) + cols - 1) // cols
    width = cols * panel_w
    # The frame strip: up to 8 frames evenly spaced over the episode.
    strip_h = 0
    thumbs = []
    if images:
        picks = np.linspace(0, len(images) - 1, min(8, len(images))).round().astype(int)
        tw = width // len(picks)
        for i in picks:
            im = Image.fromarray(np.asarray(images[i], dtype=np.uint8))
            th = max(1, round(im.height * tw / im.width))
            thumbs.append(im.resize((tw, th)))
        strip_h = max(t.height for t in thumbs)
    canvas = Image.new("RGB", (width, strip_h + rows * panel_h), "white")
    for k, t in enumerate(thumbs):
        canvas.paste(t, (k * (width // len(thumbs)), 0))
    draw = ImageDraw.Draw(canvas)
    for d, label in enumerate(LABELS):
        left = (d % cols) * panel_w
        x0 = left + margin
        y0 = strip_h + (d // cols) * panel_h + 18
        x1, y1 = x0 + panel_w - margin - 10, y0 + panel_h - 40
        draw.rectangle([x0, y0, x1, y1], outline=(120, 120, 120))
        draw.text((x0, y0 - 14), label, fill="black")
        if len(acts) == 0:
            continue
        v = acts[:, d]
        lo, hi = float(v.min()), float(v.max())
        if hi - lo < 1e-9:
            lo, hi = lo - 1.0, hi + 1.0
        draw.text((left + 2, y0), f"{hi:.3g}", fill="black")
        draw.text((left + 2, y1 - 10), f"{lo:.3g}", fill="black")
        draw.text((x0, y1 + 2), "0", fill="black")
        draw.text((x1 - 24, y1 + 2), f"{len(v) - 1}", fill="black")
        n = max(len(v) - 1, 1)
        pts = [(x0 + (x1 - x0) * i / n, y1 - (y1 - y0) * (float(val) - lo) / (hi - lo)) for i, val in enumerate(v)]
        if len(pts) == 1:
            pts = pts * 2
        draw.line(pts, fill=(31, 119, 180), width=2)
    path = Path(save_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    canvas.save(path)
