//! Training targets as SpatialVLA (after Octo/OpenVLA's `bridge_orig` transform) builds them from
//! Bridge episodes.
//!
//! With every switch on ([`TargetConfig::spatialvla`]), for an episode of `T` raw steps:
//! 1. drop the first step (its action is the zero placeholder), leaving steps `1..T`;
//! 2. binarise the gripper: `> 0.95` open (1), `< 0.05` closed (0), anything in between takes the
//!    value of the next step that is open or closed (a reverse scan; a trailing in-between value
//!    becomes closed, as Octo's `binarize_gripper_actions` does);
//! 3. relabel xyz/rpy as state deltas `s[t+1, :6] - s[t, :6]`, which drops the last step; the
//!    roll/pitch/yaw deltas are wrapped into `[-pi, pi)` (the upstream code subtracts raw angles;
//!    that is the same on Bridge, whose angles stay away from +-pi, but a gripper pointing
//!    straight down has roll near +-pi and its raw deltas jump by 2 pi).
//!
//! The result has `T - 2` targets; `frames[i]` is the raw step index whose observation goes with
//! `actions[i]`. With `state_deltas` off, `drop_last` alone decides whether the last step goes.

use st_core::episode::EpisodeMeta;

use crate::error::{DataError, Result};

/// Which parts of the transform to apply.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct TargetConfig {
    /// Drop the first step.
    pub drop_first: bool,
    /// Binarise the gripper dimension.
    pub binarize_gripper: bool,
    /// Replace xyz/rpy by state deltas (implies dropping the last step).
    pub state_deltas: bool,
    /// Drop the last step (always, when `state_deltas` is on).
    pub drop_last: bool,
}

impl TargetConfig {
    /// SpatialVLA's Bridge targets: everything on.
    #[must_use]
    pub fn spatialvla() -> Self {
        Self {
            drop_first: true,
            binarize_gripper: true,
            state_deltas: true,
            drop_last: true,
        }
    }

    /// The raw actions, unchanged.
    #[must_use]
    pub fn raw() -> Self {
        Self {
            drop_first: false,
            binarize_gripper: false,
            state_deltas: false,
            drop_last: false,
        }
    }
}

impl Default for TargetConfig {
    fn default() -> Self {
        Self::spatialvla()
    }
}

/// Training targets of one episode.
#[derive(Clone, Debug, PartialEq)]
pub struct Targets {
    /// Raw step index of the observation that goes with each target.
    pub frames: Vec<usize>,
    /// The 7-D target actions.
    pub actions: Vec<[f32; 7]>,
}

/// Octo's gripper binarisation (see the module doc).
#[must_use]
pub fn binarize_gripper(g: &[f32]) -> Vec<f32> {
    let is_open = |v: f32| if v > 0.95 { 1.0 } else { 0.0 };
    let between = |v: f32| (0.05..=0.95).contains(&v) || v.is_nan();
    let mut out = vec![0.0; g.len()];
    let Some(&last) = g.last() else {
        return out;
    };
    let mut carry = is_open(last);
    for i in (0..g.len()).rev() {
        if !between(g[i]) {
            carry = is_open(g[i]);
        }
        out[i] = carry;
    }
    out
}

/// `x` wrapped into `[-pi, pi)`.
#[must_use]
pub fn wrap_angle(x: f32) -> f32 {
    let tau = std::f32::consts::TAU;
    x - tau * ((x + std::f32::consts::PI) / tau).floor()
}

/// Builds the targets of one episode from its raw actions and states.
pub fn build_targets(
    actions: &[[f32; 7]],
    states: &[[f32; 7]],
    cfg: &TargetConfig,
) -> Result<Targets> {
    if actions.len() != states.len() {
        return Err(DataError::Invalid(format!(
            "targets: {} actions but {} states",
            actions.len(),
            states.len()
        )));
    }
    let start = usize::from(cfg.drop_first).min(actions.len());
    let mut frames: Vec<usize> = (start..actions.len()).collect();
    let mut acts: Vec<[f32; 7]> = actions[start..].to_vec();
    if cfg.binarize_gripper {
        let g: Vec<f32> = acts.iter().map(|a| a[6]).collect();
        for (a, b) in acts.iter_mut().zip(binarize_gripper(&g)) {
            a[6] = b;
        }
    }
    if cfg.state_deltas || cfg.drop_last {
        frames.pop();
        acts.pop();
    }
    if cfg.state_deltas {
        for (a, &t) in acts.iter_mut().zip(&frames) {
            for d in 0..6 {
                let delta = states[t + 1][d] - states[t][d];
                a[d] = if d >= 3 { wrap_angle(delta) } else { delta };
            }
        }
    }
    Ok(Targets {
        frames,
        actions: acts,
    })
}

/// How a recorded episode's labels relate to what its robot executed, read from the metadata
/// `stvla sim record` writes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Execution {
    /// Every step executed its label (demonstrations, Bridge).
    Labelled,
    /// The first `n` steps executed random actions (`sim record --perturb-steps n`); their
    /// labels are the expert's actions in the states those reached.
    Perturbed(usize),
    /// A learner executed some steps (`sim record --policy`, DAgger's mixture with the
    /// expert's share `beta` below 1); which ones is not recorded, every label is the expert's.
    Learner {
        /// The expert's share of the executed actions.
        beta: f64,
    },
}

