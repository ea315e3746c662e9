//! Triangle meshes for rendering (positions, texture coordinates, a texture or a flat colour) and
//! their loading from COLLADA / OBJ / STL files with `mesh-loader`.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use crate::error::{Result, SimError};

/// Textures larger than this (in either dimension) are box-filtered down to it at load: the objects
/// cover a few hundred pixels at most, and a 4096 px texture would only cost memory.
const MAX_TEXTURE_SIZE: usize = 1024;

/// One mip level of a texture: row-major sRGB bytes, row 0 at the top.
#[derive(Clone, Debug)]
struct MipLevel {
    width: usize,
    height: usize,
    data: Vec<u8>,
}

impl MipLevel {
    /// The level half the size (box filter, at least 1 texel).
    fn half(&self) -> Self {
        let (w, h) = ((self.width / 2).max(1), (self.height / 2).max(1));
        let mut data = Vec::with_capacity(w * h * 3);
        for y in 0..h {
            for x in 0..w {
                for k in 0..3 {
                    let mut acc = 0u32;
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let sx = (2 * x + dx).min(self.width - 1);
                        let sy = (2 * y + dy).min(self.height - 1);
                        acc += u32::from(self.data[(sy * self.width + sx) * 3 + k]);
                    }
                    data.push(((acc + 2) / 4) as u8);
                }
            }
        }
        Self {
            width: w,
            height: h,
            data,
        }
    }
}

/// sRGB byte to linear value.
fn srgb_lut() -> &'static [f32; 256] {
    static LUT: std::sync::OnceLock<[f32; 256]> = std::sync::OnceLock::new();
    LUT.get_or_init(|| {
        std::array::from_fn(|i| {
            let c = i as f32 / 255.0;
            if c <= 0.04045 {
                c / 12.92
            } else {
                ((c + 0.055) / 1.055).powf(2.4)
            }
        })
    })
}

/// A colour texture (sRGB-encoded, as SAPIEN loads colour textures) with its mip pyramid.
#[derive(Clone, Debug)]
pub struct Texture {
    /// Width in texels of the finest level (at most 1024: larger images are reduced at load).
    pub width: usize,
    /// Height in texels of the finest level.
    pub height: usize,
    /// Row-major sRGB bytes of the finest level, row 0 at the top of the image.
    pub data: Vec<u8>,
    /// Coarser levels, each half the previous one, down to 1x1.
    mips: Vec<MipLevel>,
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
        Ok(Self::from_rgb(img.width, img.height, img.data))
    }

    /// A texture from row-major sRGB bytes (`width * height * 3` of them).
    #[must_use]
    pub fn from_rgb(width: usize, height: usize, data: Vec<u8>) -> Self {
        let mut level = MipLevel {
            width,
            height,
            data,
        };
        while level.width > MAX_TEXTURE_SIZE || level.height > MAX_TEXTURE_SIZE {
            level = level.half();
        }
        let mut mips = Vec::new();
        let mut cur = level.clone();
        while cur.width > 1 || cur.height > 1 {
            cur = cur.half();
            mips.push(cur.clone());
        }
        Self {
            width: level.width,
            height: level.height,
            data: level.data,
            mips,
        }
    }

    /// Bilinear lookup with wrapping in linear RGB (sRGB decoded), on the mip level `lod`
    /// (0 = finest, rounded, clamped to the pyramid); `v = 0` is the bottom row (OpenGL).
    #[must_use]
    pub fn sample(&self, u: f32, v: f32, lod: f32) -> [f32; 3] {
        let l = if lod.is_finite() {
            (lod.round().max(0.0) as usize).min(self.mips.len())
        } else {
            0
        };
        if l == 0 {
            return bilinear(self.width, self.height, &self.data, u, v);
        }
        let m = &self.mips[l - 1];
        bilinear(m.width, m.height, &m.data, u, v)
    }

    /// The mean colour in linear RGB (used where a mesh has no texture coordinates).
    #[must_use]
    pub fn mean(&self) -> [f32; 3] {
        let lut = srgb_lut();
        let mut s = [0.0f64; 3];
        for t in self.data.chunks_exact(3) {
            for k in 0..3 {
                s[k] += f64::from(lut[usize::from(t[k])]);
            }
        }
        let n = (self.data.len() / 3).max(1) as f64;
        [(s[0] / n) as f32, (s[1] / n) as f32, (s[2] / n) as f32]
    }
}

