#![allow(clippy::unwrap_used, missing_docs)]
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use st_sim::{AssetSource, Env, EnvConfig, Task};

fn main() {
    let shared = st_core::shared::shared_root();
    let reference = shared.join("data/simpler_reference");
    let assets = AssetSource::Folder(shared.join("assets/simpler_bridge"));
    let mut env = Env::new(EnvConfig { assets, width: 640, height: 480, render: true }).unwrap();
    let task = Task::Eggplant;
    let eps: Vec<usize> = std::env::args().skip(1).map(|s| s.parse().unwrap()).collect();
    let eps = if eps.is_empty() { (0..12).collect() } else { eps };
    for ep in eps {
        let dir = reference.join("initial").join(task.simpler_name()).join(format!("ep{ep:02}"));
        let obs = env.reset(task, ep, 0).unwrap();
        let seg = image::open(dir.join("seg.png")).unwrap().into_luma8().into_raw();
        let (mut i, mut u) = (0usize, 0usize);
        for k in 0..seg.len() {
            let a = seg[k] == 2;
            let b = obs.seg[k] == 2;
            i += usize::from(a && b);
            u += usize::from(a || b);
        }
        let st: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("state.json")).unwrap()).unwrap();
        let p: Vec<f64> = st["source"]["pose_world"]["p"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        let q: Vec<f64> = st["source"]["pose_world"]["q_wxyz"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        let rq = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
        let s = env.state().unwrap().source;
        let dp = (s.translation.vector - Vector3::new(p[0], p[1], p[2])).norm();
        let dang = s.rotation.angle_to(&rq).to_degrees();
        let tilt = |r: &UnitQuaternion<f64>| (r * Vector3::z()).z.acos().to_degrees();
        let yaw = |r: &UnitQuaternion<f64>| { let x = r * Vector3::x(); x.y.atan2(x.x).to_degrees() };
        println!(
            "ep{ep:02} IoU {:.3} dpos {:.1} mm drot {:.1} deg | ours p {:.4} {:.4} {:.4} tilt {:.1} yaw {:.1} | ref p {:.4} {:.4} {:.4} tilt {:.1} yaw {:.1}",
            i as f64 / u.max(1) as f64, dp * 1e3, dang,
            s.translation.x, s.translation.y, s.translation.z, tilt(&s.rotation), yaw(&s.rotation),
            p[0], p[1], p[2], tilt(&rq), yaw(&rq)
        );
    }
}
