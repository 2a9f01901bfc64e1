//! What the kernel shows of a block at every sample, and who looks: the metrics of every lane
//! at once ([`crate::metrics`]'s recorder), and [`Observer`]s of single runs, one a lane.

use super::{Lanes, Mask};
use crate::sim::{Observer, Sample};

/// A block at one sample time t_k, every lane at once (the [`Sample`] of each lane).
pub struct Block<'a, const W: usize> {
    pub t: f64,
    /// Basis functions: Θ has m × p entries, Γ is m × m.
    pub m: usize,
    /// Lanes flying at t_k; the others have stopped (or are padding) and hold stale values.
    pub active: Mask<W>,
    pub x: &'a [Lanes<W>],
    pub xm: &'a [Lanes<W>],
    pub r: Lanes<W>,
    /// Control computed at t_k, after the actuator limits and before the delay, one an input.
    pub u: &'a [Lanes<W>],
    /// Control the plant receives over the step, u(t_k - td).
    pub u_plant: &'a [Lanes<W>],
    /// Θ (m × p, column-major).
    pub theta: &'a [Lanes<W>],
    /// Γ before normalization: its upper triangle, row by row.
    pub gamma: &'a [Lanes<W>],
    /// Factor the law applies to Γ: 1 / (1 + Φᵀ R Φ) with gain normalization, else 1.
    pub gamma_scale: Lanes<W>,
    /// Θ* in effect (m × p, column-major; zero before the uncertainty's onset).
    pub theta_star: &'a [Lanes<W>],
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

impl<const W: usize> Block<'_, W> {
    /// The twin's log growth in lane `i`, as [`Sample::twin_growth`] has it.
    #[inline(always)]
    pub fn twin_growth(&self, i: usize) -> f64 {
        self.twin_ratio.0[i].ln() + self.twin_log_scale.0[i]
    }

    /// Γ's entry (i, j) from its triangle.
    #[inline(always)]
    pub fn gamma_at(&self, i: usize, j: usize) -> Lanes<W> {
        let (a, b) = if i <= j { (i, j) } else { (j, i) };
        self.gamma[a * self.m - (a * a - a) / 2 + (b - a)]
    }
}

/// Looks at a block at every sample.
pub trait Watch<const W: usize> {
    fn observe(&mut self, block: &Block<'_, W>);
}

/// Sends each lane's [`Sample`] to its observer (the first lanes' observers given), while the
/// lane flies: traces of single runs, the slow path.
pub fn send_samples<const W: usize>(b: &Block<'_, W>, observers: &mut [&mut dyn Observer]) {
    let lane = |v: &[Lanes<W>], i: usize| -> Vec<f64> { v.iter().map(|l| l.0[i]).collect() };
    for (i, observer) in observers.iter_mut().enumerate() {
        if !b.active.get(i) {
            continue;
        }
        // Column-major, as the library's matrices are.
        let m = b.m;
        let gamma: Vec<f64> = (0..m * m).map(|k| b.gamma_at(k % m, k / m).0[i]).collect();
        observer.observe(&Sample {
            t: b.t,
            x: &lane(b.x, i),
            xm: &lane(b.xm, i),
            r: b.r.0[i],
            u: &lane(b.u, i),
            u_plant: &lane(b.u_plant, i),
            theta: &lane(b.theta, i),
            gamma: &gamma,
            gamma_scale: b.gamma_scale.0[i],
            theta_star: &lane(b.theta_star, i),
            twin_growth: b.twin_growth(i),
            twin_injected: b.twin_injected.get(i),
            reset: b.reset.get(i),
            stiffness: b.stiffness.0[i],
        });
    }
}
