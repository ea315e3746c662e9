//! A z-buffer rasteriser of our own: RGB, metric z-depth and per-pixel segmentation in one pass,
//! with perspective-correct, mip-mapped texturing, smooth normals, SAPIEN's shading (ambient,
//! directional lights with Lambert and GGX terms, emission, gamma 1/2.2; see [`Lighting`]) and
//! the "visual matching" background overlay.
//!
//! [`Lighting`]: crate::camera::Lighting

use std::sync::Arc;

use st_core::{DepthMap, Rgb8Image};

use crate::camera::Camera;
use crate::math::Iso;
use crate::mesh::RenderMesh;

/// Segmentation labels of the reference data.
pub mod label {
    /// Background, table, nothing hit.
    pub const BACKGROUND: u8 = 0;
    /// A robot link.
    pub const ROBOT: u8 = 1;
    /// The source object.
    pub const SOURCE: u8 = 2;
    /// The target object.
    pub const TARGET: u8 = 3;
    /// Other task actors (the sink).
    pub const OTHER: u8 = 4;
}

/// Something to draw: meshes at a pose with a segmentation label.
#[derive(Clone, Copy, Debug)]
pub struct DrawItem<'a> {
    /// Meshes in the item frame.
    pub meshes: &'a [RenderMesh],
    /// Item frame to world.
    pub pose: Iso,
    /// Segmentation label.
    pub label: u8,
    /// Whether its pixels show its own colour (false: the background photo shows through, as for
    /// SimplerEnv's `rgb_always_overlay_objects` and the table).
    pub rgb: bool,
}

/// One rendered frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Colour image.
    pub rgb: Rgb8Image,
    /// z-depth in metres, 0 where nothing was hit.
    pub depth: DepthMap,
    /// Segmentation labels, row-major.
    pub seg: Vec<u8>,
}

const NEAR: f32 = 0.01;

/// A partly drawn frame: z-buffer, segmentation and final colours, over a background.
///
/// The camera of an episode never moves, so the scenery that never moves either (table, sink,
/// robot base) is drawn once into a layer; each step copies it and draws only the moving items
/// over it with the z-test ([`Layer::frame`]). Pixels an item with `rgb = false` covers show the
/// background, exactly as when everything is drawn at once.
#[derive(Clone, Debug)]
pub struct Layer {
    width: usize,
    height: usize,
    /// z-depth, `INFINITY` where nothing was drawn.
    zbuf: Vec<f32>,
    seg: Vec<u8>,
    /// Final RGB bytes: an item's shaded colour, or the background.
    rgb: Vec<u8>,
    /// The background at this resolution (shared by copies of the layer).
    background: Arc<[u8]>,
}

impl Layer {
    /// An empty layer of the camera's size over `background` (resized by nearest neighbour if the
    /// sizes differ) or, without one, the colour `plain`.
    #[must_use]
    pub fn new(cam: &Camera, background: Option<&Rgb8Image>, plain: [u8; 3]) -> Self {
        let (w, h) = (cam.width, cam.height);
        let mut bg = Vec::with_capacity(w * h * 3);
        for y in 0..h {
            for x in 0..w {
                let px = match background {
                    Some(b) => b.pixel(x * b.width / w, y * b.height / h),
                    None => plain,
                };
                bg.extend_from_slice(&px);
            }
        }
        Self {
            width: w,
            height: h,
            zbuf: vec![f32::INFINITY; w * h],
            seg: vec![label::BACKGROUND; w * h],
            rgb: bg.clone(),
            background: bg.into(),
        }
    }

