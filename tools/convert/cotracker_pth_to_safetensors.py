"""Convert an upstream CoTracker3 checkpoint (`scaled_offline.pth`) to safetensors.

Usage: python3 tools/convert/cotracker_pth_to_safetensors.py IN.pth OUT.safetensors
(`stvla model convert-cotracker IN.pth OUT.safetensors` runs this same script.)

The names are kept as in the upstream `state_dict` (a `{"model": ...}` wrapper and `module.`
prefixes are removed, as upstream's `build_cotracker` does); every tensor is stored as float32.
Needs `torch` and `safetensors` from PyPI.
"""

import sys

import torch
from safetensors.torch import save_file


def main() -> None:
    if len(sys.argv) != 3:
        sys.exit("usage: cotracker_pth_to_safetensors.py IN.pth OUT.safetensors")
    src, dst = sys.argv[1], sys.argv[2]
    sd = torch.load(src, map_location="cpu", weights_only=True)
    if isinstance(sd, dict) and isinstance(sd.get("model"), dict):
        sd = sd["model"]
    if not isinstance(sd, dict):
        sys.exit(f"{src}: expected a state_dict (a dict of tensors), got {type(sd).__name__}")
    out = {}
    for k, v in sd.items():
        if not torch.is_tensor(v):
            continue
        if k.startswith("module."):
            k = k[len("module."):]
        out[k] = v.detach().to(torch.float32).contiguous()
    if not out:
        sys.exit(f"{src}: no tensors in the state_dict")
    save_file(out, dst, metadata={"format": "pt"})
    print(f"{len(out)} tensors, {sum(v.numel() for v in out.values())} values -> {dst}")


if __name__ == "__main__":
    main()
