//! Triangle meshes for rendering (positions, texture coordinates, a texture or a flat colour) and
//! their loading from COLLADA / OBJ / STL files with `mesh-loader`.

use std::path::Path;
use std::sync::Arc;

use crate::error::{Result, SimError};

/// An RGB texture with values in `0..1`.
#[derive(Clone, Debug)]
pub struct Texture {
    /// Width in texels.
    pub width: usize,
    /// Height in texels.
    pub height: usize,
    /// Row-major RGB bytes, row 0 at the top of the image.
    pub data: Vec<u8>,
}

impl Texture {
    /// Loads a PNG or JPEG texture.
    pub fn load(path: &Path) -> Result<Self> {
        let img = st_core::io::load_rgb(path)?;
        if img.width == 0 || img.height == 0 {
            return Err(SimError::Asset {
                path: path.to_path_buf(),
                message: "texture is empty".into(),
            });
        }
        Ok(Self {
            width: img.width,
            height: img.height,
            data: img.data,
        })
    }

    /// Nearest-texel lookup with wrapping; `v = 0` is the bottom row (OpenGL convention).
    #[must_use]
    pub fn sample(&self, u: f32, v: f32) -> [f32; 3] {
        let fu = u - u.floor();
        let fv = v - v.floor();
        let x = ((fu * self.width as f32) as usize).min(self.width - 1);
        let y = (((1.0 - fv) * self.height as f32) as usize).min(self.height - 1);
        let i = (y * self.width + x) * 3;
        [
            f32::from(self.data[i]) / 255.0,
            f32::from(self.data[i + 1]) / 255.0,
            f32::from(self.data[i + 2]) / 255.0,
        ]
    }

    /// The mean colour (used where a mesh has no texture coordinates).
    #[must_use]
    pub fn mean(&self) -> [f32; 3] {
        let mut s = [0.0f64; 3];
        for t in self.data.chunks_exact(3) {
            for k in 0..3 {
                s[k] += f64::from(t[k]);
            }
        }
        let n = (self.data.len() / 3).max(1) as f64 * 255.0;
        [(s[0] / n) as f32, (s[1] / n) as f32, (s[2] / n) as f32]
    }
}

/// One triangle mesh with a single material.
#[derive(Clone, Debug)]
pub struct RenderMesh {
    /// Vertex positions in the mesh frame (metres).
    pub positions: Vec<[f32; 3]>,
    /// Texture coordinates per vertex (empty when the mesh has none).
    pub uvs: Vec<[f32; 2]>,
    /// Triangles as vertex indices.
    pub triangles: Vec<[u32; 3]>,
    /// Flat colour used without a texture.
    pub color: [f32; 3],
    /// Diffuse texture.
    pub texture: Option<Arc<Texture>>,
}

impl RenderMesh {
    /// An axis-aligned box centred at the origin with the given full extents.
    #[must_use]
    pub fn cuboid(extents: [f32; 3], color: [f32; 3]) -> Self {
        let [hx, hy, hz] = [extents[0] / 2.0, extents[1] / 2.0, extents[2] / 2.0];
        let positions = box_corners(hx, hy, hz);
        let quads: [[u32; 4]; 6] = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        let mut triangles = Vec::new();
        for q in quads {
            triangles.push([q[0], q[1], q[2]]);
            triangles.push([q[0], q[2], q[3]]);
        }
        Self {
            positions,
            uvs: Vec::new(),
            triangles,
            color,
            texture: None,
        }
    }

    /// Scales and then transforms every vertex by `f`.
    #[must_use]
    pub fn mapped(mut self, f: impl Fn([f32; 3]) -> [f32; 3]) -> Self {
        for p in &mut self.positions {
            *p = f(*p);
        }
        self
    }

    /// Axis-aligned bounds `(min, max)` of the vertices.
    #[must_use]
    pub fn bounds(meshes: &[Self]) -> ([f32; 3], [f32; 3]) {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for m in meshes {
            for p in &m.positions {
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
        }
        (lo, hi)
    }
}

/// The 8 corners of a box with half extents, index bit 0 = +z, bit 1 = +y, bit 2 = +x.
#[must_use]
pub fn box_corners(hx: f32, hy: f32, hz: f32) -> Vec<[f32; 3]> {
    let mut v = Vec::with_capacity(8);
    for i in 0..8u32 {
        v.push([
            if i & 4 != 0 { hx } else { -hx },
            if i & 2 != 0 { hy } else { -hy },
            if i & 1 != 0 { hz } else { -hz },
        ]);
    }
    v
}

fn load_scene(path: &Path) -> Result<mesh_loader::Scene> {
    if !path.is_file() {
        return Err(SimError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "file not found"),
        });
    }
    let scene = mesh_loader::Loader::default()
        .merge_meshes(false)
        .load(path)
        .map_err(|e| SimError::Asset {
            path: path.to_path_buf(),
            message: format!("cannot parse mesh: {e}"),
        })?;
    if scene.meshes.iter().all(|m| m.faces.is_empty()) {
        return Err(SimError::Asset {
            path: path.to_path_buf(),
            message: "mesh file has no triangles".into(),
        });
    }
    Ok(scene)
}

