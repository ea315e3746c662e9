"""SimplerEnv's evaluation protocol for the four WidowX (Bridge) tasks, over any SimplerEnv policy.

This follows ``simpler_env/evaluation/maniskill2_evaluator.py`` (``run_maniskill2_eval_single_episode``),
the loop the papers' SimplerEnv numbers come from:

- an episode runs until the environment truncates it (its horizon: 60 steps, 120 for the eggplant)
  or the policy sets ``terminate_episode`` on the final subtask; it does **not** stop at the first
  ``done``;
- success is the **last** step's ``done``; the grasp (GCS) is ``is_src_obj_grasped`` at any step
  (``info["episode_stats"]`` when the env keeps it, else the per-step flags);
- the episode's frames are written as an MP4 (5 fps) and the policy's actions as a PNG
  (``policy.visualize_epoch``) at the evaluator's paths:
  ``LOGGING_DIR/CKPT/SCENE/CONTROL_MODE/ENV/rob_X_Y_rot_R_P_Y_rgb_overlay_OVERLAY/{success|failure}_obj_episode_N_<stats>.mp4``
  and ``.../actions/<same name>.png``, so SimplerEnv's own tools that read those names work;
- ``LOGGING_DIR/CKPT/results.json`` holds every episode (task, episode, success, grasped, steps,
  episode_stats, video) and per task GCS/SR; it is rewritten after each episode, and a rerun with
  the same ``LOGGING_DIR`` and ``CKPT`` skips the episodes it already holds.

The environment is anything with SimplerEnv's contract: ``reset(options=...) -> (obs, info)``,
``step(action) -> (obs, reward, done, truncated, info)``, ``get_language_instruction()`` and,
optionally, ``is_final_subtask()`` / ``advance_to_next_subtask()``; observations in ManiSkill2's
layout (``obs["image"]["3rd_view_camera"]["rgb"]``, and ``["depth"]`` in metres when the env
renders it).
"""

import json
import os
import warnings
from pathlib import Path
from typing import Any, Callable, Dict, Iterable, List, Optional, Sequence

import numpy as np

CAMERA = "3rd_view_camera"
CONTROL_MODE = "arm_pd_ee_target_delta_pose_align2_gripper_pd_joint_pos"

# SimplerEnv's task names -> (env id, scene, robot init "x_y", rgb overlay), as its
# scripts/bridge.sh evaluates them (robot init quaternion [0, 0, 0, 1]: rot 0.000 -0.000 3.142).
TASKS: Dict[str, tuple] = {
    "widowx_spoon_on_towel": ("PutSpoonOnTableClothInScene-v0", "bridge_table_1_v1", "0.147_0.028", "bridge_real_eval_1"),
    "widowx_carrot_on_plate": ("PutCarrotOnPlateInScene-v0", "bridge_table_1_v1", "0.147_0.028", "bridge_real_eval_1"),
    "widowx_stack_cube": ("StackGreenCubeOnYellowCubeBakedTexInScene-v0", "bridge_table_1_v1", "0.147_0.028", "bridge_real_eval_1"),
    "widowx_put_eggplant_in_basket": ("PutEggplantInBasketScene-v0", "bridge_table_1_v2", "0.127_0.06", "bridge_sink"),
}


def parse_tasks(text: str) -> List[str]:
    """``all`` or a comma-separated list of SimplerEnv task names."""
    if text == "all":
        return list(TASKS)
    tasks = [t.strip() for t in text.split(",") if t.strip()]
    for t in tasks:
        if t not in TASKS:
            raise ValueError(f"--task: unknown task {t!r}: expected all or one of {', '.join(TASKS)}")
    if not tasks:
        raise ValueError("--task: expected all or at least one task name")
    return tasks


def parse_episodes(text: str) -> List[int]:
    """``N`` (episodes 0..N), ``A..B`` (A included, B not) or a comma-separated list."""
    try:
        if ".." in text:
            a, b = text.split("..", 1)
            eps = list(range(int(a), int(b)))
        elif "," in text:
            eps = [int(t) for t in text.split(",")]
        else:
            eps = list(range(int(text)))
    except ValueError:
        raise ValueError(f"--episodes: expected N, A..B or a list like 0,3,5, got {text!r}") from None
    if not eps or min(eps) < 0 or len(set(eps)) != len(eps):
        raise ValueError(f"--episodes: expected distinct non-negative episode ids, got {text!r}")
    return eps


