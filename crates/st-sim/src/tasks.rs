//! The four Bridge tasks: names, instructions, horizons, models, and the 24 episode layouts.

use crate::error::{Result, SimError};
use crate::math::{iso_from, yaw, Iso, Quat, V3};

/// One of SimplerEnv's four WidowX tasks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Task {
    /// Put the spoon on the towel.
    Spoon,
    /// Put the carrot on the plate.
    Carrot,
    /// Stack the green block on the yellow block.
    Stack,
    /// Put the eggplant into the basket (sink setup).
    Eggplant,
}

/// Episodes per task.
pub const EPISODES: usize = 24;

impl Task {
    /// All four, in the paper's order.
    pub const ALL: [Task; 4] = [Task::Spoon, Task::Carrot, Task::Stack, Task::Eggplant];

    /// Parses a short name or SimplerEnv's task / env name.
    pub fn parse(name: &str) -> Result<Self> {
        let n = name.trim().to_ascii_lowercase();
        Ok(match n.as_str() {
            "spoon" | "widowx_spoon_on_towel" | "putspoonontableclothinscene-v0" => Task::Spoon,
            "carrot" | "widowx_carrot_on_plate" | "putcarrotonplateinscene-v0" => Task::Carrot,
            "stack" | "widowx_stack_cube" | "stackgreencubeonyellowcubebakedtexinscene-v0" => {
                Task::Stack
            }
            "eggplant" | "widowx_put_eggplant_in_basket" | "puteggplantinbasketscene-v0" => {
                Task::Eggplant
            }
            _ => return Err(SimError::UnknownTask(name.to_string())),
        })
    }

    /// The task whose instruction is `text` (case and surrounding space ignored), if any.
    #[must_use]
    pub fn from_instruction(text: &str) -> Option<Self> {
        let t = text.trim().trim_end_matches('.').to_lowercase();
        Self::ALL.into_iter().find(|task| task.instruction() == t)
    }

    /// Short alias.
    #[must_use]
    pub fn alias(self) -> &'static str {
        match self {
            Task::Spoon => "spoon",
            Task::Carrot => "carrot",
            Task::Stack => "stack",
            Task::Eggplant => "eggplant",
        }
    }

    /// SimplerEnv's task name (the reference data's folder name).
    #[must_use]
    pub fn simpler_name(self) -> &'static str {
        match self {
            Task::Spoon => "widowx_spoon_on_towel",
            Task::Carrot => "widowx_carrot_on_plate",
            Task::Stack => "widowx_stack_cube",
            Task::Eggplant => "widowx_put_eggplant_in_basket",
        }
    }

    /// ManiSkill2 env id.
    #[must_use]
    pub fn env_id(self) -> &'static str {
        match self {
            Task::Spoon => "PutSpoonOnTableClothInScene-v0",
            Task::Carrot => "PutCarrotOnPlateInScene-v0",
            Task::Stack => "StackGreenCubeOnYellowCubeBakedTexInScene-v0",
            Task::Eggplant => "PutEggplantInBasketScene-v0",
        }
    }

    /// Language instruction.
    #[must_use]
    pub fn instruction(self) -> &'static str {
        match self {
            Task::Spoon => "put the spoon on the towel",
            Task::Carrot => "put carrot on plate",
            Task::Stack => "stack the green block on the yellow block",
            Task::Eggplant => "put eggplant into yellow basket",
        }
    }

    /// Episode length in control steps.
    #[must_use]
    pub fn max_steps(self) -> usize {
        if self == Task::Eggplant {
            120
        } else {
            60
        }
    }

    /// Source and target model names.
    #[must_use]
    pub fn models(self) -> (&'static str, &'static str) {
        match self {
            Task::Spoon => (
                "bridge_spoon_generated_modified",
                "table_cloth_generated_shorter",
            ),
            Task::Carrot => (
                "bridge_carrot_generated_modified",
                "bridge_plate_objaverse_larger",
            ),
            Task::Stack => ("baked_green_cube_3cm", "baked_yellow_cube_3cm"),
            Task::Eggplant => ("eggplant", "dummy_sink_target_plane"),
        }
    }

    /// Whether this is the sink setup.
    #[must_use]
    pub fn is_sink(self) -> bool {
        self == Task::Eggplant
    }

    /// Table-top height.
    #[must_use]
    pub fn table_z(self) -> f64 {
        if self.is_sink() {
            0.85
        } else {
            0.87
        }
    }

    /// Robot base pose in the world (yawed 180 degrees).
    #[must_use]
    pub fn base_pose(self) -> Iso {
        let p = if self.is_sink() {
            [0.127, 0.06, 0.85]
        } else {
            [0.147, 0.028, 0.870]
        };
        iso_from(p, [0.0, 0.0, 0.0, 1.0])
    }

    /// A world point in the robot base frame.
    #[must_use]
    pub fn world_to_base(self, p: [f64; 3]) -> [f64; 3] {
        let q = self
            .base_pose()
            .inverse_transform_point(&nalgebra::Point3::new(p[0], p[1], p[2]));
        [q.x, q.y, q.z]
    }

    /// Initial joint positions.
    #[must_use]
    pub fn init_qpos(self) -> [f64; 8] {
        if self.is_sink() {
            [
                -0.260_059_9,
                -0.128_756_18,
                0.044_613_69,
                -0.006_527_61,
                1.703_341_5,
                -0.269_830_38,
                0.037,
                0.037,
            ]
        } else {
            [
                -0.018_407_77,
                0.039_883_5,
                0.222_427_22,
                -0.004_601_94,
                1.365_242_96,
                0.001_533_98,
                0.037,
                0.037,
            ]
        }
    }

    /// The background photo file under `real_inpainting/`.
    #[must_use]
    pub fn background_file(self) -> &'static str {
        if self.is_sink() {
            "bridge_sink.png"
        } else {
            "bridge_real_eval_1.png"
        }
    }

    /// Contact check in `src_on_target` (carrot and stack only).
    #[must_use]
    pub fn checks_contacts(self) -> bool {
        matches!(self, Task::Carrot | Task::Stack)
    }

    /// The z tolerance of `src_on_target`.
    #[must_use]
    pub fn z_tolerance(self) -> f64 {
        if self == Task::Eggplant {
            0.06
        } else {
            0.02
        }
    }
}

