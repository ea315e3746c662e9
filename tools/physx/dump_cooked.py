"""PhysX's cooked collision pieces of SimplerEnv models, as SAPIEN 2.2.2 builds them with
`add_multiple_collisions_from_file`: prints each model's piece count and cooked vertex count and
writes the cooked pieces (one `o` object per piece, triangulated) to OUT/<model>/collision.obj,
an assets folder st-sim can load with `--assets` after copying the rest of the assets in. The
reference for st-sim's `mesh::load_collision_pieces` (the split) and `cooking` (the hulls).

    /tmp/sapenv/bin/python tools/physx/dump_cooked.py OUT eggplant sink ...   (setup: settle.py)
"""
import os
import sys

import numpy as np
import sapien.core as sapien

SHARED = os.environ.get("STVLA_SHARED", os.path.join(os.path.dirname(__file__), "../../../shared"))
MODELS = f"{SHARED}/assets/simpler_bridge/custom/models"

if __name__ == "__main__":
    out, names = sys.argv[1], sys.argv[2:]
    scene = sapien.Engine().create_scene(sapien.SceneConfig())
    mat = scene.create_physical_material(0.5, 0.5, 0.0)
    for name in names:
        b = scene.create_actor_builder()
        b.add_multiple_collisions_from_file(f"{MODELS}/{name}/collision.obj", scale=[1.0] * 3, material=mat, density=1000)
        shapes = b.build(name=name).get_collision_shapes()
        lines, base = [], 1
        for k, s in enumerate(shapes):
            v = np.array(s.geometry.vertices)
            tris = np.array(s.geometry.indices).reshape(-1, 3)
            lines.append(f"o piece{k}")
            lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in v]
            lines += [f"f {a + base} {b_ + base} {c + base}" for a, b_, c in tris]
            base += len(v)
        os.makedirs(f"{out}/{name}", exist_ok=True)
        open(f"{out}/{name}/collision.obj", "w").write("\n".join(lines) + "\n")
        print(name, len(shapes), "pieces", base - 1, "cooked vertices")
