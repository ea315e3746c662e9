//! The collision pieces as SimplerEnv's SAPIEN splits them and PhysX cooks them, checked against
//! what PhysX computed from them: the centres of mass in the reference states
//! (`cmass_local_pose`) and the eggplant's cooked vertex count.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

mod common;

use st_sim::cooking::cooked_hull_points;
use st_sim::mesh::load_collision_pieces;
use st_sim::physics::compound_shape;
use st_sim::Task;

/// The reference's centre of mass of `key` ("source" or "target") in the model frame.
fn reference_com(task: Task, key: &str) -> Option<[f64; 3]> {
    let root = st_core::shared::shared_data("simpler_reference/initial")?;
    let path = root.join(task.simpler_name()).join("ep00/state.json");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let p = &v[key]["cmass_local_pose"]["p"];
    Some([0, 1, 2].map(|k| p[k].as_f64().unwrap()))
}

/// Distance (metres) from the centre of mass of `pieces` to `want`.
fn com_error(pieces: &[Vec<[f32; 3]>], cook: bool, want: [f64; 3]) -> f64 {
    let c = compound_shape(pieces, cook)
        .unwrap()
        .mass_properties(1.0)
        .local_com;
    [c.x, c.y, c.z]
        .iter()
        .zip(want)
        .map(|(a, b)| (f64::from(*a) - b).powi(2))
        .sum::<f64>()
        .sqrt()
}

#[test]
fn pieces_and_centres_of_mass_match_physx() {
    let Some(assets) = common::assets() else {
        return;
    };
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
        let Some(want) = reference_com(task, key) else {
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
    assert!((100..=120).contains(&n), "eggplant cooked to {n} vertices");
}