    /// Draws `items` into the layer with the z-test (a nearer or equal pixel already drawn wins).
    pub fn draw(&mut self, cam: &Camera, items: &[DrawItem<'_>]) {
        debug_assert_eq!((cam.width, cam.height), (self.width, self.height));
        for item in items {
            draw_item(cam, item, self);
        }
    }

    /// A copy of the layer with `items` drawn over it, as a frame.
    #[must_use]
    pub fn frame(&self, cam: &Camera, items: &[DrawItem<'_>]) -> Frame {
        let mut l = self.clone();
        l.draw(cam, items);
        l.into_frame()
    }

    /// The finished frame: depth 0 where nothing was drawn.
    #[must_use]
    pub fn into_frame(self) -> Frame {
        let mut depth = self.zbuf;
        for z in &mut depth {
            if !z.is_finite() {
                *z = 0.0;
            }
        }
        Frame {
            rgb: Rgb8Image {
                width: self.width,
                height: self.height,
                data: self.rgb,
            },
            depth: DepthMap {
                width: self.width,
                height: self.height,
                data: depth,
            },
            seg: self.seg,
        }
    }
}

/// Renders the items. Pixels not covered by an item with `rgb = true` take `background` (resized
/// by nearest neighbour if the sizes differ) or `plain` when there is none.
#[must_use]
pub fn render(
    cam: &Camera,
    items: &[DrawItem<'_>],
    background: Option<&Rgb8Image>,
    plain: [u8; 3],
) -> Frame {
    let mut l = Layer::new(cam, background, plain);
    l.draw(cam, items);
    l.into_frame()
}

/// A directional light in camera space: unit vector towards the light, colour.
type CamLight = ([f32; 3], [f32; 3]);

fn draw_item(cam: &Camera, item: &DrawItem<'_>, tg: &mut Layer) {
    let k = cam.intrinsics;
    let cam_rot = cam.world_to_cam.rotation.cast::<f32>();
    let lights: Vec<CamLight> = cam
        .lighting
        .directional
        .iter()
        .filter_map(|l| {
            let d = nalgebra::Vector3::from(l.direction);
            let n = d.norm();
            (n > 0.0).then(|| {
                let to_light = cam_rot * (-d / n);
                ([to_light.x, to_light.y, to_light.z], l.color)
            })
        })
        .collect();
    let m = (cam.world_to_cam * item.pose)
        .to_homogeneous()
        .cast::<f32>();
    for mesh in item.meshes {
        let pts: Vec<[f32; 3]> = mesh
            .positions
            .iter()
            .map(|p| {
                [
                    m[(0, 0)] * p[0] + m[(0, 1)] * p[1] + m[(0, 2)] * p[2] + m[(0, 3)],
                    m[(1, 0)] * p[0] + m[(1, 1)] * p[1] + m[(1, 2)] * p[2] + m[(1, 3)],
                    m[(2, 0)] * p[0] + m[(2, 1)] * p[1] + m[(2, 2)] * p[2] + m[(2, 3)],
                ]
            })
            .collect();
        let smooth = item.rgb && mesh.normals.len() == mesh.positions.len();
        let nrm: Vec<[f32; 3]> = if smooth {
            mesh.normals
                .iter()
                .map(|n| {
                    [
                        m[(0, 0)] * n[0] + m[(0, 1)] * n[1] + m[(0, 2)] * n[2],
                        m[(1, 0)] * n[0] + m[(1, 1)] * n[1] + m[(1, 2)] * n[2],
                        m[(2, 0)] * n[0] + m[(2, 1)] * n[1] + m[(2, 2)] * n[2],
                    ]
                })
                .collect()
        } else {
            Vec::new()
        };
        let tex = if mesh.uvs.len() == mesh.positions.len() {
            mesh.texture.as_deref()
        } else {
            None
        };
        let style = Style {
            label: item.label,
            rgb: item.rgb,
            tex,
            flat: mesh.color,
            emission: mesh.emission,
            specular: mesh.specular,
            roughness: mesh.roughness,
            lights: &lights,
            ambient: cam.lighting.ambient,
        };
        for t in &mesh.triangles {
            let idx = [t[0] as usize, t[1] as usize, t[2] as usize];
            let e1 = sub(pts[idx[1]], pts[idx[0]]);
            let e2 = sub(pts[idx[2]], pts[idx[0]]);
            let face = [
                e1[1] * e2[2] - e1[2] * e2[1],
                e1[2] * e2[0] - e1[0] * e2[2],
                e1[0] * e2[1] - e1[1] * e2[0],
            ];
            let tri = idx.map(|i| Vert {
                p: pts[i],
                uv: if tex.is_some() { mesh.uvs[i] } else { [0.0; 2] },
                n: if smooth { nrm[i] } else { face },
            });
            let mut tris = [tri; 2];
            let n_tris = if tri.iter().all(|v| v.p[2] >= NEAR) {
                1
            } else {
                let (poly, n) = clip_near(&tri);
                for i in 1..n.saturating_sub(1) {
                    tris[i - 1] = [poly[0], poly[i], poly[i + 1]];
                }
                n.saturating_sub(2)
            };
            for t in &tris[..n_tris] {
                raster(&k, t, &style, tg);
            }
        }
    }
}

#[derive(Clone, Copy)]
struct Vert {
    p: [f32; 3],
    uv: [f32; 2],
    /// Normal in camera space (not necessarily unit).
    n: [f32; 3],
}

struct Style<'a> {
    label: u8,
    rgb: bool,
    tex: Option<&'a crate::mesh::Texture>,
    flat: [f32; 3],
    emission: [f32; 3],
    specular: f32,
    roughness: f32,
    lights: &'a [CamLight],
    ambient: [f32; 3],
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn normalized(a: [f32; 3]) -> [f32; 3] {
    let l = dot(a, a).sqrt();
    if l > 0.0 {
        [a[0] / l, a[1] / l, a[2] / l]
    } else {
        [0.0, 0.0, 0.0]
    }
}

/// Clips a triangle against the plane z = NEAR (Sutherland-Hodgman), keeping z >= NEAR.
fn clip_near(tri: &[Vert; 3]) -> ([Vert; 4], usize) {
    let mut out = [tri[0]; 4];
    let mut n = 0;
    for i in 0..3 {
        let a = tri[i];
        let b = tri[(i + 1) % 3];
        let ina = a.p[2] >= NEAR;
        let inb = b.p[2] >= NEAR;
        if ina {
            out[n] = a;
            n += 1;
        }
        if ina != inb {
            let t = (NEAR - a.p[2]) / (b.p[2] - a.p[2]);
            let lerp = |x: f32, y: f32| x + (y - x) * t;
            out[n] = Vert {
                p: [lerp(a.p[0], b.p[0]), lerp(a.p[1], b.p[1]), NEAR],
                uv: [lerp(a.uv[0], b.uv[0]), lerp(a.uv[1], b.uv[1])],
                n: [
                    lerp(a.n[0], b.n[0]),
                    lerp(a.n[1], b.n[1]),
                    lerp(a.n[2], b.n[2]),
                ],
            };
            n += 1;
        }
    }
    (out, n)
}

/// SAPIEN's GGX specular term for one light (times `NoL`), per unit light colour.
fn ggx(nol: f32, nov: f32, noh: f32, voh: f32, roughness: f32, fresnel: f32) -> f32 {
    let alpha = roughness * roughness;
    let alpha2 = alpha * alpha;
    let k = (alpha + 2.0 * roughness + 1.0) / 8.0;
    let fmi = (-5.55473 * voh - 6.98316) * voh;
    let frac = (fresnel + (1.0 - fresnel) * fmi.exp2()) * alpha2;
    let nom0 = noh * noh * (alpha2 - 1.0) + 1.0;
    let nom1 = nov * (1.0 - k) + k;
    let nom2 = nol * (1.0 - k) + k;
    let pi = std::f32::consts::PI;
    let nom = (4.0 * pi * nom0 * nom0 * nom1 * nom2).clamp(1e-6, 4.0 * pi);
    frac / nom * nol
}

/// SAPIEN's deferred lighting of one surface point (camera space): emission, ambient times base
/// colour, and for every directional light Lambert (`/ pi`) plus GGX; then the 1/2.2 gamma of its
/// composite pass. `n` faces the camera, `v` is the unit vector to the camera.
fn shade(base: [f32; 3], n: [f32; 3], v: [f32; 3], st: &Style<'_>) -> [u8; 3] {
    let mut c = [
        st.emission[0] + st.ambient[0] * base[0],
        st.emission[1] + st.ambient[1] * base[1],
        st.emission[2] + st.ambient[2] * base[2],
    ];
    let nov = dot(n, v).clamp(1e-6, 1.0);
    for (l, e) in st.lights {
        let nol = dot(n, *l).clamp(0.0, 1.0);
        let h = normalized([l[0] + v[0], l[1] + v[1], l[2] + v[2]]);
        let noh = dot(n, h).clamp(1e-6, 1.0);
        let voh = dot(v, h).clamp(1e-6, 1.0);
        let d = nol / std::f32::consts::PI;
        let s = ggx(nol, nov, noh, voh, st.roughness, st.specular);
        for k in 0..3 {
            c[k] += e[k] * (base[k] * d + s);
        }
    }
    c.map(gamma_u8)
}

/// Entries of the gamma table over linear values `0..=1`.
const GAMMA_STEPS: usize = 1 << 16;

/// `x^(1/2.2)` as a byte, from a table (the per-pixel `powf` was a third of the shading time).
fn gamma_u8(x: f32) -> u8 {
    static TABLE: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    let t = TABLE.get_or_init(|| {
        (0..=GAMMA_STEPS)
            .map(|i| to_u8((i as f32 / GAMMA_STEPS as f32).powf(1.0 / 2.2)))
            .collect()
    });
    let i = (x.clamp(0.0, 1.0) * GAMMA_STEPS as f32).round() as usize;
    t[i.min(GAMMA_STEPS)]
}

/// Rasterises one camera-space triangle (all vertices at z >= NEAR).
fn raster(k: &st_core::Intrinsics, tri: &[Vert; 3], st: &Style<'_>, tg: &mut Layer) {
    let (w, h) = (tg.width, tg.height);
    let proj = |p: [f32; 3]| {
        (
            k.fx * p[0] / p[2] + k.cx,
            k.fy * p[1] / p[2] + k.cy,
            1.0 / p[2],
        )
    };
    let (p0, p1, p2) = (proj(tri[0].p), proj(tri[1].p), proj(tri[2].p));
    let area = (p1.0 - p0.0) * (p2.1 - p0.1) - (p1.1 - p0.1) * (p2.0 - p0.0);
    if area.abs() < 1e-12 || !area.is_finite() {
        return;
    }
    let minx = p0.0.min(p1.0).min(p2.0).floor().max(0.0);
    let maxx = p0.0.max(p1.0).max(p2.0).ceil().min(w as f32 - 1.0);
    let miny = p0.1.min(p1.1).min(p2.1).floor().max(0.0);
    let maxy = p0.1.max(p1.1).max(p2.1).ceil().min(h as f32 - 1.0);
    if maxx < minx || maxy < miny {
        return;
    }
    // Mip level of the texture: texels per pixel over the triangle.
    let lod = st.tex.map_or(0.0, |tx| {
        let (a, b, c) = (tri[0].uv, tri[1].uv, tri[2].uv);
        let uv_area = ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])).abs()
            * (tx.width * tx.height) as f32;
        0.5 * (uv_area / area.abs()).max(1e-12).log2()
    });
    let (minx, maxx, miny, maxy) = (minx as usize, maxx as usize, miny as usize, maxy as usize);
    let inv_area = 1.0 / area;
    // w0 = ((p1 - p) x (p2 - p)) / area is affine in (px, py): step it along the row.
    let d0x = (p1.1 - p2.1) * inv_area;
    let d1x = (p2.1 - p0.1) * inv_area;
    for y in miny..=maxy {
        let py = y as f32 + 0.5;
        let px0 = minx as f32 + 0.5;
        let mut w0 = ((p1.0 - px0) * (p2.1 - py) - (p1.1 - py) * (p2.0 - px0)) * inv_area;
        let mut w1 = ((p2.0 - px0) * (p0.1 - py) - (p2.1 - py) * (p0.0 - px0)) * inv_area;
        for x in minx..=maxx {
            let (cw0, cw1) = (w0, w1);
            w0 += d0x;
            w1 += d1x;
            let w0 = cw0;
            let w1 = cw1;
            let w2 = 1.0 - w0 - w1;
            if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                continue;
            }
            let iz = w0 * p0.2 + w1 * p1.2 + w2 * p2.2;
            let z = 1.0 / iz;
            let i = y * w + x;
            if z >= tg.zbuf[i] {
                continue;
            }
            tg.zbuf[i] = z;
            tg.seg[i] = st.label;
            let px = &mut tg.rgb[3 * i..3 * i + 3];
            if !st.rgb {
                px.copy_from_slice(&tg.background[3 * i..3 * i + 3]);
                continue;
            }
            // Perspective-correct barycentrics.
            let (a0, a1, a2) = (w0 * p0.2 * z, w1 * p1.2 * z, w2 * p2.2 * z);
            let base = match st.tex {
                Some(tx) => {
                    let u = a0 * tri[0].uv[0] + a1 * tri[1].uv[0] + a2 * tri[2].uv[0];
                    let v = a0 * tri[0].uv[1] + a1 * tri[1].uv[1] + a2 * tri[2].uv[1];
                    tx.sample(u, v, lod)
                }
                None => st.flat,
            };
            let lerp3 = |f: fn(&Vert) -> [f32; 3]| {
                let (q0, q1, q2) = (f(&tri[0]), f(&tri[1]), f(&tri[2]));
                [
                    a0 * q0[0] + a1 * q1[0] + a2 * q2[0],
                    a0 * q0[1] + a1 * q1[1] + a2 * q2[1],
                    a0 * q0[2] + a1 * q1[2] + a2 * q2[2],
                ]
            };
            let pos = lerp3(|v| v.p);
            let view = normalized([-pos[0], -pos[1], -pos[2]]);
            let mut n = normalized(lerp3(|v| v.n));
            if dot(n, view) < 0.0 {
                n = [-n[0], -n[1], -n[2]];
            }
            px.copy_from_slice(&shade(base, n, view, st));
        }
    }
}

