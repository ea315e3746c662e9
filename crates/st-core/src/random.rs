//! The Box–Muller transform shared by every seeded Gaussian sampler of the workspace (random
//! weights, LoRA init, demonstration noise), so that one seed gives the same numbers everywhere.

/// Two independent standard normal samples from two uniforms: `u1` in (0, 1] (the caller keeps
/// it away from 0) and `u2` in [0, 1); returns `(r cos t, r sin t)` with `r = sqrt(-2 ln u1)`,
/// `t = 2 pi u2`.
#[must_use]
pub fn box_muller(u1: f64, u2: f64) -> (f64, f64) {
    let r = (-2.0 * u1.ln()).sqrt();
    let t = std::f64::consts::TAU * u2;
    (r * t.cos(), r * t.sin())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moments_are_standard_normal() {
        let mut state = 1u64;
        let mut u = || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((state >> 11) as f64 + 1.0) / 9_007_199_254_740_992.0
        };
        let (mut s, mut s2, n) = (0.0, 0.0, 20_000);
        for _ in 0..n {
            let (a, b) = box_muller(u(), u());
            s += a + b;
            s2 += a * a + b * b;
        }
        let m = s / f64::from(2 * n);
        let v = s2 / f64::from(2 * n) - m * m;
        assert!(m.abs() < 0.02 && (v - 1.0).abs() < 0.03, "mean {m} var {v}");
    }
}
