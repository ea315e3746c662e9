//! Episode layouts beyond SimplerEnv's 24: a seeded continuous distribution per task that covers
//! the region and yaws of SimplerEnv's grid and somewhat beyond, never equal to a canonical one.
//!
//! Each random layout is a pure function of `(seed, task, index)`, so episode `i` of
//! `random:SEED` is the same whatever other episodes are run, and equal inputs give
//! bit-identical layouts.

use std::f64::consts::PI;
use std::fmt;

use crate::error::{Result, SimError};
use crate::math::{yaw, Iso, Quat};
use crate::tasks::{layout, Layout, Task, DROP_HEIGHT, EPISODES};

/// Which layouts an environment's episodes use.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum LayoutSet {
    /// SimplerEnv's 24 episodes per task (`0..24`), the benchmark's.
    #[default]
    Canonical,
    /// Layouts drawn from [`Region`]s with this seed; any episode index.
    Random {
        /// The seed of the draw.
        seed: u64,
    },
}

/// The most episodes a random layout set serves (indices `0..MAX_RANDOM_EPISODES`).
pub const MAX_RANDOM_EPISODES: usize = 1 << 24;

impl LayoutSet {
    /// Parses `canonical` or `random:SEED`.
    pub fn parse(text: &str) -> Result<Self> {
        let t = text.trim();
        if t.eq_ignore_ascii_case("canonical") {
            return Ok(Self::Canonical);
        }
        let seed = t
            .strip_prefix("random:")
            .and_then(|s| s.trim().parse::<u64>().ok())
            .ok_or_else(|| {
                SimError::Invalid(format!(
                    "layouts {text:?}: expected `canonical` (SimplerEnv's 24 episodes) or \
                     `random:SEED` (e.g. random:0)"
                ))
            })?;
        Ok(Self::Random { seed })
    }

    /// How many episodes the set has per task.
    #[must_use]
    pub fn episode_count(self) -> usize {
        match self {
            Self::Canonical => EPISODES,
            Self::Random { .. } => MAX_RANDOM_EPISODES,
        }
    }

    /// Checks that `index` names an episode of the set (canonical: `0..24`).
    pub fn check_episode(self, index: usize) -> Result<()> {
        match self {
            Self::Canonical if index >= EPISODES => Err(SimError::EpisodeOutOfRange(index)),
            Self::Random { .. } if index >= MAX_RANDOM_EPISODES => Err(SimError::Invalid(format!(
                "random layout index {index} is out of range: expected 0..{MAX_RANDOM_EPISODES}"
            ))),
            _ => Ok(()),
        }
    }

    /// The layout of episode `index` of `task`.
    pub fn layout(self, task: Task, index: usize) -> Result<Layout> {
        match self {
            Self::Canonical => layout(task, index),
            Self::Random { seed } => random_layout(task, seed, index),
        }
    }
}

impl fmt::Display for LayoutSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Canonical => write!(f, "canonical"),
            Self::Random { seed } => write!(f, "random:{seed}"),
        }
    }
}

/// Where one object of a task may start: an x/y box (world frame) and a yaw interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Region {
    /// x range, metres.
    pub x: [f64; 2],
    /// y range, metres.
    pub y: [f64; 2],
    /// yaw range, radians.
    pub yaw: [f64; 2],
}

impl Region {
    /// Whether a start position and yaw lie in the region.
    #[must_use]
    pub fn contains(&self, x: f64, y: f64, yaw: f64) -> bool {
        let inside = |v: f64, r: [f64; 2]| v >= r[0] - 1e-12 && v <= r[1] + 1e-12;
        inside(x, self.x) && inside(y, self.y) && inside(yaw, self.yaw)
    }
}

/// How far beyond SimplerEnv's grid the positions reach, as a fraction of its half-width.
pub const REGION_MARGIN: f64 = 0.25;
/// How far beyond SimplerEnv's yaws the yaws reach, radians.
pub const YAW_MARGIN: f64 = 0.3;

fn widened(c: [f64; 2], half: [f64; 2], yaws: [f64; 2]) -> Region {
    let h = half.map(|v| v * (1.0 + REGION_MARGIN));
    Region {
        x: [c[0] - h[0], c[0] + h[0]],
        y: [c[1] - h[1], c[1] + h[1]],
        yaw: [yaws[0] - YAW_MARGIN, yaws[1] + YAW_MARGIN],
    }
}