fn to_u8(v: f32) -> u8 {
    (v * 255.0).round().clamp(0.0, 255.0) as u8
}

/// Mean absolute RGB errors (0..255, over the three channels) of a frame against a reference
/// inside the reference's segmentation masks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MaskErrors {
    /// Over every pixel labelled robot, source or target (labels 1-3); 0 when there is none.
    pub all: f64,
    /// Per label 0..=4 (NaN where the label has no pixel).
    pub per_label: [f64; 5],
}

/// Mean absolute RGB error of `ours` against `reference` inside the reference's masks `seg`
/// (row-major labels of [`label`]). The images must have the same size as `seg`.
#[must_use]
pub fn mask_errors(ours: &Rgb8Image, reference: &Rgb8Image, seg: &[u8]) -> MaskErrors {
    let mut sum = [0.0f64; 5];
    let mut n = [0usize; 5];
    for (i, &l) in seg.iter().enumerate() {
        let (Some(a), Some(b)) = (
            ours.data.get(3 * i..3 * i + 3),
            reference.data.get(3 * i..3 * i + 3),
        ) else {
            break;
        };
        let l = usize::from(l).min(4);
        let e: f64 = (0..3).map(|k| f64::from(a[k].abs_diff(b[k]))).sum::<f64>() / 3.0;
        sum[l] += e;
        n[l] += 1;
    }
    let per_label = std::array::from_fn(|l| {
        if n[l] == 0 {
            f64::NAN
        } else {
            sum[l] / n[l] as f64
        }
    });
    let masked: usize = n[1..4].iter().sum();
    let all = if masked == 0 {
        0.0
    } else {
        sum[1..4].iter().sum::<f64>() / masked as f64
    };
    MaskErrors { all, per_label }
}

