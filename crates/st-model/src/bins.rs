//! Equal-probability Gaussian action grids, fitted as SpatialVLA fits its `bin_policy`: a normal
//! distribution per coordinate (theta, phi, r of the normalised translation; roll, pitch, yaw),
//! and boundaries `ppf(linspace(cdf(lo), cdf(hi), n + 1))` clipped to the coordinate's range.
//! Real checkpoints ship their grids, which are loaded, never recomputed; fitting is for models
//! trained here from scratch, whose uniform placeholder grids spend as many bins on the rare
//! large actions as on the frequent small ones. Equal-probability bins balance how often each
//! token is used; they are not finer everywhere (a coordinate far from normal gains nothing).

use crate::processor::{BinPolicy, RotationBins, TranslationBins};

/// Spread below which a coordinate's fitted normal is widened (a coordinate that never varies
/// would otherwise have no distribution to divide).
pub const MIN_SIGMA: f64 = 1e-6;

/// Mean and standard deviation of one grid coordinate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gaussian {
    /// Mean.
    pub mu: f64,
    /// Standard deviation.
    pub sigma: f64,
}

impl Gaussian {
    /// The mean and (population) standard deviation of `xs`; `None` when `xs` is empty.
    #[must_use]
    pub fn fit(xs: &[f64]) -> Option<Self> {
        if xs.is_empty() {
            return None;
        }
        let n = xs.len() as f64;
        let mu = xs.iter().sum::<f64>() / n;
        let var = xs.iter().map(|x| (x - mu) * (x - mu)).sum::<f64>() / n;
        Some(Self {
            mu,
            sigma: var.sqrt(),
        })
    }

    /// `n + 1` boundaries splitting `[lo, hi]` into `n` bins of equal probability under this
    /// normal (SpatialVLA's `get_bin_policy`).
    #[must_use]
    pub fn equal_probability_bins(&self, lo: f64, hi: f64, n: usize) -> Vec<f64> {
        let sigma = self.sigma.max(MIN_SIGMA);
        let (p_lo, p_hi) = (
            norm_cdf((lo - self.mu) / sigma),
            norm_cdf((hi - self.mu) / sigma),
        );
        (0..=n)
            .map(|i| {
                let p = p_lo + (p_hi - p_lo) * i as f64 / n as f64;
                (self.mu + sigma * norm_ppf(p)).clamp(lo, hi)
            })
            .collect()
    }
}

/// The standard normal CDF.
#[must_use]
pub fn norm_cdf(z: f64) -> f64 {
    0.5 * libm::erfc(-z / std::f64::consts::SQRT_2)
}

/// The standard normal quantile function (Acklam's approximation refined by one Halley step,
/// about 1e-15 relative); `-inf` at 0 and `inf` at 1.
#[must_use]
pub fn norm_ppf(p: f64) -> f64 {
    if p <= 0.0 {
        return f64::NEG_INFINITY;
    }
    if p >= 1.0 {
        return f64::INFINITY;
    }
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    let x = if p < 0.024_25 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.024_25 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    };
    let e = norm_cdf(x) - p;
    let u = e * (2.0 * std::f64::consts::PI).sqrt() * (x * x / 2.0).exp();
    x - u / (1.0 + x * u / 2.0)
}

/// SpatialVLA's range of each grid coordinate (`range_bins`): theta in [0, pi], phi in
/// [-pi, pi], r in [0, sqrt 3], roll, pitch and yaw in [-1, 1].
#[must_use]
pub fn coordinate_ranges() -> [(f64, f64); 6] {
    let pi = std::f64::consts::PI;
    [
        (0.0, pi),
        (-pi, pi),
        (0.0, 3f64.sqrt()),
        (-1.0, 1.0),
        (-1.0, 1.0),
        (-1.0, 1.0),
    ]
}

/// The grid coordinates of one normalised action: theta, phi, r of the translation (as the
/// tokenizer encodes them) and roll, pitch, yaw.
#[must_use]
pub fn grid_coordinates(a: &[f64; 7]) -> [f64; 6] {
    let (x, y, z) = (a[0], a[1], a[2]);
    [
        (x * x + y * y).sqrt().atan2(z),
        y.atan2(x),
        (x * x + y * y + z * z).sqrt(),
        a[3],
        a[4],
        a[5],
    ]
}

