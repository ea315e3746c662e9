"""Drives ``stvla serve --checkpoint DIR`` (an ST-VLA policy) with the real openpi-client and with
the SimplerEnv adapter, for whole episodes of fake 640x480 frames with depth.

Usage: python drive_stvla.py HOST PORT STEPS
Checks the metadata frame; one episode of STEPS frames (a square moving over a plain table, so
Spatial Traces appear after the warm-up) through WebsocketClientPolicy; the same episode again
after ``reset`` must give the same actions (per-episode state is reset, inference deterministic);
a request without depth is refused with an error naming ``observation/depth``; then one episode
through SimplerPolicy (which sends depth because the metadata says ``uses_depth``). Prints ``ok``.
"""

import sys

import numpy as np
from openpi_client.websocket_client_policy import WebsocketClientPolicy

from stvla_client import SimplerPolicy

PROMPT = "put carrot on plate"


def frame(i: int):
    image = np.full((480, 640, 3), 90, dtype=np.uint8)
    depth = np.full((480, 640), 1.0, dtype=np.float32)
    x, y = 200 + 6 * i, 180 + 3 * i
    image[y : y + 60, x : x + 60] = (230, 120, 40)
    image[y + 20 : y + 40, x + 20 : x + 40] = (20, 20, 200)
    depth[y : y + 60, x : x + 60] = 0.6
    return image, depth


def episode(client: WebsocketClientPolicy, steps: int) -> np.ndarray:
    out = []
    for i in range(steps):
        image, depth = frame(i)
        obs = {"observation/image": image, "observation/depth": depth, "prompt": PROMPT}
        if i == 0:
            obs["reset"] = True
        reply = client.infer(obs)
        a = reply["actions"]
        assert a.dtype == np.float32 and a.shape == (1, 7), (a.dtype, a.shape)
        assert np.all(np.isfinite(a)), a
        assert "infer_ms" in reply["server_timing"], reply
        out.append(a[0])
    return np.stack(out)


def main() -> None:
    host, port, steps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    client = WebsocketClientPolicy(host=host, port=port)
    meta = client.get_server_metadata()
    assert meta["action_dim"] == 7 and meta["uses_depth"], meta
    assert str(meta["policy"]).startswith("st-vla"), meta

    first = episode(client, steps)
    again = episode(client, steps)
    assert np.array_equal(first, again), np.abs(first - again).max()

    image, _ = frame(0)
    try:
        WebsocketClientPolicy(host=host, port=port).infer({"observation/image": image, "prompt": PROMPT})
    except Exception as e:  # openpi-client raises on the server's text error frame
        assert "observation/depth" in str(e), e
    else:
        raise AssertionError("a request without depth was accepted")

    # No send_depth: the adapter sends depth because the server's metadata says the policy uses it.
    policy = SimplerPolicy(host=host, port=port)
    assert policy.send_depth is True, policy.server_metadata
    policy.reset(PROMPT)
    for i in range(steps):
        image, depth = frame(i)
        raw, action = policy.step(image, PROMPT, depth=depth)
        assert np.allclose(raw["world_vector"], first[i, :3], atol=1e-6), (i, raw, first[i])
        assert action["gripper"][0] in (-1.0, 1.0), action
    print("ok")


if __name__ == "__main__":
    main()
