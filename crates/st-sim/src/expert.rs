//! Scripted experts from privileged state (the plan of the reference rollouts): approach above
//! the source's settled origin, descend, close, lift, carry above the target, lower, open,
//! retreat; translation deltas clipped to 2 cm per step, and during the approach a yaw about base
//! z (<= 0.25 rad per step) that puts the finger closing axis across the source's short axis.

use st_core::Action;

use crate::env::PrivilegedState;
use crate::error::{Result, SimError};
use crate::math::{from_pose7, pose7, Iso, V3};
use crate::tasks::Task;

/// Length of [`ExpertState::to_vec`]: four poses `[x, y, z, qw, qx, qy, qz]`.
pub const EXPERT_STATE_LEN: usize = 28;

/// What the scripted expert reads from the simulator: enough to plan and to act, and small
/// enough to travel with an observation (`observation/privileged` of the policy protocol).
#[derive(Clone, Debug, PartialEq)]
pub struct ExpertState {
    /// Robot base pose in the world.
    pub base: Iso,
    /// Controller target in the base frame.
    pub tcp_target_base: Iso,
    /// Source pose right after settling, world frame.
    pub source_settled: Iso,
    /// Target pose right after settling, world frame.
    pub target_settled: Iso,
}

impl ExpertState {
    /// The expert's view of the simulator's privileged state.
    #[must_use]
    pub fn from_privileged(s: &PrivilegedState) -> Self {
        Self {
            base: s.base,
            tcp_target_base: s.tcp_target_base,
            source_settled: s.source_settled,
            target_settled: s.target_settled,
        }
    }

    /// The flat vector: base, TCP target (base frame), settled source, settled target.
    #[must_use]
    pub fn to_vec(&self) -> Vec<f64> {
        [
            &self.base,
            &self.tcp_target_base,
            &self.source_settled,
            &self.target_settled,
        ]
        .iter()
        .flat_map(|p| pose7(p))
        .collect()
    }

    /// Parses [`ExpertState::to_vec`]'s layout; the wrong length or a non-finite value is an error.
    pub fn from_slice(v: &[f64]) -> Result<Self> {
        if v.len() != EXPERT_STATE_LEN || v.iter().any(|x| !x.is_finite()) {
            return Err(SimError::Invalid(format!(
                "expert state must be {EXPERT_STATE_LEN} finite values (4 poses \
                 [x,y,z,qw,qx,qy,qz]: base, tcp target in base, settled source, settled target), \
                 got {} values",
                v.len()
            )));
        }
        let pose = |i: usize| {
            let mut p = [0.0; 7];
            p.copy_from_slice(&v[7 * i..7 * i + 7]);
            from_pose7(&p)
        };
        Ok(Self {
            base: pose(0),
            tcp_target_base: pose(1),
            source_settled: pose(2),
            target_settled: pose(3),
        })
    }
}

/// One phase of the plan.
#[derive(Clone, Debug)]
pub struct Phase {
    /// Name (as in the reference rollouts).
    pub name: &'static str,
    /// Goal TCP position in the base frame.
    pub goal: V3,
    /// Gripper command.
    pub gripper: f32,
    /// Most steps.
    pub max_steps: usize,
    /// Fewest steps before the phase may end early.
    pub min_steps: usize,
}

/// Heights of the plan.
#[derive(Clone, Copy, Debug)]
pub struct Params {
    /// Above the source during the approach.
    pub approach_dz: f64,
    /// Lift height.
    pub lift_dz: f64,
    /// Carry height above the target.
    pub carry_dz: f64,
    /// Release height above the target.
    pub place_dz: f64,
    /// Retreat height above the target.
    pub retreat_dz: f64,
    /// Yaw the gripper to the source's short axis.
    pub align_yaw: bool,
}

impl Params {
    /// The reference expert's heights for `task`.
    #[must_use]
    pub fn for_task(task: Task) -> Self {
        match task {
            Task::Eggplant => Self {
                approach_dz: 0.08,
                lift_dz: 0.12,
                carry_dz: 0.12,
                place_dz: 0.08,
                retreat_dz: 0.14,
                align_yaw: true,
            },
            Task::Stack => Self {
                approach_dz: 0.08,
                lift_dz: 0.10,
                carry_dz: 0.10,
                place_dz: 0.045,
                retreat_dz: 0.12,
                align_yaw: true,
            },
            Task::Spoon | Task::Carrot => Self {
                approach_dz: 0.08,
                lift_dz: 0.10,
                carry_dz: 0.10,
                place_dz: 0.05,
                retreat_dz: 0.12,
                align_yaw: true,
            },
        }
    }
}

/// Translation clip per step.
pub const MAX_TRANS: f64 = 0.02;
/// Rotation clip per step.
pub const MAX_ROT: f64 = 0.25;

/// The scripted expert of one episode.
#[derive(Clone, Debug)]
pub struct Expert {
    /// The plan.
    pub plan: Vec<Phase>,
    /// The total yaw to apply during the approach.
    pub yaw_alignment: f64,
    phase: usize,
    in_phase: usize,
    yaw_left: f64,
}