/// Grids with `like`'s bin counts, fitted to the normalised actions `actions` (SpatialVLA's
/// coordinate ranges); `None` when `actions` is empty.
#[must_use]
pub fn fit_bin_policy(actions: &[[f64; 7]], like: &BinPolicy) -> Option<BinPolicy> {
    let coords: Vec<[f64; 6]> = actions.iter().map(grid_coordinates).collect();
    let ranges = coordinate_ranges();
    let bins = |k: usize, like: &[f64]| -> Option<Vec<f64>> {
        let g = Gaussian::fit(&coords.iter().map(|c| c[k]).collect::<Vec<_>>())?;
        let (lo, hi) = ranges[k];
        Some(g.equal_probability_bins(lo, hi, like.len().saturating_sub(1).max(1)))
    };
    let (t, r) = (&like.translation, &like.rotation);
    Some(BinPolicy {
        translation: TranslationBins {
            theta_bins: bins(0, &t.theta_bins)?,
            phi_bins: bins(1, &t.phi_bins)?,
            r_bins: bins(2, &t.r_bins)?,
        },
        rotation: RotationBins {
            roll_bins: bins(3, &r.roll_bins)?,
            pitch_bins: bins(4, &r.pitch_bins)?,
            yaw_bins: bins(5, &r.yaw_bins)?,
        },
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests")]
    use super::*;
    use crate::init::uniform_bin_policy;

    #[test]
    fn the_quantile_function_inverts_the_cdf() {
        // Python's statistics.NormalDist().inv_cdf.
        for (p, z) in [
            (0.975, 1.959_963_984_540_054),
            (0.5, 0.0),
            (0.001, -3.090_232_306_167_813),
            (1e-9, -5.997_807_015_007_686_5),
        ] {
            assert!(
                (norm_ppf(p) - z).abs() < 1e-12,
                "ppf({p}) = {}",
                norm_ppf(p)
            );
        }
        for z in [-6.0, -2.5, -0.3, 0.0, 0.7, 3.1] {
            assert!((norm_ppf(norm_cdf(z)) - z).abs() < 1e-9, "{z}");
        }
        assert_eq!(norm_ppf(0.0), f64::NEG_INFINITY);
    }

    #[test]
    fn bins_are_spatialvlas_equal_probability_grid() {
        // SpatialVLA's formula evaluated with numpy.linspace and Python's statistics.NormalDist
        // (mu 0.1, sigma 0.2, [-1, 1], 4 bins).
        let g = Gaussian {
            mu: 0.1,
            sigma: 0.2,
        };
        let b = g.equal_probability_bins(-1.0, 1.0, 4);
        let want = [
            -0.999_999_999_977_444_8,
            -0.034_898_475_676_989_17,
            0.099_999_153_089_625_19,
            0.234_896_349_228_580_27,
            0.999_999_999_999_891_6,
        ];
        for (x, w) in b.iter().zip(want) {
            assert!((x - w).abs() < 1e-9, "{b:?}");
        }
        // A coordinate that never varies gets every inner boundary at its value.
        let flat = Gaussian {
            mu: 0.3,
            sigma: 0.0,
        }
        .equal_probability_bins(-1.0, 1.0, 4);
        assert_eq!((flat[0], flat[4]), (-1.0, 1.0));
        assert!(
            flat[1..4].iter().all(|x| (x - 0.3).abs() < 1e-5),
            "{flat:?}"
        );
    }

    #[test]
    fn fitted_grids_share_the_targets_equally_between_bins() {
        let like = uniform_bin_policy();
        // Normalised rotations (seeded normals, as q01/q99 normalisation leaves them) and a
        // translation.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut normal = |mu: f64, sigma: f64| {
            let (z, _) = st_core::random::box_muller(rng.random(), rng.random());
            (mu + sigma * z).clamp(-1.0, 1.0)
        };
        let n = 4000;
        let actions: Vec<[f64; 7]> = (0..n)
            .map(|i| {
                let s = (i as f64 * 0.37).sin();
                [
                    0.5 * s,
                    0.4 * s * s,
                    -0.1,
                    normal(0.1, 0.3),
                    normal(-0.2, 0.2),
                    0.0,
                    1.0,
                ]
            })
            .collect();
        let fitted = fit_bin_policy(&actions, &like).unwrap();
        assert_eq!(
            fitted.rotation.roll_bins.len(),
            like.rotation.roll_bins.len()
        );
        // Roll and pitch: each of the 16 bins holds about n / 16 targets; on the uniform grid
        // the middle bins hold more than twice their share.
        let counts = |bins: &[f64], k: usize| -> Vec<usize> {
            let mut c = vec![0; bins.len() - 1];
            for a in &actions {
                let i = crate::action_tokenizer::digitize(a[k], bins).clamp(1, bins.len() - 1);
                c[i - 1] += 1;
            }
            c
        };
        for (k, fitted, uniform) in [
            (3, &fitted.rotation.roll_bins, &like.rotation.roll_bins),
            (4, &fitted.rotation.pitch_bins, &like.rotation.pitch_bins),
        ] {
            let f = counts(fitted, k);
            assert!(
                f.iter().all(|&c| c.abs_diff(n / 16) < n / 40),
                "dim {k}: fitted bins hold {f:?}"
            );
            let u = counts(uniform, k);
            assert!(
                u.iter().max() > Some(&(n / 8)),
                "dim {k}: uniform bins hold {u:?}"
            );
        }
        // A coordinate that never varies (yaw) is decoded exactly.
        let tok = crate::action_tokenizer::ActionTokenizer::new(&fitted, 0);
        let (d, _) = tok.decode(tok.encode(&actions[0]));
        assert!(d[5].abs() < 1e-5, "{d:?}");
        assert!(fit_bin_policy(&[], &like).is_none());
    }
}