/// Where an episode's objects start (before they drop and settle).
#[derive(Clone, Debug)]
pub struct Layout {
    /// Source start pose.
    pub source: Iso,
    /// Target start pose.
    pub target: Iso,
}

/// How far above the table top the objects are dropped (SimplerEnv: `scene_table_height + 0.5`):
/// z = 1.37 on the flat table, 1.35 in the sink scene. A PhysX (SAPIEN 2.2.2) re-run of the
/// eggplant settle (`tools/physx/settle.py`) ends as the reference's in all 12
/// episodes from 1.35, including the roll-overs of ep2 and ep3, and in 10 from 1.37.
pub const DROP_HEIGHT: f64 = 0.5;

fn corners(half: f64) -> [[f64; 2]; 4] {
    let c = [-0.16, 0.0];
    [[-1.0, -1.0], [-1.0, 1.0], [1.0, -1.0], [1.0, 1.0]]
        .map(|g| [c[0] + g[0] * half, c[1] + g[1] * half])
}

fn pairs(half: f64) -> Vec<([f64; 2], [f64; 2])> {
    let g = corners(half);
    let mut out = Vec::new();
    for i in 0..4 {
        for j in 0..4 {
            if i != j {
                out.push((g[i], g[j]));
            }
        }
    }
    out
}

fn at(xy: [f64; 2], z: f64, q: Quat) -> Iso {
    Iso::from_parts(nalgebra::Translation3::new(xy[0], xy[1], z), q)
}

/// The layout of `episode_id` (0..24) of `task`.
pub fn layout(task: Task, episode_id: usize) -> Result<Layout> {
    if episode_id >= EPISODES {
        return Err(SimError::EpisodeOutOfRange(episode_id));
    }
    let pi = std::f64::consts::PI;
    let id = Quat::identity();
    let drop_z = task.table_z() + DROP_HEIGHT;
    Ok(match task {
        Task::Spoon | Task::Carrot => {
            let p = pairs(0.075);
            let (s, t) = p[episode_id / 2];
            let rots = if task == Task::Spoon {
                [id, yaw(pi / 2.0)]
            } else {
                [yaw(pi), yaw(-pi / 2.0)]
            };
            Layout {
                source: at(s, drop_z, rots[episode_id % 2]),
                target: at(t, drop_z, id),
            }
        }
        Task::Stack => {
            let half = if episode_id < 12 { 0.05 } else { 0.10 };
            let (s, t) = pairs(half)[episode_id % 12];
            Layout {
                source: at(s, drop_z, id),
                target: at(t, drop_z, id),
            }
        }
        Task::Eggplant => {
            let mut grid = Vec::new();
            for x in [-0.01, 0.01] {
                for k in 0..4 {
                    let y = -0.015 + 0.01 * f64::from(k);
                    grid.push([-0.105 + x, 0.206 + y]);
                }
            }
            let yaws = [0.0, pi / 4.0, -pi / 4.0];
            Layout {
                source: at(grid[episode_id / 3], drop_z, yaw(yaws[episode_id % 3])),
                target: at([-0.125, 0.025], drop_z, id),
            }
        }
    })
}

/// The locked sink of the eggplant task.
#[must_use]
pub fn sink_pose() -> Iso {
    Iso::translation(-0.16, 0.13, 0.88)
}

/// Unit x axis of a rotation.
#[must_use]
pub fn x_axis(q: &Quat) -> V3 {
    q * V3::x()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_and_layouts_match_the_reference_order() {
        assert_eq!(Task::parse("widowx_carrot_on_plate").unwrap(), Task::Carrot);
        assert!(Task::parse("nope")
            .unwrap_err()
            .to_string()
            .contains("nope"));
        assert!(matches!(
            layout(Task::Spoon, 24),
            Err(SimError::EpisodeOutOfRange(24))
        ));
        // carrot ep 6: source (-0.235, 0.075), target (-0.235, -0.075) in the reference.
        let l = layout(Task::Carrot, 6).unwrap();
        assert!((l.source.translation.vector.y - 0.075).abs() < 1e-9);
        assert!((l.target.translation.vector.y + 0.075).abs() < 1e-9);
        // stack ep 1: target (-0.11, -0.05).
        let l = layout(Task::Stack, 1).unwrap();
        assert!((l.target.translation.vector.x + 0.11).abs() < 1e-9);
        let l = layout(Task::Stack, 12).unwrap();
        assert!((l.source.translation.vector.x + 0.26).abs() < 1e-9);
    }
}
