//! `Lanes<W>`: W numbers that move together, one a run of a block; multiply-adds are fused.
//!
//! A block of 4 lanes is AVX2's and a block of 8 AVX-512's ([`super::run`] flies 4 lanes only
//! in code compiled for AVX2 and FMA, 8 only in code compiled for AVX-512, after it found them
//! on the machine): their operations are written as AVX2 or AVX-512 instructions, one a lane
//! vector, so that a large kernel stays vectorized whatever the compiler's vectorizer decides
//! (left to it, a kernel of 18 state vectors came out partly in 2-lane and scalar
//! instructions, and the 8-lane kernel summed parts of RK4's stages lane by lane). Other
//! widths are loops over the lanes that the compiler turns into SIMD instructions, and every
//! width rounds the same: the same IEEE operations, and `max`/`min` as `f64::max`/`f64::min`
//! (the number where the other is NaN).
//!
//! The types are the crate's own, so no code but a kernel's holds 4 or 8 lanes.

use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub};

/// W lanes of f64, aligned to 32 bytes. The block's state lives on the stack between stages;
/// aligned to 8, as `[f64; W]` is, most 8-lane (64-byte) loads and stores of it straddle two
/// cache lines. Aligned to 32, the AVX-512 kernel does 20 to 30 % more run-steps a second
/// (aligned to 64 it measured the same), and 4 lanes are 32 bytes anyway.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(32))]
pub struct Lanes<const W: usize>(pub [f64; W]);

/// W lanes of a condition, each all ones or all zeros: the form a vector compare gives and a
/// blend takes, so that a mask kept in memory needs no conversion.
/// Aligned as [`Lanes`] are.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(C, align(32))]
pub struct Mask<const W: usize>([u64; W]);

macro_rules! each {
    ($w:ident, |$i:ident| $e:expr) => {{
        let mut out = [Default::default(); $w];
        let mut $i = 0;
        while $i < $w {
            out[$i] = $e;
            $i += 1;
        }
        out
    }};
}

/// AVX2 and FMA forms of the operations on 4 lanes. Each function must only be called where
/// W = 4, in a kernel that [`super::run`] entered after it found AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    pub use std::arch::x86_64::*;

    use super::{Lanes, Mask};

    #[inline(always)]
    pub fn v<const W: usize>(a: Lanes<W>) -> __m256d {
        debug_assert_eq!(W, 4);
        // SAFETY: W = 4 f64 are read; the caller runs where AVX is (module doc).
        unsafe { _mm256_loadu_pd(a.0.as_ptr()) }
    }

    #[inline(always)]
    pub fn lanes<const W: usize>(v: __m256d) -> Lanes<W> {
        let mut out = [0.0; W];
        // SAFETY: as above, 4 f64 written.
        unsafe { _mm256_storeu_pd(out.as_mut_ptr(), v) };
        Lanes(out)
    }

    #[inline(always)]
    pub fn vm<const W: usize>(a: Mask<W>) -> __m256d {
        // SAFETY: as above; a mask lane is 64 bits.
        unsafe { _mm256_loadu_pd(a.0.as_ptr().cast()) }
    }

    #[inline(always)]
    pub fn mask<const W: usize>(v: __m256d) -> Mask<W> {
        let mut out = [0u64; W];
        // SAFETY: as above.
        unsafe { _mm256_storeu_pd(out.as_mut_ptr().cast(), v) };
        Mask(out)
    }

    /// `f64::max` lane by lane: the number where the other is NaN.
    #[inline(always)]
    pub fn max(a: __m256d, b: __m256d) -> __m256d {
        // SAFETY: the caller runs where AVX is.
        unsafe { _mm256_blendv_pd(_mm256_max_pd(b, a), b, _mm256_cmp_pd(a, a, _CMP_UNORD_Q)) }
    }

    /// `f64::min` lane by lane.
    #[inline(always)]
    pub fn min(a: __m256d, b: __m256d) -> __m256d {
        // SAFETY: as above.
        unsafe { _mm256_blendv_pd(_mm256_min_pd(b, a), b, _mm256_cmp_pd(a, a, _CMP_UNORD_Q)) }
    }
}

/// AVX-512 forms of the operations on 8 lanes. Each function must only be called where
/// W = 8, in a kernel that [`super::run`] entered after it found AVX-512 (F, DQ, VL) and FMA.
/// Masks stay lanes of all ones or zeros; compares and blends convert to and from the mask
/// registers (`vpmovm2q`, `vpmovq2m`).
#[cfg(target_arch = "x86_64")]
mod avx512 {
    pub use std::arch::x86_64::*;