/// Loads a visual mesh file (COLLADA, OBJ with MTL, STL) with its textures. `fallback_color` is
/// used for materials with neither a texture nor a diffuse colour.
pub fn load_visual(path: &Path, fallback_color: [f32; 3]) -> Result<Vec<RenderMesh>> {
    let scene = load_scene(path)?;
    let mut out = Vec::new();
    let mut cache: Vec<(std::path::PathBuf, Arc<Texture>)> = Vec::new();
    for (i, m) in scene.meshes.iter().enumerate() {
        if m.faces.is_empty() {
            continue;
        }
        let mat = scene.materials.get(i);
        let mut color = mat
            .and_then(|m| m.color.diffuse)
            .map_or(fallback_color, |c| [c[0], c[1], c[2]]);
        let mut texture = None;
        if let Some(tp) = mat.and_then(|m| m.texture.diffuse.clone()) {
            let tp = if tp.is_absolute() {
                tp
            } else {
                path.parent().unwrap_or(Path::new(".")).join(tp)
            };
            if let Some((_, t)) = cache.iter().find(|(p, _)| *p == tp) {
                texture = Some(t.clone());
            } else if tp.is_file() {
                let t = Arc::new(Texture::load(&tp)?);
                cache.push((tp, t.clone()));
                texture = Some(t);
            } else {
                return Err(SimError::Asset {
                    path: path.to_path_buf(),
                    message: format!("texture {} named by the material is missing", tp.display()),
                });
            }
        }
        let uvs: Vec<[f32; 2]> = if m.texcoords[0].len() == m.vertices.len() {
            m.texcoords[0].clone()
        } else {
            Vec::new()
        };
        if uvs.is_empty() {
            if let Some(t) = texture.take() {
                color = t.mean();
            }
        }
        let n = m.vertices.len() as u32;
        if m.faces.iter().any(|f| f.iter().any(|&v| v >= n)) {
            return Err(SimError::Asset {
                path: path.to_path_buf(),
                message: "a face indexes a vertex that does not exist".into(),
            });
        }
        out.push(RenderMesh {
            positions: m.vertices.clone(),
            uvs,
            triangles: m.faces.clone(),
            color,
            texture,
        });
    }
    Ok(out)
}

/// Loads the convex pieces of a collision file: one point set per `o`/`g` object of an OBJ file
/// (each piece is a convex hull, as SAPIEN's `add_multiple_collisions_from_file` reads them), or
/// one per mesh of other formats.
pub fn load_collision_pieces(path: &Path) -> Result<Vec<Vec<[f32; 3]>>> {
    let is_obj = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("obj"));
    let pieces = if is_obj {
        obj_pieces(path)?
    } else {
        load_scene(path)?
            .meshes
            .into_iter()
            .map(|m| m.vertices)
            .collect()
    };
    let pieces: Vec<Vec<[f32; 3]>> = pieces.into_iter().filter(|p| p.len() >= 4).collect();
    if pieces.is_empty() {
        return Err(SimError::Asset {
            path: path.to_path_buf(),
            message: "no collision piece with at least 4 vertices".into(),
        });
    }
    Ok(pieces)
}

fn obj_pieces(path: &Path) -> Result<Vec<Vec<[f32; 3]>>> {
    let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let bad = |line: usize, what: &str| SimError::Asset {
        path: path.to_path_buf(),
        message: format!("line {line}: {what}"),
    };
    let mut verts: Vec<[f32; 3]> = Vec::new();
    let mut groups: Vec<Vec<usize>> = vec![Vec::new()];
    for (ln, line) in text.lines().enumerate() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let mut v = [0.0f32; 3];
                for c in &mut v {
                    *c = it
                        .next()
                        .and_then(|x| x.parse().ok())
                        .ok_or_else(|| bad(ln + 1, "vertex needs 3 numbers"))?;
                }
                verts.push(v);
            }
            Some("o" | "g") if groups.last().is_some_and(|g| !g.is_empty()) => {
                groups.push(Vec::new());
            }
            Some("f") => {
                for tok in it {
                    let i: i64 = tok
                        .split('/')
                        .next()
                        .and_then(|x| x.parse().ok())
                        .ok_or_else(|| bad(ln + 1, "bad face index"))?;
                    let idx = if i < 0 { verts.len() as i64 + i } else { i - 1 };
                    if idx < 0 || idx as usize >= verts.len() {
                        return Err(bad(ln + 1, "face index out of range"));
                    }
                    if let Some(g) = groups.last_mut() {
                        g.push(idx as usize);
                    }
                }
            }
            _ => {}
        }
    }
    Ok(groups
        .into_iter()
        .map(|mut g| {
            g.sort_unstable();
            g.dedup();
            g.into_iter().map(|i| verts[i]).collect()
        })
        .collect())
}