/// The yaw about base z that turns the TCP's y axis onto the object's y axis, mod 180 degrees.
#[must_use]
pub fn alignment_yaw(tcp_base: &Iso, obj_base: &Iso) -> f64 {
    let e = tcp_base.rotation * V3::y();
    let o = obj_base.rotation * V3::y();
    let mut a = (e.x * o.y - e.y * o.x).atan2(e.x * o.x + e.y * o.y);
    let pi = std::f64::consts::PI;
    while a > pi / 2.0 {
        a -= pi;
    }
    while a <= -pi / 2.0 {
        a += pi;
    }
    a
}

impl Expert {
    /// Plans from the settled poses of the current episode.
    #[must_use]
    pub fn new(s: &ExpertState, params: Params) -> Self {
        let inv = s.base.inverse();
        let src = inv * s.source_settled;
        let tgt = inv * s.target_settled;
        let sp = src.translation.vector;
        let tp = tgt.translation.vector;
        let up = |p: V3, dz: f64| V3::new(p.x, p.y, p.z + dz);
        let plan = vec![
            Phase {
                name: "approach",
                goal: up(sp, params.approach_dz),
                gripper: 1.0,
                max_steps: 15,
                min_steps: 2,
            },
            Phase {
                name: "descend",
                goal: sp,
                gripper: 1.0,
                max_steps: 8,
                min_steps: 2,
            },
            Phase {
                name: "close",
                goal: sp,
                gripper: -1.0,
                max_steps: 4,
                min_steps: 4,
            },
            Phase {
                name: "lift",
                goal: up(sp, params.lift_dz),
                gripper: -1.0,
                max_steps: 8,
                min_steps: 2,
            },
            Phase {
                name: "carry",
                goal: up(tp, params.carry_dz),
                gripper: -1.0,
                max_steps: 12,
                min_steps: 2,
            },
            Phase {
                name: "lower",
                goal: up(tp, params.place_dz),
                gripper: -1.0,
                max_steps: 8,
                min_steps: 2,
            },
            Phase {
                name: "open",
                goal: up(tp, params.place_dz),
                gripper: 1.0,
                max_steps: 4,
                min_steps: 4,
            },
            Phase {
                name: "retreat",
                goal: up(tp, params.retreat_dz),
                gripper: 1.0,
                max_steps: usize::MAX,
                min_steps: usize::MAX,
            },
        ];
        let yaw = if params.align_yaw {
            alignment_yaw(&s.tcp_target_base, &src)
        } else {
            0.0
        };
        Self {
            plan,
            yaw_alignment: yaw,
            phase: 0,
            in_phase: 0,
            yaw_left: yaw,
        }
    }

    /// The current phase's name.
    #[must_use]
    pub fn phase_name(&self) -> &'static str {
        self.plan[self.phase.min(self.plan.len() - 1)].name
    }

    /// The next action, from the controller's target pose (base frame).
    pub fn act(&mut self, target_base: &Iso) -> Action {
        let p = target_base.translation.vector;
        loop {
            let ph = &self.plan[self.phase];
            let near = (ph.goal - p).norm() < 1e-3;
            let yaw_pending = self.phase == 0 && self.yaw_left.abs() > 1e-9;
            let done = self.in_phase >= ph.max_steps
                || (self.in_phase >= ph.min_steps && near && !yaw_pending);
            if done && self.phase + 1 < self.plan.len() {
                self.phase += 1;
                self.in_phase = 0;
            } else {
                break;
            }
        }
        let ph = &self.plan[self.phase];
        let d = ph.goal - p;
        let clip = |v: f64| v.clamp(-MAX_TRANS, MAX_TRANS);
        let mut rz = 0.0;
        if self.phase == 0 {
            rz = self.yaw_left.clamp(-MAX_ROT, MAX_ROT);
            self.yaw_left -= rz;
        }
        self.in_phase += 1;
        Action::from_array([
            clip(d.x) as f32,
            clip(d.y) as f32,
            clip(d.z) as f32,
            0.0,
            0.0,
            rz as f32,
            ph.gripper,
        ])
    }
}

/// The fingers' joint position when open ([`crate::env::gripper_to_finger`] of +1).
const FINGER_OPEN: f64 = 0.038;
/// The fingers' joint position when closed on nothing (gripper -1).
const FINGER_CLOSED: f64 = 0.014;
/// xy distance under which the TCP counts as above its goal (hysteresis-free: the goal is where
/// the actions lead).
const XY_TOL: f64 = 0.01;
/// Distance under which a goal counts as reached.
const REACHED: f64 = 0.003;
/// Yaw error (radians) under which the gripper counts as aligned with the source.
const YAW_TOL: f64 = 0.05;