    use super::{Lanes, Mask};

    #[inline(always)]
    pub fn v<const W: usize>(a: Lanes<W>) -> __m512d {
        debug_assert_eq!(W, 8);
        // SAFETY: W = 8 f64 are read; the caller runs where AVX-512 is (module doc).
        unsafe { _mm512_loadu_pd(a.0.as_ptr()) }
    }

    #[inline(always)]
    pub fn lanes<const W: usize>(v: __m512d) -> Lanes<W> {
        let mut out = [0.0; W];
        // SAFETY: as above, 8 f64 written.
        unsafe { _mm512_storeu_pd(out.as_mut_ptr(), v) };
        Lanes(out)
    }

    /// The mask register of a mask.
    #[inline(always)]
    pub fn k<const W: usize>(a: Mask<W>) -> __mmask8 {
        // SAFETY: as above; a mask lane is 64 bits, all ones or zeros.
        unsafe { _mm512_movepi64_mask(_mm512_loadu_si512(a.0.as_ptr().cast())) }
    }

    /// A mask of a mask register.
    #[inline(always)]
    pub fn mask<const W: usize>(k: __mmask8) -> Mask<W> {
        let mut out = [0u64; W];
        // SAFETY: as above.
        unsafe { _mm512_storeu_si512(out.as_mut_ptr().cast(), _mm512_movm_epi64(k)) };
        Mask(out)
    }

    /// `f64::max` lane by lane: the number where the other is NaN.
    #[inline(always)]
    pub fn max(a: __m512d, b: __m512d) -> __m512d {
        // SAFETY: the caller runs where AVX-512 is.
        unsafe {
            let nan = _mm512_cmp_pd_mask::<_CMP_UNORD_Q>(a, a);
            _mm512_mask_blend_pd(nan, _mm512_max_pd(b, a), b)
        }
    }

    /// `f64::min` lane by lane.
    #[inline(always)]
    pub fn min(a: __m512d, b: __m512d) -> __m512d {
        // SAFETY: as above.
        unsafe {
            let nan = _mm512_cmp_pd_mask::<_CMP_UNORD_Q>(a, a);
            _mm512_mask_blend_pd(nan, _mm512_min_pd(b, a), b)
        }
    }
}

/// Returns `$e`, computed with [`avx2`]'s functions and intrinsics, where the block has 4
/// lanes (on x86-64); falls through to the lane loop below it elsewhere.
macro_rules! avx2 {
    ($w:ident, $e:expr) => {
        #[cfg(target_arch = "x86_64")]
        if $w == 4 {
            #[allow(unused_unsafe)]
            // SAFETY: 4 lanes fly only where AVX2 and FMA are (module doc).
            return unsafe {
                use avx2::*;
                $e
            };
        }
    };
}

/// Returns `$e`, computed with [`avx512`]'s functions and intrinsics, where the block has 8
/// lanes (on x86-64); falls through elsewhere.
macro_rules! avx512 {
    ($w:ident, $e:expr) => {
        #[cfg(target_arch = "x86_64")]
        if $w == 8 {
            #[allow(unused_unsafe)]
            // SAFETY: 8 lanes fly only where AVX-512 and FMA are (module doc).
            return unsafe {
                use avx512::*;
                $e
            };
        }
    };
}

impl<const W: usize> Lanes<W> {
    #[inline(always)]
    pub fn splat(v: f64) -> Self {
        Lanes([v; W])
    }

    /// self · a + b, fused.
    #[inline(always)]
    pub fn mul_add(self, a: Self, b: Self) -> Self {
        avx2!(W, lanes(_mm256_fmadd_pd(v(self), v(a), v(b))));
        avx512!(W, lanes(_mm512_fmadd_pd(v(self), v(a), v(b))));
        Lanes(each!(W, |i| self.0[i].mul_add(a.0[i], b.0[i])))
    }

    #[inline(always)]
    pub fn sqrt(self) -> Self {
        avx2!(W, lanes(_mm256_sqrt_pd(v(self))));
        avx512!(W, lanes(_mm512_sqrt_pd(v(self))));
        Lanes(each!(W, |i| self.0[i].sqrt()))
    }

    #[inline(always)]
    pub fn abs(self) -> Self {
        Lanes(each!(W, |i| self.0[i].abs()))
    }

    #[inline(always)]
    pub fn max(self, o: Self) -> Self {
        avx2!(W, lanes(max(v(self), v(o))));
        avx512!(W, lanes(max(v(self), v(o))));
        Lanes(each!(W, |i| self.0[i].max(o.0[i])))
    }

