//! The metrics of every lane of a kernel block at once: sums, peaks and filters kept in lanes,
//! then handed lane by lane to a [`Recorder`] to finish.
//!
//! The sums and peaks are taken in every lane, unmasked: a lane that stops has its totals
//! handed to its scalar recorder at the next sample, before that sample is taken, and what its
//! lane holds after is never read. (Kept masked, each sum was a blend stored back, which the
//! compiler makes a masked store: slow on AMD's cores, about a tenth of the kernel's time on Zen 2.)

use super::verdict::Adaptation;
use super::{HighPass, Recorder};
use crate::sim::kernel::{Block, Lanes, Mask, Watch, send_samples};
use crate::sim::{Flight, Flown, Observer, SimConfig};

use super::RunMetrics;

/// An input within this relative distance of its position limit is at it.
const SATURATION_TOL: f64 = 1e-6;

/// [`HighPass`] in lanes: one filter, W signals.
#[derive(Clone, Copy)]
pub(super) struct HighPassLanes<const W: usize> {
    b: [f64; 3],
    a: [f64; 2],
    x: [Lanes<W>; 2],
    y: [Lanes<W>; 2],
    energy_in: Lanes<W>,
    energy_out: Lanes<W>,
}

impl<const W: usize> HighPassLanes<W> {
    pub(super) fn new(f: &HighPass) -> Self {
        let z = Lanes::splat(0.0);
        HighPassLanes {
            b: f.b,
            a: f.a,
            x: [z; 2],
            y: [z; 2],
            energy_in: z,
            energy_out: z,
        }
    }

    #[inline(always)]
    pub(super) fn push(&mut self, x: Lanes<W>) {
        let s = |c: f64| Lanes::splat(c);
        let y = s(self.b[0]) * x + s(self.b[1]) * self.x[0] + s(self.b[2]) * self.x[1]
            - s(self.a[0]) * self.y[0]
            - s(self.a[1]) * self.y[1];
        self.x = [x, self.x[0]];
        self.y = [y, self.y[0]];
        self.energy_in += x * x;
        self.energy_out += y * y;
    }

    /// Lane `i`'s energies into the scalar filter `f`.
    pub(super) fn finish(&self, i: usize, f: &mut HighPass) {
        f.energy_in = self.energy_in.0[i];
        f.energy_out = self.energy_out.0[i];
    }
}

/// The verdict's segment peaks in lanes. The twin's log growth ln(ratio) + log_scale is only
/// taken where a lane's segment or rescaling changes: within one, the largest ratio has the
/// largest log.
struct PeakLanes<const W: usize> {
    window_start: Lanes<W>,
    window_s: Lanes<W>,
    /// The segment being collected (-1 before the window) and its rescaling.
    segment: Lanes<W>,
    log_scale: Lanes<W>,
    best_ratio: Lanes<W>,
}

/// Accumulates the metrics of a block's lanes sample by sample; [`LaneRecorder::finish`] gives
/// each lane's [`RunMetrics`]. Observers given (one for each of the first lanes) see their
/// lane's samples too.
pub struct LaneRecorder<'o, const W: usize> {
    observers: Vec<&'o mut dyn Observer>,
    /// One scalar recorder a lane: its settings going in, its totals coming out.
    lanes: Vec<Recorder>,
    /// The lanes whose totals are still taken (the others were handed over).
    flying: Mask<W>,
    tracked: usize,
    rate: usize,
    windows_from: [f64; 2],
    last_t: Option<f64>,
    last_theta_error2: Lanes<W>,
    last_e2: Lanes<W>,
    last_u: Vec<Lanes<W>>,
    ise: Lanes<W>,
    e2: Lanes<W>,
    max_abs_e: Lanes<W>,
    /// Largest |e_i| in the verdict's evaluation window.
    max_abs_e_window: Lanes<W>,
    max_abs_theta_error: Lanes<W>,
    max_abs_q: Lanes<W>,
    max_abs_u: Lanes<W>,
    max_abs_du: Lanes<W>,
    ultimate_bound: Lanes<W>,
    max_xm_norm: Lanes<W>,
    /// Per-component (min, max) of e in the fifth before last and the last fifth, and whether
    /// any sample fell in each.
    windows: [Vec<(Lanes<W>, Lanes<W>)>; 2],
    windows_seen: [bool; 2],
    hf_q: HighPassLanes<W>,
    hf_u: HighPassLanes<W>,
    peaks: PeakLanes<W>,
    /// Basis functions, and the last sample's Θ, Θ* (m × p) and Γ's triangle.
    m: usize,
    theta: Vec<Lanes<W>>,
    theta_star: Vec<Lanes<W>>,
    gamma: Vec<Lanes<W>>,
    gamma_scale: Lanes<W>,
    /// Largest ‖Γ‖² (before normalization) so far: read at the window's start.
    gamma_peak2: Lanes<W>,
    /// Each lane's actuator position limit (infinite where it has none), a little inside, and
    /// the lanes with an input at it at this sample.
    position_limit: Lanes<W>,
    saturated: Mask<W>,
}

