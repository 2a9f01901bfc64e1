//! `Lanes<W>`: W numbers that move together, one a run of a block. Every operation is a loop
//! over the lanes that the compiler turns into SIMD instructions when the calling function is
//! compiled for them (see [`super::dispatch`]); multiply-adds are fused.

use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub};

/// W lanes of f64.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(transparent)]
pub struct Lanes<const W: usize>(pub [f64; W]);

/// W lanes of a condition.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Mask<const W: usize>(pub [bool; W]);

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

impl<const W: usize> Lanes<W> {
    #[inline(always)]
    pub fn splat(v: f64) -> Self {
        Lanes([v; W])
    }

    /// self · a + b, fused.
    #[inline(always)]
    pub fn mul_add(self, a: Self, b: Self) -> Self {
        Lanes(each!(W, |i| self.0[i].mul_add(a.0[i], b.0[i])))
    }

    #[inline(always)]
    pub fn sqrt(self) -> Self {
        Lanes(each!(W, |i| self.0[i].sqrt()))
    }

    #[inline(always)]
    pub fn abs(self) -> Self {
        Lanes(each!(W, |i| self.0[i].abs()))
    }

    #[inline(always)]
    pub fn max(self, o: Self) -> Self {
        Lanes(each!(W, |i| self.0[i].max(o.0[i])))
    }

    #[inline(always)]
    pub fn min(self, o: Self) -> Self {
        Lanes(each!(W, |i| self.0[i].min(o.0[i])))
    }

    /// 1 / self.
    #[inline(always)]
    pub fn recip(self) -> Self {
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
        Mask(each!(W, |i| self.0[i] == o.0[i]))
    }

    #[inline(always)]
    pub fn lt(self, o: Self) -> Mask<W> {
        Mask(each!(W, |i| self.0[i] < o.0[i]))
    }

    #[inline(always)]
    pub fn gt(self, o: Self) -> Mask<W> {
        Mask(each!(W, |i| self.0[i] > o.0[i]))
    }

    #[inline(always)]
    pub fn le(self, o: Self) -> Mask<W> {
        Mask(each!(W, |i| self.0[i] <= o.0[i]))
    }

    #[inline(always)]
    pub fn is_finite(self) -> Mask<W> {
        Mask(each!(W, |i| self.0[i].is_finite()))
    }

    /// `a` where the mask holds, `b` elsewhere.
    #[inline(always)]
    pub fn select(m: Mask<W>, a: Self, b: Self) -> Self {
        Lanes(each!(W, |i| if m.0[i] { a.0[i] } else { b.0[i] }))
    }
}

impl<const W: usize> Mask<W> {
    #[inline(always)]
    pub fn splat(v: bool) -> Self {
        Mask([v; W])
    }

    #[inline(always)]
    pub fn and(self, o: Self) -> Self {
        Mask(each!(W, |i| self.0[i] & o.0[i]))
    }

    #[inline(always)]
    pub fn or(self, o: Self) -> Self {
        Mask(each!(W, |i| self.0[i] | o.0[i]))
    }

    #[inline(always)]
    pub fn negate(self) -> Self {
        Mask(each!(W, |i| !self.0[i]))
    }

    #[inline(always)]
    pub fn any(self) -> bool {
        // Without the early exit of `Iterator::any`, a reduction the compiler vectorizes.
        self.0.iter().fold(false, |a, b| a | *b)
    }

    #[inline(always)]
    pub fn all(self) -> bool {
        self.0.iter().fold(true, |a, b| a & *b)
    }
}

impl<const W: usize> crate::law::Real for Lanes<W> {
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
    fn max(self, other: Self) -> Self {
        Lanes::max(self, other)
    }
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        Lanes::min(self, other)
    }
}

impl<const W: usize> Add for Lanes<W> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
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
        Lanes(each!(W, |i| self.0[i] - o.0[i]))
    }
}

impl<const W: usize> Div for Lanes<W> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        Lanes(each!(W, |i| self.0[i] / o.0[i]))
    }
}

impl<const W: usize> Mul for Lanes<W> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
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
        let a = Lanes([1.0, -2.0, 3.0, 4.0]);
        let b = Lanes::splat(2.0);
        assert_eq!((a * b + b).0, [4.0, -2.0, 8.0, 10.0]);
        assert_eq!(a.mul_add(b, b), a * b + b);
        assert_eq!(a.abs().max(b).0, [2.0, 2.0, 3.0, 4.0]);
        let m = a.gt(b);
        assert_eq!(m.0, [false, false, true, true]);
        assert_eq!(Lanes::select(m, a, -a).0, [-1.0, 2.0, 3.0, 4.0]);
        assert!(m.any() && !m.and(m.negate()).any());
    }
}
