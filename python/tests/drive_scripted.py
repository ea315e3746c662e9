"""Drives ``stvla serve --policy scripted`` with the real openpi-client for a whole episode.

Usage: python drive_scripted.py HOST PORT STEPS
The scripted expert plans from ``observation/privileged`` (four poses ``[x, y, z, qw, qx, qy,
qz]``: robot base in the world, controller target in the base frame, settled source and settled
target in the world). This script stands in for the simulator with a kinematic arm: each returned
translation is added to the controller target. It checks that the expert closes the gripper on
the source, carries it, opens above the target and retreats, and prints ``ok``.
"""

import sys

import numpy as np
from openpi_client.websocket_client_policy import WebsocketClientPolicy

IDENTITY = [1.0, 0.0, 0.0, 0.0]


def main() -> None:
    host, port, steps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    client = WebsocketClientPolicy(host=host, port=port)
    assert client.get_server_metadata()["policy"] == "scripted"
    base = [0.0, 0.0, 0.0] + IDENTITY
    source = np.array([0.35, 0.05, 0.02])
    target = np.array([0.30, -0.08, 0.0])
    tcp = np.array([0.30, 0.0, 0.15])
    image = np.zeros((480, 640, 3), dtype=np.uint8)
    closed_at, opened_after_close = None, False
    for i in range(steps):
        privileged = np.array(
            base + list(tcp) + IDENTITY + list(source) + IDENTITY + list(target) + IDENTITY,
            dtype=np.float64,
        )
        obs = {"observation/image": image, "observation/privileged": privileged, "prompt": "put carrot on plate"}
        if i == 0:
            obs["reset"] = True
        a = client.infer(obs)["actions"]
        assert a.shape == (1, 7) and np.all(np.abs(a[0, :3]) <= 0.02 + 1e-6), a
        opened = a[0, 6]
        assert opened in (0.0, 1.0), a
        if opened == 0.0 and closed_at is None:
            closed_at = tcp.copy()
        if opened == 1.0 and closed_at is not None:
            opened_after_close = True
        tcp = tcp + a[0, :3]
    assert closed_at is not None and np.abs(closed_at - source).max() < 2e-3, closed_at
    assert opened_after_close
    assert np.abs(tcp[:2] - target[:2]).max() < 2e-3 and tcp[2] > target[2] + 0.1, tcp
    print("ok")


if __name__ == "__main__":
    main()
