"""Drives ``run_simpler_eval.py`` against a running ``stvla serve --policy replay`` with a fake
``simpler_env`` that follows SimplerEnv's reset/step/info contract, and checks SimplerEnv's
protocol: episodes run to the horizon (60 steps; 120 for the eggplant) even after ``done``,
success is the last step's ``done``, the grasp is ``is_src_obj_grasped`` at any step, videos
and action plots at the evaluator's paths, ``results.json``, and a rerun skips finished episodes.

Usage: python drive_evaluator.py HOST PORT STEPS (STEPS: the replayed actions' count).
The server replays actions whose x component is the step index, then zero. Prints ``ok``.
"""

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

FAKE_SIMPLER_ENV = '''
from collections import OrderedDict
import numpy as np

REPLAYED = int(__import__("os").environ["FAKE_REPLAYED_STEPS"])


class FakeEnv:
    def __init__(self, task):
        self.task = task
        self.horizon = 120 if "eggplant" in task else 60

    def _obs(self):
        rgb = np.full((480, 640, 3), (self.t * 3) % 256, dtype=np.uint8)
        depth = np.full((480, 640, 1), 0.8, dtype=np.float32)
        return {"image": {"3rd_view_camera": {"rgb": rgb, "depth": depth}}, "agent": {}}

    def reset(self, seed=None, options=None):
        self.episode = options["obj_init_options"]["episode_id"]
        self.t = 0
        self.stats = OrderedDict(moved_correct_obj=False, moved_wrong_obj=False,
                                 is_src_obj_grasped=False, consecutive_grasp=False, src_on_target=False)
        return self._obs(), {}

    def get_language_instruction(self):
        return "put carrot on plate"

    def is_final_subtask(self):
        return True

    def step(self, action):
        action = np.asarray(action)
        assert action.shape == (7,), action.shape
        # The replayed x is the step index; past the list the server holds still (x = 0).
        assert action[0] == (self.t if self.t < REPLAYED else 0), (self.t, action)
        assert self.t < self.horizon, "stepped past truncation"
        self.t += 1
        # Episode 0: grasped at steps 5-8 and on the target at steps 10-20 only (stopping at the
        # first done would call it a success); episode 1: on the target from step 50 to the end.
        grasped = self.episode == 0 and 5 <= self.t < 9
        done = 10 <= self.t <= 20 if self.episode == 0 else self.t >= 50
        self.stats["is_src_obj_grasped"] |= grasped
        self.stats["src_on_target"] = done
        info = {"elapsed_steps": self.t, "is_src_obj_grasped": grasped, "src_on_target": done,
                "success": done, "episode_stats": OrderedDict(self.stats)}
        return self._obs(), float(done), done, self.t >= self.horizon, info


def make(task):
    return FakeEnv(task)
'''

OBSERVATION_UTILS = '''
def get_image_from_maniskill2_obs_dict(env, obs, camera_name=None):
    return obs["image"][camera_name or "3rd_view_camera"]["rgb"]
'''


def main() -> None:
    host, port, steps = sys.argv[1], sys.argv[2], int(sys.argv[3])
    script = Path(__file__).resolve().parents[1] / "run_simpler_eval.py"
    with tempfile.TemporaryDirectory() as tmp:
        fake = Path(tmp) / "fake"
        (fake / "simpler_env/utils/env").mkdir(parents=True)
        (fake / "simpler_env/__init__.py").write_text(FAKE_SIMPLER_ENV)
        (fake / "simpler_env/utils/__init__.py").write_text("")
        (fake / "simpler_env/utils/env/__init__.py").write_text("")
        (fake / "simpler_env/utils/env/observation_utils.py").write_text(OBSERVATION_UTILS)
        logs = Path(tmp) / "results"
        env = dict(os.environ, FAKE_REPLAYED_STEPS=str(steps),
                   PYTHONPATH=os.pathsep.join([str(fake), os.environ.get("PYTHONPATH", "")]))
        cmd = [sys.executable, str(script), "--task", "widowx_carrot_on_plate,widowx_put_eggplant_in_basket",
               "--episodes", "2", "--host", host, "--port", port, "--logging-dir", str(logs), "--ckpt-name", "replay"]
        first = subprocess.run(cmd, capture_output=True, text=True, env=env)
        assert first.returncode == 0, first.stdout + first.stderr

        results = json.loads((logs / "replay/results.json").read_text())
        eps = {(r["task"], r["episode"]): r for r in results["episodes"]}
        assert len(eps) == 4, eps
        for task, horizon in [("widowx_carrot_on_plate", 60), ("widowx_put_eggplant_in_basket", 120)]:
            e0, e1 = eps[(task, 0)], eps[(task, 1)]
            assert e0["steps"] == e1["steps"] == horizon, (e0, e1)
            assert (e0["success"], e0["grasped"]) == (False, True), e0
            assert (e1["success"], e1["grasped"]) == (True, False), e1
            assert e0["episode_stats"]["is_src_obj_grasped"] is True, e0
        s = results["summary"]
        assert s["overall"] == {"episodes": 4, "gcs": 0.5, "sr": 0.5}, s

        try:
            import imageio_ffmpeg  # noqa: F401
            mp4 = True
        except ImportError:
            mp4 = False
        required = os.environ.get("STVLA_REQUIRE_PYTHON") == "1"
        assert mp4 or not required, "STVLA_REQUIRE_PYTHON=1 but imageio-ffmpeg (MP4 videos) is missing"
        folder = (logs / "replay/bridge_table_1_v1/arm_pd_ee_target_delta_pose_align2_gripper_pd_joint_pos"
                  / "PutCarrotOnPlateInScene-v0/rob_0.147_0.028_rot_0.000_-0.000_3.142_rgb_overlay_bridge_real_eval_1")
        name = ("failure_obj_episode_0_moved_correct_obj_False_moved_wrong_obj_False_is_src_obj_grasped_True"
                "_consecutive_grasp_False_src_on_target_False")
        video = folder / (name + (".mp4" if mp4 else ".gif"))
        assert video.is_file() and video.stat().st_size > 1000, sorted(p.name for p in folder.iterdir())
        assert eps[("widowx_carrot_on_plate", 0)]["video"] == str(video)
        assert (folder / "actions" / (name + ".png")).is_file()
        sink = logs / "replay/bridge_table_1_v2/arm_pd_ee_target_delta_pose_align2_gripper_pd_joint_pos"
        assert (sink / "PutEggplantInBasketScene-v0/rob_0.127_0.06_rot_0.000_-0.000_3.142_rgb_overlay_bridge_sink").is_dir()

        # A rerun finds every episode done and runs none.
        again = subprocess.run(cmd, capture_output=True, text=True, env=env)
        assert again.returncode == 0, again.stdout + again.stderr
        assert "episode 0:" not in again.stdout and "overall: GCS=0.500 SR=0.500" in again.stdout, again.stdout
        # Bad arguments: a clear message, exit 2.
        bad = subprocess.run(cmd[:3] + ["widowx_laundry"], capture_output=True, text=True, env=env)
        assert bad.returncode == 2 and "unknown task 'widowx_laundry'" in bad.stderr, bad.stderr
    print("ok")


if __name__ == "__main__":
    main()