def image_from_obs(env: Any, obs: Dict, camera: str = CAMERA) -> np.ndarray:
    """The camera's uint8 [H, W, 3] frame (``get_image_from_maniskill2_obs_dict`` for WidowX)."""
    return np.asarray(obs["image"][camera]["rgb"])


def depth_from_obs(obs: Dict, camera: str = CAMERA) -> Optional[np.ndarray]:
    """The camera's depth as float32 [H, W] metres, or ``None`` when the env does not render it."""
    d = obs.get("image", {}).get(camera, {}).get("depth")
    if d is None:
        return None
    d = np.asarray(d, dtype=np.float32)
    return d[..., 0] if d.ndim == 3 else d


def write_video(path: Path, images: Sequence[np.ndarray], fps: int = 5) -> Path:
    """Writes the frames as an MP4 (mediapy, SimplerEnv's writer, else imageio with ffmpeg); with
    neither installed, as a GIF beside it (Pillow), with a warning. Returns the written path."""
    path.parent.mkdir(parents=True, exist_ok=True)
    frames = [np.asarray(im, dtype=np.uint8) for im in images]
    try:
        import mediapy  # noqa: PLC0415

        mediapy.write_video(str(path), frames, fps=fps)
        return path
    except ImportError:
        pass
    try:
        import imageio.v2 as imageio  # noqa: PLC0415

        imageio.mimwrite(str(path), frames, fps=fps, macro_block_size=1)
        return path
    except (ImportError, ValueError, RuntimeError) as e:  # no imageio, or no ffmpeg backend
        from PIL import Image  # noqa: PLC0415

        gif = path.with_suffix(".gif")
        warnings.warn(f"cannot write MP4 {path} ({e}); writing {gif} (pip install mediapy or imageio[ffmpeg])")
        pil = [Image.fromarray(f) for f in frames]
        pil[0].save(gif, save_all=True, append_images=pil[1:], duration=int(1000 / fps), loop=0)
        return gif


def video_name(success: bool, episode: int, episode_stats: Dict) -> str:
    """The evaluator's file name: ``{success|failure}_obj_episode_N`` then ``_{key}_{value}`` per stat."""
    name = f"{'success' if success else 'failure'}_obj_episode_{episode}"
    for k, v in episode_stats.items():
        name += f"_{k}_{v}"
    return name + ".mp4"


def episode_dir(logging_dir: Path, ckpt_name: str, task: str) -> Path:
    """``LOGGING_DIR/CKPT/SCENE/CONTROL_MODE/ENV/rob_..._rgb_overlay_...`` for the task."""
    env_id, scene, robot_xy, overlay = TASKS[task]
    rob = f"rob_{robot_xy}_rot_0.000_-0.000_3.142_rgb_overlay_{overlay}"
    return logging_dir / ckpt_name / scene / CONTROL_MODE / env_id / rob


def run_episode(
    env: Any,
    policy: Any,
    episode: int,
    get_image: Callable[[Any, Dict], np.ndarray] = image_from_obs,
    max_steps: Optional[int] = None,
) -> Dict[str, Any]:
    """One episode by SimplerEnv's rules; returns success, grasped, steps, episode_stats, the
    frames and the policy's raw actions."""
    obs, _ = env.reset(options={"obj_init_options": {"episode_id": episode}})
    is_final = env.is_final_subtask() if hasattr(env, "is_final_subtask") else True
    instruction = env.get_language_instruction()
    policy.reset(instruction)
    image = get_image(env, obs)
    images, raw_actions = [image], []
    terminated = truncated = done = False
    grasped, info, steps = False, {}, 0
    while not (terminated or truncated):
        raw, action = policy.step(image, instruction, depth=depth_from_obs(obs))
        raw_actions.append(raw)
        terminated = bool(action["terminate_episode"][0] > 0)
        if terminated and not is_final:
            terminated = False
            env.advance_to_next_subtask()
        obs, _, done, truncated, info = env.step(
            np.concatenate([action["world_vector"], action["rot_axangle"], action["gripper"]])
        )
        grasped |= bool(info.get("is_src_obj_grasped", False))
        new_instruction = env.get_language_instruction()
        if new_instruction != instruction:
            instruction = new_instruction
        if hasattr(env, "is_final_subtask"):
            is_final = env.is_final_subtask()
        image = get_image(env, obs)
        images.append(image)
        steps += 1
        if max_steps is not None and steps >= max_steps:
            break
    stats = dict(info.get("episode_stats", {}))
    grasped |= bool(stats.get("is_src_obj_grasped", False))
    return {
        "success": bool(done),
        "grasped": grasped,
        "steps": steps,
        "episode_stats": {k: _plain(v) for k, v in stats.items()},
        "images": images,
        "raw_actions": raw_actions,
    }


