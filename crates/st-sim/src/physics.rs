//! The rapier3d world of one episode: the table, the task objects (dynamic, density and friction
//! from the spec, collision from their convex pieces), the locked sink, and the robot: arm links as
//! kinematic bodies following the joint PD model, the two fingers as dynamic bodies on prismatic
//! joints whose force-limited PD motors grip objects by friction.

use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::prelude::*;

use crate::cooking::cooked_hull_points;
use crate::math::{Iso, Quat, V3};
use crate::planes::plane_polytope;
use crate::robot::RobotModel;

/// Physics rate.
pub const SIM_HZ: f64 = 500.0;
/// Control rate.
pub const CONTROL_HZ: f64 = 5.0;
/// Physics substeps per control step.
pub const SUBSTEPS: usize = 100;
/// Arm PD stiffness (spec).
pub const ARM_STIFFNESS: [f64; 6] = [1169.79, 730.0, 808.46, 1229.13, 1272.28, 1056.33];
/// Arm PD damping (spec).
pub const ARM_DAMPING: [f64; 6] = [330.0, 180.0, 152.12, 309.62, 201.05, 269.51];
/// Arm force limits (spec); they limit the drive force, which stays near zero for these light
/// links, so [`World::substep`] never reaches them.
pub const ARM_FORCE: [f64; 6] = [200.0, 200.0, 100.0, 100.0, 100.0, 100.0];
/// Gripper PD stiffness, damping, force limit (spec).
pub const GRIPPER_PD: [f64; 3] = [1000.0, 200.0, 60.0];
/// Object friction.
pub const OBJECT_FRICTION: f32 = 0.5;
/// Finger friction.
pub const FINGER_FRICTION: f32 = 2.0;
/// Object linear and angular damping.
pub const OBJECT_DAMPING: f32 = 0.1;
/// Object angular damping while the objects drop with their tilt locked (the first half of the
/// settle; then [`OBJECT_DAMPING`]). With x/y rotation locked it damps only the spin about the
/// vertical: landing on one vertex, an object can pick up a yaw spin that nothing in rapier stops
/// (it has no torsional friction; 60 degrees/s in eggplant episode 5, 12 degrees off by the
/// unlock).
pub const DROP_ANGULAR_DAMPING: f32 = 50.0;

/// The solver during an episode: TGS substeps per physics step and PGS sweeps per substep
/// (see [`World::new`] for why 16 and 4).
pub const EPISODE_SOLVER: Solver = Solver {
    substeps: 16,
    sweeps: 4,
};

/// The solver from the unlock to the end of the settle: PhysX's scheme, one solve per 2 ms step
/// with 25 iterations (SimplerEnv's `solver_iterations`).
///
/// How a released object rocks into its rest pose depends on how much energy each impact of its
/// rocking hull takes, and that is the solver's doing. Substepped, rapier keeps more of it than
/// PhysX: the spoon, released level, rolls -9.1, +9.9, -3.1, +4.1 degrees with 16 substeps and
/// still rocks at 0.5 s (2 to 8 substeps: much the same, or it stops on a facet at 9.4), where
/// PhysX's rolls -4.3, +5.5, -1.5, +2.1 and rests at 0.7; with one solve of 25 sweeps ours rolls
/// -5.7, +5.8, -1.1, +1.7 and rests at 0.8. With PhysX's damping 0.1 and no extra damping, and
/// the sink as PhysX's planes ([`physx_shape`]), the eggplant rolls over on the drainboard in
/// episodes 2 and 3 as the reference's does and the other ten rest where the reference's do
/// (BENCHMARKS.md, "Simulator", "Fidelity").
pub const SETTLE_SOLVER: Solver = Solver {
    substeps: 1,
    sweeps: 25,
};

/// rapier's iteration counts: TGS substeps per step and PGS sweeps per substep.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Solver {
    /// `num_solver_iterations`: substeps of each physics step.
    pub substeps: usize,
    /// `num_internal_pgs_iterations`: PGS sweeps in each substep.
    pub sweeps: usize,
}

