//! The WidowX 250s: kinematic tree from the URDF (or the same numbers built in), forward
//! kinematics of every link, damped-least-squares IK on the six arm joints, link meshes.

use std::path::Path;

use crate::assets::AssetSource;
use crate::error::{Result, SimError};
use crate::math::{iso_xyz_rpy, Iso, V3};
use crate::mesh::{box_corners, load_visual, RenderMesh};

/// Names of the 8 active joints in SimplerEnv's qpos order.
pub const ACTIVE_JOINTS: [&str; 8] = [
    "waist",
    "shoulder",
    "elbow",
    "forearm_roll",
    "wrist_angle",
    "wrist_rotate",
    "left_finger",
    "right_finger",
];

/// The tool-centre-point link.
pub const TCP_LINK: &str = "ee_gripper_link";

/// Joint type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Rigid.
    Fixed,
    /// Rotation about `axis`.
    Revolute,
    /// Translation along `axis`.
    Prismatic,
}

/// One joint of the tree.
#[derive(Clone, Debug)]
pub struct Joint {
    /// URDF name.
    pub name: String,
    /// Type.
    pub kind: JointKind,
    /// Parent link index.
    pub parent: usize,
    /// Child link index.
    pub child: usize,
    /// Child frame in the parent frame at q = 0.
    pub origin: Iso,
    /// Unit axis in the joint frame.
    pub axis: V3,
    /// Lower limit.
    pub lower: f64,
    /// Upper limit.
    pub upper: f64,
}

/// The robot's tree, meshes and collision pieces.
#[derive(Clone, Debug)]
pub struct RobotModel {
    /// Link names; index 0 is `base_link`.
    pub links: Vec<String>,
    /// Joints ordered so that every parent link is placed before its children.
    pub joints: Vec<Joint>,
    /// Index into `joints` of each active joint, in [`ACTIVE_JOINTS`] order.
    pub active: [usize; 8],
    /// Visual meshes per link, in the link frame.
    pub visuals: Vec<Vec<RenderMesh>>,
    /// Convex collision pieces per link, in the link frame.
    pub collision: Vec<Vec<Vec<[f32; 3]>>>,
    /// Index of the TCP link.
    pub tcp: usize,
}

struct Spec {
    name: &'static str,
    kind: JointKind,
    parent: &'static str,
    child: &'static str,
    xyz: [f64; 3],
    axis: [f64; 3],
    limits: [f64; 2],
}

const PI: f64 = std::f64::consts::PI;

