//! The environment: `reset(task, episode_id, seed)` builds, drops and settles the scene;
//! `step(action)` runs the spec's controller (delta EE target in base axes, IK, PD) for 100
//! physics substeps, evaluates the metrics and renders the observation.

use std::collections::BTreeMap;
use std::sync::{Arc, OnceLock};

use rapier3d::prelude::{MassProperties, SharedShape};
use st_core::{Action, DepthMap, Intrinsics, Pose, Rgb8Image};

use crate::assets::{load_background, load_info, load_object, AssetSource, ModelInfo, ObjectModel};
use crate::camera::Camera;
use crate::diagnostics::{SettleSample, SettleTrace};
use crate::error::{Result, SimError};
use crate::layouts::LayoutSet;
use crate::mass::mass_properties;
use crate::math::{to_pose, Iso, Quat, V3};
use crate::mesh::RenderMesh;
use crate::metrics::{bbox_world, finger_flag, moved_flags, OnTarget, StepFlags};
use crate::physics::{
    compound_shape, finger_shape, physx_shape, BodyKind, World, DROP_ANGULAR_DAMPING,
    EPISODE_SOLVER, OBJECT_DAMPING, SETTLE_SOLVER, SUBSTEPS,
};
use crate::render::{label, DrawItem, Frame, Layer};
use crate::robot::{JointKind, RobotModel};
use crate::tasks::{sink_pose, Task};

/// Background colour without a background photo (primitive scenes).
const PLAIN: [u8; 3] = [150, 150, 155];

/// Drops the objects with x/y rotation locked for 0.5 s, unlocks and stops them (zero
/// velocities, as SimplerEnv does) and settles them 0.5 s under [`SETTLE_SOLVER`], +1.5 s if
/// their speeds sum to more than 1 mm/s or 0.01 rad/s; `trace` records object `traced` from the
/// unlock on.
fn drop_and_settle(
    world: &mut World,
    robot: &RobotModel,
    traced: usize,
    mut trace: Option<&mut SettleTrace>,
) {
    world.robot_collisions(false);
    world.set_object_angular_damping(DROP_ANGULAR_DAMPING);
    world.lock_tilt(true);
    for _ in 0..250 {
        world.substep(robot);
    }
    world.lock_tilt(false);
    world.stop_objects();
    world.set_object_angular_damping(OBJECT_DAMPING);
    world.set_solver(SETTLE_SOLVER);
    if let Some(t) = trace.as_deref_mut() {
        t.unlock = world.object_pose(traced);
    }
    let mut settle = |world: &mut World, steps: usize| {
        for _ in 0..steps {
            world.substep(robot);
            if let Some(t) = trace.as_deref_mut() {
                t.steps.push(SettleSample {
                    pose: world.object_pose(traced),
                    angvel: world.object_angvel(traced),
                });
            }
        }
    };
    settle(world, 250);
    let (lin, ang) = world.object_speed_sums();
    if lin > 1e-3 || ang > 1e-2 {
        settle(world, 750);
    }
    world.set_solver(EPISODE_SOLVER);
    world.robot_collisions(true);
}

/// Gripper command `-1..1` to finger target (spec: linear onto 0.014..0.038 m).
#[must_use]
pub fn gripper_to_finger(g: f64) -> f64 {
    0.014 + (g + 1.0) / 2.0 * (0.038 - 0.014)
}

/// The new controller target: `T(dp) * T(p) * dR * T(p)^-1 * previous`, all in the base frame,
/// `p` the current TCP position.
#[must_use]
pub fn compose_target(prev: &Iso, tcp_now: &V3, dp: &V3, drot: &V3) -> Iso {
    let r = Quat::from_scaled_axis(*drot);
    let about = Iso::translation(tcp_now.x, tcp_now.y, tcp_now.z)
        * Iso::from_parts(nalgebra::Translation3::identity(), r)
        * Iso::translation(-tcp_now.x, -tcp_now.y, -tcp_now.z);
    Iso::translation(dp.x, dp.y, dp.z) * about * prev
}

