//! SimplerEnv's per-step metrics of the Bridge tasks and the per-episode scores.

use serde::{Deserialize, Serialize};

use crate::math::{Iso, V3};

/// The metric flags of one control step (SimplerEnv's `info` keys).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StepFlags {
    /// Both fingers touch the source with impulses pointing into the grip.
    pub is_src_obj_grasped: bool,
    /// Grasped for at least 5 control steps in a row.
    pub consecutive_grasp: bool,
    /// The source moved > 3 cm in xy and more than every other object.
    pub moved_correct_obj: bool,
    /// Another object moved > 3 cm and more than the source.
    pub moved_wrong_obj: bool,
    /// The source rests on the target.
    pub src_on_target: bool,
    /// `src_on_target`.
    pub success: bool,
}

/// The angle test of `check_grasp`: impulse `imp` on a finger within `max_deg` of `dir`.
#[must_use]
pub fn finger_flag(imp: &V3, dir: &V3, min_impulse: f64, max_deg: f64) -> bool {
    let n = imp.norm();
    if n < min_impulse {
        return false;
    }
    let c = (imp.dot(dir) / (n * dir.norm().max(1e-12))).clamp(-1.0, 1.0);
    c.acos().to_degrees() <= max_deg
}

/// `quat2mat(q_settled) @ bbox_extents`, as SimplerEnv's evaluate uses it (entries may be negative).
#[must_use]
pub fn bbox_world(settled: &Iso, extents: [f64; 3]) -> V3 {
    settled.rotation * V3::from(extents)
}

/// Inputs of `src_on_target` for one step.
#[derive(Clone, Copy, Debug)]
pub struct OnTarget {
    /// Source centre of mass now.
    pub src_com: V3,
    /// Target centre of mass now.
    pub tgt_com: V3,
    /// Source bbox in the world at settle.
    pub src_bbox: V3,
    /// Target bbox in the world at settle.
    pub tgt_bbox: V3,
    /// z tolerance (0.02, 0.06 for eggplant).
    pub z_tol: f64,
    /// The source touches something other than the target and the robot (carrot and stack).
    pub touches_other: bool,
}

impl OnTarget {
    /// The flag.
    #[must_use]
    pub fn eval(&self) -> bool {
        let off = self.src_com - self.tgt_com;
        let th = self.tgt_bbox / 2.0;
        let sh = self.src_bbox / 2.0;
        let xy = off.xy().norm() <= th.xy().norm() + 0.003;
        let z = off.z > 0.0 && off.z - th.z - sh.z <= self.z_tol;
        xy && z && !self.touches_other
    }
}

/// Whether the source moved correctly / another object moved wrongly, from xy displacements.
#[must_use]
pub fn moved_flags(src_move: f64, others: &[f64]) -> (bool, bool) {
    let correct = src_move > 0.03 && others.iter().all(|&o| o < src_move);
    let wrong = others.iter().any(|&o| o > 0.03) && others.iter().any(|&o| o > src_move);
    (correct, wrong)
}

/// Scores of one episode.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct EpisodeScore {
    /// Grasped at any step (GCS).
    pub grasped: bool,
    /// Success at the final step (SR).
    pub success: bool,
    /// `consecutive_grasp` at any step.
    pub consecutive_grasp: bool,
    /// First step (1-based) with success, if any.
    pub first_success_step: Option<usize>,
    /// First step (1-based) with a grasp, if any.
    pub first_grasp_step: Option<usize>,
}

impl EpisodeScore {
    /// Scores from the flags of every step.
    #[must_use]
    pub fn from_steps(steps: &[StepFlags]) -> Self {
        Self {
            grasped: steps.iter().any(|s| s.is_src_obj_grasped),
            success: steps.last().is_some_and(|s| s.success),
            consecutive_grasp: steps.iter().any(|s| s.consecutive_grasp),
            first_success_step: steps.iter().position(|s| s.success).map(|i| i + 1),
            first_grasp_step: steps
                .iter()
                .position(|s| s.is_src_obj_grasped)
                .map(|i| i + 1),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_follow_the_spec() {
        assert!(finger_flag(&V3::new(0.0, 1e-3, 0.0), &V3::y(), 1e-6, 60.0));
        assert!(!finger_flag(
            &V3::new(1e-3, 1e-3 * 0.5, 0.0),
            &V3::y(),
            1e-6,
            60.0
        ));
        assert!(!finger_flag(&V3::new(0.0, 1e-7, 0.0), &V3::y(), 1e-6, 60.0));
        let on = OnTarget {
            src_com: V3::new(0.0, 0.0, 0.9),
            tgt_com: V3::new(0.01, 0.0, 0.87),
            src_bbox: V3::new(0.1, 0.03, 0.03),
            tgt_bbox: V3::new(0.11, 0.11, 0.006),
            z_tol: 0.02,
            touches_other: false,
        };
        assert!(on.eval());
        assert!(!OnTarget {
            touches_other: true,
            ..on
        }
        .eval());
        assert!(!OnTarget {
            src_com: V3::new(0.2, 0.0, 0.9),
            ..on
        }
        .eval());
        assert_eq!(moved_flags(0.05, &[0.01]), (true, false));
        assert_eq!(moved_flags(0.01, &[0.05]), (false, true));
        let s = EpisodeScore::from_steps(&[
            StepFlags {
                is_src_obj_grasped: true,
                ..Default::default()
            },
            StepFlags {
                success: true,
                src_on_target: true,
                ..Default::default()
            },
        ]);
        assert!(s.grasped && s.success);
        assert_eq!(s.first_grasp_step, Some(1));
    }
}