impl<'o, const W: usize> LaneRecorder<'o, W> {
    /// A recorder for `flights` (at most W, compatible) flown with `config`, and observers
    /// of the first lanes' samples.
    pub fn new(
        flights: &[&Flight],
        config: &SimConfig,
        observers: Vec<&'o mut dyn Observer>,
    ) -> Self {
        let lanes: Vec<Recorder> = flights.iter().map(|f| Recorder::new(f, config)).collect();
        let first = &lanes[0];
        let per_lane = |f: &dyn Fn(&Recorder) -> f64, pad: f64| {
            let mut out = [pad; W];
            for (o, r) in out.iter_mut().zip(&lanes) {
                *o = f(r);
            }
            Lanes(out)
        };
        let z = Lanes::splat(0.0);
        let limit = |l: Option<f64>| l.map_or(f64::INFINITY, |v| v * (1.0 - SATURATION_TOL));
        let mut position_limit = Lanes::splat(f64::INFINITY);
        for (i, f) in flights.iter().enumerate() {
            position_limit.0[i] = limit(f.actuator.position_limit);
        }
        let plant = &flights[0].model.plant;
        let (n, m, p) = (plant.n(), plant.m(), plant.p());
        let fifth = config.duration_s / 5.0;
        let empty = (Lanes::splat(f64::INFINITY), Lanes::splat(f64::NEG_INFINITY));
        LaneRecorder {
            observers,
            flying: Mask::first(lanes.len()),
            tracked: first.tracked,
            rate: first.rate,
            windows_from: [3.0 * fifth, 4.0 * fifth],
            last_t: None,
            last_theta_error2: z,
            last_e2: z,
            last_u: vec![z; p],
            ise: z,
            e2: z,
            max_abs_e: z,
            max_abs_e_window: z,
            max_abs_theta_error: z,
            max_abs_q: z,
            max_abs_u: z,
            max_abs_du: z,
            ultimate_bound: z,
            max_xm_norm: z,
            windows: [vec![empty; n], vec![empty; n]],
            windows_seen: [false; 2],
            hf_q: HighPassLanes::new(&first.hf_q),
            hf_u: HighPassLanes::new(&first.hf_u),
            peaks: PeakLanes {
                window_start: per_lane(&|r| r.verdict.window_start(), f64::INFINITY),
                window_s: per_lane(&|r| r.verdict.window_s(), 1.0),
                segment: Lanes::splat(-1.0),
                log_scale: z,
                best_ratio: z,
            },
            m,
            theta: vec![z; m * p],
            theta_star: vec![z; m * p],
            gamma: vec![z; m * (m + 1) / 2],
            gamma_scale: z,
            gamma_peak2: z,
            position_limit,
            saturated: Mask::splat(false),
            lanes,
        }
    }

    /// Lane `i`'s peak of the segment it was collecting, into its verdict.
    fn close_segment(&mut self, i: usize) {
        let p = &self.peaks;
        if p.segment.0[i] >= 0.0 {
            let growth = p.best_ratio.0[i].ln() + p.log_scale.0[i];
            self.lanes[i]
                .verdict
                .raise_peak(p.segment.0[i] as usize, growth);
        }
    }

    /// The metrics of each lane, given how its flight ended.
    pub fn finish(mut self, flown: &[Flown]) -> Vec<RunMetrics> {
        self.hand_over(self.flying);
        let mut out = Vec::with_capacity(self.lanes.len());
        for (r, flown) in std::mem::take(&mut self.lanes).into_iter().zip(flown) {
            out.push(r.finish(flown));
        }
        out
    }

