//! A z-buffer rasteriser of our own: RGB, metric z-depth and per-pixel segmentation in one pass,
//! with perspective-correct texturing, two-sided Lambert shading and the "visual matching"
//! background overlay.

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

fn draw_item(cam: &Camera, item: &DrawItem<'_>, tg: &mut Layer) {
    let k = cam.intrinsics;
    let light = nalgebra::Vector3::new(0.3f32, -0.5, -1.0).normalize();
    let cam_rot = cam.world_to_cam.rotation.cast::<f32>();
    let light_cam = cam_rot * (-light);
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
        let tex = if mesh.uvs.is_empty() {
            None
        } else {
            mesh.texture.as_deref()
        };
        for t in &mesh.triangles {
            let idx = [t[0] as usize, t[1] as usize, t[2] as usize];
            let tri = idx.map(|i| Vert {
                p: pts[i],
                uv: if tex.is_some() { mesh.uvs[i] } else { [0.0; 2] },
            });
            let e1 = sub(tri[1].p, tri[0].p);
            let e2 = sub(tri[2].p, tri[0].p);
            let n = nalgebra::Vector3::new(
                e1[1] * e2[2] - e1[2] * e2[1],
                e1[2] * e2[0] - e1[0] * e2[2],
                e1[0] * e2[1] - e1[1] * e2[0],
            );
            let nn = n.norm();
            let shade = if nn > 0.0 {
                0.55 + 0.45 * (n.dot(&light_cam) / nn).abs()
            } else {
                1.0
            };
            let style = Style {
                label: item.label,
                rgb: item.rgb,
                shade,
                tex,
                flat: mesh.color,
            };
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
}

struct Style<'a> {
    label: u8,
    rgb: bool,
    shade: f32,
    tex: Option<&'a crate::mesh::Texture>,
    flat: [f32; 3],
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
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
            };
            n += 1;
        }
    }
    (out, n)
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
            let base = match st.tex {
                Some(tx) => {
                    let (a0, a1, a2) = (w0 * p0.2 * z, w1 * p1.2 * z, w2 * p2.2 * z);
                    let u = a0 * tri[0].uv[0] + a1 * tri[1].uv[0] + a2 * tri[2].uv[0];
                    let v = a0 * tri[0].uv[1] + a1 * tri[1].uv[1] + a2 * tri[2].uv[1];
                    tx.sample(u, v)
                }
                None => st.flat,
            };
            px[0] = to_u8(base[0] * st.shade);
            px[1] = to_u8(base[1] * st.shade);
            px[2] = to_u8(base[2] * st.shade);
        }
    }
}

fn to_u8(v: f32) -> u8 {
    (v * 255.0).round().clamp(0.0, 255.0) as u8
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
}
