//! The 3rd-view camera of the Bridge tasks: 640x480, SimplerEnv's K and measured extrinsics
//! (OpenCV convention: x right, y down, z forward), optionally at a lower resolution.

use st_core::Intrinsics;

use crate::math::{Iso, V3};

/// A directional light: where its light travels (world frame) and its colour (linear RGB).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DirectionalLight {
    /// Direction the light travels in, world frame (normalised when shading).
    pub direction: [f32; 3],
    /// Colour (linear RGB, SAPIEN's units: a white surface facing it reflects `colour / pi`).
    pub color: [f32; 3],
}

/// The scene lights of a setup, as SimplerEnv's `_setup_lighting` puts them (shadows off).
#[derive(Clone, Debug, PartialEq)]
pub struct Lighting {
    /// Ambient light (linear RGB), multiplied by the base colour.
    pub ambient: [f32; 3],
    /// Directional lights.
    pub directional: Vec<DirectionalLight>,
}

impl Lighting {
    /// The flat-table Bridge tasks: ambient 0.3, a 2.2 light from above and two 0.7 side lights.
    #[must_use]
    pub fn flat_table() -> Self {
        let d = |direction: [f32; 3], c: f32| DirectionalLight {
            direction,
            color: [c; 3],
        };
        Self {
            ambient: [0.3; 3],
            directional: vec![
                d([0.0, 0.0, -1.0], 2.2),
                d([-1.0, -0.5, -1.0], 0.7),
                d([1.0, 1.0, -1.0], 0.7),
            ],
        }
    }

    /// The sink setup (eggplant task): ambient 0.3 and one 0.3 light from above.
    #[must_use]
    pub fn sink() -> Self {
        Self {
            ambient: [0.3; 3],
            directional: vec![DirectionalLight {
                direction: [0.0, 0.0, -1.0],
                color: [0.3; 3],
            }],
        }
    }
}

/// A pinhole camera: intrinsics, image size and the world-to-camera transform (OpenCV axes), with
/// the lights of the scene it looks at (they come with the camera set-up: flat table or sink).
#[derive(Clone, Debug)]
pub struct Camera {
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Intrinsics; projecting gives continuous coordinates whose pixel centres are at +0.5.
    pub intrinsics: Intrinsics,
    /// World to camera.
    pub world_to_cam: Iso,
    /// The scene lights used for shading.
    pub lighting: Lighting,
}

/// SimplerEnv's K at 640x480.
pub const K_FULL: [f32; 4] = [623.588, 623.588, 319.501, 239.545];

fn from_rows(r: [[f64; 4]; 3]) -> Iso {
    let m = nalgebra::Matrix3::new(
        r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
    );
    let rot = nalgebra::Rotation3::from_matrix(&m);
    Iso::from_parts(
        nalgebra::Translation3::new(r[0][3], r[1][3], r[2][3]),
        nalgebra::UnitQuaternion::from_rotation_matrix(&rot),
    )
}

impl Camera {
    /// The flat-table camera (spoon, carrot, stack), world-to-camera as SimplerEnv measured it.
    #[must_use]
    pub fn flat() -> Self {
        Self::full(
            from_rows([
                [-0.483_933, 0.875_106, 0.0, -0.093_381_5],
                [0.602_558, 0.333_214, -0.725_184, 0.740_757],
                [-0.634_613, -0.350_941, -0.688_555, 1.006_19],
            ]),
            Lighting::flat_table(),
        )
    }

    /// The sink-setup camera (eggplant).
    #[must_use]
    pub fn sink() -> Self {
        Self::full(
            from_rows([
                [-0.41036, 0.91192, 0.0, -0.19287],
                [0.63068, 0.28381, -0.72228, 0.73701],
                [-0.65866, -0.29640, -0.69160, 1.02324],
            ]),
            Lighting::sink(),
        )
    }

    fn full(world_to_cam: Iso, lighting: Lighting) -> Self {
        Self {
            width: 640,
            height: 480,
            intrinsics: Intrinsics::new(K_FULL[0], K_FULL[1], K_FULL[2], K_FULL[3]),
            world_to_cam,
            lighting,
        }
    }

    /// The same camera at `width` x `height`, intrinsics scaled to match.
    #[must_use]
    pub fn at_resolution(&self, width: usize, height: usize) -> Self {
        let sx = width as f32 / self.width as f32;
        let sy = height as f32 / self.height as f32;
        Self {
            width,
            height,
            intrinsics: self.intrinsics.scaled(sx, sy),
            world_to_cam: self.world_to_cam,
            lighting: self.lighting.clone(),
        }
    }

    /// Camera-to-world pose (OpenCV axes).
    #[must_use]
    pub fn cam_to_world(&self) -> Iso {
        self.world_to_cam.inverse()
    }

    /// Projects a world point to continuous pixel coordinates and z-depth.
    #[must_use]
    pub fn project(&self, p: &V3) -> Option<(f64, f64, f64)> {
        let c = self.world_to_cam * nalgebra::Point3::from(*p);
        if c.z <= 1e-6 {
            return None;
        }
        let k = self.intrinsics;
        Some((
            f64::from(k.fx) * c.x / c.z + f64::from(k.cx),
            f64::from(k.fy) * c.y / c.z + f64::from(k.cy),
            c.z,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_camera_centre_matches_the_reference() {
        // cam_pose_world_cv.p of the reference state.
        let c = Camera::flat().cam_to_world().translation.vector;
        assert!((c - V3::new(0.147, 0.188, 1.23)).norm() < 1e-4, "{c}");
        let half = Camera::flat().at_resolution(320, 240);
        assert!((half.intrinsics.fx - 311.794).abs() < 1e-3);
    }
}
