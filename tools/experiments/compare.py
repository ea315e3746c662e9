"""Rates with Wilson 95 % intervals for `stvla eval` folders, and paired tests between them.

Usage: python3 tools/experiments/compare.py EVAL_DIR [EVAL_DIR ...]
For each folder: GCS and SR per task and over all episodes with Wilson 95 % intervals. For each
folder after the first, against the first on the episodes both hold (same task and id): the
episodes gained and lost on GCS and on SR and McNemar's exact two-sided p-value over the
discordant ones. Reads `eval_info.json` (or, for an unfinished run, its finished episodes);
standard library only.
"""

import json
import math
import sys
from pathlib import Path


def wilson(k: int, n: int, z: float = 1.959964) -> tuple:
    """The Wilson score interval of k successes in n trials, as fractions."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def mcnemar_exact(gained: int, lost: int) -> float:
    """Two-sided exact McNemar p-value: the binomial(gained + lost, 1/2) tail, doubled."""
    n = gained + lost
    if n == 0:
        return 1.0
    k = min(gained, lost)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2**n
    return min(1.0, 2 * tail)


def episodes(folder: Path) -> dict:
    """The folder's episodes by (task, id): `eval_info.json`, or for a run that has not finished,
    the `result.json` of each finished episode (said on stderr)."""
    info = folder / "eval_info.json"
    if info.is_file():
        eps = json.loads(info.read_text())["episodes"]
    else:
        eps = [json.loads(p.read_text()) for p in sorted(folder.glob("episodes/*/result.json"))]
        if not eps:
            sys.exit(f"{folder}: no eval_info.json and no finished episode: not an `stvla eval` folder")
        print(f"{folder}: not finished, {len(eps)} episodes so far", file=sys.stderr)
    return {(e["task"], e["episode_id"]): e for e in eps}


def rate(eps, key: str) -> str:
    k, n = sum(e[key] for e in eps), len(eps)
    lo, hi = wilson(k, n)
    return f"{100 * k / max(n, 1):5.1f} % [{100 * lo:4.1f}, {100 * hi:4.1f}] ({k}/{n})"


def main() -> None:
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    runs = [(Path(a), episodes(Path(a))) for a in sys.argv[1:]]
    for folder, eps in runs:
        print(f"== {folder}")
        tasks = sorted({t for t, _ in eps})
        for t in tasks + ["all"]:
            sel = [e for (tt, _), e in eps.items() if t in ("all", tt)]
            print(f"  {t:>9}: GCS {rate(sel, 'gcs')}  SR {rate(sel, 'sr')}")
    base_name, base = runs[0]
    for folder, eps in runs[1:]:
        common = sorted(set(base) & set(eps))
        print(f"== {folder} against {base_name} on {len(common)} paired episodes")
        for key in ("gcs", "sr"):
            gained = sum(1 for k in common if eps[k][key] and not base[k][key])
            lost = sum(1 for k in common if base[k][key] and not eps[k][key])
            print(f"  {key.upper()}: gained {gained}, lost {lost}, McNemar exact p = {mcnemar_exact(gained, lost):.3g}")


if __name__ == "__main__":
    main()
