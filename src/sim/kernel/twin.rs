//! The twin: a second copy of each lane's loop, started a tiny distance δ from it at t = 0
//! and again at every change of the plant (the uncertainty's onset, a change of Θ*). It sees
//! the same command, the same noise and the same discrete decisions (resets, projection,
//! sub-steps), so the distance between the two grows or decays as a small perturbation of the
//! loop does: at the rate of the loop's rightmost pole when it is linear (a finite-time
//! Lyapunov exponent), whatever the command and the noise.
//!
//! The distance is measured in the metric of the paper's Lyapunov function at t = 0,
//! V = eᵀ P e + tr(Θ̃ᵀ Γ(0)⁻¹ Θ̃) (eq. 16): sqrt(δxᵀ P δx + ‖δΘ‖² / γ0) for Γ(0) = γ0 I. In
//! this metric an undelayed MRAC loop does not stretch perturbations (V̇ ≤ 0), and the
//! neutral directions of Θ weigh as little as the gain is large. The metric is fixed: one
//! that followed a changing Γ would read a constant δΘ as growth.
//!
//! The twin is rescaled to its injection distance whenever its distance leaves
//! [δ 1e-6, δ 1e3], which keeps it in the linear regime and above rounding; the log of the
//! rescalings is kept, so that the perturbation's whole growth since injection is
//! ln(distance / injected distance) + log of the rescalings.

use super::block::Replica;
use super::rhs::Loop;
use super::step::take_where;
use super::{Lanes, Mask, Shape};
use crate::law::AdaptiveLaw;
use crate::sim::Flight;

/// The twin's distance when injected, relative to the flight's size (see [`twin_size`]).
pub const TWIN_DISTANCE: f64 = 1e-6;

/// The twin is rescaled to its injection distance when its distance leaves this band (as
/// multiples of it).
pub const TWIN_BAND: (f64, f64) = (1e-6, 1e3);

/// How far the twin's x is moved at injection: [`TWIN_DISTANCE`] times the size of the
/// flight's states, the largest of ‖x0‖, ‖xm0‖ and the command's peak, at least 0.01.
pub(super) fn twin_size(flight: &Flight) -> f64 {
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let scale = norm(&flight.x0)
        .max(norm(&flight.xm0))
        .max(flight.command.peak())
        .max(1e-2);
    TWIN_DISTANCE * scale
}

/// The twin's distance from the loop, per lane: at its injection, now, and the log of its
/// rescalings since, with the size it is injected at.
pub(super) struct Track<const W: usize> {
    pub size: Lanes<W>,
    pub injected_at: Lanes<W>,
    pub now: Lanes<W>,
    pub log_scale: Lanes<W>,
}

impl<const W: usize> Track<W> {
    /// Puts the twin of the lanes of `m` back at its injection distance from the loop: a copy
    /// of the loop (state, stored controls, the actuator's last output) with x moved by the
    /// twin distance along (1, ..., 1) / √n.
    #[inline(always)]
    pub fn inject<S: Shape<W>, L: AdaptiveLaw>(
        &mut self,
        lp: &Loop<W, S, L>,
        m: Mask<W>,
        twin: &mut Replica<W, S>,
        primary: &Replica<W, S>,
    ) {
        let n = lp.shape.n();
        let shape = lp.shape;
        take_where(shape.live_mut(&mut twin.y), m, shape.live(&primary.y));
        twin.delays.take_where(m, &primary.delays);
        take_where(
            &mut twin.u_last.as_mut()[..lp.shape.p()],
            m,
            primary.u_last.as_ref(),
        );
        let along = self.size * Lanes::splat((n as f64).sqrt()).recip();
        for x in &mut twin.y.as_mut()[..n] {
            *x = Lanes::select(m, *x + along, *x);
        }
        self.log_scale = Lanes::select(m, Lanes::splat(0.0), self.log_scale);
        let d = lp.twin_distance(twin.y.as_ref(), primary.y.as_ref());
        self.injected_at = Lanes::select(m, d, self.injected_at);
        self.now = Lanes::select(m, d, self.now);
    }

    /// Measures the twin after a step (but where it was just restarted, `bad`), and rescales
    /// it towards the loop where it drifted out of the band: every state the future depends
    /// on, the delay line's stored controls included.
    #[inline(always)]
    pub fn follow<S: Shape<W>, L: AdaptiveLaw>(
        &mut self,
        lp: &Loop<W, S, L>,
        bad: Mask<W>,
        active: Mask<W>,
        twin: &mut Replica<W, S>,
        primary: &Replica<W, S>,
    ) {
        let d = lp.twin_distance(twin.y.as_ref(), primary.y.as_ref());
        self.now = Lanes::select(bad, self.now, d);
        let ratio = self.now * self.injected_at.recip();
        let (lo, hi) = TWIN_BAND;
        let far = ratio
            .gt(Lanes::splat(hi))
            .or(ratio
                .le(Lanes::splat(lo))
                .and(self.now.gt(Lanes::splat(0.0))))
            .and(bad.negate())
            .and(active);
        if far.any() {
            let scale = Lanes::select(far, ratio.recip(), Lanes::splat(1.0));
            blend(
                lp.shape.live_mut(&mut twin.y),
                lp.shape.live(&primary.y),
                scale,
            );
            blend(
                &mut twin.u_last.as_mut()[..lp.shape.p()],
                primary.u_last.as_ref(),
                scale,
            );
            twin.delays.blend_from(&primary.delays, scale);
            self.log_scale = self.log_scale - Lanes(scale.0.map(f64::ln));
            self.now = Lanes::select(far, self.injected_at, self.now);
        }
    }

    /// The twin's distance now over its distance at injection, at least the least positive
    /// number: the perturbation's growth is ln(ratio) + log_scale.
    #[inline(always)]
    pub fn ratio(&self) -> Lanes<W> {
        self.now.max(Lanes::splat(f64::MIN_POSITIVE)) * self.injected_at.recip()
    }
}

/// `own` moved to `base + scale (own - base)`. (A function, not a closure: the compiler left
/// the closure a call of its own, outside the kernel's instruction set.)
#[inline(always)]
fn blend<const W: usize>(own: &mut [Lanes<W>], base: &[Lanes<W>], scale: Lanes<W>) {
    for (o, b) in own.iter_mut().zip(base) {
        *o = scale.mul_add(*o - *b, *b);
    }
}
