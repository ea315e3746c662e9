"""Type stubs of the native module (``spatial_traces._native``)."""

from os import PathLike
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

_Path = Union[str, "PathLike[str]"]
_Traces = Sequence[Union["Trace", npt.NDArray[np.floating]]]

class Trace:
    """One trace: pixel positions of one tracked point over consecutive frames, oldest first."""

    def __init__(self, points: npt.NDArray[np.floating], first_frame: int = 0) -> None:
        """A trace from ``points`` (float [n, 2], pixel x, y) whose first position lies in
        frame ``first_frame`` of the history it is drawn with (0 = oldest)."""
    @property
    def points(self) -> npt.NDArray[np.float32]:
        """Pixel positions ``[x, y]``, float32 [n, 2], oldest first."""
    @property
    def frames(self) -> List[int]:
        """Episode frame index of each position."""
    @property
    def first_frame(self) -> int:
        """Index of the first position's frame in the buffer (0 = oldest buffered frame)."""
    @property
    def track(self) -> int:
        """Index of the track among the tracker's points."""
    @property
    def mean_displacement(self) -> float:
        """Mean per-step L1 displacement over the measured span, pixels."""
    def __len__(self) -> int: ...

class StepResult:
    """What one ``SpatialTraces.step`` produced."""

    step: int
    """Episode step index (0-based)."""
    traced_depth: npt.NDArray[np.float32]
    """The current depth map with the traces drawn in, float32 [H, W] metres."""
    traces: List[Trace]
    """The chosen traces."""
    active: int
    """Eligible tracks that moved more than the activity threshold."""
    eligible: int
    """Tracks inside the image and visible over the tested span."""
    num_tracks: int
    """Tracks the tracker returned."""
    buffer_start: int
    """Episode step index of the oldest buffered frame."""
    no_trace: Optional[str]
    """Why there is no trace: ``"warm_up"``, ``"too_few_frames"``, ``"too_few_active"``."""
    nearest_depth: Optional[float]
    """Variant C: the constant depth drawn (metres)."""
    compute_ms: float
    """Milliseconds the Rust pipeline took (the call's time without its Python conversions)."""

class SpatialTraces:
    """The Spatial Traces pipeline of one episode (``stvla trace``'s defaults)."""

    def __init__(
        self,
        buffer: int = 30,
        variant: str = "c",
        tracker: str = "lk",
        k: int = 5,
        window: Optional[int] = None,
        warmup: int = 5,
        seed: int = 0,
        grid_size: int = 30,
        min_positions: int = 10,
        active_threshold: float = 1.0,
        activity_span: str = "window",
        line_width: float = 2.0,
        percentile: float = 1.0,
        tracker_mode: str = "streaming",
        weights: Optional[_Path] = None,
        resolution: Tuple[int, int] = (384, 512),
        lk_window: int = 21,
        lk_levels: int = 3,
    ) -> None:
        """``buffer`` frames (the paper: 30; 7, 15), ``variant`` "a"/"b"/"c", ``tracker`` "lk"
        or "cotracker3" (with ``weights``, window mode), ``k`` traces per step, ``window``
        latest positions per trace (TraceVLA: 10), ``warmup`` steps without traces."""
    def step(self, rgb: npt.NDArray[np.uint8], depth: npt.NDArray[np.floating]) -> StepResult:
        """One control step: uint8 [H, W, 3] and its metric depth float32 [H, W]."""
    def reset(self) -> None:
        """Starts a new episode: empties the buffer, the tracks and the step counter."""
    @property
    def steps(self) -> int:
        """Steps taken since the last reset."""

def track(
    frames: npt.NDArray[np.uint8],
    queries: npt.NDArray[np.floating],
    tracker: str = "lk",
    weights: Optional[_Path] = None,
    resolution: Tuple[int, int] = (384, 512),
) -> Tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_]]:
    """Tracks ``queries`` (float [N, 2] on the first frame) through ``frames`` (uint8
    [T, H, W, 3]): ``(tracks float32 [N, T, 2], visible bool [N, T])``."""

def draw_traces_rgb(
    rgb: npt.NDArray[np.uint8], traces: _Traces, line_width: float = 2.0
) -> npt.NDArray[np.uint8]:
    """The traces drawn on a copy of ``rgb`` (polylines and arrow heads)."""

def draw_traces_into_depth(
    depth: npt.NDArray[np.floating],
    traces: _Traces,
    variant: str = "c",
    depth_history: Optional[Sequence[npt.NDArray[np.floating]]] = None,
    line_width: float = 2.0,
    percentile: float = 1.0,
) -> npt.NDArray[np.float32]:
    """The traces drawn into a copy of ``depth``; ``depth_history`` (older frames, oldest
    first) gives variants A and B the depths of the traces' earlier frames."""

