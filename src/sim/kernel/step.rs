//! One step of the integrator for every lane (RK4 or Euler), and a sub-step of the loop and
//! its twin under projection (eq. 38).

use super::rhs::{Held, Loop, Scratch, Sink};
use super::{Buffer, Lanes, Mask, Shape};
use crate::law::gain::{inner, norm2};
use crate::law::{AdaptiveLaw, projection};

/// y + h k, into y (Euler, from a copy of y's start).
struct Advance<'a, const W: usize> {
    y: &'a mut [Lanes<W>],
    h: Lanes<W>,
}

impl<const W: usize> Sink<W> for Advance<'_, W> {
    #[inline(always)]
    fn put(&mut self, c: usize, k: Lanes<W>) {
        self.y[c] = self.h.mul_add(k, self.y[c]);
    }
}

/// k kept, and the next stage's point y + h k.
struct Keep<'a, const W: usize> {
    y: &'a [Lanes<W>],
    h: Lanes<W>,
    k: &'a mut [Lanes<W>],
    point: &'a mut [Lanes<W>],
}

impl<const W: usize> Sink<W> for Keep<'_, W> {
    #[inline(always)]
    fn put(&mut self, c: usize, k: Lanes<W>) {
        self.k[c] = k;
        self.point[c] = self.h.mul_add(k, self.y[c]);
    }
}

/// k3: k1 becomes k1 + 2 (k2 + k3), and the last stage's point is y + h k3.
struct Third<'a, const W: usize> {
    y: &'a [Lanes<W>],
    h: Lanes<W>,
    k1: &'a mut [Lanes<W>],
    k2: &'a [Lanes<W>],
    point: &'a mut [Lanes<W>],
}

impl<const W: usize> Sink<W> for Third<'_, W> {
    #[inline(always)]
    fn put(&mut self, c: usize, k: Lanes<W>) {
        self.k1[c] = Lanes::splat(2.0).mul_add(self.k2[c] + k, self.k1[c]);
        self.point[c] = self.h.mul_add(k, self.y[c]);
    }
}

/// k4: y + h/6 (k1 + 2 (k2 + k3) + k4), into y.
struct Last<'a, const W: usize> {
    y: &'a mut [Lanes<W>],
    sixth: Lanes<W>,
    sum: &'a [Lanes<W>],
}

impl<const W: usize> Sink<W> for Last<'_, W> {
    #[inline(always)]
    fn put(&mut self, c: usize, k: Lanes<W>) {
        let total = self.sum[c] + k;
        self.y[c] = self.sixth.mul_add(total, self.y[c]);
    }
}

/// The states a step works in besides the loop's own: RK4's stages, and projection's start
/// and free end of a sub-step. Kept between steps, so that no step allocates.
pub(super) struct Stages<const W: usize, S: Shape<W>> {
    k1: S::State,
    k2: S::State,
    p: S::State,
    q: S::State,
    start: S::State,
    free: S::State,
    /// ΔΓ of a free sub-step (its first entries: Γ's triangle).
    delta: S::State,
    pub scratch: Scratch<W, S>,
}

impl<const W: usize, S: Shape<W>> Stages<W, S> {
    pub fn new(shape: S) -> Self {
        let state = || S::State::filled(shape.len(), Lanes::splat(0.0));
        Stages {
            k1: state(),
            k2: state(),
            p: state(),
            q: state(),
            start: state(),
            free: state(),
            delta: state(),
            scratch: Scratch::new(shape),
        }
    }
}

