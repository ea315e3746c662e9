"""Spatial Traces (ST-VLA, arXiv 2508.09032) in-process from Python.

The Rust runtime of spatial-traces under a small numpy API: the Spatial Traces pipeline
(``SpatialTraces``), the point trackers (``track``), the trace drawing functions, ZoeDepth,
the ST-VLA policy with openpi's ``infer(obs) -> dict`` (``Policy``) and the four SimplerEnv
WidowX tasks in the project's simulator with gymnasium's shapes (``Env``).

Images are uint8 ``[H, W, 3]``, depth maps float32 ``[H, W]`` in metres (0 = no depth), pixel
positions float32 ``[..., 2]`` as ``(x, y)``. Bad input raises ``ValueError`` / ``TypeError``
naming the argument; missing files ``FileNotFoundError``; failures inside the runtime
``RuntimeError``. Every call releases the GIL while it computes.
"""

from ._native import (
    Env,
    Policy,
    SpatialTraces,
    StepResult,
    Trace,
    ZoeDepth,
    __version__,
    draw_traces_into_depth,
    draw_traces_rgb,
    env_action,
    track,
)

__all__ = [
    "Env",
    "Policy",
    "SpatialTraces",
    "StepResult",
    "Trace",
    "ZoeDepth",
    "__version__",
    "draw_traces_into_depth",
    "draw_traces_rgb",
    "env_action",
    "track",
]