/// The reactive expert: the next action from the current state alone (TCP and controller
/// target, the fingers, the objects' current poses and the last step's grasp and success
/// flags), so that it can label any state a learner visits (DAgger) and recovers from
/// perturbations. Its phases are those of [`Expert`], chosen by the state:
/// - source grasped: lift it straight up to the carry height, carry it over the target, lower it
///   to the release height (aiming the *source*, not the TCP, at the goals), then open;
/// - source on the target and released: retreat upwards with the gripper open;
/// - gripper closing: keep closing until the grasp registers; closed on nothing: open;
/// - otherwise: rise to the approach height if low and off the source, turn the fingers across
///   the source and move above it, descend to it with the gripper open, close.
///
/// Translations are clipped to [`MAX_TRANS`] per axis, the yaw to [`MAX_ROT`].
#[derive(Clone, Copy, Debug)]
pub struct ReactiveExpert {
    /// The heights of the plan.
    pub params: Params,
}

impl ReactiveExpert {
    /// The reactive expert of `task` with the reference heights.
    #[must_use]
    pub fn new(task: Task) -> Self {
        Self {
            params: Params::for_task(task),
        }
    }

    /// The next action and the name of the phase it belongs to.
    #[must_use]
    pub fn act(&self, s: &PrivilegedState) -> (Action, &'static str) {
        let inv = s.base.inverse();
        let src = inv * s.source;
        let tgt = inv * s.target;
        let sp = src.translation.vector;
        let tp = tgt.translation.vector;
        let p = s.tcp_target_base.translation.vector;
        let fingers = 0.5 * (s.qpos[6] + s.qpos[7]);
        let closing = s.finger_target < 0.5 * (FINGER_OPEN + FINGER_CLOSED);
        let pr = &self.params;
        let mv = |d: V3, rz: f64, gripper: f32, name: &'static str| {
            let clip = |v: f64| v.clamp(-MAX_TRANS, MAX_TRANS) as f32;
            let a = [
                clip(d.x),
                clip(d.y),
                clip(d.z),
                0.0,
                0.0,
                rz.clamp(-MAX_ROT, MAX_ROT) as f32,
                gripper,
            ];
            (Action::from_array(a), name)
        };
        let grasped = s.flags.is_src_obj_grasped;
        if grasped && closing {
            // Goals for the source, moved to the controller target by the source's offset
            // from the measured TCP (the arm lags its target).
            let lag = s.tcp_base.translation.vector - p;
            let carry = tp.z + pr.carry_dz;
            let off = V3::new(tp.x - sp.x, tp.y - sp.y, 0.0);
            if off.norm() > XY_TOL {
                if sp.z < carry - 0.05 && off.norm() > 2.0 * XY_TOL {
                    return mv(V3::new(0.0, 0.0, carry - sp.z) + lag, 0.0, -1.0, "lift");
                }
                return mv(
                    V3::new(off.x, off.y, carry - sp.z) + lag,
                    0.0,
                    -1.0,
                    "carry",
                );
            }
            // Lower until the source is at the release height (or below it: blocked by the
            // target), then open.
            let d = V3::new(off.x, off.y, tp.z + pr.place_dz - sp.z);
            if d.z < -REACHED {
                return mv(d + lag, 0.0, -1.0, "lower");
            }
            return mv(V3::zeros(), 0.0, 1.0, "open");
        }
        if !closing && fingers < FINGER_OPEN - 0.006 && (sp - p).norm() < 0.05 {
            // Opening next to the source: wait for the fingers before moving.
            return mv(V3::zeros(), 0.0, 1.0, "open");
        }
        if s.flags.src_on_target && !grasped {
            let d = V3::new(0.0, 0.0, tp.z + pr.retreat_dz - p.z);
            return mv(d.map(|v| v.max(0.0)), 0.0, 1.0, "retreat");
        }
        if closing {
            // Closing at the source: wait while the fingers are still wide, then lift (the
            // grasp registers once the source hangs in the fingers). Closed far from the source
            // without a grasp: open again.
            if (sp - p).norm() < 0.03 {
                if fingers > FINGER_OPEN - 0.004 {
                    return mv(V3::zeros(), 0.0, -1.0, "close");
                }
                return mv(V3::new(0.0, 0.0, MAX_TRANS), 0.0, -1.0, "lift");
            }
            return mv(V3::zeros(), 0.0, 1.0, "open");
        }
        let rz = if pr.align_yaw {
            alignment_yaw(&s.tcp_target_base, &src)
        } else {
            0.0
        };
        let hover = sp.z + pr.approach_dz;
        let off = V3::new(sp.x - p.x, sp.y - p.y, 0.0);
        if off.norm() > XY_TOL || rz.abs() > YAW_TOL {
            if p.z < hover - 0.02 && off.norm() > 2.0 * XY_TOL {
                return mv(V3::new(0.0, 0.0, hover - p.z), rz, 1.0, "approach");
            }
            return mv(V3::new(off.x, off.y, hover - p.z), rz, 1.0, "approach");
        }
        let d = sp - p;
        if d.norm() > REACHED {
            return mv(d, rz, 1.0, "descend");
        }
        mv(V3::zeros(), 0.0, -1.0, "close")
    }
}
