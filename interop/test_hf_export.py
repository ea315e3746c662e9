"""An export and its LoRA adapters load in transformers and peft and give our logits.

A tiny PaliGemma2-layout base (`stvla model init`, the architecture transformers ships, so no
remote code is needed) is fine-tuned with LoRA by `stvla train` on one recorded episode and
exported merged (`stvla train export`). Then, on the same image and prompt:

- `PaliGemmaForConditionalGeneration.from_pretrained(export)` gives `stvla model forward`'s logits;
- `PeftModel.from_pretrained(base, adapters)` gives the export's logits (the adapter files carry
  peft's names, scale and config), and they differ from the base's (the adapters matter).

Run with the transformers a user installs (CI: the pinned 4.47.1 and the current release). The
binary is `$STVLA_BIN`, else the newest of target/{release,debug}/stvla.
"""

import json
import os
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file, save_file

REPO = Path(__file__).resolve().parents[1]
# Logits are O(10) (the final soft-cap is 30); f32 with different summation orders.
ATOL = 2e-3


def stvla_bin() -> Path:
    if "STVLA_BIN" in os.environ:
        b = Path(os.environ["STVLA_BIN"]).resolve()
        if not b.is_file():
            pytest.fail(f"STVLA_BIN={os.environ['STVLA_BIN']}: no such file")
        return b
    target = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    found = [p for p in (target / "release/stvla", target / "debug/stvla") if p.exists()]
    if not found:
        pytest.fail(f"no stvla binary under {target} (cargo build -p stvla, or set STVLA_BIN)")
    return max(found, key=lambda p: p.stat().st_mtime)


def cli(*args, cwd: Path) -> None:
    r = subprocess.run([str(stvla_bin()), "-q", *map(str, args)], cwd=cwd,
                       capture_output=True, text=True)
    assert r.returncode == 0, f"stvla {' '.join(map(str, args))}:\n{r.stderr}"


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    """base/ (PaliGemma2 layout), run/final/ (LoRA adapters), export/ (merged), inputs."""
    d = tmp_path_factory.mktemp("hf_export")
    cli("model", "init", "--preset", "tiny", "--out", "tiny", cwd=d)
    cfg = json.loads((d / "tiny/config.json").read_text())
    cfg["model_type"] = "paligemma"
    (d / "paligemma.json").write_text(json.dumps(cfg))
    cli("model", "init", "--preset", "paligemma.json", "--seed", "1", "--out", "base", cwd=d)
    cli("sim", "record", "--expert", "reactive", "--tasks", "eggplant", "--episodes", "0..1",
        "--width", "64", "--height", "48", "--out", "store", cwd=d)
    cli("train", "--base", "base", "--data", "store", "--traces", "none", "--val-episodes", "0",
        "--epochs", "1", "--batch-size", "4", "--lr", "2e-2", "--lora-rank", "4", "--seed", "0",
        "--no-progress", "--out", "run", cwd=d)
    cli("train", "export", "run", "--out", "export", cwd=d)

    v = cfg["vision_config"]
    n, s = (v["image_size"] // v["patch_size"]) ** 2, v["image_size"]
    rng = np.random.default_rng(0)
    ids = [cfg["image_token_index"]] * n + [2] + rng.integers(3, 250, 9).tolist() + [108]
    save_file({"pixel_values": rng.random((1, 3, s, s), dtype=np.float32),
               "input_ids": np.array([ids], dtype=np.int64)}, str(d / "inputs.safetensors"))
    return d


def ours(work: Path, ckpt: str) -> np.ndarray:
    out = work / f"ours_{ckpt}.safetensors"
    cli("model", "forward", ckpt, "--inputs", "inputs.safetensors", "--out", out, cwd=work)
    return load_file(str(out))["logits"]


def hf_logits(model, work: Path) -> np.ndarray:
    x = load_file(str(work / "inputs.safetensors"))
    ids = torch.from_numpy(x["input_ids"])
    # Our pixel_values are in [0, 1]; PaliGemma's processor hands the model (x - 0.5) / 0.5.
    px = (torch.from_numpy(x["pixel_values"]) - 0.5) / 0.5
    with torch.no_grad():
        # The whole prompt is the prefix (bidirectional attention), as SpatialVLA and PaliGemma
        # prompt at inference: token type 0 marks prefix tokens for transformers >= 4.50 and
        # is ignored at inference by 4.47, which treats every prefill token as prefix.
        return model(input_ids=ids, pixel_values=px, token_type_ids=torch.zeros_like(ids),
                     attention_mask=torch.ones_like(ids)).logits.numpy()


def load_paligemma(path: Path):
    from transformers import PaliGemmaForConditionalGeneration

    return PaliGemmaForConditionalGeneration.from_pretrained(
        path, attn_implementation="eager", torch_dtype=torch.float32).eval()


def peft_v5_workaround() -> dict:
    """transformers >= 5 renames PaliGemma's modules (`multi_modal_projector` ->
    `model.multi_modal_projector`, ...); peft 0.22 renames the adapter keys to match, but undoes
    the projector's renaming (its check "the new key is a suffix of the old one" is fooled by the
    `base_model.model.` prefix), so that adapter would be dropped. Naming the renaming fixes it.
    SpatialVLA's remote code keeps the old names in every version: its adapters need nothing."""
    import transformers

    if int(transformers.__version__.split(".")[0]) < 5:
        return {}
    return {"key_mapping": {"^multi_modal_projector": "model.multi_modal_projector"}}


def max_diff(a: np.ndarray, b: np.ndarray) -> float:
    assert a.shape == b.shape, (a.shape, b.shape)
    assert np.isfinite(a).all() and np.isfinite(b).all(), "non-finite logits"
    return float(np.abs(a - b).max())


def test_export_loads_in_transformers_with_our_logits(work):
    ref = ours(work, "export")
    got = hf_logits(load_paligemma(work / "export"), work)
    assert max_diff(got, ref) < ATOL


def test_adapters_load_in_peft_and_equal_the_merged_export(work):
    from peft import PeftModel

    merged = hf_logits(load_paligemma(work / "export"), work)
    base = hf_logits(load_paligemma(work / "base"), work)
    # The adapters must change the model, or the equality below would prove nothing.
    assert max_diff(base, merged) > 50 * ATOL
    with warnings.catch_warnings():
        # A key peft drops (a missing or unexpected adapter weight, a config key it lacks) fails.
        warnings.filterwarnings("error", message=".*(adapter keys|Unexpected keyword).*")
        lora = PeftModel.from_pretrained(load_paligemma(work / "base"), work / "run/final",
                                         **peft_v5_workaround()).eval()
    got = hf_logits(lora, work)
    assert max_diff(got, merged) < ATOL
    assert max_diff(ours(work, "base"), base) < ATOL
