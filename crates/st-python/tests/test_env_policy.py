"""`Env` and `Policy`: gymnasium's shapes, SimplerEnv's info keys, the scripted expert reaching
success, and the shipped ST-VLA checkpoint giving the CLI's actions step by step."""

import numpy as np
import pytest

import spatial_traces as st
from conftest import read_json, run_cli

INFO_KEYS = {"elapsed_steps", "is_src_obj_grasped", "consecutive_grasp", "moved_correct_obj",
             "moved_wrong_obj", "src_on_target", "success"}


def rollout(env, policy):
    """One episode as `stvla sim run` drives it: every action of each chunk, to the horizon."""
    obs, info = env.reset()
    policy.reset()
    actions, infos = [], [info]
    truncated = False
    while not truncated:
        out = policy.infer(obs)
        for raw in out["actions"]:
            a = st.env_action(raw)
            obs, reward, terminated, truncated, info = env.step(a)
            actions.append(a)
            infos.append(info)
            assert reward == float(info["success"]) and terminated == info["success"]
            if truncated:
                break
    return np.stack(actions), infos


def test_the_default_scene_is_the_bundled_real_one(assets):
    def first(**kw):
        obs, _ = st.Env("carrot", width=160, height=120, **kw).reset()
        return obs["observation/image"]

    default = first()
    np.testing.assert_array_equal(default, first(assets=assets))
    assert not np.array_equal(default, first(assets="primitive")), "primitive is asked for by name"


def test_env_episode_with_the_scripted_policy_succeeds():
    # No `assets`: the repository's bundled SimplerEnv scenes are the default.
    env = st.Env("carrot", episode=0, width=160, height=120)
    obs, info = env.reset()
    assert obs["observation/image"].shape == (120, 160, 3)
    assert obs["observation/image"].dtype == np.uint8
    assert obs["observation/depth"].shape == (120, 160)
    assert obs["prompt"] == env.get_language_instruction() == "put carrot on plate"
    assert INFO_KEYS <= set(info) and info["elapsed_steps"] == 0
    actions, infos = rollout(env, st.Policy.scripted())
    assert len(actions) == env.max_episode_steps == 60
    assert infos[-1]["success"], "the scripted expert solves carrot episode 0"
    assert any(i["is_src_obj_grasped"] for i in infos)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(7, np.float32))


def test_policy_matches_stvla_sim_run(tmp_path, assets, stvla, default_checkpoint):
    out = tmp_path / "cli"
    run_cli(stvla, "sim", "run", "--task", "spoon", "--episode", "1", "--policy",
            str(default_checkpoint), "--traces", "c", "--assets", str(assets), "--gif-width", "0",
            "--out", str(out))
    cli = read_json(out / "metrics.json")
    policy = st.Policy.load(default_checkpoint, traces="c", buffer=30)
    meta = policy.metadata
    assert meta["action_dim"] == 7 and meta["uses_depth"]
    env = st.Env("spoon", episode=1, assets=assets)
    actions, infos = rollout(env, policy)
    theirs = np.asarray([s["action"] for s in cli["steps"]], np.float32)
    assert actions.shape == theirs.shape
    np.testing.assert_array_equal(actions, theirs)
    assert infos[-1]["success"] == cli["sr"]


def test_infer_is_openpi_shaped(default_checkpoint):
    policy = st.Policy.load(default_checkpoint, traces="none")
    rng = np.random.default_rng(0)
    obs = {
        "observation/image": rng.integers(0, 256, (120, 160, 3), dtype=np.uint8),
        "observation/depth": np.full((120, 160), 0.9, np.float32),
        "prompt": "put carrot on plate",
    }
    other = dict(obs, **{"observation/image": rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)})
    fresh = st.Policy.load(default_checkpoint, traces="none").infer(other)
    out = policy.infer(obs)
    assert out["actions"].dtype == np.float32 and out["actions"].shape[1] == 7
    assert np.isfinite(out["actions"]).all()
    assert out["policy_timing"]["infer_ms"] > 0
    # Without a reset the ensembler mixes in the previous chunk; `reset` in the observation
    # starts a new episode, as a fresh policy does.
    continued = policy.infer(other)
    assert not np.array_equal(continued["actions"], fresh["actions"])
    restarted = policy.infer(dict(other, reset=True))
    np.testing.assert_array_equal(restarted["actions"], fresh["actions"])