impl Solver {
    fn apply(self, ip: &mut IntegrationParameters) {
        ip.num_solver_iterations = self.substeps;
        ip.num_internal_pgs_iterations = self.sweeps;
    }
}

const G_ROBOT: Group = Group::GROUP_1;
const G_OBJECT: Group = Group::GROUP_2;
const G_STATIC: Group = Group::GROUP_3;
/// The sink task's basket target: it collides with the scenery's full hulls, not with its planes
/// (see [`World::add_full_hulls`]).
const G_TARGET: Group = Group::GROUP_4;
/// The scenery's full hulls, for the basket target alone.
const G_FULL_HULLS: Group = Group::GROUP_5;

/// Collision groups of a robot link (fingers also touch the scenery).
fn link_groups(is_finger: bool) -> InteractionGroups {
    InteractionGroups::new(
        G_ROBOT,
        G_OBJECT | G_TARGET | if is_finger { G_STATIC } else { Group::NONE },
        InteractionTestMode::And,
    )
}

/// Converts a transform to rapier's pose.
#[must_use]
pub fn to_rapier(iso: &Iso) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation;
    Pose::from_parts(
        Vector::new(t.x as f32, t.y as f32, t.z as f32),
        Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize(),
    )
}

/// Converts rapier's pose to a transform.
#[must_use]
pub fn from_rapier(p: &Pose) -> Iso {
    let t = p.translation;
    let q = p.rotation;
    Iso::from_parts(
        nalgebra::Translation3::new(f64::from(t.x), f64::from(t.y), f64::from(t.z)),
        Quat::from_quaternion(nalgebra::Quaternion::new(
            f64::from(q.w),
            f64::from(q.x),
            f64::from(q.y),
            f64::from(q.z),
        )),
    )
}

/// A convex-compound shape built once per model from its pieces: each piece's hull as PhysX
/// cooks it ([`cooked_hull_points`]) when `cook` is set, else its full convex hull.
pub fn compound_shape(pieces: &[Vec<[f32; 3]>], cook: bool) -> Option<SharedShape> {
    compound_of(pieces, |p| {
        if cook {
            cooked_hull_points(p)
        } else {
            p.to_vec()
        }
    })
}

/// The pieces as PhysX's contact generation sees them: each bounded by the planes of its cooked
/// polygons ([`plane_polytope`]).
pub fn physx_shape(pieces: &[Vec<[f32; 3]>]) -> Option<SharedShape> {
    compound_of(pieces, plane_polytope)
}

fn compound_of(
    pieces: &[Vec<[f32; 3]>],
    hull: impl Fn(&[[f32; 3]]) -> Vec<[f32; 3]>,
) -> Option<SharedShape> {
    let mut parts = Vec::new();
    for p in pieces {
        let pts: Vec<Vector> = hull(p)
            .iter()
            .map(|v| Vector::new(v[0], v[1], v[2]))
            .collect();
        if let Some(s) = SharedShape::convex_hull(&pts) {
            parts.push((Pose::identity(), s));
        }
    }
    match parts.len() {
        0 => None,
        1 => parts.pop().map(|(_, s)| s),
        _ => Some(SharedShape::compound(parts)),
    }
}

/// Depth (metres) within which hull points count as the finger's inner pad.
const PAD_TOLERANCE: f32 = 5e-5;

