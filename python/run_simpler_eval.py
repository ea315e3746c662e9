"""Runs SimplerEnv's WidowX evaluation with a spatial-traces (or any openpi) policy server, by the
protocol of SimplerEnv's own evaluator (``stvla_client.evaluator``): every episode runs to the
task's horizon (or the policy's terminate flag), success is the last step's ``done``, the grasp is
``is_src_obj_grasped`` at any step; MP4 videos and action plots at the evaluator's paths and
``LOGGING_DIR/CKPT/results.json`` (a rerun skips the episodes already there).

Needs SimplerEnv installed (``pip install -e SimplerEnv`` with its ManiSkill2_real2sim) and a server:
    stvla serve --checkpoint DIR --port 8000
    python python/run_simpler_eval.py --task all --episodes 24 --port 8000 --logging-dir results
Depth is sent when the server says its policy uses it (``uses_depth`` in its metadata).
"""

import argparse
import sys
from pathlib import Path

from stvla_client import SimplerPolicy
from stvla_client.evaluator import evaluate, parse_episodes, parse_tasks


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", default="widowx_carrot_on_plate", help="a SimplerEnv task name, a comma list, or all")
    ap.add_argument("--episodes", default="24", help="N (0..N), A..B or a list 0,3,5 (default 24)")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=8000)
    ap.add_argument("--logging-dir", type=Path, default=Path("results"))
    ap.add_argument("--ckpt-name", default="stvla", help="the folder under --logging-dir (SimplerEnv: the checkpoint's name)")
    ap.add_argument("--max-steps", type=int, default=None, help="stop earlier than the task's horizon (debugging only)")
    args = ap.parse_args()
    try:
        tasks = parse_tasks(args.task)
        episodes = parse_episodes(args.episodes)
    except ValueError as e:
        print(f"run_simpler_eval: {e}", file=sys.stderr)
        return 2

    import simpler_env  # noqa: PLC0415 (only users with SimplerEnv have it)
    from simpler_env.utils.env.observation_utils import get_image_from_maniskill2_obs_dict  # noqa: PLC0415

    policy = SimplerPolicy(host=args.host, port=args.port)
    evaluate(
        simpler_env.make,
        policy,
        tasks,
        episodes,
        args.logging_dir,
        ckpt_name=args.ckpt_name,
        get_image=get_image_from_maniskill2_obs_dict,
        max_steps=args.max_steps,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