impl Execution {
    /// Reads `perturb_steps` and `dagger_beta` from `meta.extra` (absent: labelled).
    pub fn of(meta: &EpisodeMeta) -> Result<Self> {
        let num = |key: &str| -> Result<Option<f64>> {
            meta.extra
                .get(key)
                .map(|v| {
                    v.parse::<f64>().map_err(|_| {
                        DataError::Invalid(format!(
                            "episode {} ({}): metadata `{key}` = `{v}` is not a number",
                            meta.episode_id, meta.task
                        ))
                    })
                })
                .transpose()
        };
        if let Some(beta) = num("dagger_beta")?.filter(|&b| b < 1.0) {
            return Ok(Self::Learner { beta });
        }
        Ok(match num("perturb_steps")? {
            Some(n) if n >= 1.0 => Self::Perturbed(n as usize),
            _ => Self::Labelled,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meta(extra: &[(&str, &str)]) -> EpisodeMeta {
        let mut m = EpisodeMeta {
            episode_id: "7".into(),
            task: "widowx_spoon_on_towel".into(),
            ..EpisodeMeta::default()
        };
        for (k, v) in extra {
            m.extra.insert((*k).into(), (*v).into());
        }
        m
    }

    #[test]
    fn execution_reads_the_recording_metadata() {
        assert_eq!(Execution::of(&meta(&[])).unwrap(), Execution::Labelled);
        let p = meta(&[("perturb_steps", "6")]);
        assert_eq!(Execution::of(&p).unwrap(), Execution::Perturbed(6));
        let d = meta(&[("dagger_beta", "0.5"), ("perturb_steps", "6")]);
        assert_eq!(Execution::of(&d).unwrap(), Execution::Learner { beta: 0.5 });
        // The expert alone (beta 1) executed every label.
        let e = meta(&[("dagger_beta", "1")]);
        assert_eq!(Execution::of(&e).unwrap(), Execution::Labelled);
        let err = Execution::of(&meta(&[("perturb_steps", "many")])).unwrap_err();
        assert!(err.to_string().contains("episode 7"), "{err}");
    }

    #[test]
    fn angle_deltas_wrap_across_pi() {
        let pi = std::f32::consts::PI;
        assert!((wrap_angle(2.0 * pi - 0.1) + 0.1).abs() < 1e-5);
        assert!((wrap_angle(-2.0 * pi + 0.1) - 0.1).abs() < 1e-5);
        assert_eq!(wrap_angle(0.25), 0.25);
        let actions = vec![[0.0f32; 7]; 3];
        let states = vec![
            [0.0, 0.0, 0.0, pi - 0.01, 0.0, 0.0, 1.0],
            [0.0, 0.0, 0.0, -pi + 0.01, 0.0, 0.0, 1.0],
            [0.0, 0.0, 0.0, -pi + 0.02, 0.0, 0.0, 1.0],
        ];
        let t = build_targets(&actions, &states, &TargetConfig::spatialvla()).unwrap();
        // Only step 1 -> 2 remains (first dropped, last has no successor).
        assert!((t.actions[0][3] - 0.01).abs() < 1e-5, "{:?}", t.actions);
    }

    #[test]
    fn gripper_in_between_takes_next_reached_state() {
        let g = [1.0, 0.5, 0.3, 0.0, 0.02, 0.6, 0.97, 0.5];
        assert_eq!(
            binarize_gripper(&g),
            vec![1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0]
        );
        assert!(binarize_gripper(&[]).is_empty());
    }

    #[test]
    fn spatialvla_targets_shape_and_values() {
        // xyz t^2, angles t^2 / 8 (deltas below pi, so the wrap leaves them alone; exact in f32).
        let states: Vec<[f32; 7]> = (0..5)
            .map(|t| {
                let a = t as f32 * t as f32;
                [a, a, a, a / 8.0, a / 8.0, a / 8.0, a]
            })
            .collect();
        let actions: Vec<[f32; 7]> = (0..5)
            .map(|t| [9.0, 9.0, 9.0, 9.0, 9.0, 9.0, if t < 3 { 1.0 } else { 0.5 }])
            .collect();
        let t = build_targets(&actions, &states, &TargetConfig::spatialvla()).unwrap();
        assert_eq!(t.frames, vec![1, 2, 3]);
        assert_eq!(t.actions[0][..6], [3.0, 3.0, 3.0, 0.375, 0.375, 0.375]); // 4 - 1
        assert_eq!(t.actions[2][..6], [7.0, 7.0, 7.0, 0.875, 0.875, 0.875]); // 16 - 9
        assert_eq!(
            t.actions.iter().map(|a| a[6]).collect::<Vec<_>>(),
            vec![1.0, 1.0, 0.0]
        );
        let raw = build_targets(&actions, &states, &TargetConfig::raw()).unwrap();
        assert_eq!(raw.actions, actions);
        assert!(build_targets(&actions[..2], &states, &TargetConfig::raw()).is_err());
        // Short episodes give no targets rather than failing.
        let short =
            build_targets(&actions[..1], &states[..1], &TargetConfig::spatialvla()).unwrap();
        assert!(short.actions.is_empty());
    }
}