/// Peak signal-to-noise ratio (dB, peak 255) of `ours` against `reference` over the whole frame
/// (infinite for equal images).
#[must_use]
pub fn psnr(ours: &Rgb8Image, reference: &Rgb8Image) -> f64 {
    let n = ours.data.len().min(reference.data.len()).max(1);
    let se: f64 = ours
        .data
        .iter()
        .zip(&reference.data)
        .map(|(&a, &b)| (f64::from(a) - f64::from(b)).powi(2))
        .sum();
    let mse = se / n as f64;
    if mse == 0.0 {
        f64::INFINITY
    } else {
        10.0 * (255.0f64 * 255.0 / mse).log10()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::V3;

    #[test]
    fn a_box_in_front_of_the_camera_has_exact_depth() {
        let cam = Camera::flat();
        // A large horizontal box whose top face is at z = 0.87 (the table).
        let table = [RenderMesh::cuboid([1.4, 1.4, 0.1], [0.5, 0.3, 0.2])];
        let items = [DrawItem {
            meshes: &table,
            pose: Iso::translation(-0.1, 0.0, 0.82),
            label: label::BACKGROUND,
            rgb: false,
        }];
        let f = render(&cam, &items, None, [9, 9, 9]);
        // Pixel centre ray through (320, 300): intersect with the plane z = 0.87 analytically.
        let (x, y) = (320usize, 300usize);
        let kk = cam.intrinsics;
        let dir_cam = V3::new(
            (x as f64 + 0.5 - f64::from(kk.cx)) / f64::from(kk.fx),
            (y as f64 + 0.5 - f64::from(kk.cy)) / f64::from(kk.fy),
            1.0,
        );
        let c2w = cam.cam_to_world();
        let o = c2w.translation.vector;
        let d = c2w.rotation * dir_cam;
        let s = (0.87 - o.z) / d.z; // z-depth equals s since dir_cam.z = 1
        assert!(
            (f64::from(f.depth.get(x, y)) - s).abs() < 1e-4,
            "{} vs {s}",
            f.depth.get(x, y)
        );
        assert_eq!(f.rgb.pixel(x, y), [9, 9, 9]);
    }

    #[test]
    fn emission_and_lambert_follow_sapiens_shading() {
        // A horizontal square under the flat-table lights, seen from the task camera: an
        // emissive black one shows gamma(emission); a grey one (albedo a) ambient + sum of the
        // lights' Lambert terms (specular 0, roughness 1 keep the GGX term small).
        let cam = Camera::flat();
        let mut sq = RenderMesh::cuboid([0.2, 0.2, 0.01], [0.0; 3]);
        sq.emission = [0.2, 0.4, 0.3];
        sq.specular = 0.0;
        let items = [DrawItem {
            meshes: std::slice::from_ref(&sq),
            pose: Iso::translation(-0.16, 0.0, 0.87),
            label: label::SOURCE,
            rgb: true,
        }];
        let f = render(&cam, &items, None, [9, 9, 9]);
        let p = cam.project(&V3::new(-0.16, 0.0, 0.875)).unwrap();
        let px = f.rgb.pixel(p.0 as usize, p.1 as usize);
        let gamma = |x: f32| (x.powf(1.0 / 2.2) * 255.0).round();
        for (k, e) in [0.2f32, 0.4, 0.3].into_iter().enumerate() {
            // The GGX grazing term adds at most a couple of levels.
            let d = f32::from(px[k]) - gamma(e);
            assert!((0.0..=3.0).contains(&d), "channel {k}: {px:?}");
        }
        let mut grey = RenderMesh::cuboid([0.2, 0.2, 0.01], [0.5; 3]);
        grey.specular = 0.0;
        let items = [DrawItem {
            meshes: std::slice::from_ref(&grey),
            ..items[0]
        }];
        let f = render(&cam, &items, None, [9, 9, 9]);
        let px = f.rgb.pixel(p.0 as usize, p.1 as usize);
        let lit: f32 = 0.3
            + cam
                .lighting
                .directional
                .iter()
                .map(|l| {
                    let d = nalgebra::Vector3::from(l.direction).normalize();
                    (-d.z).max(0.0) * l.color[0] / std::f32::consts::PI
                })
                .sum::<f32>();
        let d = f32::from(px[0]) - gamma(0.5 * lit);
        assert!((0.0..=4.0).contains(&d), "{px:?} vs {}", gamma(0.5 * lit));
    }
}
