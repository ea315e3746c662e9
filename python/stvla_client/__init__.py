"""SimplerEnv policy adapter for spatial-traces policy servers (openpi websocket protocol)."""

from stvla_client.rotation import euler_to_axangle
from stvla_client.simpler import SimplerPolicy

__all__ = ["SimplerPolicy", "euler_to_axangle"]
