//! SIMD lanes for the tracker's inner loops, without `unsafe` in this crate.
//!
//! The compiler does not vectorise the window sums by itself (a float sum may not be
//! re-associated, and its SLP pass leaves the bilinear sampling scalar), so the loops are
//! written over a [`Lanes`] type and keep one partial sum per lane:
//!
//! - [`Sse`]: four lanes (`wide::f32x4`), SSE on `x86_64` and NEON on `aarch64`, always
//!   available.
//! - [`Avx`] (`x86_64` only): eight lanes with fused multiply–add, through `pulp`'s run-time
//!   checked AVX2+FMA token; code using it must run inside [`Avx::run`] and be
//!   `#[inline(always)]` so that it is compiled with those instructions.
//! - [`Avx24`] (`x86_64` only): 24 lanes as one 16-lane AVX-512 and one 8-lane vector, the
//!   same way through `pulp`'s AVX-512 token. Only for windows whose rows are 24 wide (17 to 24
//!   pixels, the default 21 among them): a row is then one vector, and its loads are two instead
//!   of three (16 lanes alone pad a 21-pixel row to 32 and were slower).

use wide::f32x4;

/// A set of `f32` lanes and the few operations the tracker needs. Every method is a handful of
/// instructions and must inline.
pub(crate) trait Lanes: Copy {
    /// One vector of [`Lanes::N`] values.
    type V: Copy;
    /// Lanes per vector.
    const N: usize;
    /// All lanes zero.
    fn zero(self) -> Self::V;
    /// All lanes `v`.
    fn splat(self, v: f32) -> Self::V;
    /// The first `N` values of `s` (zeros when `s` is shorter; callers slice exactly).
    fn load(self, s: &[f32]) -> Self::V;
    /// Writes the lanes to the first `N` values of `out` (nothing when it is shorter).
    fn store(self, v: Self::V, out: &mut [f32]);
    /// `a + b`.
    fn add(self, a: Self::V, b: Self::V) -> Self::V;
    /// `a * b`.
    fn mul(self, a: Self::V, b: Self::V) -> Self::V;
    /// `a * b + c` (fused where the instruction set has it).
    fn mul_add(self, a: Self::V, b: Self::V, c: Self::V) -> Self::V;
    /// The sum of the lanes.
    fn sum(self, v: Self::V) -> f32;
}

/// Four lanes (`wide::f32x4`).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Sse;

impl Lanes for Sse {
    type V = f32x4;
    const N: usize = 4;

    #[inline(always)]
    fn zero(self) -> f32x4 {
        f32x4::ZERO
    }

    #[inline(always)]
    fn splat(self, v: f32) -> f32x4 {
        f32x4::splat(v)
    }

    #[inline(always)]
    fn load(self, s: &[f32]) -> f32x4 {
        f32x4::new(s.first_chunk::<4>().copied().unwrap_or_default())
    }

    #[inline(always)]
    fn store(self, v: f32x4, out: &mut [f32]) {
        if let Some(o) = out.first_chunk_mut::<4>() {
            *o = v.to_array();
        }
    }

    #[inline(always)]
    fn add(self, a: f32x4, b: f32x4) -> f32x4 {
        a + b
    }

    #[inline(always)]
    fn mul(self, a: f32x4, b: f32x4) -> f32x4 {
        a * b
    }

    #[inline(always)]
    fn mul_add(self, a: f32x4, b: f32x4, c: f32x4) -> f32x4 {
        a * b + c
    }

    #[inline(always)]
    fn sum(self, v: f32x4) -> f32 {
        v.reduce_add()
    }
}

#[cfg(target_arch = "x86_64")]
pub(crate) use avx::{Avx, Avx24};

/// Work that runs with whichever [`Lanes`] the CPU offers (a generic closure).
pub(crate) trait WithLanes {
    /// The result.
    type Output;
    /// Runs with lanes `l`; must be `#[inline(always)]`, and so must what it calls with `l`.
    fn with<L: Lanes>(self, l: L) -> Self::Output;
}

/// The instruction set the tracker's loops run with, chosen once per tracker.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Isa {
    /// [`Sse`] lanes.
    Sse,
    /// [`Avx`] lanes.
    #[cfg(target_arch = "x86_64")]
    Avx(Avx),
    /// [`Avx24`] lanes.
    #[cfg(target_arch = "x86_64")]
    Avx24(Avx24),
}

