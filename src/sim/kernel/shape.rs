//! The sizes of a block's loops (n states, m basis functions, p inputs) and where their numbers
//! are kept: arrays when the sizes are known when compiled ([`Fixed`]), vectors when they are
//! read at run time ([`Dynamic`]). The closed loop is written once against [`Shape`]; with a
//! fixed shape every size is a constant and its loops unroll.
//!
//! The loop's state is one flat run of lanes: x (n), xm (n), Θ (m × p, column-major), and
//! the upper triangle of the symmetric Γ (m (m + 1) / 2, row by row), the only part of Γ that
//! is kept and integrated, so that Γ stays symmetric to the bit and fewer numbers are copied.

use std::ops::{Index, IndexMut, Range, RangeFrom, RangeTo};

use super::Lanes;
use crate::model::Plant;
use crate::sim::Flight;

/// A run of numbers a block keeps: an array or a vector.
pub(crate) trait Buffer<T>:
    Clone
    + Send
    + Index<usize, Output = T>
    + IndexMut<usize>
    + Index<Range<usize>, Output = [T]>
    + IndexMut<Range<usize>>
    + Index<RangeTo<usize>, Output = [T]>
    + Index<RangeFrom<usize>, Output = [T]>
    + AsRef<[T]>
    + AsMut<[T]>
{
    /// `len` numbers `v` (an array keeps its whole length).
    fn filled(len: usize, v: T) -> Self;
}

impl<T: Copy + Send, const L: usize> Buffer<T> for [T; L] {
    #[inline(always)]
    fn filled(len: usize, v: T) -> Self {
        debug_assert!(len <= L, "{len} numbers in an array of {L}");
        [v; L]
    }
}

impl<T: Copy + Send> Buffer<T> for Vec<T> {
    fn filled(len: usize, v: T) -> Self {
        vec![v; len]
    }
}

/// The sizes of a block's loops and the buffers they live in.
pub(crate) trait Shape<const W: usize>: Copy + Send + Sync + 'static {
    /// The state: [`Shape::len`] lanes.
    type State: Buffer<Lanes<W>>;
    /// A vector of at most max(n, m p) lanes (x, Φ, u, Θ*).
    type Small: Buffer<Lanes<W>>;
    /// A matrix of the design, at most max(n², n p) numbers.
    type Numbers: Buffer<f64>;

    /// Whether the sizes are constants of the compiled code.
    const FIXED: bool;

    fn n(self) -> usize;
    fn m(self) -> usize;
    fn p(self) -> usize;

    /// Where Θ starts in the state.
    #[inline(always)]
    fn theta(self) -> usize {
        2 * self.n()
    }

    /// Where Γ's triangle starts in the state.
    #[inline(always)]
    fn gamma(self) -> usize {
        2 * self.n() + self.m() * self.p()
    }

    /// Entries of Γ's triangle.
    #[inline(always)]
    fn triangle(self) -> usize {
        self.m() * (self.m() + 1) / 2
    }

    /// Entries of the state.
    #[inline(always)]
    fn len(self) -> usize {
        self.gamma() + self.triangle()
    }

    /// Where Γ's entry (i, j) (or (j, i)) is kept in its triangle: row a starts after the a
    /// rows above it, of m, m - 1, ... entries.
    #[inline(always)]
    fn entry(self, i: usize, j: usize) -> usize {
        let (a, b) = if i <= j { (i, j) } else { (j, i) };
        a * self.m() - (a * a - a) / 2 + (b - a)
    }

    /// Whether Φ(x) = [x; 1] (the state and a bias) rather than x.
    #[inline(always)]
    fn bias(self) -> bool {
        self.m() > self.n()
    }

    /// The entries of state `y` (an array's room beyond them unused).
    #[inline(always)]
    fn live(self, y: &Self::State) -> &[Lanes<W>] {
        &y.as_ref()[..self.len()]
    }

    /// The entries of state `y`, to change.
    #[inline(always)]
    fn live_mut(self, y: &mut Self::State) -> &mut [Lanes<W>] {
        &mut y.as_mut()[..self.len()]
    }

    /// State `from`'s entries into `to`.
    #[inline(always)]
    fn copy(self, to: &mut Self::State, from: &Self::State) {
        self.live_mut(to).copy_from_slice(self.live(from));
    }
}

/// Sizes known when compiled: N states, M basis functions, one input, and the state's
/// length S = 2 N + M + M (M + 1) / 2 (a parameter of its own: stable Rust cannot size an
/// array by an expression of N and M).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Fixed<const N: usize, const M: usize, const S: usize>;

impl<const N: usize, const M: usize, const S: usize> Fixed<N, M, S> {
    const CHECKED: () = assert!(
        S == 2 * N + M + M * (M + 1) / 2 && M >= N && M <= N + 1 && S >= N * N,
        "a fixed shape's state holds x, xm, Θ and Γ's triangle"
    );
}

