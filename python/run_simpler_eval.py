"""Runs SimplerEnv's WidowX evaluation loop with a spatial-traces policy server.

Needs SimplerEnv installed (``pip install -e SimplerEnv`` with its ManiSkill2_real2sim) and a server:
    stvla serve ... --port 8000
    python python/run_simpler_eval.py --task widowx_carrot_on_plate --episodes 24 --port 8000
Prints per episode whether the source object was grasped and whether the task succeeded, then GCS/SR.
"""

import argparse

import numpy as np

from stvla_client import SimplerPolicy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", default="widowx_carrot_on_plate")
    ap.add_argument("--episodes", type=int, default=24)
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=8000)
    ap.add_argument("--max-steps", type=int, default=None, help="default: the task's own horizon")
    args = ap.parse_args()

    import simpler_env  # noqa: PLC0415 (only users with SimplerEnv have it)
    from simpler_env.utils.env.observation_utils import get_image_from_maniskill2_obs_dict  # noqa: PLC0415

    env = simpler_env.make(args.task)
    policy = SimplerPolicy(host=args.host, port=args.port)
    grasped, success = [], []
    for ep in range(args.episodes):
        obs, _ = env.reset(options={"obj_init_options": {"episode_id": ep}})
        instruction = env.get_language_instruction()
        policy.reset(instruction)
        ever_grasped, done, truncated, info = False, False, False, {}
        steps = 0
        while not (done or truncated):
            image = get_image_from_maniskill2_obs_dict(env, obs)
            _, action = policy.step(image, instruction)
            obs, _, done, truncated, info = env.step(
                np.concatenate([action["world_vector"], action["rot_axangle"], action["gripper"]])
            )
            ever_grasped |= bool(info.get("is_src_obj_grasped", False))
            steps += 1
            if args.max_steps is not None and steps >= args.max_steps:
                break
        grasped.append(ever_grasped)
        success.append(bool(info.get("success", False)))
        print(f"episode {ep}: grasped={ever_grasped} success={success[-1]} steps={steps}")
    print(f"{args.task}: GCS={np.mean(grasped):.3f} SR={np.mean(success):.3f} over {args.episodes} episodes")


if __name__ == "__main__":
    main()