/// The URDF's joints (wx250s.urdf), used when no assets folder exists.
const BUILTIN: [Spec; 13] = [
    Spec {
        name: "waist",
        kind: JointKind::Revolute,
        parent: "base_link",
        child: "shoulder_link",
        xyz: [0.0, 0.0, 0.072],
        axis: [0.0, 0.0, 1.0],
        limits: [-PI, PI],
    },
    Spec {
        name: "shoulder",
        kind: JointKind::Revolute,
        parent: "shoulder_link",
        child: "upper_arm_link",
        xyz: [0.0, 0.0, 0.03865],
        axis: [0.0, 1.0, 0.0],
        limits: [-1.884_955_592_153_875_9, 1.989_675_347_273_535_8],
    },
    Spec {
        name: "elbow",
        kind: JointKind::Revolute,
        parent: "upper_arm_link",
        child: "upper_forearm_link",
        xyz: [0.04975, 0.0, 0.25],
        axis: [0.0, 1.0, 0.0],
        limits: [-2.146_754_979_953_025_4, 1.605_702_911_834_783_2],
    },
    Spec {
        name: "forearm_roll",
        kind: JointKind::Revolute,
        parent: "upper_forearm_link",
        child: "lower_forearm_link",
        xyz: [0.175, 0.0, 0.0],
        axis: [1.0, 0.0, 0.0],
        limits: [-3.141_582_653_589_793, 3.141_582_653_589_793],
    },
    Spec {
        name: "wrist_angle",
        kind: JointKind::Revolute,
        parent: "lower_forearm_link",
        child: "wrist_link",
        xyz: [0.075, 0.0, 0.0],
        axis: [0.0, 1.0, 0.0],
        limits: [-1.745_329_251_994_329_5, 2.146_754_979_953_025_4],
    },
    Spec {
        name: "wrist_rotate",
        kind: JointKind::Revolute,
        parent: "wrist_link",
        child: "gripper_link",
        xyz: [0.065, 0.0, 0.0],
        axis: [1.0, 0.0, 0.0],
        limits: [-3.141_582_653_589_793, 3.141_582_653_589_793],
    },
    Spec {
        name: "ee_arm",
        kind: JointKind::Fixed,
        parent: "gripper_link",
        child: "ee_arm_link",
        xyz: [0.043, 0.0, 0.0],
        axis: [1.0, 0.0, 0.0],
        limits: [0.0, 0.0],
    },
    Spec {
        name: "gripper",
        kind: JointKind::Fixed,
        parent: "ee_arm_link",
        child: "gripper_prop_link",
        xyz: [0.0055, 0.0, 0.0],
        axis: [1.0, 0.0, 0.0],
        limits: [0.0, 0.0],
    },
    Spec {
        name: "gripper_bar",
        kind: JointKind::Fixed,
        parent: "ee_arm_link",
        child: "gripper_bar_link",
        xyz: [0.0, 0.0, 0.0],
        axis: [1.0, 0.0, 0.0],
        limits: [0.0, 0.0],
    },
    Spec {
        name: "ee_bar",
        kind: JointKind::Fixed,
        parent: "gripper_bar_link",
        child: "fingers_link",
        xyz: [0.023, 0.0, 0.0],
        axis: [1.0, 0.0, 0.0],
        limits: [0.0, 0.0],
    },
    Spec {
        name: "left_finger",
        kind: JointKind::Prismatic,
        parent: "fingers_link",
        child: "left_finger_link",
        xyz: [0.0, 0.0, 0.0],
        axis: [0.0, 1.0, 0.0],
        limits: [0.015, 0.037],
    },
    Spec {
        name: "right_finger",
        kind: JointKind::Prismatic,
        parent: "fingers_link",
        child: "right_finger_link",
        xyz: [0.0, 0.0, 0.0],
        axis: [0.0, -1.0, 0.0],
        limits: [0.015, 0.037],
    },
    Spec {
        name: "ee_gripper",
        kind: JointKind::Fixed,
        parent: "fingers_link",
        child: "ee_gripper_link",
        xyz: [0.027575, 0.0, 0.0],
        axis: [1.0, 0.0, 0.0],
        limits: [0.0, 0.0],
    },
];

const ROBOT_COLOR: [f32; 3] = [0.12, 0.12, 0.13];

fn order_joints(links: &[String], mut joints: Vec<Joint>) -> Result<Vec<Joint>> {
    let mut placed = vec![false; links.len()];
    placed[0] = true;
    let mut out = Vec::with_capacity(joints.len());
    while !joints.is_empty() {
        let Some(i) = joints.iter().position(|j| placed[j.parent]) else {
            return Err(SimError::Invalid(
                "robot joints do not form a tree rooted at base_link".into(),
            ));
        };
        let j = joints.remove(i);
        placed[j.child] = true;
        out.push(j);
    }
    Ok(out)
}

fn finish(
    links: Vec<String>,
    joints: Vec<Joint>,
    visuals: Vec<Vec<RenderMesh>>,
    collision: Vec<Vec<Vec<[f32; 3]>>>,
    what: &Path,
) -> Result<RobotModel> {
    let joints = order_joints(&links, joints)?;
    let mut active = [0usize; 8];
    for (k, name) in ACTIVE_JOINTS.iter().enumerate() {
        active[k] = joints
            .iter()
            .position(|j| j.name == *name)
            .ok_or_else(|| SimError::Asset {
                path: what.to_path_buf(),
                message: format!("the robot has no joint {name}"),
            })?;
    }
    let tcp = links
        .iter()
        .position(|l| l == TCP_LINK)
        .ok_or_else(|| SimError::Asset {
            path: what.to_path_buf(),
            message: format!("the robot has no link {TCP_LINK}"),
        })?;
    Ok(RobotModel {
        links,
        joints,
        active,
        visuals,
        collision,
        tcp,
    })
}