/// The regions of a task's source and target. SimplerEnv's grids: spoon and carrot put both
/// objects on the corners of a 15 cm square about (-0.16, 0) (spoon yaws 0 and pi/2, carrot pi
/// and 3pi/2, targets unrotated); stack on 10 and 20 cm squares (unrotated cubes); the eggplant on
/// a 2 x 3 cm grid about (-0.105, 0.2015) with yaws -pi/4..pi/4, the basket fixed.
#[must_use]
pub fn regions(task: Task) -> (Region, Region) {
    let c = [-0.16, 0.0];
    match task {
        Task::Spoon | Task::Carrot => {
            let src_yaws = if task == Task::Spoon {
                [0.0, PI / 2.0]
            } else {
                [PI, 1.5 * PI]
            };
            (
                widened(c, [0.075; 2], src_yaws),
                widened(c, [0.075; 2], [0.0, 0.0]),
            )
        }
        Task::Stack => (
            widened(c, [0.10; 2], [0.0, 0.0]),
            widened(c, [0.10; 2], [0.0, 0.0]),
        ),
        Task::Eggplant => (
            widened([-0.105, 0.2015], [0.01, 0.015], [-PI / 4.0, PI / 4.0]),
            Region {
                x: [-0.125; 2],
                y: [0.025; 2],
                yaw: [0.0; 2],
            },
        ),
    }
}

/// The least distance between the source's and the target's start centres (spoon, carrot: 12
/// cm, SimplerEnv's least is 15; stack: 8 cm, SimplerEnv's least is 10).
#[must_use]
pub fn min_separation(task: Task) -> f64 {
    match task {
        Task::Spoon | Task::Carrot => 0.12,
        Task::Stack => 0.08,
        Task::Eggplant => 0.0,
    }
}

/// How close (position, metres, and yaw, radians) a layout may come to a canonical one.
const CANONICAL_EXCLUSION: (f64, f64) = (0.005, 0.05);

/// splitmix64 over `(seed, task, index)`: the random stream of one layout.
struct Stream(u64);

