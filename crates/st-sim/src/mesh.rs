//! Triangle meshes for rendering (positions, texture coordinates, a texture or a flat colour) and
//! their loading from COLLADA / OBJ / STL files with `mesh-loader`.

use std::collections::HashMap;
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

/// Loads the convex pieces of a collision file as SAPIEN's `add_multiple_collisions_from_file`
/// reads them: one point set per connected part (faces sharing a vertex position) of each
/// `o`/`g` object of an OBJ file, or one per mesh of other formats. The bridge spoon's single
/// object is four parts, and its one hull would fill the bowl.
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
    let mut groups: Vec<Vec<Vec<usize>>> = vec![Vec::new()];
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
                let mut face = Vec::new();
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
                    face.push(idx as usize);
                }
                if let Some(g) = groups.last_mut() {
                    g.push(face);
                }
            }
            _ => {}
        }
    }
    Ok(groups
        .iter()
        .flat_map(|faces| connected_parts(&verts, faces))
        .collect())
}

/// The vertex sets of the connected parts of one object's faces (each face a list of vertex
/// indices); vertices at the same position connect.
fn connected_parts(verts: &[[f32; 3]], faces: &[Vec<usize>]) -> Vec<Vec<[f32; 3]>> {
    let mut welded: HashMap<[u32; 3], usize> = HashMap::new();
    let mut positions: Vec<[f32; 3]> = Vec::new();
    let mut id = |i: usize| {
        let v = verts[i];
        *welded.entry(v.map(f32::to_bits)).or_insert_with(|| {
            positions.push(v);
            positions.len() - 1
        })
    };
    let faces: Vec<Vec<usize>> = faces
        .iter()
        .map(|f| f.iter().map(|&i| id(i)).collect())
        .collect();
    let mut parent: Vec<usize> = (0..positions.len()).collect();
    fn root(parent: &mut [usize], mut x: usize) -> usize {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    }
    for f in &faces {
        for &i in f.iter().skip(1) {
            let (a, b) = (root(&mut parent, i), root(&mut parent, f[0]));
            parent[a] = b;
        }
    }
    let mut part_of: HashMap<usize, usize> = HashMap::new();
    let mut parts: Vec<Vec<[f32; 3]>> = Vec::new();
    for (i, v) in positions.iter().enumerate() {
        let r = root(&mut parent, i);
        let k = *part_of.entry(r).or_insert_with(|| {
            parts.push(Vec::new());
            parts.len() - 1
        });
        parts[k].push(*v);
    }
    parts
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_obj_object_splits_into_its_connected_parts() {
        // Object `a`: a tetrahedron whose faces repeat its corners (welded: one part) and a
        // second tetrahedron apart from it; object `b`: one tetrahedron.
        let mut obj = String::from("o a\n");
        let tet = |o: f32| {
            [
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
            ]
            .map(|v: [f32; 3]| format!("v {} {} {}\n", v[0] + o, v[1], v[2]))
            .concat()
        };
        obj += &tet(0.0);
        obj += &tet(0.0);
        obj += "f 1 2 3\nf 5 6 8\nf 1 3 4\n";
        obj += &tet(5.0);
        obj += "f 9 10 11\nf 9 11 12\n";
        obj += "o b\n";
        obj += &tet(10.0);
        obj += "f 13 14 15\nf 13 15 16\n";
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("collision.obj");
        std::fs::write(&path, obj).unwrap();
        let pieces = load_collision_pieces(&path).unwrap();
        let xs: Vec<(usize, f32)> = pieces.iter().map(|p| (p.len(), p[0][0])).collect();
        assert_eq!(xs, vec![(4, 0.0), (4, 5.0), (4, 10.0)]);
    }
}