impl RobotModel {
    /// Loads `widowx_description/wx250s.urdf` from the folder, or builds the built-in tree with
    /// box links in primitive mode.
    pub fn load(source: &AssetSource) -> Result<Self> {
        match source {
            AssetSource::Primitives => Self::builtin(),
            AssetSource::Folder(root) => {
                let path = root.join("widowx_description/wx250s.urdf");
                if !path.is_file() {
                    return Err(SimError::MissingAsset {
                        root: root.clone(),
                        what: "WidowX URDF".into(),
                        path,
                    });
                }
                Self::from_urdf(&path)
            }
        }
    }

    /// The built-in tree (the URDF's numbers) with box-shaped links.
    pub fn builtin() -> Result<Self> {
        let mut links = vec!["base_link".to_string()];
        for s in &BUILTIN {
            links.push(s.child.to_string());
        }
        let idx = |n: &str| links.iter().position(|l| l == n).unwrap_or(0);
        let joints: Vec<Joint> = BUILTIN
            .iter()
            .map(|s| Joint {
                name: s.name.into(),
                kind: s.kind,
                parent: idx(s.parent),
                child: idx(s.child),
                origin: iso_xyz_rpy(s.xyz, [0.0; 3]),
                axis: V3::from(s.axis),
                lower: s.limits[0],
                upper: s.limits[1],
            })
            .collect();
        let mut visuals = vec![Vec::new(); links.len()];
        let mut collision = vec![Vec::new(); links.len()];
        let boxes: [(&str, [f32; 3], [f32; 3]); 8] = [
            ("base_link", [0.0, 0.0, 0.035], [0.12, 0.12, 0.07]),
            ("shoulder_link", [0.0, 0.0, 0.02], [0.06, 0.08, 0.04]),
            ("upper_arm_link", [0.025, 0.0, 0.125], [0.04, 0.04, 0.27]),
            ("upper_forearm_link", [0.09, 0.0, 0.0], [0.18, 0.04, 0.04]),
            ("lower_forearm_link", [0.04, 0.0, 0.0], [0.08, 0.04, 0.04]),
            ("wrist_link", [0.035, 0.0, 0.0], [0.06, 0.04, 0.04]),
            ("gripper_link", [0.03, 0.0, 0.0], [0.05, 0.09, 0.03]),
            ("fingers_link", [-0.01, 0.0, 0.0], [0.01, 0.1, 0.02]),
        ];
        for (name, c, e) in boxes {
            let i = idx(name);
            let m = RenderMesh::cuboid(e, ROBOT_COLOR)
                .mapped(|p| [p[0] + c[0], p[1] + c[1], p[2] + c[2]]);
            collision[i].push(m.positions.clone());
            visuals[i].push(m);
        }
        for (name, sign) in [("left_finger_link", 1.0f32), ("right_finger_link", -1.0)] {
            let i = idx(name);
            let m = RenderMesh::cuboid([0.04, 0.012, 0.02], ROBOT_COLOR)
                .mapped(|p| [p[0] + 0.01, p[1] - sign * 0.006, p[2]]);
            let c: Vec<[f32; 3]> = box_corners(0.02, 0.006, 0.01)
                .into_iter()
                .map(|p| [p[0] + 0.01, p[1] - sign * 0.006, p[2]])
                .collect();
            collision[i].push(c);
            visuals[i].push(m);
        }
        finish(
            links,
            joints,
            visuals,
            collision,
            Path::new("built-in WidowX"),
        )
    }