/// How far (metres) an object may end up from where it was dropped, in xy, and below the table
/// top, before its layout counts as invalid.
const SETTLE_LIMITS: (f64, f64) = (0.06, 0.08);

/// Checks that both objects of a freshly settled layout rest near where they were dropped and not
/// below the table top (an object that slid away, fell off or was knocked over by the other one
/// makes the layout invalid).
pub fn check_settled(
    task: Task,
    layouts: LayoutSet,
    episode_id: usize,
    lay: &crate::tasks::Layout,
    src: &Iso,
    tgt: &Iso,
) -> Result<()> {
    for (name, drop, rest) in [("source", &lay.source, src), ("target", &lay.target, tgt)] {
        let d = drop.translation.vector - rest.translation.vector;
        let z = rest.translation.vector.z;
        if d.xy().norm() > SETTLE_LIMITS.0 || z < task.table_z() - SETTLE_LIMITS.1 {
            return Err(SimError::Invalid(format!(
                "layout {layouts} episode {episode_id} of {}: the {name} did not settle on the \
                 table (dropped at {:?}, rests at {:?})",
                task.alias(),
                drop.translation.vector.xy(),
                rest.translation.vector
            )));
        }
    }
    Ok(())
}

/// Environment options.
#[derive(Clone, Debug)]
pub struct EnvConfig {
    /// Where scenes come from.
    pub assets: AssetSource,
    /// Image size (640x480 by default; intrinsics scale with it).
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// Render an observation on every step (off for fast rollouts).
    pub render: bool,
    /// Which layouts [`Env::reset`]'s episode ids index.
    pub layouts: LayoutSet,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            assets: AssetSource::default_source(),
            width: 640,
            height: 480,
            render: true,
            layouts: LayoutSet::Canonical,
        }
    }
}

/// What the environment shows after reset and each step.
#[derive(Clone, Debug)]
pub struct Observation {
    /// Colour image (empty 0x0 when rendering is off).
    pub rgb: Rgb8Image,
    /// z-depth in metres, 0 where nothing was hit.
    pub depth: DepthMap,
    /// Segmentation: 0 background, 1 robot, 2 source, 3 target, 4 other task actors.
    pub seg: Vec<u8>,
    /// Intrinsics of the images.
    pub intrinsics: Intrinsics,
    /// Camera-to-world pose (OpenCV axes).
    pub camera_pose: Pose,
    /// TCP (`ee_gripper_link`) pose in the base frame.
    pub tcp_pose: Pose,
    /// Controller target pose in the base frame.
    pub tcp_target: Pose,
    /// Joint positions (6 arm joints, 2 fingers).
    pub qpos: [f64; 8],
    /// The task's instruction.
    pub instruction: String,
}

/// What one step reports besides the observation.
#[derive(Clone, Debug)]
pub struct StepInfo {
    /// Step index, 1-based.
    pub t: usize,
    /// Metric flags.
    pub flags: StepFlags,
    /// Whether the horizon is reached.
    pub truncated: bool,
    /// Whether IK failed for this step's target (the joints kept their targets).
    pub ik_failed: bool,
}

/// Privileged state (for experts, replay records, state.json).
#[derive(Clone, Debug)]
pub struct PrivilegedState {
    /// Robot base pose in the world.
    pub base: Iso,
    /// TCP pose in the base frame.
    pub tcp_base: Iso,
    /// Controller target in the base frame.
    pub tcp_target_base: Iso,
    /// Joint positions.
    pub qpos: [f64; 8],
    /// Source pose in the world.
    pub source: Iso,
    /// Target pose in the world.
    pub target: Iso,
    /// Source pose right after settling.
    pub source_settled: Iso,
    /// Target pose right after settling.
    pub target_settled: Iso,
    /// Source centre of mass in the world.
    pub source_com: V3,
    /// Target centre of mass in the world.
    pub target_com: V3,
    /// Link poses in the world by name.
    pub links: Vec<(String, Iso)>,
    /// The fingers' joint target (0.038 open .. 0.014 closed, [`gripper_to_finger`]).
    pub finger_target: f64,
    /// The metric flags of the last step (all false after reset).
    pub flags: StepFlags,
}

