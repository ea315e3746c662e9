//! Writes a copy of the assets folder in which the sink's collision pieces are the polytopes
//! PhysX collides with ([`st_sim::planes::plane_polytope`] of each cooked piece), to measure what
//! PhysX's polygon planes change (BENCHMARKS.md, "Fidelity now"):
//!
//! ```text
//! cargo run --release -p st-sim --example physx_hulls -- /tmp/px_assets [MODEL ...]
//! STVLA_ASSETS=/tmp/px_assets cargo run --release -p st-sim --example fidelity_report -- /tmp/fid
//! ```
//!
//! Models default to `sink` (fixed scenery collides with its pieces' full hulls, so these are
//! used as written; a dynamic object's would be cooked again at load). Assets are read from
//! `STVLA_ASSETS` or `shared/assets/simpler_bridge`.

use std::error::Error;
use std::fmt::Write as _;
use std::path::Path;

use rapier3d::math::Vector;
use rapier3d::parry::transformation::try_convex_hull;
use st_sim::cooking::cooked_hull_points;
use st_sim::mesh::load_collision_pieces;
use st_sim::planes::plane_polytope;

fn copy_dir(from: &Path, to: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(to)?;
    for entry in std::fs::read_dir(from)? {
        let entry = entry?;
        let target = to.join(entry.file_name());
        if entry.file_type()?.is_dir() {
            copy_dir(&entry.path(), &target)?;
        } else {
            std::fs::copy(entry.path(), target)?;
        }
    }
    Ok(())
}

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(out) = args.first().map(Path::new) else {
        return Err("usage: physx_hulls OUT_DIR [MODEL ...]".into());
    };
    let models: Vec<&str> = if args.len() > 1 {
        args[1..].iter().map(String::as_str).collect()
    } else {
        vec!["sink"]
    };
    let src = std::env::var_os("STVLA_ASSETS").map_or_else(
        || st_core::shared::shared_root().join("assets/simpler_bridge"),
        Into::into,
    );
    copy_dir(&src, out)?;
    for model in models {
        let path = out.join("custom/models").join(model).join("collision.obj");
        let pieces = load_collision_pieces(&path)?;
        let (mut obj, mut base, mut verts) = (String::new(), 1usize, 0usize);
        for (k, piece) in pieces.iter().enumerate() {
            let pts: Vec<Vector> = plane_polytope(&cooked_hull_points(piece))
                .iter()
                .map(|v| Vector::new(v[0], v[1], v[2]))
                .collect();
            let (v, tris) =
                try_convex_hull(&pts).map_err(|e| format!("{model} piece {k}: {e:?}"))?;
            writeln!(obj, "o piece{k}")?;
            for p in &v {
                writeln!(obj, "v {} {} {}", p.x, p.y, p.z)?;
            }
            for t in &tris {
                writeln!(
                    obj,
                    "f {} {} {}",
                    t[0] as usize + base,
                    t[1] as usize + base,
                    t[2] as usize + base
                )?;
            }
            base += v.len();
            verts += v.len();
        }
        std::fs::write(&path, obj)?;
        println!(
            "{model}: {} pieces, {verts} vertices -> {}",
            pieces.len(),
            path.display()
        );
    }
    Ok(())
}
