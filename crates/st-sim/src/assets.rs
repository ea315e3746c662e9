//! The assets folder (ManiSkill2_real2sim's `data/` layout) and the object models built from it:
//! info JSON (bbox, density), visual meshes with textures, convex collision pieces. Without a
//! folder, the same objects are built from boxes with the info's extents and plain colours.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{Result, SimError};
use crate::mesh::{box_corners, load_collision_pieces, load_visual, RenderMesh};

/// Where scenes come from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum AssetSource {
    /// A folder with `custom/`, `real_inpainting/` and `widowx_description/`.
    Folder(PathBuf),
    /// No folder: boxes with the objects' extents and colours, a plain background.
    Primitives,
}

impl AssetSource {
    /// `explicit` if given, else `$STVLA_ASSETS`, else `../shared/assets/simpler_bridge` beside the
    /// repository when it exists, else primitives.
    #[must_use]
    pub fn resolve(explicit: Option<&Path>) -> Self {
        if let Some(p) = explicit {
            return Self::Folder(p.to_path_buf());
        }
        if let Some(p) = std::env::var_os("STVLA_ASSETS") {
            if !p.is_empty() {
                return Self::Folder(PathBuf::from(p));
            }
        }
        let default = st_core::shared::shared_root().join("assets/simpler_bridge");
        if default.is_dir() {
            Self::Folder(default)
        } else {
            Self::Primitives
        }
    }

    /// A one-line description of the active mode.
    #[must_use]
    pub fn describe(&self) -> String {
        match self {
            Self::Folder(p) => format!("assets: real meshes from {}", p.display()),
            Self::Primitives => {
                "assets: none found, primitive scene (boxes, plain background)".into()
            }
        }
    }
}

/// One model's entry in the info JSON.
#[derive(Clone, Debug, Deserialize)]
pub struct ModelInfo {
    /// Bounding box of the model.
    pub bbox: BBox,
    /// Density in kg/m^3.
    pub density: f64,
}

/// An axis-aligned bounding box in the model frame.
#[derive(Clone, Copy, Debug, Deserialize)]
pub struct BBox {
    /// Lower corner.
    pub min: [f64; 3],
    /// Upper corner.
    pub max: [f64; 3],
}

impl BBox {
    /// Full extents `max - min`.
    #[must_use]
    pub fn extents(&self) -> [f64; 3] {
        [
            self.max[0] - self.min[0],
            self.max[1] - self.min[1],
            self.max[2] - self.min[2],
        ]
    }
}

/// Built-in facts about the models (spec table), used in primitive mode and to check the JSON.
#[must_use]
pub fn builtin_info(name: &str) -> Option<(ModelInfo, [f32; 3])> {
    let (ext, density, color): ([f64; 3], f64, [f32; 3]) = match name {
        "bridge_spoon_generated_modified" => {
            ([0.140, 0.0346, 0.026042], 1200.0, [0.75, 0.75, 0.78])
        }
        "table_cloth_generated_shorter" => ([0.100, 0.100, 0.010], 330.0, [0.35, 0.45, 0.75]),
        "bridge_carrot_generated_modified" => ([0.115, 0.032, 0.038], 700.0, [0.95, 0.45, 0.10]),
        "bridge_plate_objaverse_larger" => ([0.110, 0.110, 0.006], 1000.0, [0.85, 0.90, 0.55]),
        "baked_green_cube_3cm" => ([0.03, 0.03, 0.03], 1000.0, [0.15, 0.65, 0.20]),
        "baked_yellow_cube_3cm" => ([0.03, 0.03, 0.03], 1000.0, [0.95, 0.85, 0.15]),
        "eggplant" => ([0.0783, 0.0374, 0.038], 400.0, [0.35, 0.15, 0.45]),
        "dummy_sink_target_plane" => ([0.13, 0.08, 0.002], 1e5, [0.5, 0.5, 0.5]),
        "sink" => ([0.269, 0.393, 0.115], 1e5, [0.7, 0.7, 0.72]),
        _ => return None,
    };
    let half = ext.map(|e| e / 2.0);
    Some((
        ModelInfo {
            bbox: BBox {
                min: [-half[0], -half[1], -half[2]],
                max: half,
            },
            density,
        },
        color,
    ))
}