struct LoadedObject {
    model: ObjectModel,
    shape: SharedShape,
    /// Fixed scenery's full hulls, for the basket target ([`World::add_full_hulls`]).
    full: Option<SharedShape>,
    /// Mass properties at the model's density, computed once: parry's lose the principal frame
    /// of small objects ([`crate::mass`]).
    mass: MassProperties,
}

struct Episode {
    task: Task,
    episode_id: usize,
    seed: u64,
    world: World,
    camera: Camera,
    src: usize,
    tgt: usize,
    others: Vec<usize>,
    settled: Vec<Iso>,
    src_bbox: V3,
    tgt_bbox: V3,
    target: Iso,
    t: usize,
    streak: usize,
    /// The last step's flags.
    flags: StepFlags,
    /// The scenery that never moves, drawn once on the first render.
    scenery: OnceLock<Layer>,
}

/// The simulator.
pub struct Env {
    cfg: EnvConfig,
    robot: RobotModel,
    robot_shapes: Vec<Option<SharedShape>>,
    /// Links whose pose never changes (fixed joints all the way to the base).
    fixed_links: Vec<bool>,
    info: BTreeMap<String, ModelInfo>,
    objects: BTreeMap<String, Arc<LoadedObject>>,
    backgrounds: BTreeMap<&'static str, Option<Rgb8Image>>,
    table: Vec<RenderMesh>,
    ep: Option<Episode>,
}