    #[inline(always)]
    pub fn min(self, o: Self) -> Self {
        avx2!(W, lanes(min(v(self), v(o))));
        avx512!(W, lanes(min(v(self), v(o))));
        Lanes(each!(W, |i| self.0[i].min(o.0[i])))
    }

    /// 1 / self.
    #[inline(always)]
    pub fn recip(self) -> Self {
        avx2!(W, lanes(_mm256_div_pd(_mm256_set1_pd(1.0), v(self))));
        avx512!(W, lanes(_mm512_div_pd(_mm512_set1_pd(1.0), v(self))));
        Lanes(each!(W, |i| 1.0 / self.0[i]))
    }

    #[inline(always)]
    pub fn floor(self) -> Self {
        Lanes(each!(W, |i| self.0[i].floor()))
    }

    #[inline(always)]
    pub fn ceil(self) -> Self {
        Lanes(each!(W, |i| self.0[i].ceil()))
    }

    #[inline(always)]
    pub fn equals(self, o: Self) -> Mask<W> {
        avx2!(W, mask(_mm256_cmp_pd(v(self), v(o), _CMP_EQ_OQ)));
        avx512!(W, mask(_mm512_cmp_pd_mask::<_CMP_EQ_OQ>(v(self), v(o))));
        Mask(each!(W, |i| bits(self.0[i] == o.0[i])))
    }

    #[inline(always)]
    pub fn lt(self, o: Self) -> Mask<W> {
        avx2!(W, mask(_mm256_cmp_pd(v(self), v(o), _CMP_LT_OQ)));
        avx512!(W, mask(_mm512_cmp_pd_mask::<_CMP_LT_OQ>(v(self), v(o))));
        Mask(each!(W, |i| bits(self.0[i] < o.0[i])))
    }

    #[inline(always)]
    pub fn gt(self, o: Self) -> Mask<W> {
        avx2!(W, mask(_mm256_cmp_pd(v(self), v(o), _CMP_GT_OQ)));
        avx512!(W, mask(_mm512_cmp_pd_mask::<_CMP_GT_OQ>(v(self), v(o))));
        Mask(each!(W, |i| bits(self.0[i] > o.0[i])))
    }

    #[inline(always)]
    pub fn le(self, o: Self) -> Mask<W> {
        avx2!(W, mask(_mm256_cmp_pd(v(self), v(o), _CMP_LE_OQ)));
        avx512!(W, mask(_mm512_cmp_pd_mask::<_CMP_LE_OQ>(v(self), v(o))));
        Mask(each!(W, |i| bits(self.0[i] <= o.0[i])))
    }

    /// `a` where the mask holds, `b` elsewhere.
    #[inline(always)]
    pub fn select(m: Mask<W>, a: Self, b: Self) -> Self {
        avx2!(W, lanes(_mm256_blendv_pd(v(b), v(a), vm(m))));
        avx512!(W, lanes(_mm512_mask_blend_pd(k(m), v(b), v(a))));
        Lanes(each!(W, |i| if m.0[i] != 0 { a.0[i] } else { b.0[i] }))
    }
}

/// A lane's condition as a mask lane.
#[inline(always)]
const fn bits(v: bool) -> u64 {
    if v { u64::MAX } else { 0 }
}

impl<const W: usize> Mask<W> {
    #[inline(always)]
    pub fn splat(v: bool) -> Self {
        Mask([bits(v); W])
    }

    /// Lane `i`'s condition.
    #[inline(always)]
    pub fn get(self, i: usize) -> bool {
        self.0[i] != 0
    }

    #[inline(always)]
    pub fn set(&mut self, i: usize, v: bool) {
        self.0[i] = bits(v);
    }

    /// The first `n` lanes.
    #[inline(always)]
    pub fn first(n: usize) -> Self {
        Mask(each!(W, |i| bits(i < n)))
    }

    #[inline(always)]
    pub fn and(self, o: Self) -> Self {
        avx2!(W, mask(_mm256_and_pd(vm(self), vm(o))));
        avx512!(W, mask(k(self) & k(o)));
        Mask(each!(W, |i| self.0[i] & o.0[i]))
    }

    #[inline(always)]
    pub fn or(self, o: Self) -> Self {
        avx2!(W, mask(_mm256_or_pd(vm(self), vm(o))));
        avx512!(W, mask(k(self) | k(o)));
        Mask(each!(W, |i| self.0[i] | o.0[i]))
    }

    #[inline(always)]
    pub fn negate(self) -> Self {
        avx2!(
            W,
            mask(_mm256_xor_pd(
                vm(self),
                _mm256_castsi256_pd(_mm256_set1_epi64x(-1))
            ))
        );
        avx512!(W, mask(!k(self)));
        Mask(each!(W, |i| !self.0[i]))
    }