/// Bilinear lookup with wrapping in a `w` x `h` level of sRGB bytes, in linear RGB; `v = 0` is
/// the bottom row.
fn bilinear(w: usize, h: usize, data: &[u8], u: f32, v: f32) -> [f32; 3] {
    let lut = srgb_lut();
    let fx = (u - u.floor()) * w as f32 - 0.5;
    let fy = (1.0 - (v - v.floor())) * h as f32 - 0.5;
    let (x0, y0) = (fx.floor(), fy.floor());
    let (tx, ty) = (fx - x0, fy - y0);
    let wrap = |i: f32, n: usize| (i as i64).rem_euclid(n as i64) as usize;
    let (xa, xb) = (wrap(x0, w), wrap(x0 + 1.0, w));
    let (ya, yb) = (wrap(y0, h), wrap(y0 + 1.0, h));
    let mut out = [0.0f32; 3];
    for (x, y, wt) in [
        (xa, ya, (1.0 - tx) * (1.0 - ty)),
        (xb, ya, tx * (1.0 - ty)),
        (xa, yb, (1.0 - tx) * ty),
        (xb, yb, tx * ty),
    ] {
        let i = (y * w + x) * 3;
        for k in 0..3 {
            out[k] += wt * lut[usize::from(data[i + k])];
        }
    }
    out
}

/// One triangle mesh with a single material, shaded as SAPIEN's rasteriser shades it: a base
/// colour (texture or flat, linear RGB), an emission added unlit, and a GGX specular lobe.
#[derive(Clone, Debug)]
pub struct RenderMesh {
    /// Vertex positions in the mesh frame (metres).
    pub positions: Vec<[f32; 3]>,
    /// Unit vertex normals in the mesh frame (empty: flat shading with the face normals).
    pub normals: Vec<[f32; 3]>,
    /// Texture coordinates per vertex (empty when the mesh has none).
    pub uvs: Vec<[f32; 2]>,
    /// Triangles as vertex indices.
    pub triangles: Vec<[u32; 3]>,
    /// Flat base colour (linear RGB) used without a texture.
    pub color: [f32; 3],
    /// Base-colour texture.
    pub texture: Option<Arc<Texture>>,
    /// Emitted colour (linear RGB), added whatever the lighting.
    pub emission: [f32; 3],
    /// Specular reflectance at normal incidence (SAPIEN's `specular`/fresnel).
    pub specular: f32,
    /// GGX roughness in `0..=1`.
    pub roughness: f32,
}