impl Env {
    /// Loads the robot (and, lazily per task, the objects) from the configured assets.
    pub fn new(cfg: EnvConfig) -> Result<Self> {
        if cfg.width == 0 || cfg.height == 0 || cfg.width > 4096 || cfg.height > 4096 {
            return Err(SimError::Invalid(format!(
                "image size {}x{} is out of range 1..4096",
                cfg.width, cfg.height
            )));
        }
        if let AssetSource::Folder(root) = &cfg.assets {
            if !root.is_dir() {
                return Err(SimError::MissingAsset {
                    root: root.clone(),
                    what: "the assets folder itself".into(),
                    path: root.clone(),
                });
            }
        }
        let robot = RobotModel::load(&cfg.assets)?;
        let robot_shapes = robot
            .collision
            .iter()
            .enumerate()
            .map(
                |(li, p)| match robot.joints.iter().find(|j| j.child == li) {
                    Some(j) if j.kind == JointKind::Prismatic => {
                        // A finger closes against its joint axis.
                        let a = -j.axis;
                        finger_shape(p, [a.x as f32, a.y as f32, a.z as f32])
                    }
                    _ => compound_shape(p, true),
                },
            )
            .collect();
        let mut fixed_links = vec![false; robot.links.len()];
        if let Some(root) = fixed_links.first_mut() {
            *root = true;
        }
        for j in &robot.joints {
            fixed_links[j.child] = fixed_links[j.parent] && j.kind == JointKind::Fixed;
        }
        let info = match &cfg.assets {
            AssetSource::Folder(root) => load_info(root)?,
            AssetSource::Primitives => BTreeMap::new(),
        };
        let table = vec![RenderMesh::cuboid([1.4, 1.4, 0.1], [0.55, 0.33, 0.2])];
        Ok(Self {
            cfg,
            robot,
            robot_shapes,
            fixed_links,
            info,
            objects: BTreeMap::new(),
            backgrounds: BTreeMap::new(),
            table,
            ep: None,
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// The robot model.
    #[must_use]
    pub fn robot(&self) -> &RobotModel {
        &self.robot
    }

    /// Turns per-step rendering on or off.
    pub fn set_render(&mut self, on: bool) {
        self.cfg.render = on;
    }

    /// Loads (once) the model `name` that enters the scene as `kind`. A dynamic object collides
    /// with its pieces as PhysX cooks them ([`compound_shape`]); fixed scenery (the sink) with the
    /// planes of PhysX's polygons of them ([`physx_shape`]), and, for the basket target only,
    /// with their full hulls: with PhysX's planes the target lands on the basket's rims, as it
    /// does in a PhysX re-run, where the reference's slides in (BENCHMARKS.md, "Fidelity").
    fn object(&mut self, name: &str, kind: BodyKind) -> Result<Arc<LoadedObject>> {
        if let Some(o) = self.objects.get(name) {
            return Ok(o.clone());
        }
        let model = load_object(&self.cfg.assets, &self.info, name)?;
        let path = match &self.cfg.assets {
            AssetSource::Folder(r) => r.join("custom/models").join(name).join("collision.obj"),
            AssetSource::Primitives => name.into(),
        };
        let no_hull = || SimError::Asset {
            path: path.clone(),
            message: "collision pieces have no convex hull".into(),
        };
        let (shape, full) = match kind {
            BodyKind::Dynamic => (compound_shape(&model.collision, true), None),
            BodyKind::Fixed => (
                physx_shape(&model.collision),
                compound_shape(&model.collision, false),
            ),
        };
        let shape = shape.ok_or_else(no_hull)?;
        let mass = mass_properties(&shape, model.info.density);
        let o = Arc::new(LoadedObject {
            model,
            shape,
            full,
            mass,
        });
        self.objects.insert(name.to_string(), o.clone());
        Ok(o)
    }

    /// Starts episode `episode_id` (0..24) of `task`: places the robot, drops the objects with
    /// x/y rotation locked, settles 0.5 s, unlocks and stops them (zero velocities, as
    /// SimplerEnv does), settles 0.5 s under PhysX's solver scheme ([`SETTLE_SOLVER`]), +1.5 s if
    /// the objects' speeds sum to more than 1 mm/s or 0.01 rad/s.
    /// The layout is fixed by the episode id within [`EnvConfig::layouts`] (an error when an
    /// object does not settle on the table, [`check_settled`]); `seed` is recorded with the
    /// episode (the settle is deterministic, so equal inputs give bit-identical results).
    pub fn reset(&mut self, task: Task, episode_id: usize, seed: u64) -> Result<Observation> {
        self.reset_traced(task, episode_id, seed, None)
    }

    /// Resets to episode `episode_id` of `task` as [`Env::reset`] does (seed 0) and returns the
    /// source object's settle from the unlock on, for comparison with PhysX's
    /// (`tools/physx/settle.py`, which takes [`SettleTrace::unlock`] as its `"unlock"` pose). A
    /// diagnostic of the simulator's fidelity, not a part of an episode.
    pub fn settle_trace(&mut self, task: Task, episode_id: usize) -> Result<SettleTrace> {
        let mut trace = SettleTrace::default();
        self.reset_traced(task, episode_id, 0, Some(&mut trace))?;
        Ok(trace)
    }

    fn reset_traced(
        &mut self,
        task: Task,
        episode_id: usize,
        seed: u64,
        trace: Option<&mut SettleTrace>,
    ) -> Result<Observation> {
        let lay = self.cfg.layouts.layout(task, episode_id)?;
        let (src_name, tgt_name) = task.models();
        let src = self.object(src_name, BodyKind::Dynamic)?;
        let tgt = self.object(tgt_name, BodyKind::Dynamic)?;
        let sink = if task.is_sink() {
            Some(self.object("sink", BodyKind::Fixed)?)
        } else {
            None
        };
        if !self.backgrounds.contains_key(task.background_file()) {
            let bg = load_background(&self.cfg.assets, task.background_file())?;
            self.backgrounds.insert(task.background_file(), bg);
        }
        let base = task.base_pose();
        let q0 = task.init_qpos();
        let mut world = World::new(task.table_z(), base, &self.robot, &q0, &self.robot_shapes);
        let si = world.add_object(&src.shape, src.mass, &lay.source, BodyKind::Dynamic);
        let ti = world.add_object(&tgt.shape, tgt.mass, &lay.target, BodyKind::Dynamic);
        let mut others = Vec::new();
        if let Some(s) = &sink {
            let k = world.add_object(&s.shape, s.mass, &sink_pose(), BodyKind::Fixed);
            if let Some(full) = &s.full {
                world.add_full_hulls(k, full);
                world.make_basket_target(ti);
            }
            others.push(k);
        }
        drop_and_settle(&mut world, &self.robot, si, trace);
        let settled: Vec<Iso> = (0..world.objects.len())
            .map(|i| world.object_pose(i))
            .collect();
        check_settled(
            task,
            self.cfg.layouts,
            episode_id,
            &lay,
            &settled[si],
            &settled[ti],
        )?;
        let ext = |m: &ObjectModel| m.info.bbox.extents();
        let src_bbox = bbox_world(&settled[si], ext(&src.model));
        let tgt_bbox = bbox_world(&settled[ti], ext(&tgt.model));
        let target = self.robot.tcp_pose(&q0);
        let camera = if task.is_sink() {
            Camera::sink()
        } else {
            Camera::flat()
        }
        .at_resolution(self.cfg.width, self.cfg.height);
        self.ep = Some(Episode {
            task,
            episode_id,
            seed,
            world,
            camera,
            src: si,
            tgt: ti,
            others,
            settled,
            src_bbox,
            tgt_bbox,
            target,
            t: 0,
            streak: 0,
            flags: StepFlags::default(),
            scenery: OnceLock::new(),
        });
        self.observe(true)
    }

    /// The physics world of the current episode (read-only, for diagnostics).
    #[must_use]
    pub fn world(&self) -> Option<&World> {
        self.ep.as_ref().map(|e| &e.world)
    }

    /// The current episode's task, id and seed.
    #[must_use]
    pub fn episode(&self) -> Option<(Task, usize, u64)> {
        self.ep.as_ref().map(|e| (e.task, e.episode_id, e.seed))
    }

    /// Applies one 7-D action (`[dx, dy, dz]` m and `[rx, ry, rz]` axis-angle in base axes,
    /// gripper -1 close .. +1 open) and runs 100 physics substeps.
    pub fn step(&mut self, action: &Action) -> Result<(Observation, StepInfo)> {
        let Some(ep) = self.ep.as_mut() else {
            return Err(SimError::NotReset);
        };
        if !action.is_finite() {
            return Err(SimError::NonFiniteAction {
                index: ep.t,
                values: action.to_array(),
            });
        }
        let a = action.to_array().map(f64::from);
        let q = ep.world.qpos(&self.robot);
        let tcp = self.robot.tcp_pose(&q);
        ep.target = compose_target(
            &ep.target,
            &tcp.translation.vector,
            &V3::new(a[0], a[1], a[2]),
            &V3::new(a[3], a[4], a[5]),
        );
        let ik = self.robot.ik(&ep.target, &q);
        if let Some(sol) = ik {
            ep.world.arm_target.copy_from_slice(&sol[..6]);
        }
        ep.world.set_finger_target(gripper_to_finger(a[6]));
        for _ in 0..SUBSTEPS {
            ep.world.substep(&self.robot);
        }
        ep.t += 1;
        let flags = Self::evaluate(&self.robot, ep);
        ep.flags = flags;
        let info = StepInfo {
            t: ep.t,
            flags,
            truncated: ep.t >= ep.task.max_steps(),
            ik_failed: ik.is_none(),
        };
        let render = self.cfg.render;
        Ok((self.observe(render)?, info))
    }

    fn evaluate(robot: &RobotModel, ep: &mut Episode) -> StepFlags {
        let w = &ep.world;
        let src_col = w.objects[ep.src].collider;
        let tgt_col = w.objects[ep.tgt].collider;
        let poses = w.link_poses(robot);
        let mut fl = [false; 2];
        for (k, &li) in w.finger_links.iter().enumerate() {
            if let Some(c) = w.link_colliders[li] {
                let imp = w.pair_impulse(c, src_col);
                let y = poses[li].rotation * V3::y();
                let dir = if k == 0 { y } else { -y };
                fl[k] = finger_flag(&imp, &dir, 1e-6, 60.0);
            }
        }
        let grasped = fl[0] && fl[1];
        ep.streak = if grasped { ep.streak + 1 } else { 0 };
        let xy_move = |i: usize| {
            let d = w.object_pose(i).translation.vector - ep.settled[i].translation.vector;
            d.xy().norm()
        };
        let src_move = xy_move(ep.src);
        let others: Vec<f64> = (0..w.objects.len())
            .filter(|&i| i != ep.src && !ep.others.contains(&i))
            .map(xy_move)
            .collect();
        let (moved_correct, moved_wrong) = moved_flags(src_move, &others);
        let touches_other = ep.task.checks_contacts() && {
            let mut allowed: Vec<_> = w.link_colliders.iter().flatten().copied().collect();
            allowed.push(tgt_col);
            w.touches_other_than(src_col, &allowed, 1e-6)
        };
        let on = OnTarget {
            src_com: w.object_com(ep.src),
            tgt_com: w.object_com(ep.tgt),
            src_bbox: ep.src_bbox,
            tgt_bbox: ep.tgt_bbox,
            z_tol: ep.task.z_tolerance(),
            touches_other,
        }
        .eval();
        StepFlags {
            is_src_obj_grasped: grasped,
            consecutive_grasp: ep.streak >= 5,
            moved_correct_obj: moved_correct,
            moved_wrong_obj: moved_wrong,
            src_on_target: on,
            success: on,
        }
    }

    /// Renders the current scene at the configured resolution.
    pub fn render_frame(&self) -> Result<Frame> {
        let ep = self.ep.as_ref().ok_or(SimError::NotReset)?;
        Ok(self.render_episode(ep))
    }

    /// Renders every item from scratch in one pass, without the scenery layer: the reference that
    /// [`Env::render_frame`] equals (slower; for tests).
    pub fn render_frame_uncached(&self) -> Result<Frame> {
        let ep = self.ep.as_ref().ok_or(SimError::NotReset)?;
        let mut items = self.items(ep, true);
        items.extend(self.items(ep, false));
        let bg = self
            .backgrounds
            .get(ep.task.background_file())
            .and_then(|b| b.as_ref());
        Ok(crate::render::render(&ep.camera, &items, bg, PLAIN))
    }

    /// The items of the scene: those that never move (`scenery`) or the others.
    fn items(&self, ep: &Episode, scenery: bool) -> Vec<DrawItem<'_>> {
        let w = &ep.world;
        let (src_name, tgt_name) = ep.task.models();
        let primitive = self.cfg.assets == AssetSource::Primitives;
        let mut items: Vec<DrawItem<'_>> = Vec::new();
        if scenery {
            items.push(DrawItem {
                meshes: &self.table,
                pose: Iso::translation(-0.1, 0.0, ep.task.table_z() - 0.05),
                label: label::BACKGROUND,
                rgb: primitive,
            });
        }
        let links = w.link_poses(&self.robot);
        for (li, pose) in links.iter().enumerate() {
            if !self.robot.visuals[li].is_empty() && self.fixed_links[li] == scenery {
                items.push(DrawItem {
                    meshes: &self.robot.visuals[li],
                    pose: *pose,
                    label: label::ROBOT,
                    rgb: true,
                });
            }
        }
        let overlay = ep.task.is_sink() && !primitive;
        let mut push = |name: &str, i: usize, lab: u8, rgb: bool| {
            if let Some(o) = self.objects.get(name) {
                items.push(DrawItem {
                    meshes: &o.model.visual,
                    pose: w.object_pose(i),
                    label: lab,
                    rgb,
                });
            }
        };
        if scenery {
            // The locked sink.
            for &i in &ep.others {
                push("sink", i, label::OTHER, !overlay);
            }
        } else {
            push(src_name, ep.src, label::SOURCE, true);
            push(tgt_name, ep.tgt, label::TARGET, !overlay);
        }
        items
    }

    /// Draws the moving items over the episode's scenery layer (drawn on the first call).
    fn render_episode(&self, ep: &Episode) -> Frame {
        let cam = &ep.camera;
        let scenery = ep.scenery.get_or_init(|| {
            let bg = self
                .backgrounds
                .get(ep.task.background_file())
                .and_then(|b| b.as_ref());
            let mut layer = Layer::new(cam, bg, PLAIN);
            layer.draw(cam, &self.items(ep, true));
            layer
        });
        scenery.frame(cam, &self.items(ep, false))
    }

    fn observe(&self, with_images: bool) -> Result<Observation> {
        let ep = self.ep.as_ref().ok_or(SimError::NotReset)?;
        let q = ep.world.qpos(&self.robot);
        let (rgb, depth, seg) = if with_images {
            let f = self.render_episode(ep);
            (f.rgb, f.depth, f.seg)
        } else {
            (
                Rgb8Image::new(0, 0),
                DepthMap::filled(0, 0, 0.0),
                Vec::new(),
            )
        };
        Ok(Observation {
            rgb,
            depth,
            seg,
            intrinsics: ep.camera.intrinsics,
            camera_pose: to_pose(&ep.camera.cam_to_world()),
            tcp_pose: to_pose(&self.robot.tcp_pose(&q)),
            tcp_target: to_pose(&ep.target),
            qpos: q,
            instruction: ep.task.instruction().to_string(),
        })
    }

    /// Privileged state of the current episode.
    pub fn state(&self) -> Result<PrivilegedState> {
        let ep = self.ep.as_ref().ok_or(SimError::NotReset)?;
        let w = &ep.world;
        let q = w.qpos(&self.robot);
        let links = w
            .link_poses(&self.robot)
            .into_iter()
            .enumerate()
            .map(|(i, p)| (self.robot.links[i].clone(), p))
            .collect();
        Ok(PrivilegedState {
            base: w.base,
            tcp_base: self.robot.tcp_pose(&q),
            tcp_target_base: ep.target,
            qpos: q,
            source: w.object_pose(ep.src),
            target: w.object_pose(ep.tgt),
            source_settled: ep.settled[ep.src],
            target_settled: ep.settled[ep.tgt],
            source_com: w.object_com(ep.src),
            target_com: w.object_com(ep.tgt),
            links,
            finger_target: w.finger_target,
            flags: ep.flags,
        })
    }

    /// Source and target model names and bbox extents of the current task.
    pub fn models(&self) -> Result<[(String, [f64; 3]); 2]> {
        let ep = self.ep.as_ref().ok_or(SimError::NotReset)?;
        let (s, t) = ep.task.models();
        let ext = |n: &str| {
            self.objects
                .get(n)
                .map_or([0.0; 3], |o| o.model.info.bbox.extents())
        };
        Ok([(s.to_string(), ext(s)), (t.to_string(), ext(t))])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn controller_target_composition() {
        let prev = Iso::translation(0.3, 0.0, 0.1);
        let t = compose_target(
            &prev,
            &V3::new(0.3, 0.0, 0.1),
            &V3::new(0.02, 0.0, -0.01),
            &V3::new(0.0, 0.0, 0.2),
        );
        assert!((t.translation.vector - V3::new(0.32, 0.0, 0.09)).norm() < 1e-12);
        assert!((t.rotation.angle() - 0.2).abs() < 1e-12);
        assert!((gripper_to_finger(1.0) - 0.038).abs() < 1e-12);
        assert!((gripper_to_finger(-1.0) - 0.014).abs() < 1e-12);
    }
}