/// The collision shape of a finger: the convex hull of its pieces with the inner pad (the points
/// within 0.05 mm of the extreme along `inward`, the closing direction in the link frame) replaced
/// by the four corners of their bounding rectangle.
///
/// The WidowX finger's pad is a 3.8 x 23.8 mm rectangle with rounded corners. parry merges
/// adjacent hull triangles whose normals differ by less than about 1.5 degrees into one face and
/// keeps the first triangle's normal, so the rounded corners chain the slanted face from the pad
/// to the fingertip into one non-planar face whose normal leans 3.3 degrees sideways (mirrored on
/// the other finger). Its contact with a cube's edge then collapses to one point at one end of the
/// edge on each finger, at opposite ends: a couple that twists a squeezed cube about the vertical
/// until its diagonal pries the fingers open. Square corners (at most 0.7 mm more material) give
/// planar faces and two-point line contacts, as PhysX's patch contacts do.
pub fn finger_shape(pieces: &[Vec<[f32; 3]>], inward: [f32; 3]) -> Option<SharedShape> {
    let d = Vector::new(inward[0], inward[1], inward[2]).normalize_or_zero();
    if d == Vector::ZERO {
        return compound_shape(pieces, true);
    }
    // The two link axes across `inward` (it is along a link axis for the WidowX).
    let k = (0..3)
        .max_by(|&a, &b| d[a].abs().total_cmp(&d[b].abs()))
        .unwrap_or(1);
    let axes = [Vector::X, Vector::Y, Vector::Z];
    let (u, v) = (axes[(k + 1) % 3], axes[(k + 2) % 3]);
    let mut pts: Vec<Vector> = pieces
        .iter()
        .flatten()
        .map(|p| Vector::new(p[0], p[1], p[2]))
        .collect();
    let depth = pts
        .iter()
        .map(|p| p.dot(d))
        .fold(f32::NEG_INFINITY, f32::max);
    if !depth.is_finite() {
        return None;
    }
    let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
    for p in pts.iter().filter(|p| p.dot(d) > depth - PAD_TOLERANCE) {
        for (i, a) in [u, v].iter().enumerate() {
            lo[i] = lo[i].min(p.dot(*a));
            hi[i] = hi[i].max(p.dot(*a));
        }
    }
    pts.retain(|p| p.dot(d) <= depth - PAD_TOLERANCE);
    for a in [lo[0], hi[0]] {
        for b in [lo[1], hi[1]] {
            // The pad's plane, off the link axes' plane by `depth` along `d`.
            let p = u * a + v * b;
            pts.push(p + d * (depth - p.dot(d)));
        }
    }
    SharedShape::convex_hull(&pts)
}

/// How an object takes part in the physics.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BodyKind {
    /// Dynamic.
    Dynamic,
    /// Locked scenery.
    Fixed,
}

/// A scene object in the world.
#[derive(Clone, Debug)]
pub struct ObjectBody {
    /// Rigid body.
    pub body: RigidBodyHandle,
    /// Its collider.
    pub collider: ColliderHandle,
}

/// The world of one episode.
pub struct World {
    /// rapier's world.
    pub world: PhysicsWorld,
    /// Robot base pose in the world.
    pub base: Iso,
    /// Body of each robot link (index as in [`RobotModel::links`]).
    pub link_bodies: Vec<RigidBodyHandle>,
    /// Collider of each robot link, when it has one.
    pub link_colliders: Vec<Option<ColliderHandle>>,
    /// Link indices of the left and right fingers.
    pub finger_links: [usize; 2],
    /// Prismatic joints of the fingers.
    pub finger_joints: [ImpulseJointHandle; 2],
    /// Objects, in the order they were added.
    pub objects: Vec<ObjectBody>,
    /// Arm joint positions of the PD model.
    pub arm_q: [f64; 6],
    /// Arm joint targets.
    pub arm_target: [f64; 6],
    /// Finger target (metres).
    pub finger_target: f64,
}