/// One RK4 (or Euler) step of `h` per lane, the command at its stages (start, middle, end)
/// given. Each stage's derivative goes straight into the sums it is needed in (the next
/// stage's point, and k1 + 2 (k2 + k3) before k4 is flown), without a state of derivatives
/// stored and loaded again in between.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn integrate<const W: usize, S: Shape<W>, L: AdaptiveLaw>(
    lp: &Loop<W, S, L>,
    r: &[Lanes<W>; 3],
    rk4: bool,
    y: &mut S::State,
    h: Lanes<W>,
    held: &Held<'_, W>,
    st: &mut Stages<W, S>,
) {
    let Stages {
        k1,
        k2,
        p,
        q,
        scratch,
        ..
    } = st;
    // Every buffer cut to the state's entries: one length, so that one check of an index
    // covers them all where the sizes are read at run time.
    let shape = lp.shape;
    let y = shape.live_mut(y);
    let k1 = shape.live_mut(k1);
    if !rk4 {
        k1.copy_from_slice(y);
        lp.derivative(k1, r[0], held, scratch, &mut Advance { y, h });
        return;
    }
    let (k2, p, q) = (shape.live_mut(k2), shape.live_mut(p), shape.live_mut(q));
    let half = h * 0.5;
    lp.derivative(
        y,
        r[0],
        held,
        scratch,
        &mut Keep {
            y,
            h: half,
            k: k1,
            point: p,
        },
    );
    lp.derivative(
        p,
        r[1],
        held,
        scratch,
        &mut Keep {
            y,
            h: half,
            k: k2,
            point: q,
        },
    );
    lp.derivative(
        q,
        r[1],
        held,
        scratch,
        &mut Third {
            y,
            h,
            k1,
            k2,
            point: p,
        },
    );
    let sixth = h * (1.0 / 6.0);
    lp.derivative(p, r[2], held, scratch, &mut Last { y, sixth, sum: k1 });
}

/// `other` in the lanes of `m`, `own` elsewhere.
#[inline(always)]
pub(super) fn take_where<const W: usize>(own: &mut [Lanes<W>], m: Mask<W>, other: &[Lanes<W>]) {
    for (a, b) in own.iter_mut().zip(other) {
        *a = Lanes::select(m, *b, *a);
    }
}

/// Γ's triangle of `y` scaled by `scale`.
#[inline(always)]
fn scale_gamma<const W: usize, S: Shape<W>>(shape: S, y: &mut [Lanes<W>], scale: Lanes<W>) {
    for g in &mut y[shape.gamma()..shape.len()] {
        *g = *g * scale;
    }
}

/// The passes of a sub-step.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Pass {
    /// The loop, its gain updated freely.
    Free,
    /// The loop again from the start, its gain held (projection).
    Held,
    /// The loop again, its gain updated at the rate projection found.
    AtRate,
    /// The twin, at the loop's rate.
    Twin,
}