impl<const W: usize, const N: usize, const M: usize, const S: usize> Shape<W> for Fixed<N, M, S> {
    type State = [Lanes<W>; S];
    type Small = [Lanes<W>; M];
    type Numbers = [f64; S];
    const FIXED: bool = true;

    #[inline(always)]
    fn n(self) -> usize {
        let () = Self::CHECKED;
        N
    }
    #[inline(always)]
    fn m(self) -> usize {
        M
    }
    #[inline(always)]
    fn p(self) -> usize {
        1
    }
}

/// Sizes read at run time, from the flight's plant, kept in vectors: any size.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Dynamic {
    n: usize,
    m: usize,
    p: usize,
}

impl Dynamic {
    pub fn of(flight: &Flight) -> Dynamic {
        let plant = &flight.model.plant;
        Dynamic {
            n: plant.n(),
            m: plant.m(),
            p: plant.p(),
        }
    }
}

impl<const W: usize> Shape<W> for Dynamic {
    type State = Vec<Lanes<W>>;
    type Small = Vec<Lanes<W>>;
    type Numbers = Vec<f64>;
    const FIXED: bool = false;

    #[inline(always)]
    fn n(self) -> usize {
        self.n
    }
    #[inline(always)]
    fn m(self) -> usize {
        self.m
    }
    #[inline(always)]
    fn p(self) -> usize {
        self.p
    }
}

/// The most states and inputs a [`Bounded`] shape has room for.
pub(crate) const BOUNDED_STATES: usize = 12;
pub(crate) const BOUNDED_INPUTS: usize = 4;

/// Room of a [`Bounded`] shape's buffers: the state of n = 12, m = 13 (a bias), p = 4, a small
/// vector of m p, a matrix of n².
const ROOM_STATE: usize = {
    let (n, m, p) = (BOUNDED_STATES, BOUNDED_STATES + 1, BOUNDED_INPUTS);
    2 * n + m * p + m * (m + 1) / 2
};
const ROOM_SMALL: usize = (BOUNDED_STATES + 1) * BOUNDED_INPUTS;
const ROOM_NUMBERS: usize = BOUNDED_STATES * BOUNDED_STATES;

/// Sizes read at run time, kept in arrays with room for every plant of at most
/// [`BOUNDED_STATES`] states and [`BOUNDED_INPUTS`] inputs. The loops are the general path's;
/// each buffer sits at a fixed place in the kernel's stack frame, where a vector is a pointer
/// and a length that a kernel of some forty buffers keeps reloading from the stack.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Bounded(Dynamic);

impl Bounded {
    /// The shape of `flight`'s plant, where it fits.
    pub fn of(flight: &Flight) -> Option<Bounded> {
        Bounded::fits(&flight.model.plant).then(|| Bounded(Dynamic::of(flight)))
    }

    /// Whether the arrays have room for `plant`.
    pub fn fits(plant: &Plant) -> bool {
        plant.n() <= BOUNDED_STATES && plant.p() <= BOUNDED_INPUTS
    }
}

impl<const W: usize> Shape<W> for Bounded {
    type State = [Lanes<W>; ROOM_STATE];
    type Small = [Lanes<W>; ROOM_SMALL];
    type Numbers = [f64; ROOM_NUMBERS];
    const FIXED: bool = false;

    #[inline(always)]
    fn n(self) -> usize {
        self.0.n
    }
    #[inline(always)]
    fn m(self) -> usize {
        self.0.m
    }
    #[inline(always)]
    fn p(self) -> usize {
        self.0.p
    }
}

/// A small vector of `shape`: room for max(n, m p) lanes.
#[inline(always)]
pub(crate) fn small<const W: usize, S: Shape<W>>(shape: S) -> S::Small {
    S::Small::filled(shape.n().max(shape.m() * shape.p()), Lanes::splat(0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every entry of Γ's triangle has a slot of its own, the same either side of the
    /// diagonal, and the slots fill the triangle.
    #[test]
    fn the_triangle_keeps_each_entry_once() {
        for m in 1..=13 {
            let shape = Dynamic { n: m, m, p: 1 };
            let mut seen = std::collections::BTreeSet::new();
            for i in 0..m {
                for j in i..m {
                    let at = <Dynamic as Shape<1>>::entry(shape, i, j);
                    assert!(seen.insert(at), "({i}, {j}) of {m} shares a slot");
                    assert_eq!(at, <Dynamic as Shape<1>>::entry(shape, j, i));
                }
            }
            let triangle = <Dynamic as Shape<1>>::triangle(shape);
            assert_eq!(
                seen.into_iter().collect::<Vec<_>>(),
                (0..triangle).collect::<Vec<_>>()
            );
        }
    }
}