    /// Parses a URDF file with its meshes.
    pub fn from_urdf(path: &Path) -> Result<Self> {
        let robot = urdf_rs::read_file(path).map_err(|e| SimError::Asset {
            path: path.to_path_buf(),
            message: format!("malformed URDF: {e}"),
        })?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let mut links: Vec<String> = Vec::new();
        let base = robot
            .links
            .iter()
            .position(|l| l.name == "base_link")
            .ok_or_else(|| SimError::Asset {
                path: path.to_path_buf(),
                message: "no link named base_link".into(),
            })?;
        links.push(robot.links[base].name.clone());
        for (i, l) in robot.links.iter().enumerate() {
            if i != base {
                links.push(l.name.clone());
            }
        }
        let idx = |n: &str| -> Result<usize> {
            links
                .iter()
                .position(|l| l == n)
                .ok_or_else(|| SimError::Asset {
                    path: path.to_path_buf(),
                    message: format!("a joint names the unknown link {n}"),
                })
        };
        let mut joints = Vec::new();
        for j in &robot.joints {
            let kind = match j.joint_type {
                urdf_rs::JointType::Fixed => JointKind::Fixed,
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                    JointKind::Revolute
                }
                urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                _ => {
                    return Err(SimError::Asset {
                        path: path.to_path_buf(),
                        message: format!("joint {} has an unsupported type", j.name),
                    })
                }
            };
            let a = V3::from(j.axis.xyz.0);
            let axis = if a.norm() > 0.0 {
                a.normalize()
            } else {
                V3::x()
            };
            joints.push(Joint {
                name: j.name.clone(),
                kind,
                parent: idx(&j.parent.link)?,
                child: idx(&j.child.link)?,
                origin: iso_xyz_rpy(j.origin.xyz.0, j.origin.rpy.0),
                axis,
                lower: j.limit.lower,
                upper: j.limit.upper,
            });
        }
        let mut visuals = vec![Vec::new(); links.len()];
        let mut collision = vec![Vec::new(); links.len()];
        let mut cache: Vec<(String, Vec<RenderMesh>)> = Vec::new();
        for l in &robot.links {
            let li = idx(&l.name)?;
            for v in &l.visual {
                let urdf_rs::Geometry::Mesh { filename, scale } = &v.geometry else {
                    continue;
                };
                let meshes = if let Some((_, m)) = cache.iter().find(|(f, _)| f == filename) {
                    m.clone()
                } else {
                    let m = load_visual(&dir.join(filename), ROBOT_COLOR)?;
                    cache.push((filename.clone(), m.clone()));
                    m
                };
                let s = scale.as_ref().map_or([1.0; 3], |s| s.0);
                let o = iso_xyz_rpy(v.origin.xyz.0, v.origin.rpy.0);
                let map = |p: [f32; 3]| {
                    let q = o * nalgebra::Point3::new(
                        f64::from(p[0]) * s[0],
                        f64::from(p[1]) * s[1],
                        f64::from(p[2]) * s[2],
                    );
                    [q.x as f32, q.y as f32, q.z as f32]
                };
                for m in meshes {
                    let m = m.mapped(map);
                    collision[li].push(m.positions.clone());
                    visuals[li].push(m);
                }
            }
        }
        finish(links, joints, visuals, collision, path)
    }

    /// Pose of every link in the base frame for the 8 active joint positions.
    #[must_use]
    pub fn fk(&self, q: &[f64; 8]) -> Vec<Iso> {
        let mut poses = vec![Iso::identity(); self.links.len()];
        for (ji, j) in self.joints.iter().enumerate() {
            let qi = self
                .active
                .iter()
                .position(|&a| a == ji)
                .map_or(0.0, |k| q[k]);
            let motion = match j.kind {
                JointKind::Fixed => Iso::identity(),
                JointKind::Revolute => Iso::rotation(j.axis * qi),
                JointKind::Prismatic => {
                    Iso::translation(j.axis.x * qi, j.axis.y * qi, j.axis.z * qi)
                }
            };
            poses[j.child] = poses[j.parent] * j.origin * motion;
        }
        poses
    }

    /// The TCP (`ee_gripper_link`) pose in the base frame.
    #[must_use]
    pub fn tcp_pose(&self, q: &[f64; 8]) -> Iso {
        self.fk(q)[self.tcp]
    }

    /// Limits of the active joint `k`.
    #[must_use]
    pub fn limits(&self, k: usize) -> (f64, f64) {
        let j = &self.joints[self.active[k]];
        (j.lower, j.upper)
    }

    /// Index of a link by name.
    #[must_use]
    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l == name)
    }

    /// Damped-least-squares IK of the 6 arm joints for a TCP pose in the base frame, starting
    /// from `q0` (fingers kept). Returns the joints when position error < 1e-4 m and rotation error
    /// < 1e-3 rad within 100 iterations and inside the joint limits, otherwise `None`.
    #[must_use]
    pub fn ik(&self, target: &Iso, q0: &[f64; 8]) -> Option<[f64; 8]> {
        let mut q = *q0;
        for _ in 0..100 {
            let poses = self.fk(&q);
            let cur = poses[self.tcp];
            let ep = target.translation.vector - cur.translation.vector;
            let er = (target.rotation * cur.rotation.inverse()).scaled_axis();
            if ep.norm() < 1e-4 && er.norm() < 1e-3 {
                let inside = (0..6).all(|k| {
                    let (lo, hi) = self.limits(k);
                    q[k] >= lo - 1e-9 && q[k] <= hi + 1e-9
                });
                return inside.then_some(q);
            }
            let mut jac = nalgebra::Matrix6::<f64>::zeros();
            for k in 0..6 {
                let j = &self.joints[self.active[k]];
                let frame = poses[j.parent] * j.origin;
                let axis = frame.rotation * j.axis;
                let lin = axis.cross(&(cur.translation.vector - frame.translation.vector));
                for r in 0..3 {
                    jac[(r, k)] = lin[r];
                    jac[(r + 3, k)] = axis[r];
                }
            }
            let err = nalgebra::Vector6::new(ep.x, ep.y, ep.z, er.x, er.y, er.z);
            let lambda2 = 1e-4;
            let jjt = jac * jac.transpose() + nalgebra::Matrix6::identity() * lambda2;
            let dq = jac.transpose() * jjt.lu().solve(&err)?;
            for k in 0..6 {
                q[k] += dq[k];
            }
        }
        None
    }
}