class ZoeDepth:
    """ZoeDepth (standalone, or the ``vision_zoe_model`` inside a SpatialVLA checkpoint)."""

    @staticmethod
    def load(
        dir: _Path, device: str = "cpu", size: Optional[int] = None, dtype: str = "f32"
    ) -> "ZoeDepth":
        """Loads checkpoint ``dir`` (or a hub id ``org/name[@rev]`` in the local cache);
        ``device`` "cpu", "cuda", "cuda:N" or "auto" (GPUs need a build with CUDA), ``dtype``
        "f32", "bf16" (GPU only) or "f16"."""
    def predict(self, rgb: npt.NDArray[np.uint8]) -> npt.NDArray[np.float32]:
        """Depth in metres, float32 [H, W], of a uint8 [H, W, 3] image."""

class Policy:
    """A control policy with explicit episodes, called as openpi's policies are."""

    @staticmethod
    def load(
        dir: _Path,
        traces: str = "c",
        buffer: int = 30,
        device: str = "cpu",
        depth: str = "observation",
        tracker: str = "lk",
        weights: Optional[_Path] = None,
        resolution: Tuple[int, int] = (384, 512),
        trace_window: Optional[int] = None,
        ensemble: bool = True,
        seed: int = 0,
        unnorm_key: Optional[str] = None,
        max_prompt_tokens: int = 512,
        dtype: str = "f32",
    ) -> "Policy":
        """An ST-VLA checkpoint with ``stvla serve``'s settings (``device`` and ``dtype`` as
        ``ZoeDepth.load``'s)."""
    @staticmethod
    def scripted() -> "Policy":
        """The simulator's scripted expert (needs ``observation/privileged``, which ``Env``
        sends)."""
    def infer(self, obs: Dict[str, Any]) -> Dict[str, Any]:
        """``{"actions": float32 [n, 7], "policy_timing": {"infer_ms": float}}`` for one
        observation with openpi's keys (``observation/image``, ``prompt``, optionally
        ``observation/depth``, ``observation/intrinsics``, ``observation/state``,
        ``observation/privileged``, ``reset``); raw actions in Bridge's space."""
    def reset(self) -> None:
        """Starts a new episode."""
    @property
    def metadata(self) -> Dict[str, Any]:
        """``policy``, ``action_horizon``, ``action_dim``, ``image_size``, ``uses_depth``."""

class Env:
    """One SimplerEnv WidowX task in the project's simulator, with gymnasium's shapes."""

    def __init__(
        self,
        task: str,
        episode: int = 0,
        assets: Optional[_Path] = None,
        width: int = 640,
        height: int = 480,
        layouts: str = "canonical",
        seed: int = 0,
    ) -> None:
        """``task``: spoon, carrot, stack, eggplant (or SimplerEnv's env names); ``assets``
        SimplerEnv's asset folder (default ``$STVLA_ASSETS``, else the repository's bundled
        ``assets/simpler_bridge``; ``"primitive"`` for primitive shapes); ``layouts``
        "canonical" (SimplerEnv's 24 episodes) or "random:SEED"."""
    def reset(
        self, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None
    ) -> Tuple[Dict[str, Any], Dict[str, Any]]:
        """Starts the episode (``options={"episode": N}`` picks another): ``(obs, info)``;
        ``obs`` has the keys ``Policy.infer`` reads."""
    def step(
        self, action: npt.NDArray[np.floating]
    ) -> Tuple[Dict[str, Any], float, bool, bool, Dict[str, Any]]:
        """One SimplerEnv action ``[dx, dy, dz, rx, ry, rz, gripper]``: ``(obs, reward,
        terminated, truncated, info)`` with SimplerEnv's info keys, plus ``elapsed_steps``,
        ``ik_failed`` and ``compute_ms`` (milliseconds of the Rust step: physics, rendering
        and the observation)."""
    def get_language_instruction(self) -> str:
        """The task's instruction."""
    @property
    def max_episode_steps(self) -> int:
        """Steps per episode (60; 120 for the eggplant)."""
    @property
    def env_id(self) -> str:
        """SimplerEnv's environment id."""

def env_action(raw: npt.NDArray[np.floating]) -> npt.NDArray[np.float32]:
    """SimplerEnv's action for a raw policy action ``[dx, dy, dz, roll, pitch, yaw, open]``."""
