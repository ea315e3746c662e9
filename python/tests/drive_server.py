"""Drives a running policy server with the real openpi-client and with the SimplerEnv adapter.

Usage: python drive_server.py HOST PORT STEPS
Checks the metadata frame, a whole episode of fake 640x480 frames through WebsocketClientPolicy,
then one through SimplerPolicy (post-processed action keys and shapes), and prints `ok`.
The server is expected to replay actions whose x component is the step index.
"""

import sys

import numpy as np
from openpi_client.websocket_client_policy import WebsocketClientPolicy

from stvla_client import SimplerPolicy, euler_to_axangle


def main() -> None:
    host, port, steps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    rng = np.random.default_rng(0)

    client = WebsocketClientPolicy(host=host, port=port)
    meta = client.get_server_metadata()
    assert meta["action_dim"] == 7, meta
    for i in range(steps):
        frame = rng.integers(0, 256, size=(480, 640, 3), dtype=np.uint8)
        obs = {"observation/image": frame, "prompt": "put carrot on plate"}
        if i == 0:
            obs["reset"] = True
        out = client.infer(obs)
        actions = out["actions"]
        assert actions.dtype == np.float32 and actions.shape[1] == 7, actions
        assert actions[0, 0] == float(i), (i, actions)
        assert "infer_ms" in out["server_timing"], out

    policy = SimplerPolicy(host=host, port=port)
    assert policy.send_depth is False, "the replay policy does not use depth"
    policy.reset("put carrot on plate")
    for i in range(steps):
        frame = rng.integers(0, 256, size=(480, 640, 3), dtype=np.uint8)
        raw, action = policy.step(frame, "put carrot on plate")
        assert set(action) == {"world_vector", "rot_axangle", "gripper", "terminate_episode"}, action
        assert action["world_vector"].shape == (3,) and action["rot_axangle"].shape == (3,)
        assert action["gripper"].shape == (1,) and action["gripper"][0] in (-1.0, 1.0)
        assert raw["world_vector"][0] == float(i), (i, raw)
        expected = euler_to_axangle(*raw["rotation_delta"])
        assert np.allclose(action["rot_axangle"], expected)
    # A new episode restarts the server-side state.
    policy.reset("put carrot on plate")
    raw, _ = policy.step(rng.integers(0, 256, size=(480, 640, 3), dtype=np.uint8))
    assert raw["world_vector"][0] == 0.0, raw
    print("ok")


if __name__ == "__main__":
    main()
