//! What the kernel shows of a block at every sample, and who looks: the metrics of every lane
//! at once ([`crate::metrics`]'s lane recorder), and scalar [`Observer`]s, one a lane.

use super::lanes::{Lanes, Mask, Sym};
use crate::sim::{Observer, Sample};

/// A block at one sample time t_k, every lane at once (the [`Sample`] of each lane).
pub struct Block<'a, const W: usize, const N: usize, const M: usize, const G: usize> {
    pub t: f64,
    /// Lanes flying at t_k; the others have stopped (or are padding) and hold stale values.
    pub active: Mask<W>,
    pub x: &'a [Lanes<W>; N],
    pub xm: &'a [Lanes<W>; N],
    pub r: Lanes<W>,
    /// Control computed at t_k, after the actuator limits and before the delay.
    pub u: Lanes<W>,
    /// Control the plant receives over the step, u(t_k - td).
    pub u_plant: Lanes<W>,
    pub theta: &'a [Lanes<W>; M],
    /// Γ before normalization.
    pub gamma: &'a Sym<W, M, G>,
    /// Factor the law applies to Γ: 1 / (1 + Φᵀ R Φ) with gain normalization, else 1.
    pub gamma_scale: Lanes<W>,
    /// Θ* in effect (zero before the uncertainty's onset).
    pub theta_star: &'a [Lanes<W>; M],
    /// The twin's distance from the loop over its distance at injection (at least the least
    /// positive number), and the log of the rescalings since: the perturbation's growth is
    /// ln(ratio) + log_scale, taken only where it is needed.
    pub twin_ratio: Lanes<W>,
    pub twin_log_scale: Lanes<W>,
    /// Lanes whose twin was injected at this sample.
    pub twin_injected: Mask<W>,
    /// Lanes whose gain was reset (eq. 40) at the end of the step before this sample.
    pub reset: Mask<W>,
    /// Estimated largest |λ| of the loop's fast modes (1/s).
    pub stiffness: Lanes<W>,
}

impl<const W: usize, const N: usize, const M: usize, const G: usize> Block<'_, W, N, M, G> {
    /// The twin's log growth in lane `i`, as [`Sample::twin_growth`] has it.
    #[inline(always)]
    pub fn twin_growth(&self, i: usize) -> f64 {
        self.twin_ratio.0[i].ln() + self.twin_log_scale.0[i]
    }
}

/// Looks at a block at every sample.
pub trait Watch<const W: usize, const N: usize, const M: usize, const G: usize> {
    fn observe(&mut self, block: &Block<'_, W, N, M, G>);
}

/// Sends each lane's [`Sample`] to its observer (the first lanes' observers given), while the
/// lane flies: traces of single runs, the slow path.
pub fn send_samples<const W: usize, const N: usize, const M: usize, const G: usize>(
    b: &Block<'_, W, N, M, G>,
    observers: &mut [&mut dyn Observer],
) {
    for (i, observer) in observers.iter_mut().enumerate() {
        if !b.active.get(i) {
            continue;
        }
        let x: [f64; N] = std::array::from_fn(|j| b.x[j].0[i]);
        let xm: [f64; N] = std::array::from_fn(|j| b.xm[j].0[i]);
        let theta: [f64; M] = std::array::from_fn(|j| b.theta[j].0[i]);
        let theta_star: [f64; M] = std::array::from_fn(|j| b.theta_star[j].0[i]);
        // Column-major, as the scalar simulator's matrices are.
        let gamma: [[f64; M]; M] = std::array::from_fn(|c| {
            let column: [f64; M] = std::array::from_fn(|r| b.gamma.at(r, c).0[i]);
            column
        });
        observer.observe(&Sample {
            t: b.t,
            x: &x,
            xm: &xm,
            r: b.r.0[i],
            u: &[b.u.0[i]],
            u_plant: &[b.u_plant.0[i]],
            theta: &theta,
            gamma: gamma.as_flattened(),
            gamma_scale: b.gamma_scale.0[i],
            theta_star: &theta_star,
            twin_growth: b.twin_growth(i),
            twin_injected: b.twin_injected.get(i),
            reset: b.reset.get(i),
            stiffness: b.stiffness.0[i],
        });
    }
}