/// Checks a finger joint value is inside its limits.
#[must_use]
pub fn clamp_finger(x: f64) -> f64 {
    x.clamp(0.015, 0.037)
}

#[cfg(test)]
mod tests {
    use super::*;

    const FLAT_Q: [f64; 8] = [
        -0.018_407_77,
        0.039_883_5,
        0.222_427_22,
        -0.004_601_94,
        1.365_242_96,
        0.001_533_98,
        0.037,
        0.037,
    ];

    #[test]
    fn builtin_fk_matches_the_reference_tcp() {
        // tcp_pose_base of simpler_reference/initial/widowx_carrot_on_plate/ep00.
        let m = RobotModel::builtin().unwrap();
        let t = m.tcp_pose(&FLAT_Q);
        let p = t.translation.vector;
        assert!(
            (p - V3::new(0.292_069, -0.006_091_47, 0.135_321)).norm() < 1e-5,
            "{p}"
        );
        let q = t.rotation;
        let r = crate::math::Quat::from_quaternion(nalgebra::Quaternion::new(
            0.686_712,
            0.005_256_95,
            0.726_866,
            -0.008_083_85,
        ));
        assert!(q.angle_to(&r) < 1e-4);
    }

    #[test]
    fn ik_recovers_a_reachable_pose() {
        let m = RobotModel::builtin().unwrap();
        let mut q = FLAT_Q;
        q[0] += 0.2;
        q[1] += 0.3;
        q[4] -= 0.2;
        let target = m.tcp_pose(&q);
        let sol = m.ik(&target, &FLAT_Q).unwrap();
        let got = m.tcp_pose(&sol);
        assert!((got.translation.vector - target.translation.vector).norm() < 1e-4);
        assert!(m.ik(&Iso::translation(2.0, 0.0, 0.0), &FLAT_Q).is_none());
    }
}