impl World {
    /// A world with the table top at `table_z` and the robot at `base` with joints `q`.
    #[must_use]
    pub fn new(
        table_z: f64,
        base: Iso,
        robot: &RobotModel,
        q: &[f64; 8],
        shapes: &[Option<SharedShape>],
    ) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = (1.0 / SIM_HZ) as f32;
        // PhysX keeps resting contacts within a fraction of a millimetre; rapier's default allows
        // 1 mm of penetration, enough to tilt a carrot off a 6 mm plate onto the table.
        world.integration_parameters.normalized_allowed_linear_error = 1e-4;
        world.integration_parameters.contact_softness = SpringCoefficients::new(120.0, 10.0);
        world.integration_parameters.static_contact_softness = SpringCoefficients::new(120.0, 10.0);
        // EPISODE_SOLVER: 8 substeps leave a grasped eggplant slipping out of the fingers during
        // the carry in 3 of the 24 episodes (the expert's SR 21/24); 16 hold it (24/24) for 1-2 ms
        // more physics per control step. With one PGS sweep per substep (rapier's default) the
        // fingers' squeeze does not converge, and a gripped cube creeps in yaw between them: 4
        // degrees during the close and 30 by the place in stack ep0, until it drops off the
        // target, where SimplerEnv's stays within 1.6 degrees; 4 sweeps hold it within 2 degrees
        // (the stack expert's SR 22/24 -> 24/24) for ~1.5 ms per control step.
        EPISODE_SOLVER.apply(&mut world.integration_parameters);
        // Contact recycling keeps points stale by up to 5 cm and clustering moves the impulses out of
        // the manifolds; at the centimetre scale of these objects both make resting bodies creep.
        world.integration_parameters.contact_recycling = false;
        world.integration_parameters.contact_clustering = false;
        world.integration_parameters.friction_model = FrictionModel::Coulomb;
        let table =
            RigidBodyBuilder::fixed().translation(Vector::new(-0.1, 0.0, table_z as f32 - 0.05));
        let table_col = ColliderBuilder::cuboid(0.7, 0.7, 0.05)
            .friction(OBJECT_FRICTION)
            .restitution(0.0)
            .collision_groups(InteractionGroups::new(
                G_STATIC,
                G_ROBOT | G_OBJECT | G_TARGET,
                InteractionTestMode::And,
            ));
        world.insert(table, table_col);
        let poses = robot.fk(q);
        let left = robot.link_index("left_finger_link").unwrap_or(0);
        let right = robot.link_index("right_finger_link").unwrap_or(0);
        let fingers_link = robot.link_index("fingers_link").unwrap_or(0);
        let mut link_bodies = Vec::new();
        let mut link_colliders = Vec::new();
        for (li, shape) in shapes.iter().enumerate() {
            let pose = to_rapier(&(base * poses[li]));
            let is_finger = li == left || li == right;
            let rb = if is_finger {
                RigidBodyBuilder::dynamic()
                    .pose(pose)
                    .gravity_scale(0.0)
                    .can_sleep(false)
            } else {
                RigidBodyBuilder::kinematic_position_based().pose(pose)
            };
            let h = world.insert_body(rb);
            let ch = shape.as_ref().map(|s| {
                let mut cb = ColliderBuilder::new(s.clone())
                    .friction(if is_finger {
                        FINGER_FRICTION
                    } else {
                        OBJECT_FRICTION
                    })
                    .restitution(0.0)
                    .collision_groups(link_groups(is_finger));
                if is_finger {
                    cb = cb.density(2000.0);
                }
                world.insert_collider(cb, Some(h))
            });
            if is_finger && ch.is_none() {
                // A finger needs mass even without a mesh.
                let cb = ColliderBuilder::ball(0.005).sensor(true).density(2000.0);
                world.insert_collider(cb, Some(h));
            }
            link_bodies.push(h);
            link_colliders.push(ch);
        }
        let mut finger_joints = Vec::new();
        for (li, k) in [(left, 6usize), (right, 7)] {
            let axis = robot
                .joints
                .iter()
                .find(|j| j.child == li)
                .map_or(V3::y(), |j| j.axis);
            let ax = Vector::new(axis.x as f32, axis.y as f32, axis.z as f32);
            let joint = PrismaticJointBuilder::new(ax)
                .limits([0.015, 0.037])
                .motor_model(MotorModel::ForceBased)
                .motor_position(q[k] as f32, GRIPPER_PD[0] as f32, GRIPPER_PD[1] as f32)
                .motor_max_force(GRIPPER_PD[2] as f32);
            let jh = world.insert_impulse_joint(link_bodies[fingers_link], link_bodies[li], joint);
            finger_joints.push(jh);
        }
        let finger_joints = [finger_joints[0], finger_joints[1]];
        Self {
            world,
            base,
            link_bodies,
            link_colliders,
            finger_links: [left, right],
            finger_joints,
            objects: Vec::new(),
            arm_q: [q[0], q[1], q[2], q[3], q[4], q[5]],
            arm_target: [q[0], q[1], q[2], q[3], q[4], q[5]],
            finger_target: q[6],
        }
    }

    /// Adds an object at `pose` with its mass properties ([`crate::mass::mass_properties`]),
    /// friction 0.5 and damping 0.1.
    pub fn add_object(
        &mut self,
        shape: &SharedShape,
        mass: MassProperties,
        pose: &Iso,
        kind: BodyKind,
    ) -> usize {
        let rb = match kind {
            BodyKind::Dynamic => RigidBodyBuilder::dynamic()
                .linear_damping(OBJECT_DAMPING)
                .angular_damping(OBJECT_DAMPING),
            BodyKind::Fixed => RigidBodyBuilder::fixed(),
        }
        .pose(to_rapier(pose));
        let cb = ColliderBuilder::new(shape.clone())
            .mass_properties(mass)
            .friction(OBJECT_FRICTION)
            .restitution(0.0)
            .collision_groups(InteractionGroups::new(
                if kind == BodyKind::Fixed {
                    G_STATIC
                } else {
                    G_OBJECT
                },
                G_ROBOT
                    | G_OBJECT
                    | if kind == BodyKind::Fixed {
                        Group::NONE
                    } else {
                        G_STATIC | G_TARGET
                    },
                InteractionTestMode::And,
            ));
        let (body, collider) = self.world.insert(rb, cb);
        self.objects.push(ObjectBody { body, collider });
        self.objects.len() - 1
    }

    /// Gives fixed object `scenery` a second shape, its `full` hulls, that only the basket target
    /// ([`World::make_basket_target`]) collides with.
    pub fn add_full_hulls(&mut self, scenery: usize, full: &SharedShape) {
        let cb = ColliderBuilder::new(full.clone())
            .friction(OBJECT_FRICTION)
            .restitution(0.0)
            .collision_groups(InteractionGroups::new(
                G_FULL_HULLS,
                G_TARGET,
                InteractionTestMode::And,
            ));
        let body = self.objects[scenery].body;
        self.world.insert_collider(cb, Some(body));
    }

    /// Makes dynamic object `i` collide with the scenery's full hulls instead of its planes (the
    /// robot, the other objects and the table as before).
    pub fn make_basket_target(&mut self, i: usize) {
        let groups = InteractionGroups::new(
            G_TARGET,
            G_ROBOT | G_OBJECT | G_STATIC | G_FULL_HULLS,
            InteractionTestMode::And,
        );
        if let Some(col) = self.world.colliders.get_mut(self.objects[i].collider) {
            col.set_collision_groups(groups);
        }
    }

    /// Turns the robot's collisions off (while the objects settle, SimplerEnv moves the robot far
    /// away) or back on.
    pub fn robot_collisions(&mut self, on: bool) {
        for (li, c) in self.link_colliders.iter().enumerate() {
            let Some(c) = c else { continue };
            let is_finger = self.finger_links.contains(&li);
            let groups = if on {
                link_groups(is_finger)
            } else {
                InteractionGroups::new(Group::NONE, Group::NONE, InteractionTestMode::And)
            };
            if let Some(col) = self.world.colliders.get_mut(*c) {
                col.set_collision_groups(groups);
            }
        }
    }

    /// Locks or unlocks the x/y rotations of every dynamic object (the settle procedure).
    pub fn lock_tilt(&mut self, locked: bool) {
        let axes = if locked {
            LockedAxes::ROTATION_LOCKED_X | LockedAxes::ROTATION_LOCKED_Y
        } else {
            LockedAxes::empty()
        };
        self.for_each_dynamic_object(|b| b.set_locked_axes(axes, true));
    }

    /// Zeroes the linear and angular velocity of every dynamic object (SimplerEnv does so when
    /// it unlocks the objects' tilt during the settle).
    pub fn stop_objects(&mut self) {
        self.for_each_dynamic_object(|b| {
            b.set_linvel(Vector::ZERO, true);
            b.set_angvel(Vector::ZERO, true);
        });
    }

    /// Sets rapier's iteration counts (the settle and the episode use different ones).
    pub fn set_solver(&mut self, solver: Solver) {
        solver.apply(&mut self.world.integration_parameters);
    }

    /// Sets the angular damping of every dynamic object.
    pub fn set_object_angular_damping(&mut self, damping: f32) {
        self.for_each_dynamic_object(|b| b.set_angular_damping(damping));
    }

    fn for_each_dynamic_object(&mut self, mut f: impl FnMut(&mut RigidBody)) {
        for o in &self.objects {
            if let Some(b) = self.world.bodies.get_mut(o.body) {
                if b.is_dynamic() {
                    f(b);
                }
            }
        }
    }

    /// World pose of object `i`.
    #[must_use]
    pub fn object_pose(&self, i: usize) -> Iso {
        self.world
            .bodies
            .get(self.objects[i].body)
            .map_or(Iso::identity(), |b| from_rapier(b.position()))
    }

    /// World angular velocity of object `i` (rad/s).
    #[must_use]
    pub fn object_angvel(&self, i: usize) -> V3 {
        self.world
            .bodies
            .get(self.objects[i].body)
            .map_or(V3::zeros(), |b| {
                let w = b.angvel();
                V3::new(f64::from(w.x), f64::from(w.y), f64::from(w.z))
            })
    }

    /// World centre of mass of object `i`.
    #[must_use]
    pub fn object_com(&self, i: usize) -> V3 {
        self.world
            .bodies
            .get(self.objects[i].body)
            .map_or(V3::zeros(), |b| {
                let c = b.center_of_mass();
                V3::new(f64::from(c.x), f64::from(c.y), f64::from(c.z))
            })
    }

    /// Linear and angular speeds summed over the objects (SimplerEnv's test for a longer settle).
    #[must_use]
    pub fn object_speed_sums(&self) -> (f64, f64) {
        let mut lin = 0.0f64;
        let mut ang = 0.0f64;
        for o in &self.objects {
            if let Some(b) = self.world.bodies.get(o.body) {
                lin += f64::from(b.linvel().length());
                ang += f64::from(b.angvel().length());
            }
        }
        (lin, ang)
    }

    /// Finger joint positions measured from the bodies.
    #[must_use]
    pub fn finger_q(&self, robot: &RobotModel) -> [f64; 2] {
        let fl = robot.link_index("fingers_link").unwrap_or(0);
        let Some(parent) = self.world.bodies.get(self.link_bodies[fl]) else {
            return [0.0; 2];
        };
        let pp = from_rapier(parent.position());
        let mut out = [0.0; 2];
        for (k, &li) in self.finger_links.iter().enumerate() {
            if let Some(b) = self.world.bodies.get(self.link_bodies[li]) {
                let rel = pp.inverse() * from_rapier(b.position());
                let axis = robot
                    .joints
                    .iter()
                    .find(|j| j.child == li)
                    .map_or(V3::y(), |j| j.axis);
                out[k] = rel.translation.vector.dot(&axis);
            }
        }
        out
    }

    /// The 8 joint positions (arm from the PD model, fingers measured).
    #[must_use]
    pub fn qpos(&self, robot: &RobotModel) -> [f64; 8] {
        let f = self.finger_q(robot);
        let a = self.arm_q;
        [a[0], a[1], a[2], a[3], a[4], a[5], f[0], f[1]]
    }

    /// Sets the finger motor targets.
    pub fn set_finger_target(&mut self, target: f64) {
        self.finger_target = target;
        for jh in self.finger_joints {
            if let Some(j) = self.world.impulse_joints.get_mut(jh, true) {
                j.data.set_motor_position(
                    JointAxis::LinX,
                    target as f32,
                    GRIPPER_PD[0] as f32,
                    GRIPPER_PD[1] as f32,
                );
            }
        }
    }

    /// One physics substep: the arm joints move under the force-limited PD law (overdamped:
    /// `d * qdot = clamp(k * (target - q), +-f)`), the arm links follow kinematically, then rapier
    /// steps the objects and fingers.
    pub fn substep(&mut self, robot: &RobotModel) {
        let dt = 1.0 / SIM_HZ;
        for k in 0..6 {
            // A PD drive on a link of negligible inertia (gravity balanced, as ManiSkill's
            // `balance_passive_force`): the drive force K e - D qdot stays near zero, so the joint
            // moves at qdot = K e / D. The drive's force limit clamps that force, not K e, so
            // it never binds here; clamping K e instead made the wrist lag the reference
            // rollouts 3x and turn during the grasp.
            let rate = ARM_STIFFNESS[k] / ARM_DAMPING[k];
            self.arm_q[k] += rate * (self.arm_target[k] - self.arm_q[k]) * dt;
        }
        let a = self.arm_q;
        let q = [a[0], a[1], a[2], a[3], a[4], a[5], 0.0, 0.0];
        let poses = robot.fk(&q);
        for (li, &h) in self.link_bodies.iter().enumerate() {
            if self.finger_links.contains(&li) {
                continue;
            }
            if let Some(b) = self.world.bodies.get_mut(h) {
                b.set_next_kinematic_position(to_rapier(&(self.base * poses[li])));
            }
        }
        self.world.step();
    }

    /// The contact impulse (on `a`, world frame) summed over the last substep's contacts between
    /// collider `a` and collider `b`.
    #[must_use]
    pub fn pair_impulse(&self, a: ColliderHandle, b: ColliderHandle) -> V3 {
        let Some(pair) = self.world.narrow_phase.contact_pair(a, b) else {
            return V3::zeros();
        };
        let sign = if pair.collider1 == a { -1.0 } else { 1.0 };
        let mut total = V3::zeros();
        for m in pair.manifolds() {
            let n = m.data.normal;
            let lambda: f32 = m.points.iter().map(|p| p.data.impulse).sum();
            total +=
                V3::new(f64::from(n.x), f64::from(n.y), f64::from(n.z)) * f64::from(lambda) * sign;
        }
        total
    }

    /// Whether collider `a` touches anything outside `allowed` with an impulse above `min`.
    #[must_use]
    pub fn touches_other_than(
        &self,
        a: ColliderHandle,
        allowed: &[ColliderHandle],
        min: f64,
    ) -> bool {
        for pair in self.world.narrow_phase.contact_pairs_with(a) {
            let other = if pair.collider1 == a {
                pair.collider2
            } else {
                pair.collider1
            };
            if allowed.contains(&other) {
                continue;
            }
            let mut total = 0.0f64;
            for m in pair.manifolds() {
                for p in &m.points {
                    total += f64::from(p.data.impulse);
                }
            }
            if total.abs() > min {
                return true;
            }
        }
        false
    }

    /// World pose of every robot link (arm from the PD model, fingers from their bodies).
    #[must_use]
    pub fn link_poses(&self, robot: &RobotModel) -> Vec<Iso> {
        let q = self.qpos(robot);
        robot.fk(&q).into_iter().map(|p| self.base * p).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_finger_pad_gets_square_corners_and_keeps_its_depth() {
        // A slab whose inner (-y) pad is a rounded rectangle: x within +-2 mm, z within +-12 mm.
        let mut pts = vec![];
        for x in [-0.01f32, 0.04] {
            for z in [-0.013f32, 0.013] {
                pts.push([x, -0.009, z]);
                pts.push([x, 0.005, z]);
            }
        }
        for k in 0..16 {
            let a = k as f32 / 16.0 * std::f32::consts::TAU;
            let (x, z) = (0.0015 * a.cos(), 0.0115 * a.sin());
            pts.push([x.clamp(-0.002, 0.002), -0.011, z.clamp(-0.012, 0.012)]);
        }
        let shape = finger_shape(&[pts], [0.0, -1.0, 0.0]).unwrap();
        let hull = shape.as_convex_polyhedron().unwrap();
        let pad: Vec<_> = hull.points().iter().filter(|p| p.y < -0.0109).collect();
        assert_eq!(pad.len(), 4, "{pad:?}");
        for p in pad {
            assert!((p.x.abs() - 0.0015).abs() < 1e-6 && (p.z.abs() - 0.0115).abs() < 1e-6);
            assert!((p.y + 0.011).abs() < 1e-7);
        }
        let face = hull
            .faces()
            .iter()
            .find(|f| f.normal.y < -0.999)
            .expect("a flat pad face");
        assert_eq!(face.num_vertices_or_edges, 4);
    }
}
