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

/// The word that asks for [`AssetSource::Primitives`] where a folder is expected (`--assets
/// primitive`, `STVLA_ASSETS=primitive`).
pub const PRIMITIVE: &str = "primitive";

/// The SimplerEnv Bridge asset subset shipped in the repository (`assets/simpler_bridge`, with
/// its LICENSE and NOTICE.md), found where this crate was built from.
#[must_use]
pub fn bundled_assets() -> PathBuf {
    // This crate sits at <repo>/crates/st-sim.
    let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    crate_dir
        .ancestors()
        .nth(2)
        .unwrap_or(crate_dir)
        .join("assets/simpler_bridge")
}

/// `$STVLA_ASSETS` when set and not empty.
fn env_assets() -> Option<PathBuf> {
    std::env::var_os("STVLA_ASSETS")
        .filter(|p| !p.is_empty())
        .map(PathBuf::from)
}

impl AssetSource {
    /// `explicit` if given, else `$STVLA_ASSETS`, else the repository's bundled assets
    /// ([`bundled_assets`]); [`PRIMITIVE`] in either place asks for the primitive scene. A named
    /// folder must exist and hold the layout's `custom/` folder, and a build whose bundled assets
    /// are gone (a binary copied away from its checkout) must be told where they are: never a
    /// silent fallback to primitives.
    ///
    /// # Errors
    /// [`SimError::Invalid`] naming the folder, where it was named, and the way to fix it.
    pub fn resolve(explicit: Option<&Path>) -> Result<Self> {
        Self::checked(Self::chosen(explicit, env_assets().as_deref()))
    }

    /// `source` when it is the primitive scene or a folder with `custom/`; else the error.
    fn checked((source, origin): (Self, &str)) -> Result<Self> {
        let Self::Folder(folder) = source else {
            return Ok(Self::Primitives);
        };
        if folder.join("custom").is_dir() {
            return Ok(Self::Folder(folder));
        }
        let what = if folder.is_dir() {
            "has no custom/ folder"
        } else {
            "is not a folder"
        };
        Err(SimError::Invalid(format!(
            "{origin} {} {what}: expected SimplerEnv's assets (ManiSkill2_real2sim's data/ \
             layout: custom/, real_inpainting/, widowx_description/), such as the repository's \
             assets/simpler_bridge; pass --assets DIR (or STVLA_ASSETS=DIR), or --assets {PRIMITIVE} \
             for the primitive scene",
            folder.display()
        )))
    }

    /// What [`AssetSource::resolve`] picks with no argument, unchecked (for defaults that cannot
    /// fail): a missing folder is then reported by the first file a scene loads from it.
    #[must_use]
    pub fn default_source() -> Self {
        Self::chosen(None, env_assets().as_deref()).0
    }

    /// The source named by `explicit`, else by the environment's value, else the bundled
    /// folder, with the words that say where it came from.
    fn chosen(explicit: Option<&Path>, from_env: Option<&Path>) -> (Self, &'static str) {
        let (folder, origin) = match (explicit, from_env) {
            (Some(p), _) => (p, "--assets"),
            (None, Some(p)) => (p, "STVLA_ASSETS"),
            (None, None) => return (Self::Folder(bundled_assets()), "the bundled assets"),
        };
        if folder.as_os_str() == PRIMITIVE {
            (Self::Primitives, origin)
        } else {
            (Self::Folder(folder.to_path_buf()), origin)
        }
    }

    /// A one-line description of the active mode.
    #[must_use]
    pub fn describe(&self) -> String {
        match self {
            Self::Folder(p) => format!("assets: real meshes from {}", p.display()),
            Self::Primitives => "assets: primitive scene (boxes, plain background)".into(),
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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_bundled_assets_are_the_default_and_primitive_is_asked_for_by_name() {
        let bundled = bundled_assets();
        assert!(bundled.join("custom/info_bridge_custom_v0.json").is_file());
        assert!(bundled.join("NOTICE.md").is_file() && bundled.join("LICENSE").is_file());
        let default = AssetSource::checked(AssetSource::chosen(None, None)).unwrap();
        assert_eq!(default, AssetSource::Folder(bundled.clone()));
        let prim = Path::new(PRIMITIVE);
        for (explicit, env) in [
            (Some(prim), None),
            (None, Some(prim)),
            (Some(prim), Some(&*bundled)),
        ] {
            let got = AssetSource::checked(AssetSource::chosen(explicit, env)).unwrap();
            assert_eq!(got, AssetSource::Primitives);
        }
        // --assets wins over the environment.
        let got = AssetSource::checked(AssetSource::chosen(Some(&bundled), Some(prim))).unwrap();
        assert_eq!(got, AssetSource::Folder(bundled));
    }

    #[test]
    fn a_folder_without_the_layout_is_refused_naming_it_and_the_fix() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("nope");
        for (explicit, env, origin) in [
            (Some(dir.path()), None, "--assets"),
            (None, Some(missing.as_path()), "STVLA_ASSETS"),
        ] {
            let e = AssetSource::checked(AssetSource::chosen(explicit, env))
                .unwrap_err()
                .to_string();
            let named = explicit.or(env).unwrap().display().to_string();
            assert!(e.starts_with(origin) && e.contains(&named), "{e}");
            assert!(e.contains("--assets primitive"), "{e}");
        }
    }
}
