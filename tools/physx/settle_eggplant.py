"""The eggplant's settle on the sink in PhysX (SAPIEN 2.2.2), as SimplerEnv's v0 env does it,
against the reference states in shared/data/simpler_reference (a diagnostic for st-sim's settle,
not used by the tests).

    python3 -m venv /tmp/sapenv && /tmp/sapenv/bin/pip install "numpy<2" transforms3d sapien==2.2.2
    apt-get install -y libvulkan1   # sapien imports it even without a renderer
    /tmp/sapenv/bin/python tools/physx/settle_eggplant.py '{}' [EPISODE ...]

The JSON argument overrides the scene config (contact_offset, pcm, iters, viters) and the drop
height z (default 1.35: the sink scene's table top 0.85 + 0.5). Assumed: ManiSkill2's scene config (contact offset 0.02, no PCM, 25 + 1 solver
iterations), object friction 0.5, damping 0.1, the reference's stand-in table box (top 0.85).
Prints each episode's settled pose error against the reference's.
"""
import json
import os
import sys

import numpy as np
import sapien.core as sapien
from transforms3d.euler import euler2quat

SHARED = os.environ.get("STVLA_SHARED", os.path.join(os.path.dirname(__file__), "../../../shared"))
A = f"{SHARED}/assets/simpler_bridge/custom/models"
REF = f"{SHARED}/data/simpler_reference/initial/widowx_put_eggplant_in_basket"

def make(cfg):
    engine = sapien.Engine()
    sc = sapien.SceneConfig()
    sc.default_dynamic_friction = 1.0
    sc.default_static_friction = 1.0
    sc.default_restitution = 0.0
    sc.contact_offset = cfg.get("contact_offset", 0.02)
    sc.enable_pcm = cfg.get("pcm", False)
    sc.solver_iterations = cfg.get("iters", 25)
    sc.solver_velocity_iterations = cfg.get("viters", 1)
    scene = engine.create_scene(sc)
    scene.set_timestep(1 / 500)
    mat = scene.create_physical_material(0.5, 0.5, 0.0)
    # the reference's stand-in table box: top at 0.85, x [-0.8, 0.6], y [-0.7, 0.7]
    b = scene.create_actor_builder()
    b.add_box_collision(pose=sapien.Pose([-0.1, 0.0, 0.85 - 0.05]), half_size=[0.7, 0.7, 0.05])
    b.build_static(name="table")
    def obj(name, density):
        b = scene.create_actor_builder()
        b.add_multiple_collisions_from_file(f"{A}/{name}/collision.obj", scale=[1.0] * 3, material=mat, density=density)
        a = b.build(name=name)
        a.set_damping(0.1, 0.1)
        return a
    sink = obj("sink", 100000)
    sink.set_pose(sapien.Pose([-0.16, 0.13, 0.88], [1, 0, 0, 0]))
    sink.lock_motion()
    egg = obj("eggplant", 400)
    return engine, scene, egg

def settle(cfg, ep, trace=False):
    engine, scene, egg = make(cfg)
    grid = [(x - 0.105, y + 0.206) for x in np.linspace(-0.01, 0.01, 2) for y in np.linspace(-0.015, 0.015, 4)]
    xy = grid[(ep % 24) // 3]
    q = euler2quat(0, 0, [0, np.pi / 4, -np.pi / 4][ep % 3], "sxyz")
    egg.set_pose(sapien.Pose([xy[0], xy[1], cfg.get("z", 1.35)], q))
    egg.lock_motion(0, 0, 0, 1, 1, 0)
    for k in range(250):
        scene.step()
    egg.lock_motion(0, 0, 0, 0, 0, 0)
    egg.set_pose(egg.pose)
    egg.set_velocity(np.zeros(3))
    egg.set_angular_velocity(np.zeros(3))
    for k in range(250):
        scene.step()
        if trace and k % 10 == 0:
            print(k, np.round(egg.pose.p, 4), np.round(egg.pose.q, 3), np.round(egg.angular_velocity, 2))
    if np.linalg.norm(egg.velocity) > 1e-3 or np.linalg.norm(egg.angular_velocity) > 1e-2:
        for k in range(750):
            scene.step()
    return egg.pose

if __name__ == "__main__":
    cfg = json.loads(sys.argv[1]) if len(sys.argv) > 1 else {}
    eps = [int(e) for e in sys.argv[2:]] or list(range(12))
    for ep in eps:
        p = settle(cfg, ep)
        ref = json.load(open(f"{REF}/ep{ep:02d}/state.json"))["source"]["pose_world"]
        d = np.linalg.norm(np.array(p.p) - np.array(ref["p"])) * 1e3
        dq = abs(np.dot(p.q, ref["q_wxyz"]))
        ang = np.degrees(2 * np.arccos(min(1, dq)))
        print(f"ep{ep:02d} dpos {d:6.2f} mm drot {ang:6.2f} deg  physx {np.round(p.p,4)} {np.round(p.q,3)}  ref {np.round(ref['p'],4)} {np.round(ref['q_wxyz'],3)}")