/// An object model ready for a scene.
#[derive(Clone, Debug)]
pub struct ObjectModel {
    /// Model name (the folder name under `custom/models`).
    pub name: String,
    /// Bbox and density.
    pub info: ModelInfo,
    /// Visual meshes in the model frame.
    pub visual: Vec<RenderMesh>,
    /// Convex collision pieces (point sets) in the model frame.
    pub collision: Vec<Vec<[f32; 3]>>,
}

/// Reads and merges the info JSON files of `custom/`.
pub fn load_info(root: &Path) -> Result<BTreeMap<String, ModelInfo>> {
    let mut all = BTreeMap::new();
    for f in [
        "info_bridge_custom_v0.json",
        "info_bridge_custom_baked_tex_v0.json",
    ] {
        let path = root.join("custom").join(f);
        let text = std::fs::read_to_string(&path).map_err(|source| {
            if source.kind() == std::io::ErrorKind::NotFound {
                SimError::MissingAsset {
                    root: root.to_path_buf(),
                    what: "model info JSON".into(),
                    path: path.clone(),
                }
            } else {
                SimError::Io {
                    path: path.clone(),
                    source,
                }
            }
        })?;
        let map: BTreeMap<String, ModelInfo> =
            serde_json::from_str(&text).map_err(|e| SimError::Asset {
                path: path.clone(),
                message: format!("malformed model info (expected {{model: {{bbox: {{min, max}}, density}}}}): {e}"),
            })?;
        all.extend(map);
    }
    Ok(all)
}

/// Loads one object model from the folder, or builds it from a box in primitive mode.
pub fn load_object(
    source: &AssetSource,
    info: &BTreeMap<String, ModelInfo>,
    name: &str,
) -> Result<ObjectModel> {
    let (builtin, color) = builtin_info(name)
        .ok_or_else(|| SimError::Invalid(format!("no built-in facts for model {name}")))?;
    match source {
        AssetSource::Primitives => {
            let ext = builtin.bbox.extents().map(|e| e as f32);
            let half = ext.map(|e| e / 2.0);
            Ok(ObjectModel {
                name: name.into(),
                visual: vec![RenderMesh::cuboid(ext, color)],
                collision: vec![box_corners(half[0], half[1], half[2])],
                info: builtin,
            })
        }
        AssetSource::Folder(root) => {
            let dir = root.join("custom/models").join(name);
            let model_info = info.get(name).cloned().ok_or_else(|| SimError::Asset {
                path: root.join("custom/info_bridge_custom_v0.json"),
                message: format!("no entry for model {name}"),
            })?;
            let collision_path = dir.join("collision.obj");
            if !collision_path.is_file() {
                return Err(SimError::MissingAsset {
                    root: root.clone(),
                    what: format!("collision mesh of {name}"),
                    path: collision_path,
                });
            }
            let collision = load_collision_pieces(&collision_path)?;
            let visual_path = ["textured.obj", "textured.dae"]
                .iter()
                .map(|f| dir.join(f))
                .find(|p| p.is_file())
                .ok_or_else(|| SimError::MissingAsset {
                    root: root.clone(),
                    what: format!("visual mesh of {name}"),
                    path: dir.join("textured.dae"),
                })?;
            let visual = load_visual(&visual_path, color)?;
            Ok(ObjectModel {
                name: name.into(),
                info: model_info,
                visual,
                collision,
            })
        }
    }
}

/// Loads a background photo, checking its size.
pub fn load_background(source: &AssetSource, file: &str) -> Result<Option<st_core::Rgb8Image>> {
    match source {
        AssetSource::Primitives => Ok(None),
        AssetSource::Folder(root) => {
            let path = root.join("real_inpainting").join(file);
            if !path.is_file() {
                return Err(SimError::MissingAsset {
                    root: root.clone(),
                    what: "background photo".into(),
                    path,
                });
            }
            let img = st_core::io::load_rgb(&path)?;
            if img.width != 640 || img.height != 480 {
                return Err(SimError::Asset {
                    path,
                    message: format!("expected a 640x480 photo, got {}x{}", img.width, img.height),
                });
            }
            Ok(Some(img))
        }
    }
}
