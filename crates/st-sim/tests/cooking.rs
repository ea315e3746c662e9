//! The collision pieces as SimplerEnv's SAPIEN splits them and PhysX cooks them, and their mass
//! properties, checked against what PhysX computed from them: the centres of mass and principal
//! frames in the reference states (`cmass_local_pose`), the eggplant's cooked vertex count, and
//! the planes PhysX collides with on the sink.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

mod common;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use st_sim::cooking::cooked_hull_points;
use st_sim::mass::inertia;
use st_sim::mesh::load_collision_pieces;
use st_sim::physics::compound_shape;
use st_sim::Task;

/// The reference's centre of mass and principal frame of `key` ("source" or "target") in the
/// model frame.
fn reference_mass_frame(task: Task, key: &str) -> Option<([f64; 3], UnitQuaternion<f64>)> {
    let root = st_testutil::shared_data("simpler_reference/initial")?;
    let path = root.join(task.simpler_name()).join("ep00/state.json");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let pose = &v[key]["cmass_local_pose"];
    let p = [0, 1, 2].map(|k| pose["p"][k].as_f64().unwrap());
    let q = [0, 1, 2, 3].map(|k| pose["q_wxyz"][k].as_f64().unwrap());
    let q = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
    Some((p, q))
}

/// Distance (metres) from the centre of mass of `pieces` to `want`.
fn com_error(pieces: &[Vec<[f32; 3]>], cook: bool, want: [f64; 3]) -> f64 {
    let c = inertia(&compound_shape(pieces, cook).unwrap(), 1.0)
        .unwrap()
        .com;
    (c - Vector3::from(want)).norm()
}

#[test]
fn pieces_and_centres_of_mass_match_physx() {
    let assets = common::assets();
    let models = [
        (Task::Eggplant, "source", "eggplant", 1),
        (Task::Spoon, "source", "bridge_spoon_generated_modified", 4),
        (Task::Spoon, "target", "table_cloth_generated_shorter", 3),
        (
            Task::Carrot,
            "source",
            "bridge_carrot_generated_modified",
            1,
        ),
        (Task::Carrot, "target", "bridge_plate_objaverse_larger", 1),
    ];
    for (task, key, model, parts) in models {
        let Some((want, _)) = reference_mass_frame(task, key) else {
            return;
        };
        let path = assets
            .join("custom/models")
            .join(model)
            .join("collision.obj");
        let pieces = load_collision_pieces(&path).unwrap();
        // SAPIEN's pieces: the spoon's one OBJ object is four connected parts.
        assert_eq!(pieces.len(), parts, "{model}");
        let err = com_error(&pieces, true, want);
        eprintln!(
            "{model}: {parts} pieces, centre of mass {:.3} mm off",
            err * 1e3
        );
        assert!(err < 2e-4, "{model}: centre of mass {err} m from PhysX's");
        if parts > 1 {
            // One hull over all parts (the bowl of the spoon filled in) is far off.
            let whole: Vec<[f32; 3]> = pieces.iter().flatten().copied().collect();
            let one = com_error(&[whole], false, want);
            assert!(
                one > 2.0 * err + 1e-4,
                "{model}: one hull {one} m vs {err} m"
            );
        }
    }
    let path = assets.join("custom/models/eggplant/collision.obj");
    let pieces = load_collision_pieces(&path).unwrap();
    // SAPIEN 2.2.2 (PhysX 4.1) cooks the eggplant's 257 hull vertices to 110.
    let n = cooked_hull_points(&pieces[0]).len();
    assert_eq!(n, 110, "eggplant cooked to {n} vertices");
}

#[test]
fn long_axes_match_physx() {
    let assets = common::assets();
    // The axis of the smallest moment, the first of PhysX's principal frame for these two
    // (SAPIEN's `actor.inertia`: eggplant [2.78, 7.67, 7.59] e-6, spoon [2.70, 62.1, 62.3] e-6
    // kg m^2). The eggplant's is tilted 8.6 degrees from the mesh's x axis.
    for (task, model) in [
        (Task::Eggplant, "eggplant"),
        (Task::Spoon, "bridge_spoon_generated_modified"),
    ] {
        let Some((_, frame)) = reference_mass_frame(task, "source") else {
            return;
        };
        let path = assets
            .join("custom/models")
            .join(model)
            .join("collision.obj");
        let shape = compound_shape(&load_collision_pieces(&path).unwrap(), true).unwrap();
        let (_, axes) = inertia(&shape, 1000.0).unwrap().principal();
        let ours = axes * Vector3::x();
        let physx = frame * Vector3::x();
        let angle = ours.dot(&physx).abs().min(1.0).acos().to_degrees();
        eprintln!("{model}: long axis {angle:.2} degrees from PhysX's");
        assert!(
            angle < 1.0,
            "{model}: long axis {angle} degrees from PhysX's"
        );
    }
}

/// Largest signed distance (metres) from `p` to the facets of the hull of `points`.
fn facet_distance(points: &[[f32; 3]], p: [f64; 3]) -> f64 {
    use rapier3d::math::Vector;
    let pts: Vec<Vector> = points
        .iter()
        .map(|v| Vector::new(v[0], v[1], v[2]))
        .collect();
    let (v, tris) = rapier3d::parry::transformation::try_convex_hull(&pts).unwrap();
    let v: Vec<Vector3<f64>> = v
        .iter()
        .map(|q| Vector3::new(f64::from(q.x), f64::from(q.y), f64::from(q.z)))
        .collect();
    let p = Vector3::from(p);
    tris.iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| v[i as usize]);
            let n = (b - a).cross(&(c - a)).normalize();
            n.dot(&(p - a))
        })
        .fold(f64::NEG_INFINITY, f64::max)
}

#[test]
fn physx_planes_lie_below_the_cooked_drainboard() {
    let assets = common::assets();
    let pieces = load_collision_pieces(&assets.join("custom/models/sink/collision.obj")).unwrap();
    // The eggplant's resting vertex at our episode-2 unlock, in the sink's frame,
    // over the drainboard piece whose two top facets (0.9 degrees apart) PhysX merges into one
    // polygon. The hull of the cooked piece has it 0.095 mm above a facet; PhysX reports it
    // 0.313 mm above that polygon's plane, along normal (0.0057, 0.0472, 0.9989).
    let pivot = [0.049513, 0.056124, 0.040767];
    let hull = facet_distance(&cooked_hull_points(&pieces[14]), pivot);
    let planes = facet_distance(&st_sim::planes::plane_polytope(&pieces[14]), pivot);
    eprintln!("hull {:.4} mm, planes {:.4} mm", hull * 1e3, planes * 1e3);
    assert!((hull - 0.095e-3).abs() < 0.005e-3, "hull {hull}");
    assert!((planes - 0.3133e-3).abs() < 0.002e-3, "planes {planes}");
}