impl Isa {
    /// The best lanes this CPU runs for window rows `stride` wide: [`Avx24`] when the stride is
    /// 24 and the CPU has AVX-512, else [`Avx`] with AVX2+FMA, else [`Sse`].
    /// `STVLA_LK_SIMD=sse` or `STVLA_LK_SIMD=avx2` in the environment caps the choice (for
    /// benchmarks and tests).
    pub fn detect(stride: usize) -> Self {
        let cap = std::env::var("STVLA_LK_SIMD").unwrap_or_default();
        if cap == "sse" {
            return Self::Sse;
        }
        #[cfg(target_arch = "x86_64")]
        {
            if cap != "avx2" && stride == Avx24::N {
                if let Some(a) = Avx24::detect() {
                    return Self::Avx24(a);
                }
            }
            if let Some(avx) = Avx::detect() {
                return Self::Avx(avx);
            }
        }
        Self::Sse
    }

    /// Runs `op` with these lanes.
    #[inline(always)]
    pub fn run<Op: WithLanes>(self, op: Op) -> Op::Output {
        match self {
            Self::Sse => op.with(Sse),
            #[cfg(target_arch = "x86_64")]
            Self::Avx(avx) => avx.run(op),
            #[cfg(target_arch = "x86_64")]
            Self::Avx24(avx) => avx.run(op),
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx {
    use core::arch::x86_64::{__m256, __m512};

    use pulp::x86::{V3, V4};

    use super::{Lanes, WithLanes};

    /// `op` run with the lanes `L`, as the closure `pulp`'s `vectorize` compiles with the
    /// token's instructions.
    struct Call<L, Op>(L, Op);

    impl<L: Lanes, Op: WithLanes> pulp::NullaryFnOnce for Call<L, Op> {
        type Output = Op::Output;
        #[inline(always)]
        fn call(self) -> Op::Output {
            self.1.with(self.0)
        }
    }

    /// Eight lanes with fused multiply–add (AVX2+FMA, checked at run time).
    #[derive(Clone, Copy, Debug)]
    pub(crate) struct Avx(V3);

    impl Avx {
        /// The token when this CPU has AVX2 and FMA.
        pub fn detect() -> Option<Self> {
            V3::try_new().map(Self)
        }

        /// Runs `op` compiled for AVX2+FMA: everything it calls with this token must be
        /// `#[inline(always)]`.
        #[inline(always)]
        pub fn run<Op: WithLanes>(self, op: Op) -> Op::Output {
            self.0.vectorize(Call(self, op))
        }
    }

    impl Lanes for Avx {
        type V = __m256;
        const N: usize = 8;

        #[inline(always)]
        fn zero(self) -> __m256 {
            self.0.avx._mm256_setzero_ps()
        }

        #[inline(always)]
        fn splat(self, v: f32) -> __m256 {
            self.0.avx._mm256_set1_ps(v)
        }

        #[inline(always)]
        fn load(self, s: &[f32]) -> __m256 {
            pulp::cast(s.first_chunk::<8>().copied().unwrap_or_default())
        }

        #[inline(always)]
        fn store(self, v: __m256, out: &mut [f32]) {
            if let Some(o) = out.first_chunk_mut::<8>() {
                *o = pulp::cast(v);
            }
        }

        #[inline(always)]
        fn add(self, a: __m256, b: __m256) -> __m256 {
            self.0.avx._mm256_add_ps(a, b)
        }

        #[inline(always)]
        fn mul(self, a: __m256, b: __m256) -> __m256 {
            self.0.avx._mm256_mul_ps(a, b)
        }

        #[inline(always)]
        fn mul_add(self, a: __m256, b: __m256, c: __m256) -> __m256 {
            self.0.fma._mm256_fmadd_ps(a, b, c)
        }

        #[inline(always)]
        fn sum(self, v: __m256) -> f32 {
            let a: [f32; 8] = pulp::cast(v);
            ((a[0] + a[4]) + (a[1] + a[5])) + ((a[2] + a[6]) + (a[3] + a[7]))
        }
    }

    /// 24 lanes: one 16-lane AVX-512 vector and one 8-lane vector (AVX-512 F, BW, CD, DQ and
    /// VL, checked at run time).
    #[derive(Clone, Copy, Debug)]
    pub(crate) struct Avx24(V4);

    impl Avx24 {
        /// The token when this CPU has AVX-512.
        pub fn detect() -> Option<Self> {
            V4::try_new().map(Self)
        }

        /// Runs `op` compiled for AVX-512: everything it calls with this token must be
        /// `#[inline(always)]`.
        #[inline(always)]
        pub fn run<Op: WithLanes>(self, op: Op) -> Op::Output {
            self.0.vectorize(Call(self, op))
        }

        /// The 8-lane half: AVX-512 implies AVX2+FMA.
        #[inline(always)]
        fn half(self) -> Avx {
            Avx(*self.0)
        }
    }

    impl Lanes for Avx24 {
        type V = (__m512, __m256);
        const N: usize = 24;

        #[inline(always)]
        fn zero(self) -> Self::V {
            (self.0.avx512f._mm512_setzero_ps(), self.half().zero())
        }

        #[inline(always)]
        fn splat(self, v: f32) -> Self::V {
            (self.0.avx512f._mm512_set1_ps(v), self.half().splat(v))
        }

        #[inline(always)]
        fn load(self, s: &[f32]) -> Self::V {
            let a: [f32; 24] = s.first_chunk::<24>().copied().unwrap_or([0.0; 24]);
            let (lo, hi) = a.split_at(16);
            (
                pulp::cast(<[f32; 16]>::try_from(lo).unwrap_or_default()),
                self.half().load(hi),
            )
        }

        #[inline(always)]
        fn store(self, v: Self::V, out: &mut [f32]) {
            if let Some(o) = out.first_chunk_mut::<24>() {
                let lo: [f32; 16] = pulp::cast(v.0);
                o[..16].copy_from_slice(&lo);
                self.half().store(v.1, &mut o[16..]);
            }
        }

        #[inline(always)]
        fn add(self, a: Self::V, b: Self::V) -> Self::V {
            (
                self.0.avx512f._mm512_add_ps(a.0, b.0),
                self.half().add(a.1, b.1),
            )
        }

        #[inline(always)]
        fn mul(self, a: Self::V, b: Self::V) -> Self::V {
            (
                self.0.avx512f._mm512_mul_ps(a.0, b.0),
                self.half().mul(a.1, b.1),
            )
        }

        #[inline(always)]
        fn mul_add(self, a: Self::V, b: Self::V, c: Self::V) -> Self::V {
            (
                self.0.avx512f._mm512_fmadd_ps(a.0, b.0, c.0),
                self.half().mul_add(a.1, b.1, c.1),
            )
        }

        #[inline(always)]
        fn sum(self, v: Self::V) -> f32 {
            let a: [f32; 16] = pulp::cast(v.0);
            let b: [f32; 8] = pulp::cast(v.1);
            a.iter().sum::<f32>() + b.iter().sum::<f32>()
        }
    }
}

/// Linear interpolation at one sub-pixel offset `t` along one axis: `(1 - t) * a + t * b`.
/// A bilinear sample is a horizontal lerp of two rows and a vertical lerp of the results, so a
/// loop over a window's rows that carries one row's horizontal lerps to the next loads each
/// image row once.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Lerp<L: Lanes> {
    l: L,
    w0: L::V,
    w1: L::V,
}

impl<L: Lanes> Lerp<L> {
    /// The splats of `1 - t` and `t`.
    #[inline(always)]
    pub fn new(l: L, t: f32) -> Self {
        Self {
            l,
            w0: l.splat(1.0 - t),
            w1: l.splat(t),
        }
    }

    /// `(1 - t) * a + t * b`, lane by lane.
    #[inline(always)]
    pub fn mix(&self, a: L::V, b: L::V) -> L::V {
        self.l.mul_add(self.w1, b, self.l.mul(self.w0, a))
    }

    /// The horizontal lerp of columns `c .. c + N` and `c + 1 .. c + N + 1` of `row` (which
    /// holds at least `c + N + 1` values).
    #[inline(always)]
    pub fn row(&self, row: &[f32], c: usize) -> L::V {
        let a = &row[c..c + L::N + 1];
        self.mix(self.l.load(a), self.l.load(&a[1..]))
    }
}

/// Lane masks of the last two vectors of a window row whose buffer is `stride` wide (a
/// multiple of 8): 1 for the columns inside the window, 0 for the padding columns.
#[derive(Clone, Copy, Debug)]
pub(crate) struct TailMask<L: Lanes> {
    l: L,
    window: usize,
    stride: usize,
    last: L::V,
    before: L::V,
}

impl<L: Lanes> TailMask<L> {
    /// The masks for this window and stride.
    #[inline(always)]
    pub fn new(l: L, window: usize, stride: usize) -> Self {
        // 32 ones then 32 zeros: the `N` values from `32 - k` are `k` ones, then zeros.
        const STEP: [f32; 64] = {
            let mut a = [0.0; 64];
            let mut i = 0;
            while i < 32 {
                a[i] = 1.0;
                i += 1;
            }
            a
        };
        let mask = |first: usize| l.load(&STEP[32 - window.saturating_sub(first).min(32)..]);
        Self {
            l,
            window,
            stride,
            last: mask(stride - L::N),
            before: mask(stride.saturating_sub(2 * L::N)),
        }
    }

    /// `v` (the vector of columns `c .. c + N`) with its padding columns zeroed.
    #[inline(always)]
    pub fn apply(&self, c: usize, v: L::V) -> L::V {
        if c + L::N <= self.window {
            v
        } else if c + L::N == self.stride {
            self.l.mul(v, self.last)
        } else {
            self.l.mul(v, self.before)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_lanes<L: Lanes>(l: L) {
        let v: Vec<f32> = (1..=L::N + 1).map(|i| i as f32).collect();
        let a = l.load(&v);
        let got = l.sum(l.mul_add(a, l.splat(2.0), l.add(a, l.zero())));
        let want: f32 = v[..L::N].iter().map(|x| 3.0 * x).sum();
        assert_eq!(got, want);
        let mut out = vec![0.0; L::N + 1];
        l.store(l.add(a, l.mul(a, l.splat(0.0))), &mut out);
        assert_eq!(&out[..L::N], &v[..L::N]);
        assert_eq!(out[L::N], 0.0);
        let r0: Vec<f32> = (0..L::N + 1).map(|i| i as f32).collect();
        let r1: Vec<f32> = (0..L::N + 1).map(|i| (10 * i) as f32).collect();
        let (tx, ty) = (0.25, 0.625);
        let (hx, vy) = (Lerp::new(l, tx), Lerp::new(l, ty));
        let mut s = vec![0.0; L::N];
        l.store(vy.mix(hx.row(&r0, 0), hx.row(&r1, 0)), &mut s);
        for (c, g) in s.iter().enumerate() {
            let w = [
                (1.0 - tx) * (1.0 - ty),
                tx * (1.0 - ty),
                (1.0 - tx) * ty,
                tx * ty,
            ];
            let want = w[0] * r0[c] + w[1] * r0[c + 1] + w[2] * r1[c] + w[3] * r1[c + 1];
            assert!((g - want).abs() < 1e-4, "{g} vs {want}");
        }
        for window in [21usize, 11, 3, 24, 17] {
            let stride = window.div_ceil(L::N) * L::N;
            let mask = TailMask::new(l, window, stride);
            let mut m = vec![0.0; stride];
            for c in (0..stride).step_by(L::N) {
                l.store(mask.apply(c, l.splat(1.0)), &mut m[c..]);
            }
            let want: Vec<f32> = (0..stride)
                .map(|c| f32::from(u8::from(c < window)))
                .collect();
            assert_eq!(m, want, "window {window}");
        }
    }

    #[test]
    fn sse_lanes_do_arithmetic_sums_and_bilinear_samples() {
        check_lanes(Sse);
    }

    struct Check;
    impl WithLanes for Check {
        type Output = ();
        #[inline(always)]
        fn with<L: Lanes>(self, l: L) {
            check_lanes(l);
        }
    }

    #[test]
    fn detected_lanes_do_arithmetic_sums_and_bilinear_samples() {
        for stride in [8, 16, 24] {
            Isa::detect(stride).run(Check);
        }
    }
}