def _plain(v: Any) -> Any:
    return v.item() if isinstance(v, np.generic) else v


def _write_json(path: Path, value: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(value, indent=1))
    os.replace(tmp, path)


def summarize(records: Iterable[Dict]) -> Dict[str, Dict[str, float]]:
    """GCS and SR per task (and ``overall``) over the episode records."""
    by_task: Dict[str, List[Dict]] = {}
    for r in records:
        by_task.setdefault(r["task"], []).append(r)
    out = {}
    every = [r for rs in by_task.values() for r in rs]
    for name, rs in list(by_task.items()) + [("overall", every)]:
        if rs:
            out[name] = {
                "episodes": len(rs),
                "gcs": float(np.mean([r["grasped"] for r in rs])),
                "sr": float(np.mean([r["success"] for r in rs])),
            }
    return out


def evaluate(
    make_env: Callable[[str], Any],
    policy: Any,
    tasks: Sequence[str],
    episodes: Sequence[int],
    logging_dir: Path,
    ckpt_name: str = "stvla",
    get_image: Callable[[Any, Dict], np.ndarray] = image_from_obs,
    max_steps: Optional[int] = None,
    log: Callable[[str], None] = print,
) -> Dict[str, Any]:
    """Every (task, episode) by SimplerEnv's protocol, videos and action plots at the evaluator's
    paths, ``LOGGING_DIR/CKPT/results.json`` rewritten after each episode (episodes already in it
    are skipped). Returns the results."""
    results_path = Path(logging_dir) / ckpt_name / "results.json"
    done_before: Dict[tuple, Dict] = {}
    if results_path.exists():
        try:
            old = json.loads(results_path.read_text())
            done_before = {(r["task"], r["episode"]): r for r in old["episodes"]}
        except (ValueError, KeyError, TypeError) as e:
            raise ValueError(f"{results_path}: not a results file of this evaluator ({e}); move it away") from None
    records = list(done_before.values())
    for task in tasks:
        todo = [ep for ep in episodes if (task, ep) not in done_before]
        if not todo:
            continue
        env = make_env(task)
        for ep in todo:
            r = run_episode(env, policy, ep, get_image=get_image, max_steps=max_steps)
            folder = episode_dir(Path(logging_dir), ckpt_name, task)
            video = write_video(folder / video_name(r["success"], ep, r["episode_stats"]), r["images"])
            if hasattr(policy, "visualize_epoch"):
                actions_png = folder / "actions" / video.with_suffix(".png").name
                policy.visualize_epoch(r["raw_actions"], r["images"], save_path=str(actions_png))
            record = {k: r[k] for k in ("success", "grasped", "steps", "episode_stats")}
            record.update(task=task, episode=ep, video=str(video))
            records.append(record)
            _write_json(results_path, {"episodes": records, "summary": summarize(records)})
            log(f"{task} episode {ep}: grasped={r['grasped']} success={r['success']} steps={r['steps']}")
    results = {"episodes": records, "summary": summarize(records)}
    _write_json(results_path, results)
    for name, s in results["summary"].items():
        log(f"{name}: GCS={s['gcs']:.3f} SR={s['sr']:.3f} over {s['episodes']} episodes")
    return results