/// One sub-step of the loop and its twin, with projection (eq. 38) lane by lane when `r0`
/// bounds ‖Γ‖. Under projection Γ̇ is the covariance update while ‖Γ‖ < R0 or the update does
/// not raise ‖Γ‖, else 0. A sub-step whose free update would end past R0 runs the update at a
/// fraction α of its rate instead, the larger of:
/// - α_n, the part of the free ΔΓ that stays within R0 (the root of ‖Γ_k + α ΔΓ‖ = R0, 0 on
///   the bound): Γ moves freely up to the bound and is held there;
/// - α_d, the rate at which ⟨Γ, Γ̇⟩ ends the sub-step at 0, interpolated between the held and
///   the free sub-step (0 when the update still points outward after a held sub-step): Γ
///   slides along the bound as the state turns the update from outward to tangent.
///
/// Γ is then put back on the bound (a second-order move). Both fractions are continuous in
/// the state and in R0, so results are too; α_d alone keeps a sliding Γ from overshooting
/// back and forth across ⟨Γ, Γ̇⟩ = 0 from step to step. The twin follows the rate the loop's
/// update ran at and the scale that put Γ back on the bound, so that it measures the loop's
/// dynamics and not how the bound's switches move differences. Every pass goes through one
/// call of [`integrate`], so that the right-hand side is compiled once a kernel.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(super) fn sub_step<const W: usize, S: Shape<W>, L: AdaptiveLaw>(
    lp: &Loop<W, S, L>,
    r: &[Lanes<W>; 3],
    rk4: bool,
    (primary, twin): (&mut S::State, &mut S::State),
    h: Lanes<W>,
    (held_p, held_t): (&Held<'_, W>, &Held<'_, W>),
    r0: Option<Lanes<W>>,
    st: &mut Stages<W, S>,
) {
    let (zero, one) = (Lanes::splat(0.0), Lanes::splat(1.0));
    let shape = lp.shape;
    let (g0, m) = (shape.gamma(), shape.m());
    // Under projection, the sub-step's start (it flies the loop again from there).
    if r0.is_some() {
        shape.copy(&mut st.start, primary);
    }
    let mut needs = Mask::splat(false);
    let (mut along_chord, mut d_free) = (zero, zero);
    let (mut rate, mut scale) = (one, one);
    let mut pass = Pass::Free;
    loop {
        if let (Pass::Held | Pass::AtRate, Some(_)) = (pass, r0) {
            shape.copy(primary, &st.start);
        }
        let (y, held) = match pass {
            Pass::Twin => (&mut *twin, held_t),
            _ => (&mut *primary, held_p),
        };
        let gamma_rate = match pass {
            Pass::Free => one,
            Pass::Held => zero,
            Pass::AtRate | Pass::Twin => rate,
        };
        let held = Held {
            gamma_rate,
            ..*held
        };
        integrate(lp, r, rk4, y, h, &held, st);
        pass = match (pass, r0) {
            (Pass::Free, None) => Pass::Twin,
            (Pass::Free, Some(r0)) => {
                let (old2, new2, bound2) = (
                    lp.gamma_norm2(st.start.as_ref()),
                    lp.gamma_norm2(y.as_ref()),
                    r0 * r0,
                );
                needs = projection::needed(old2, new2, bound2);
                if !needs.any() {
                    Pass::Twin
                } else {
                    shape.copy(&mut st.free, y);
                    // ΔΓ over the triangle first: a closure that subtracted was left a call
                    // of its own, outside the kernel's instruction set.
                    let (before, after) = (&shape.live(&st.start)[g0..], &shape.live(y)[g0..]);
                    for ((d, a), b) in st.delta.as_mut().iter_mut().zip(after).zip(before) {
                        *d = *a - *b;
                    }
                    let (delta, old) = (&st.delta, &st.start[g0..]);
                    let delta = |i, j| delta[lp.entry(i, j)];
                    let old = |i, j| old[lp.entry(i, j)];
                    let a = norm2(delta, m);
                    let b = inner(old, delta, m);
                    along_chord = projection::along_chord(a, b, old2 - bound2);
                    d_free = lp.gamma_update_direction(y.as_ref(), held_p, &mut st.scratch);
                    Pass::Held
                }
            }
            (Pass::Held, _) => {
                let d_held = lp.gamma_update_direction(y.as_ref(), held_p, &mut st.scratch);
                let to_tangent = projection::to_tangent(d_held, d_free);
                rate = Lanes::select(needs, along_chord.max(to_tangent), one);
                Pass::AtRate
            }
            (Pass::AtRate, Some(r0)) => {
                // Lanes that needed it flew again at their rate; the others keep the free
                // sub-step.
                take_where(shape.live_mut(y), needs.negate(), shape.live(&st.free));
                let back = projection::back_on_bound(lp.gamma_norm2(y.as_ref()), r0);
                scale = Lanes::select(needs, back, one);
                scale_gamma(shape, y.as_mut(), scale);
                Pass::Twin
            }
            // Only projection flies the loop at a rate.
            (Pass::AtRate, None) => Pass::Twin,
            (Pass::Twin, Some(_)) => {
                scale_gamma(shape, y.as_mut(), scale);
                return;
            }
            (Pass::Twin, None) => return,
        };
    }
}