    /// The totals of the lanes of `m` into their scalar recorders, which have them from now.
    #[cold]
    fn hand_over(&mut self, m: Mask<W>) {
        for i in 0..self.lanes.len() {
            if !m.get(i) {
                continue;
            }
            // Lane by lane: this cold path is compiled outside the kernel's instruction set,
            // where a mask operation would be an intrinsic left as a call.
            self.flying.set(i, false);
            self.close_segment(i);
            let r = &mut self.lanes[i];
            r.ise = self.ise.0[i];
            r.e2 = self.e2.0[i];
            r.max_abs_e = self.max_abs_e.0[i];
            r.max_abs_e_window = self.max_abs_e_window.0[i];
            r.max_abs_theta_error = self.max_abs_theta_error.0[i];
            r.max_abs_q = self.max_abs_q.0[i];
            r.max_abs_u = self.max_abs_u.0[i];
            r.max_abs_du = self.max_abs_du.0[i];
            r.ultimate_bound = self.ultimate_bound.0[i];
            r.max_xm_norm = self.max_xm_norm.0[i];
            for (w, seen) in self.windows_seen.iter().enumerate() {
                if *seen {
                    r.windows[w] = self.windows[w]
                        .iter()
                        .map(|(lo, hi)| (lo.0[i], hi.0[i]))
                        .collect();
                }
            }
            self.hf_q.finish(i, &mut r.hf_q);
            self.hf_u.finish(i, &mut r.hf_u);
            r.theta = self.theta.iter().map(|v| v.0[i]).collect();
            r.theta_star = self.theta_star.iter().map(|v| v.0[i]).collect();
            // Column-major, as the library's matrices are.
            let m = self.m;
            let at = |i: usize, j: usize| {
                let (a, b) = if i <= j { (i, j) } else { (j, i) };
                self.gamma[a * m - (a * a - a) / 2 + (b - a)]
            };
            r.gamma_raw = (0..m * m).map(|k| at(k % m, k / m).0[i]).collect();
            let scale = self.gamma_scale.0[i];
            r.gamma = r.gamma_raw.iter().map(|g| g * scale).collect();
        }
    }
}

impl<const W: usize> Watch<W> for LaneRecorder<'_, W> {
    #[inline(always)]
    fn observe(&mut self, b: &Block<'_, W>) {
        let stopped = self.flying.and(b.active.negate());
        if stopped.any() {
            self.hand_over(stopped);
        }
        // e = xm - x, taken again in each loop rather than kept.
        let mut e2 = error(b, 0) * error(b, 0);
        for i in 1..b.x.len() {
            e2 += error(b, i) * error(b, i);
        }
        let theta_error = error(b, self.tracked);
        let theta_error2 = theta_error * theta_error;
        let mut saturated = Mask::splat(false);
        for u in b.u {
            saturated = saturated.or(self.position_limit.le(u.abs()));
        }
        if let Some(t_last) = self.last_t {
            let h = b.t - t_last;
            let half_h = Lanes::splat(0.5 * h);
            self.ise += half_h * (self.last_theta_error2 + theta_error2);
            self.e2 += half_h * (self.last_e2 + e2);
            for (u, last) in b.u.iter().zip(&self.last_u) {
                let du = (*u - *last).abs() / Lanes::splat(h);
                self.max_abs_du = self.max_abs_du.max(du);
            }
        }
        self.saturated = saturated;
        self.last_t = Some(b.t);
        self.last_theta_error2 = theta_error2;
        self.last_e2 = e2;
        self.last_u.copy_from_slice(b.u);
        let mut abs_e = error(b, 0).abs();
        for i in 1..b.x.len() {
            abs_e = abs_e.max(error(b, i).abs());
        }
        self.max_abs_e = self.max_abs_e.max(abs_e);
        self.max_abs_theta_error = self.max_abs_theta_error.max(theta_error.abs());
        let q = b.x[self.rate];
        self.max_abs_q = self.max_abs_q.max(q.abs());
        for u in b.u {
            self.max_abs_u = self.max_abs_u.max(u.abs());
        }
        let mut xm2 = b.xm[0] * b.xm[0];
        for v in &b.xm[1..] {
            xm2 += *v * *v;
        }
        self.max_xm_norm = self.max_xm_norm.max(xm2.sqrt());
        self.hf_q.push(q);
        self.hf_u.push(b.u[0]);
        self.observe_verdict(b, error(b, self.tracked), error(b, self.rate), abs_e);

        let window = if b.t >= self.windows_from[1] {
            Some(1)
        } else if b.t >= self.windows_from[0] {
            Some(0)
        } else {
            None
        };
        if let Some(w) = window {
            self.windows_seen[w] = true;
            for (i, (lo, hi)) in self.windows[w].iter_mut().enumerate() {
                *lo = lo.min(error(b, i));
                *hi = hi.max(error(b, i));
            }
            if w == 1 {
                self.ultimate_bound = self.ultimate_bound.max(e2.sqrt());
            }
        }
        self.theta.copy_from_slice(b.theta);
        self.theta_star.copy_from_slice(b.theta_star);
        self.gamma.copy_from_slice(b.gamma);
        self.gamma_scale = b.gamma_scale;
        if !self.observers.is_empty() {
            send_samples(b, &mut self.observers);
        }
    }
}