/// Specular reflectance at normal incidence of every material (the GGX lobe keeps its Schlick
/// grazing term). Fitted to the reference frames: 0 gives the lowest masked error on the robot,
/// source and target (0.04 adds 0.7-1.5 of 255 to the worst episode of three tasks).
pub const DEFAULT_SPECULAR: f32 = 0.0;
/// Roughness of a material without a shininess.
pub const DEFAULT_ROUGHNESS: f32 = 1.0;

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
            normals: Vec::new(),
            uvs: Vec::new(),
            triangles,
            color,
            texture: None,
            emission: [0.0; 3],
            specular: DEFAULT_SPECULAR,
            roughness: DEFAULT_ROUGHNESS,
        }
    }

    /// Scales and then transforms every vertex by the affine map `f`; the normals follow (by the
    /// inverse transpose of its linear part).
    #[must_use]
    pub fn mapped(mut self, f: impl Fn([f32; 3]) -> [f32; 3]) -> Self {
        if !self.normals.is_empty() {
            let o = f([0.0; 3]);
            let col = |e: [f32; 3]| {
                let p = f(e);
                nalgebra::Vector3::new(p[0] - o[0], p[1] - o[1], p[2] - o[2])
            };
            let j = nalgebra::Matrix3::from_columns(&[
                col([1.0, 0.0, 0.0]),
                col([0.0, 1.0, 0.0]),
                col([0.0, 0.0, 1.0]),
            ]);
            if let Some(inv) = j.try_inverse() {
                let nt = inv.transpose();
                for n in &mut self.normals {
                    let m = (nt * nalgebra::Vector3::new(n[0], n[1], n[2])).normalize();
                    *n = [m.x, m.y, m.z];
                }
            } else {
                self.normals.clear();
            }
        }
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

/// A material as read from a mesh file.
#[derive(Clone, Debug, Default)]
struct MaterialDesc {
    diffuse: Option<[f32; 3]>,
    diffuse_texture: Option<std::path::PathBuf>,
    emission: [f32; 3],
    shininess: Option<f32>,
}

impl MaterialDesc {
    fn from_loader(m: &mesh_loader::Material) -> Self {
        let rgb = |c: [f32; 4]| [c[0], c[1], c[2]];
        Self {
            diffuse: m.color.diffuse.map(rgb),
            diffuse_texture: m.texture.diffuse.clone(),
            emission: m.color.emissive.map_or([0.0; 3], rgb),
            shininess: m.shininess,
        }
    }
}

/// SAPIEN's (svulkan2's) conversion of a Phong shininess to a roughness.
fn shininess_to_roughness(ns: f32) -> f32 {
    if ns <= 5.0 {
        1.0
    } else if ns >= 1605.0 {
        0.0
    } else {
        1.0 - (ns - 5.0).sqrt() * 0.025
    }
}

/// The first child element of `n` named `tag`.
fn child<'a, 'i>(n: roxmltree::Node<'a, 'i>, tag: &str) -> Option<roxmltree::Node<'a, 'i>> {
    n.children()
        .find(|c| c.is_element() && c.tag_name().name() == tag)
}

/// The triangle primitives of every geometry of a COLLADA file, in document order: geometry id
/// to `(triangle count, material)` per primitive. `mesh-loader` keeps only a geometry's first
/// material, so the per-primitive materials (the spoon's silver bowl, the cubes' faces) are
/// read here.
fn collada_primitives(path: &Path) -> Result<HashMap<String, Vec<(usize, MaterialDesc)>>> {
    let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let doc = roxmltree::Document::parse(&text).map_err(|e| SimError::Asset {
        path: path.to_path_buf(),
        message: format!("cannot parse COLLADA XML: {e}"),
    })?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let by_id: HashMap<&str, roxmltree::Node<'_, '_>> = doc
        .descendants()
        .filter_map(|n| n.attribute("id").map(|id| (id, n)))
        .collect();
    let floats = |n: Option<roxmltree::Node<'_, '_>>| -> Option<Vec<f32>> {
        let t = n?.text()?;
        Some(
            t.split_whitespace()
                .filter_map(|x| x.parse().ok())
                .collect(),
        )
    };
    let color = |n: Option<roxmltree::Node<'_, '_>>| -> Option<[f32; 3]> {
        let v = floats(n.and_then(|n| child(n, "color")))?;
        (v.len() >= 3).then(|| [v[0], v[1], v[2]])
    };
    // Symbol (as primitives name it) to material id.
    let mut symbols: HashMap<&str, &str> = HashMap::new();
    for im in doc
        .descendants()
        .filter(|n| n.has_tag_name("instance_material"))
    {
        if let (Some(sym), Some(t)) = (im.attribute("symbol"), im.attribute("target")) {
            symbols.insert(sym, t.trim_start_matches('#'));
        }
    }
    let material = |symbol: &str| -> MaterialDesc {
        let mat_id = symbols.get(symbol).copied().unwrap_or(symbol);
        let Some(effect) = by_id
            .get(mat_id)
            .and_then(|m| child(*m, "instance_effect"))
            .and_then(|ie| ie.attribute("url"))
            .and_then(|u| by_id.get(u.trim_start_matches('#')))
        else {
            return MaterialDesc::default();
        };
        let Some(profile) = child(*effect, "profile_COMMON") else {
            return MaterialDesc::default();
        };
        let params: HashMap<&str, roxmltree::Node<'_, '_>> = profile
            .children()
            .filter(|c| c.has_tag_name("newparam"))
            .filter_map(|c| c.attribute("sid").map(|sid| (sid, c)))
            .collect();
        let Some(shader) = child(profile, "technique").and_then(|t| {
            t.children().find(|c| {
                c.is_element()
                    && ["lambert", "phong", "blinn", "constant"].contains(&c.tag_name().name())
            })
        }) else {
            return MaterialDesc::default();
        };
        let texture_file = |n: roxmltree::Node<'_, '_>| -> Option<std::path::PathBuf> {
            let sampler = child(n, "texture")?.attribute("texture")?;
            let image_id = params
                .get(sampler)
                .and_then(|p| child(*p, "sampler2D"))
                .and_then(|s| child(s, "source"))
                .and_then(|s| s.text())
                .and_then(|src| params.get(src.trim()))
                .and_then(|p| child(*p, "surface"))
                .and_then(|s| child(s, "init_from"))
                .and_then(|i| i.text())
                .map_or(sampler, str::trim);
            let file = by_id
                .get(image_id)
                .and_then(|img| child(*img, "init_from"))
                .and_then(|i| i.text())?;
            Some(dir.join(file.trim().trim_start_matches("file://")))
        };
        let diffuse = child(shader, "diffuse");
        MaterialDesc {
            diffuse: color(diffuse),
            diffuse_texture: diffuse.and_then(texture_file),
            emission: color(child(shader, "emission")).unwrap_or([0.0; 3]),
            shininess: floats(child(shader, "shininess").and_then(|s| child(s, "float")))
                .and_then(|v| v.first().copied()),
        }
    };
    let mut out = HashMap::new();
    for g in doc.descendants().filter(|n| n.has_tag_name("geometry")) {
        let (Some(id), Some(mesh)) = (g.attribute("id"), child(g, "mesh")) else {
            continue;
        };
        let prims: Vec<(usize, MaterialDesc)> = mesh
            .children()
            .filter(|c| c.has_tag_name("triangles") || c.has_tag_name("polylist"))
            .map(|c| {
                let count = c
                    .attribute("count")
                    .and_then(|n| n.parse().ok())
                    .unwrap_or(0);
                (
                    count,
                    c.attribute("material").map(&material).unwrap_or_default(),
                )
            })
            .collect();
        out.insert(id.to_string(), prims);
    }
    Ok(out)
}

/// Unit normals per vertex: area-weighted face normals summed over the vertices at the same
/// position (smooth shading, as SAPIEN generates for meshes without normals).
fn smooth_normals(positions: &[[f32; 3]], triangles: &[[u32; 3]]) -> Vec<[f32; 3]> {
    let mut id: HashMap<[u32; 3], usize> = HashMap::new();
    let keys: Vec<usize> = positions
        .iter()
        .map(|p| {
            let n = id.len();
            *id.entry(p.map(f32::to_bits)).or_insert(n)
        })
        .collect();
    let mut acc = vec![[0.0f32; 3]; id.len()];
    for t in triangles {
        let [a, b, c] = t.map(|i| positions[i as usize]);
        let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let n = [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ];
        for &i in t {
            let s = &mut acc[keys[i as usize]];
            for k in 0..3 {
                s[k] += n[k];
            }
        }
    }
    keys.iter().map(|&k| unit_or_z(acc[k])).collect()
}

/// `n` scaled to unit length, or +z for a zero vector.
fn unit_or_z(n: [f32; 3]) -> [f32; 3] {
    let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    if l > 0.0 {
        [n[0] / l, n[1] / l, n[2] / l]
    } else {
        [0.0, 0.0, 1.0]
    }
}

/// Loads a visual mesh file (COLLADA, OBJ with MTL, STL) with its materials: base colour or
/// texture (with its coordinates), emission, specular and roughness, and vertex normals (the
/// file's, else smooth ones). A COLLADA geometry with several materials becomes one mesh per
/// material. `fallback_color` is used for materials with neither a texture nor a diffuse colour.
pub fn load_visual(path: &Path, fallback_color: [f32; 3]) -> Result<Vec<RenderMesh>> {
    let scene = load_scene(path)?;
    let is_dae = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("dae"));
    let prims = if is_dae {
        collada_primitives(path)?
    } else {
        HashMap::new()
    };
    let mut out = Vec::new();
    let mut cache: Vec<(std::path::PathBuf, Arc<Texture>)> = Vec::new();
    for (i, m) in scene.meshes.iter().enumerate() {
        if m.faces.is_empty() {
            continue;
        }
        let n = m.vertices.len() as u32;
        if m.faces.iter().any(|f| f.iter().any(|&v| v >= n)) {
            return Err(SimError::Asset {
                path: path.to_path_buf(),
                message: "a face indexes a vertex that does not exist".into(),
            });
        }
        let whole = scene
            .materials
            .get(i)
            .map(MaterialDesc::from_loader)
            .unwrap_or_default();
        // Face ranges with their materials: the COLLADA primitives when they account for every
        // face (mesh-loader emits them in order, three fresh vertices per face), else one.
        let mut parts: Vec<(std::ops::Range<usize>, MaterialDesc)> = Vec::new();
        if let Some(p) = prims.get(&m.name) {
            let total: usize = p.iter().map(|(c, _)| c).sum();
            if total == m.faces.len() && m.vertices.len() == 3 * total && !p.is_empty() {
                let mut start = 0;
                for (c, desc) in p {
                    parts.push((start..start + c, desc.clone()));
                    start += c;
                }
            }
        }
        if parts.is_empty() {
            parts.push((0..m.faces.len(), whole));
        }
        let split = parts.len() > 1;
        for (range, desc) in parts {
            let (positions, normals, uvs, triangles) = if split {
                let vr = 3 * range.start..3 * range.end;
                let sub = |v: &Vec<[f32; 3]>| {
                    if v.len() == m.vertices.len() {
                        v[vr.clone()].to_vec()
                    } else {
                        Vec::new()
                    }
                };
                let uvs = if m.texcoords[0].len() == m.vertices.len() {
                    m.texcoords[0][vr.clone()].to_vec()
                } else {
                    Vec::new()
                };
                let tris: Vec<[u32; 3]> = (0..range.len() as u32)
                    .map(|f| [3 * f, 3 * f + 1, 3 * f + 2])
                    .collect();
                (m.vertices[vr.clone()].to_vec(), sub(&m.normals), uvs, tris)
            } else {
                let normals = if m.normals.len() == m.vertices.len() {
                    m.normals.clone()
                } else {
                    Vec::new()
                };
                let uvs = if m.texcoords[0].len() == m.vertices.len() {
                    m.texcoords[0].clone()
                } else {
                    Vec::new()
                };
                (m.vertices.clone(), normals, uvs, m.faces.clone())
            };
            let normals =
                if normals.is_empty() || normals.iter().any(|n| !n.iter().all(|x| x.is_finite())) {
                    smooth_normals(&positions, &triangles)
                } else {
                    normals.iter().map(|&n| unit_or_z(n)).collect()
                };
            let mut color = desc.diffuse.unwrap_or(fallback_color);
            let mut texture = None;
            if let Some(tp) = desc.diffuse_texture.clone() {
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
                        message: format!(
                            "texture {} named by the material is missing",
                            tp.display()
                        ),
                    });
                }
            }
            if uvs.is_empty() {
                if let Some(t) = texture.take() {
                    color = t.mean();
                }
            }
            // SAPIEN's images match its default reflectance, not the files' specular colours
            // (the WidowX's MTL says Ks 0.5: measured against the reference frames, that makes
            // the arm twice as bright as SimplerEnv draws it).
            let specular = DEFAULT_SPECULAR;
            let roughness = desc
                .shininess
                .map_or(DEFAULT_ROUGHNESS, shininess_to_roughness);
            out.push(RenderMesh {
                positions,
                normals,
                uvs,
                triangles,
                color,
                texture,
                emission: desc.emission,
                specular,
                roughness,
            });
        }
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

    #[test]
    fn a_collada_geometry_with_two_materials_becomes_two_meshes() {
        // Two triangles of one geometry: the first emissive with a black diffuse (as the baked
        // cubes), the second grey (as the spoon's bowl).
        let dae = r##"<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset><unit name="meter" meter="1"/><up_axis>Z_UP</up_axis></asset>
  <library_effects>
    <effect id="a-effect"><profile_COMMON><technique sid="common"><lambert>
      <emission><color sid="emission">0.2 0.4 0.3 1</color></emission>
      <diffuse><color sid="diffuse">0 0 0 1</color></diffuse>
    </lambert></technique></profile_COMMON></effect>
    <effect id="b-effect"><profile_COMMON><technique sid="common"><lambert>
      <emission><color sid="emission">0 0 0 1</color></emission>
      <diffuse><color sid="diffuse">0.6 0.6 0.6 1</color></diffuse>
    </lambert></technique></profile_COMMON></effect>
  </library_effects>
  <library_materials>
    <material id="a-material" name="a"><instance_effect url="#a-effect"/></material>
    <material id="b-material" name="b"><instance_effect url="#b-effect"/></material>
  </library_materials>
  <library_geometries>
    <geometry id="g-mesh" name="g"><mesh>
      <source id="g-pos"><float_array id="g-pos-array" count="12">0 0 0 1 0 0 0 1 0 1 1 0</float_array>
        <technique_common><accessor source="#g-pos-array" count="4" stride="3">
          <param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/>
        </accessor></technique_common></source>
      <vertices id="g-vtx"><input semantic="POSITION" source="#g-pos"/></vertices>
      <triangles material="a-material" count="1"><input semantic="VERTEX" source="#g-vtx" offset="0"/><p>0 1 2</p></triangles>
      <triangles material="b-material" count="1"><input semantic="VERTEX" source="#g-vtx" offset="0"/><p>1 3 2</p></triangles>
    </mesh></geometry>
  </library_geometries>
  <library_visual_scenes><visual_scene id="Scene" name="Scene">
    <node id="n" name="n" type="NODE"><matrix sid="transform">1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1</matrix>
      <instance_geometry url="#g-mesh" name="g"><bind_material><technique_common>
        <instance_material symbol="a-material" target="#a-material"/>
        <instance_material symbol="b-material" target="#b-material"/>
      </technique_common></bind_material></instance_geometry></node>
  </visual_scene></library_visual_scenes>
  <scene><instance_visual_scene url="#Scene"/></scene>
</COLLADA>"##;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("textured.dae");
        std::fs::write(&path, dae).unwrap();
        let meshes = load_visual(&path, [1.0, 0.0, 1.0]).unwrap();
        assert_eq!(meshes.len(), 2);
        assert_eq!(meshes[0].emission, [0.2, 0.4, 0.3]);
        assert_eq!(meshes[0].color, [0.0; 3]);
        assert_eq!(meshes[1].emission, [0.0; 3]);
        assert_eq!(meshes[1].color, [0.6; 3]);
        for m in &meshes {
            assert_eq!(m.triangles.len(), 1);
            // No normals in the file: smooth ones, here the plane's.
            assert_eq!(m.normals.len(), 3);
            assert!(m.normals.iter().all(|n| (n[2].abs() - 1.0).abs() < 1e-6));
        }
    }

    #[test]
    fn mipmapped_textures_decode_srgb() {
        // 4x2 texels: white and black columns; level 1 averages them (in sRGB bytes).
        let data: Vec<u8> = (0..8)
            .flat_map(|i| [if i % 2 == 0 { 255 } else { 0 }; 3])
            .collect();
        let t = Texture::from_rgb(4, 2, data);
        let white = t.sample(0.125, 0.5, 0.0);
        assert!((white[0] - 1.0).abs() < 1e-6, "{white:?}");
        let grey = t.sample(0.3, 0.5, 1.0)[0];
        let expect = srgb_lut()[128];
        assert!((grey - expect).abs() < 1e-3, "{grey} vs {expect}");
    }
}
