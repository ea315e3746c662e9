//! Helpers shared by the integration tests.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::path::{Path, PathBuf};

use st_sim::{AssetSource, Env, EnvConfig};

/// The real assets: the repository's bundled SimplerEnv subset.
pub fn assets() -> PathBuf {
    st_sim::assets::bundled_assets()
}

/// An env on the real assets.
pub fn env(render: bool) -> Env {
    Env::new(EnvConfig {
        assets: AssetSource::Folder(assets()),
        width: 640,
        height: 480,
        render,
        layouts: st_sim::LayoutSet::Canonical,
    })
    .unwrap()
}

/// Reads an 8-bit PNG as raw bytes.
pub fn load_gray(path: &Path) -> (usize, usize, Vec<u8>) {
    let img = image::open(path).unwrap().into_luma8();
    let (w, h) = img.dimensions();
    (w as usize, h as usize, img.into_raw())
}

/// Median of a list.
pub fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}