impl<const W: usize> LaneRecorder<'_, W> {
    /// The verdict's part of a sample: segment peaks of the twin's growth and the errors kept
    /// for the limit-cycle test, in the lanes past their window's start; and the peak of
    /// `abs_e`, the sample's largest |e_i|, over the window.
    #[inline(always)]
    fn observe_verdict(
        &mut self,
        b: &Block<'_, W>,
        tracked: Lanes<W>,
        rate: Lanes<W>,
        abs_e: Lanes<W>,
    ) {
        let gamma2 = gamma_norm2(b, self.m);
        self.gamma_peak2 = self.gamma_peak2.max(gamma2);
        let t = Lanes::splat(b.t);
        let p = &mut self.peaks;
        let inside = b.active.and(p.window_start.le(t));
        if !inside.any() {
            return;
        }
        let peak = self.max_abs_e_window.max(abs_e);
        self.max_abs_e_window = Lanes::select(inside, peak, self.max_abs_e_window);
        let segments = super::verdict::SEGMENTS as f64;
        let segment = ((t - p.window_start) / p.window_s * Lanes::splat(segments))
            .floor()
            .min(Lanes::splat(segments - 1.0));
        let same = segment
            .equals(p.segment)
            .and(b.twin_log_scale.equals(p.log_scale));
        let fresh = inside.and(same.negate());
        if fresh.any() {
            for i in 0..self.lanes.len() {
                if fresh.get(i) {
                    if self.peaks.segment.0[i] < 0.0 {
                        let theta2: f64 = b.theta.iter().map(|v| v.0[i] * v.0[i]).sum();
                        let verdict = &mut self.lanes[i].verdict;
                        verdict.before_window(self.gamma_peak2.0[i].sqrt());
                        verdict.start_window(Adaptation {
                            theta_norm: theta2.sqrt(),
                            gamma_norm: gamma2.0[i].sqrt(),
                        });
                    }
                    self.close_segment(i);
                    let p = &mut self.peaks;
                    p.segment.0[i] = segment.0[i];
                    p.log_scale.0[i] = b.twin_log_scale.0[i];
                    p.best_ratio.0[i] = b.twin_ratio.0[i];
                }
            }
        }
        // Every lane: those outside the window open a segment when they enter it.
        let p = &mut self.peaks;
        p.best_ratio = p.best_ratio.max(b.twin_ratio);
        for (i, r) in self.lanes.iter_mut().enumerate() {
            if inside.get(i) {
                let saturated = self.saturated.get(i);
                r.verdict.keep(b.t, tracked.0[i], rate.0[i], saturated);
            }
        }
    }
}

/// ‖Γ‖² of a block, Γ before normalization (its upper triangle, row by row).
#[inline(always)]
fn gamma_norm2<const W: usize>(b: &Block<'_, W>, m: usize) -> Lanes<W> {
    let mut sum = Lanes::splat(0.0);
    let mut k = 0;
    for row in 0..m {
        for col in row..m {
            let g = b.gamma[k];
            let weight = Lanes::splat(if row == col { 1.0 } else { 2.0 });
            sum = (weight * g).mul_add(g, sum);
            k += 1;
        }
    }
    sum
}

/// e_i = xm_i - x_i of a block. (A function, not a closure's body: a closure doing lane
/// arithmetic may be left a call of its own, outside the kernel's instruction set.)
#[inline(always)]
fn error<const W: usize>(b: &Block<'_, W>, i: usize) -> Lanes<W> {
    b.xm[i] - b.x[i]
}
