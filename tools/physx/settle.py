"""The settle of the eggplant (on the sink) or the spoon (on the flat table) in PhysX (SAPIEN
2.2.2), as SimplerEnv's v0 envs do it, against the reference states in
shared/data/simpler_reference (a diagnostic for st-sim's settle, not used by the tests).

    python3 -m venv /tmp/sapenv && /tmp/sapenv/bin/pip install "numpy<2" transforms3d sapien==2.2.2
    apt-get install -y libvulkan1   # sapien imports it even without a renderer
    /tmp/sapenv/bin/python tools/physx/settle.py '{}' [EPISODE ...]
    /tmp/sapenv/bin/python tools/physx/settle.py '{"task": "spoon", "trace": 5}' 0

The JSON argument picks the task ("eggplant", the default, or "spoon"), overrides the scene
config (contact_offset, pcm, iters, viters, SAPIEN's enable_* solver flags), the objects' friction (0.5) and the drop height z (default: table top + 0.5,
1.35 for the sink, 1.37 for the flat table), and with "trace": N prints the source's pose (mm,
roll/pitch/yaw in degrees) and angular velocity every N steps after the unlock; "unlock": [x, y,
z, qw, qx, qy, qz] skips the tilt-locked drop and starts the rest of the settle from that pose
(st-sim's pose at the unlock, say: PhysX then ends within 0.1 mm of the reference in eggplant
ep0, ep3, ep5 and 1.2 mm in ep2). Assumed:
ManiSkill2's scene config with the contact offset of SimplerEnv's MoveNearInSceneEnv (0.005),
no PCM, 25 + 1 solver iterations, object friction 0.5, damping 0.1, the reference's stand-in
table box. Only the source is simulated (the eggplant's target and the towel lie far from it).
Prints each episode's settled pose error against the reference's.
"""
import json
import os
import sys

import numpy as np
import sapien.core as sapien
from transforms3d.euler import euler2quat, quat2euler

SHARED = os.environ.get("STVLA_SHARED", os.path.join(os.path.dirname(__file__), "../../../shared"))
A = f"{SHARED}/assets/simpler_bridge/custom/models"
REF = f"{SHARED}/data/simpler_reference/initial"
TASKS = {
    # reference folder, model, density, table top, sink
    "eggplant": ("widowx_put_eggplant_in_basket", "eggplant", 400, 0.85, True),
    "spoon": ("widowx_spoon_on_towel", "bridge_spoon_generated_modified", 1200, 0.87, False),
}


def make(cfg, task):
    _, model, density, table, sink = TASKS[task]
    engine = sapien.Engine()
    sc = sapien.SceneConfig()
    sc.default_dynamic_friction = 1.0
    sc.default_static_friction = 1.0
    sc.default_restitution = 0.0
    sc.contact_offset = cfg.get("contact_offset", 0.005)
    sc.enable_pcm = cfg.get("pcm", False)
    sc.solver_iterations = cfg.get("iters", 25)
    sc.solver_velocity_iterations = cfg.get("viters", 1)
    for flag in ("enable_friction_every_iteration", "enable_tgs", "enable_adaptive_force"):
        setattr(sc, flag, cfg.get(flag, getattr(sc, flag)))
    scene = engine.create_scene(sc)
    scene.set_timestep(1 / 500)
    mu = cfg.get("friction", 0.5)
    mat = scene.create_physical_material(mu, mu, 0.0)
    # the reference's stand-in table box: x [-0.8, 0.6], y [-0.7, 0.7]
    b = scene.create_actor_builder()
    b.add_box_collision(pose=sapien.Pose([-0.1, 0.0, table - 0.05]), half_size=[0.7, 0.7, 0.05])
    b.build_static(name="table")

    def obj(name, density):
        b = scene.create_actor_builder()
        b.add_multiple_collisions_from_file(f"{A}/{name}/collision.obj", scale=[1.0] * 3, material=mat, density=density)
        a = b.build(name=name)
        a.set_damping(0.1, 0.1)
        return a

    if sink:
        s = obj("sink", 100000)
        s.set_pose(sapien.Pose([-0.16, 0.13, 0.88], [1, 0, 0, 0]))
        s.lock_motion()
    return engine, scene, obj(model, density), table


def start_pose(task, ep):
    if task == "eggplant":
        grid = [(x - 0.105, y + 0.206) for x in np.linspace(-0.01, 0.01, 2) for y in np.linspace(-0.015, 0.015, 4)]
        return grid[(ep % 24) // 3], [0, np.pi / 4, -np.pi / 4][ep % 3]
    corners = [(-0.16 + gx * 0.075, gy * 0.075) for gx, gy in [(-1, -1), (-1, 1), (1, -1), (1, 1)]]
    pairs = [(i, j) for i in range(4) for j in range(4) if i != j]
    return corners[pairs[(ep % 24) // 2][0]], [0, np.pi / 2][ep % 2]


def settle(cfg, task, ep):
    engine, scene, src, table = make(cfg, task)
    if "unlock" in cfg:
        # start from a given pose at the unlock: [x, y, z, qw, qx, qy, qz]
        v = cfg["unlock"]
        src.set_pose(sapien.Pose(v[:3], v[3:]))
    else:
        xy, yaw = start_pose(task, ep)
        src.set_pose(sapien.Pose([xy[0], xy[1], cfg.get("z", table + 0.5)], euler2quat(0, 0, yaw, "sxyz")))
        src.lock_motion(0, 0, 0, 1, 1, 0)
        for _ in range(250):
            scene.step()
        src.lock_motion(0, 0, 0, 0, 0, 0)
    src.set_pose(src.pose)
    src.set_velocity(np.zeros(3))
    src.set_angular_velocity(np.zeros(3))
    trace = cfg.get("trace", 0)
    for k in range(250):
        if trace and k % trace == 0:
            e = np.degrees(quat2euler(src.pose.q, "sxyz"))
            print(f"t {k:3} p {np.round(np.array(src.pose.p) * 1e3, 1)} rpy {np.round(e, 2)} w {np.round(src.angular_velocity, 3)}")
        scene.step()
    if np.linalg.norm(src.velocity) > 1e-3 or np.linalg.norm(src.angular_velocity) > 1e-2:
        for _ in range(750):
            scene.step()
    return src.pose


if __name__ == "__main__":
    cfg = json.loads(sys.argv[1]) if len(sys.argv) > 1 else {}
    task = cfg.get("task", "eggplant")
    eps = [int(e) for e in sys.argv[2:]] or list(range(12))
    for ep in eps:
        p = settle(cfg, task, ep)
        ref = json.load(open(f"{REF}/{TASKS[task][0]}/ep{ep:02d}/state.json"))["source"]["pose_world"]
        d = np.linalg.norm(np.array(p.p) - np.array(ref["p"])) * 1e3
        dq = abs(np.dot(p.q, ref["q_wxyz"]))
        ang = np.degrees(2 * np.arccos(min(1, dq)))
        print(f"ep{ep:02d} dpos {d:6.2f} mm drot {ang:6.2f} deg  physx {np.round(p.p,4)} {np.round(p.q,3)}  ref {np.round(ref['p'],4)} {np.round(ref['q_wxyz'],3)}")
