//! A policy that replays recorded actions, in order, ignoring the observation.

use std::path::Path;

use serde::Deserialize;

use crate::error::{PolicyError, Result};
use crate::policy::{ActionChunk, Policy, PolicyMetadata, PolicyObservation};

/// Replays a fixed action list, `horizon` actions per call; past the end it repeats a zero-motion
/// action that keeps the last gripper command.
#[derive(Clone, Debug)]
pub struct ReplayPolicy {
    actions: Vec<[f32; 7]>,
    horizon: usize,
    cursor: usize,
}

#[derive(Deserialize)]
struct ActionsFile {
    actions: Vec<[f32; 7]>,
}

impl ReplayPolicy {
    /// A replay of `actions`, `horizon` (at least 1) per call. Non-finite values are refused.
    pub fn new(actions: Vec<[f32; 7]>, horizon: usize) -> Result<Self> {
        if horizon == 0 {
            return Err(PolicyError::Setup(
                "replay horizon must be at least 1".into(),
            ));
        }
        if let Some(i) = actions
            .iter()
            .position(|a| a.iter().any(|v| !v.is_finite()))
        {
            return Err(PolicyError::Setup(format!(
                "action {i} has a non-finite value"
            )));
        }
        Ok(Self {
            actions,
            horizon,
            cursor: 0,
        })
    }

    /// Reads `{"actions": [[7 floats], ...]}` from a JSON file.
    pub fn from_json_file(path: &Path, horizon: usize) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| PolicyError::Setup(format!("{}: {e}", path.display())))?;
        let file: ActionsFile = serde_json::from_str(&text).map_err(|e| {
            PolicyError::Setup(format!(
                "{}: expected {{\"actions\": [[7 floats], ...]}}: {e}",
                path.display()
            ))
        })?;
        Self::new(file.actions, horizon)
            .map_err(|e| PolicyError::Setup(format!("{}: {e}", path.display())))
    }

    fn action_at(&self, i: usize) -> [f32; 7] {
        match self.actions.get(i) {
            Some(a) => *a,
            None => {
                let gripper = self.actions.last().map_or(1.0, |a| a[6]);
                [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, gripper]
            }
        }
    }
}

impl Policy for ReplayPolicy {
    fn metadata(&self) -> PolicyMetadata {
        PolicyMetadata {
            policy: "replay".into(),
            action_horizon: self.horizon,
            action_dim: 7,
            image_size: None,
            uses_depth: false,
        }
    }

    fn reset(&mut self) {
        self.cursor = 0;
    }

    fn infer(&mut self, _obs: &PolicyObservation) -> Result<ActionChunk> {
        let actions = (self.cursor..self.cursor + self.horizon)
            .map(|i| self.action_at(i))
            .collect();
        self.cursor += self.horizon;
        Ok(ActionChunk { actions })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use st_core::Rgb8Image;

    #[test]
    fn replays_in_chunks_then_holds() {
        let acts = vec![[0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]; 3];
        let mut p = ReplayPolicy::new(acts, 2).unwrap();
        let obs = PolicyObservation::new(Rgb8Image::new(1, 1), "x");
        assert_eq!(p.infer(&obs).unwrap().actions.len(), 2);
        let second = p.infer(&obs).unwrap().actions;
        assert_eq!(second[0][0], 0.1);
        assert_eq!(second[1], [0.0; 7]);
    }

    #[test]
    fn bad_files_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.json");
        std::fs::write(&p, r#"{"actions": [[1, 2]]}"#).unwrap();
        let e = ReplayPolicy::from_json_file(&p, 1).unwrap_err().to_string();
        assert!(e.contains("a.json"), "{e}");
        assert!(ReplayPolicy::new(vec![[f32::NAN; 7]], 1).is_err());
        assert!(ReplayPolicy::new(vec![], 0).is_err());
    }
}