impl Stream {
    fn new(seed: u64, task: Task, index: usize) -> Self {
        let t = Task::ALL.iter().position(|&k| k == task).unwrap_or(0) as u64;
        let mixed = Self(seed).next();
        Self(mixed ^ (t + 1).wrapping_mul(0xD6E8_FEB8_6659_FD93) ^ (index as u64).rotate_left(32))
    }

    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[lo, hi]`.
    fn uniform(&mut self, r: [f64; 2]) -> f64 {
        let u = (self.next() >> 11) as f64 / 9_007_199_254_740_992.0;
        r[0] + (r[1] - r[0]) * u
    }
}

fn yaw_of(q: &Quat) -> f64 {
    let x = q * crate::math::V3::x();
    x.y.atan2(x.x)
}

fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(2.0 * PI);
    d.min(2.0 * PI - d)
}

/// Whether `l` is within [`CANONICAL_EXCLUSION`] of canonical episode `id` of `task`.
fn near_canonical(task: Task, l: &Layout) -> bool {
    (0..EPISODES).filter_map(|i| layout(task, i).ok()).any(|c| {
        let close = |a: &Iso, b: &Iso| {
            (a.translation.vector - b.translation.vector).xy().norm() < CANONICAL_EXCLUSION.0
                && angle_diff(yaw_of(&a.rotation), yaw_of(&b.rotation)) < CANONICAL_EXCLUSION.1
        };
        close(&l.source, &c.source) && close(&l.target, &c.target)
    })
}

/// Checks a layout of `task` before anything is simulated: both objects inside their regions
/// and far enough apart, and not a canonical layout.
pub fn check_random(task: Task, l: &Layout) -> Result<()> {
    let (rs, rt) = regions(task);
    let s = l.source.translation.vector;
    let t = l.target.translation.vector;
    let name = task.alias();
    let within = |r: &Region, p: &crate::math::V3, q: &Quat| {
        let mut y = yaw_of(q);
        // Yaws are compared on the branch of the region's interval.
        while y < r.yaw[0] - 1e-9 {
            y += 2.0 * PI;
        }
        while y > r.yaw[1] + 1e-9 && y - 2.0 * PI >= r.yaw[0] - 1e-9 {
            y -= 2.0 * PI;
        }
        r.contains(p.x, p.y, y)
    };
    if !within(&rs, &s, &l.source.rotation) || !within(&rt, &t, &l.target.rotation) {
        return Err(SimError::Invalid(format!(
            "{name} layout: an object starts outside its region (source {s:?}, target {t:?}; \
             regions {rs:?}, {rt:?})"
        )));
    }
    let d = (s - t).xy().norm();
    if d < min_separation(task) {
        return Err(SimError::Invalid(format!(
            "{name} layout: source and target start {d:.3} m apart, they would collide \
             (at least {} m)",
            min_separation(task)
        )));
    }
    if near_canonical(task, l) {
        return Err(SimError::Invalid(format!(
            "{name} layout equals a canonical one"
        )));
    }
    Ok(())
}

/// Random layout `index` of `task` under `seed` (rejection-sampled: inside the regions, apart,
/// not canonical).
pub fn random_layout(task: Task, seed: u64, index: usize) -> Result<Layout> {
    LayoutSet::Random { seed }.check_episode(index)?;
    let (rs, rt) = regions(task);
    let z = task.table_z() + DROP_HEIGHT;
    let mut rng = Stream::new(seed, task, index);
    let mut draw = |r: &Region| {
        let (x, y, a) = (rng.uniform(r.x), rng.uniform(r.y), rng.uniform(r.yaw));
        Iso::from_parts(nalgebra::Translation3::new(x, y, z), yaw(a))
    };
    for _ in 0..1000 {
        let l = Layout {
            source: draw(&rs),
            target: draw(&rt),
        };
        if check_random(task, &l).is_ok() {
            return Ok(l);
        }
    }
    Err(SimError::Invalid(format!(
        "no valid {} layout found for random:{seed} episode {index} in 1000 draws",
        task.alias()
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_and_display_round_trip() {
        assert_eq!(LayoutSet::parse("canonical").unwrap(), LayoutSet::Canonical);
        assert_eq!(
            LayoutSet::parse("random:42").unwrap(),
            LayoutSet::Random { seed: 42 }
        );
        assert_eq!(LayoutSet::Random { seed: 7 }.to_string(), "random:7");
        let e = LayoutSet::parse("random:x").unwrap_err().to_string();
        assert!(e.contains("random:SEED"), "{e}");
        assert!(LayoutSet::parse("grid").is_err());
    }

    #[test]
    fn random_layouts_are_seeded_valid_and_never_canonical() {
        for task in Task::ALL {
            let set = LayoutSet::Random { seed: 3 };
            let a: Vec<_> = (0..50).map(|i| set.layout(task, i).unwrap()).collect();
            let b: Vec<_> = (0..50).map(|i| set.layout(task, i).unwrap()).collect();
            let other = LayoutSet::Random { seed: 4 }.layout(task, 0).unwrap();
            for (x, y) in a.iter().zip(&b) {
                assert_eq!(x.source, y.source);
                assert_eq!(x.target, y.target);
                check_random(task, x).unwrap();
            }
            assert_ne!(a[0].source, other.source, "{}", task.alias());
            assert_ne!(a[0].source, a[1].source, "{}", task.alias());
            // Every canonical layout is rejected, and the draws spread over the region.
            for i in 0..EPISODES {
                let c = layout(task, i).unwrap();
                assert!(near_canonical(task, &c));
                assert!(check_random(task, &c).is_err(), "{} {i}", task.alias());
            }
            let (rs, _) = regions(task);
            let xs: Vec<f64> = a.iter().map(|l| l.source.translation.vector.x).collect();
            let span = xs.iter().copied().fold(f64::MIN, f64::max)
                - xs.iter().copied().fold(f64::MAX, f64::min);
            assert!(span > 0.5 * (rs.x[1] - rs.x[0]), "{}: {span}", task.alias());
        }
    }

    #[test]
    fn random_layouts_reach_beyond_the_grid() {
        let (rs, _) = regions(Task::Carrot);
        assert!(rs.x[0] < -0.235 && rs.x[1] > -0.085);
        assert!(rs.yaw[0] < PI && rs.yaw[1] > 1.5 * PI);
        assert!(random_layout(Task::Spoon, 0, MAX_RANDOM_EPISODES).is_err());
    }
}
