"""A SimplerEnv policy (``reset(task_description)``, ``step(image, task_description)``) that asks a
policy server speaking openpi's websocket protocol (``stvla serve``, or any openpi server).

Each ``step`` sends ``observation/image`` (the full uint8 frame), ``prompt``, ``observation/depth``
when the server's metadata says its policy uses depth (``uses_depth``; ``send_depth`` overrides) and
a depth map is given, and, on the first step of an episode, ``reset: True`` (so a stateful server
such as ST-VLA starts a new trace buffer). The
reply's ``actions`` is a chunk ``[horizon, 7]`` of ``[dx, dy, dz, roll, pitch, yaw, gripper]``; the
adapter executes ``replan_steps`` of them (default 1: infer every step, as SpatialVLA's SimplerEnv
adapter does, the server ensembling its chunks) before asking again.

WidowX post-processing as Octo, OpenVLA and SpatialVLA do it in SimplerEnv: translation scaled by
``action_scale`` (1.0), roll/pitch/yaw to axis-angle, gripper ``2 * (open > 0.5) - 1``, no sticky
gripper, ``terminate_episode`` always 0.
"""

from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
from openpi_client.websocket_client_policy import WebsocketClientPolicy

from stvla_client.rotation import euler_to_axangle


class SimplerPolicy:
    """SimplerEnv's policy interface over a websocket policy server."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: Optional[int] = 8000,
        action_scale: float = 1.0,
        replan_steps: int = 1,
        send_depth: Optional[bool] = None,
    ) -> None:
        if replan_steps < 1:
            raise ValueError("replan_steps must be at least 1")
        self.client = WebsocketClientPolicy(host=host, port=port)
        self.action_scale = action_scale
        self.replan_steps = replan_steps
        if send_depth is None:
            send_depth = bool(self.server_metadata.get("uses_depth", False))
        self.send_depth = send_depth
        self.task_description: Optional[str] = None
        self._queue: list = []
        self._new_episode = True

    @property
    def server_metadata(self) -> Dict:
        """The metadata frame the server sent on connect."""
        return self.client.get_server_metadata()

    def reset(self, task_description: str) -> None:
        """Starts a new episode."""
        self.task_description = task_description
        self._queue = []
        self._new_episode = True

    def step(
        self,
        image: np.ndarray,
        task_description: Optional[str] = None,
        depth: Optional[np.ndarray] = None,
        *args: Any,
        **kwargs: Any,
    ) -> Tuple[Dict[str, np.ndarray], Dict[str, np.ndarray]]:
        """One control step: ``image`` is the uint8 [H, W, 3] frame, ``depth`` float [H, W] (or
        [H, W, 1]) metres. Returns ``(raw_action, action)``. Further arguments that newer
        evaluators pass (``eef_pos=...``) are accepted and not used."""
        if task_description is not None and task_description != self.task_description:
            self.reset(task_description)
        if self.task_description is None:
            raise ValueError("call reset(task_description) before step, or pass task_description")
        image = np.asarray(image)
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f"image must be uint8 [H, W, 3], got {image.dtype} {image.shape}")
        if not self._queue:
            obs = {"observation/image": np.ascontiguousarray(image), "prompt": self.task_description}
            if self._new_episode:
                obs["reset"] = True
            if self.send_depth and depth is not None:
                depth = np.asarray(depth, dtype=np.float32)
                obs["observation/depth"] = depth[..., 0] if depth.ndim == 3 else depth
            reply = self.client.infer(obs)
            self._new_episode = False
            chunk = np.asarray(reply["actions"], dtype=np.float64).reshape(-1, 7)
            self._queue = list(chunk[: self.replan_steps])
        a = self._queue.pop(0)
        raw_action = {
            "world_vector": a[0:3].copy(),
            "rotation_delta": a[3:6].copy(),
            "open_gripper": a[6:7].copy(),
        }
        action = {
            "world_vector": raw_action["world_vector"] * self.action_scale,
            "rot_axangle": euler_to_axangle(*raw_action["rotation_delta"]) * self.action_scale,
            "gripper": np.array([2.0 * (raw_action["open_gripper"][0] > 0.5) - 1.0]),
            "terminate_episode": np.array([0.0]),
        }
        return raw_action, action

    def visualize_epoch(
        self, predicted_raw_actions: Sequence[Dict[str, np.ndarray]], images: List[np.ndarray], save_path: str
    ) -> None:
        """SimplerEnv's per-episode action plot: a strip of frames above one panel per action
        dimension over the episode, written as PNG to ``save_path``."""
        from stvla_client.plot import plot_actions  # noqa: PLC0415 (Pillow only when plotting)

        plot_actions(predicted_raw_actions, images, save_path)