    #[inline(always)]
    pub fn any(self) -> bool {
        avx2!(W, _mm256_movemask_pd(vm(self)) != 0);
        avx512!(W, k(self) != 0);
        // Without the early exit of `Iterator::any`, a reduction the compiler vectorizes.
        self.0.iter().fold(0, |a, b| a | *b) != 0
    }
}

impl<const W: usize> crate::law::Cond for Mask<W> {
    #[inline(always)]
    fn and(self, other: Self) -> Self {
        Mask::and(self, other)
    }
    #[inline(always)]
    fn or(self, other: Self) -> Self {
        Mask::or(self, other)
    }
    #[inline(always)]
    fn not(self) -> Self {
        self.negate()
    }
    #[inline(always)]
    fn any(self) -> bool {
        Mask::any(self)
    }
}

impl<const W: usize> crate::law::Real for Lanes<W> {
    type Cond = Mask<W>;
    #[inline(always)]
    fn splat(v: f64) -> Self {
        Lanes::splat(v)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        Lanes::abs(self)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        Lanes::sqrt(self)
    }
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        Lanes::mul_add(self, a, b)
    }
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        Lanes::max(self, other)
    }
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        Lanes::min(self, other)
    }
    #[inline(always)]
    fn gt(self, other: Self) -> Mask<W> {
        Lanes::gt(self, other)
    }
    #[inline(always)]
    fn le(self, other: Self) -> Mask<W> {
        Lanes::le(self, other)
    }
    #[inline(always)]
    fn select(c: Mask<W>, a: Self, b: Self) -> Self {
        Lanes::select(c, a, b)
    }
}

impl<const W: usize> Add for Lanes<W> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        avx2!(W, lanes(_mm256_add_pd(v(self), v(o))));
        avx512!(W, lanes(_mm512_add_pd(v(self), v(o))));
        Lanes(each!(W, |i| self.0[i] + o.0[i]))
    }
}

impl<const W: usize> AddAssign for Lanes<W> {
    #[inline(always)]
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}

impl<const W: usize> Sub for Lanes<W> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        avx2!(W, lanes(_mm256_sub_pd(v(self), v(o))));
        avx512!(W, lanes(_mm512_sub_pd(v(self), v(o))));
        Lanes(each!(W, |i| self.0[i] - o.0[i]))
    }
}

impl<const W: usize> Div for Lanes<W> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        avx2!(W, lanes(_mm256_div_pd(v(self), v(o))));
        avx512!(W, lanes(_mm512_div_pd(v(self), v(o))));
        Lanes(each!(W, |i| self.0[i] / o.0[i]))
    }
}

impl<const W: usize> Mul for Lanes<W> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        avx2!(W, lanes(_mm256_mul_pd(v(self), v(o))));
        avx512!(W, lanes(_mm512_mul_pd(v(self), v(o))));
        Lanes(each!(W, |i| self.0[i] * o.0[i]))
    }
}

impl<const W: usize> Mul<f64> for Lanes<W> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: f64) -> Self {
        Lanes(each!(W, |i| self.0[i] * o))
    }
}

impl<const W: usize> Neg for Lanes<W> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Lanes(each!(W, |i| -self.0[i]))
    }
}

impl<const W: usize> Default for Lanes<W> {
    fn default() -> Self {
        Lanes([0.0; W])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lanes_compute_lane_by_lane() {
        let (a, c) = (Lanes([1.0, -2.0]), Lanes([3.0, 4.0]));
        let b = Lanes::splat(2.0);
        assert_eq!((a * b + b).0, [4.0, -2.0]);
        assert_eq!(a.mul_add(b, b), a * b + b);
        assert_eq!(a.abs().max(b).0, [2.0, 2.0]);
        let m = c.gt(a.abs().max(b));
        assert_eq!([m.get(0), m.get(1)], [true, true]);
        let m = a.gt(Lanes::splat(0.0));
        assert_eq!([m.get(0), m.get(1)], [true, false]);
        assert_eq!(Lanes::select(m, a, -a).0, [1.0, 2.0]);
        assert!(m.any() && !m.and(m.negate()).any());
    }

    /// Blocks of 4 lanes run AVX2 instructions; every operation must give what the lane loop
    /// of the other widths gives, bit for bit, on every kind of number.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn four_lanes_round_as_the_lane_loop() {
        if !(is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")) {
            return;
        }
        // SAFETY: the machine has AVX2 and FMA.
        unsafe { check_four_lanes() }
    }

    /// Blocks of 8 lanes run AVX-512 instructions; likewise. (Skipped on a machine without
    /// AVX-512, which never flies 8 lanes.)
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn eight_lanes_round_as_the_lane_loop() {
        if super::super::Isa::available("avx512").is_err() {
            return;
        }
        // SAFETY: the machine has AVX-512 (F, DQ, VL) and FMA.
        unsafe { check_eight_lanes() }
    }

    /// An operation lane by lane: of a, b, c and whether a < b.
    #[cfg(target_arch = "x86_64")]
    type LaneOp = fn(f64, f64, f64, bool) -> f64;

    /// A condition lane by lane.
    #[cfg(target_arch = "x86_64")]
    type LaneTest = fn(f64, f64) -> bool;

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn check_four_lanes() {
        check_lanes::<4>();
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2,fma")]
    fn check_eight_lanes() {
        check_lanes::<8>();
    }

    /// Each operation on W lanes against the lane loop, on every kind of number in every
    /// lane. Inlined into the caller, so that it runs the caller's instructions.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn check_lanes<const W: usize>() {
        // Which of the values each lane of a and b takes (past the first), so that the lanes
        // of one operation see different kinds of numbers; None: b's lane is y itself.
        const A: [usize; 8] = [0, 1, 3, 7, 2, 5, 8, 4];
        const B: [Option<usize>; 8] = [
            None,
            Some(2),
            None,
            Some(5),
            Some(1),
            None,
            Some(6),
            Some(3),
        ];
        let values = [
            0.0,
            -0.0,
            1.5,
            -2.25,
            1e-310,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            -f64::NAN,
        ];
        let same = |x: f64, y: f64| x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan());
        for (k, &x) in values.iter().enumerate() {
            let a = Lanes::<W>(std::array::from_fn(|i| {
                if i == 0 { x } else { values[(k + A[i]) % 9] }
            }));
            for &y in &values {
                let b = Lanes::<W>(std::array::from_fn(|i| {
                    B[i].map_or(y, |o| values[(k + o) % 9])
                }));
                let c = Lanes::splat(values[(k + 4) % 9]);
                let m = a.lt(b);
                let lanewise: [(&str, Lanes<W>, LaneOp); 11] = [
                    ("mul_add", a.mul_add(b, c), |x, y, z, _| x.mul_add(y, z)),
                    ("add", a + b, |x, y, _, _| x + y),
                    ("sub", a - b, |x, y, _, _| x - y),
                    ("mul", a * b, |x, y, _, _| x * y),
                    ("div", a / b, |x, y, _, _| x / y),
                    ("max", a.max(b), |x, y, _, _| x.max(y)),
                    ("min", a.min(b), |x, y, _, _| x.min(y)),
                    ("sqrt", a.sqrt(), |x, _, _, _| x.sqrt()),
                    ("recip", a.recip(), |x, _, _, _| 1.0 / x),
                    (
                        "select",
                        Lanes::select(m, a, b),
                        |x, y, _, m| if m { x } else { y },
                    ),
                    ("abs", a.abs(), |x, _, _, _| x.abs()),
                ];
                for (name, got, f) in lanewise {
                    for i in 0..W {
                        let want = f(a.0[i], b.0[i], c.0[i], a.0[i] < b.0[i]);
                        assert!(
                            same(got.0[i], want),
                            "{name}({}, {}, {}): {} against {want}",
                            a.0[i],
                            b.0[i],
                            c.0[i],
                            got.0[i]
                        );
                    }
                }
                let masks: [(&str, Mask<W>, LaneTest); 4] = [
                    ("lt", a.lt(b), |x, y| x < y),
                    ("gt", a.gt(b), |x, y| x > y),
                    ("le", a.le(b), |x, y| x <= y),
                    ("equals", a.equals(b), |x, y| x == y),
                ];
                for (name, got, f) in masks {
                    for i in 0..W {
                        assert_eq!(
                            got.get(i),
                            f(a.0[i], b.0[i]),
                            "{name}({}, {})",
                            a.0[i],
                            b.0[i]
                        );
                    }
                    let bits: [bool; W] = std::array::from_fn(|i| got.get(i));
                    assert_eq!(got.any(), bits.iter().any(|b| *b), "{name}: any");
                    let n = got.negate();
                    assert!((0..W).all(|i| n.get(i) != got.get(i)), "{name}: negate");
                    let (and, or) = (got.and(m), got.or(m));
                    for i in 0..W {
                        assert_eq!(and.get(i), got.get(i) && m.get(i), "{name}: and");
                        assert_eq!(or.get(i), got.get(i) || m.get(i), "{name}: or");
                    }
                }
            }
        }
    }
}
