//! The input delay lines of a block: the plant receives the control computed td earlier.
//!
//! Controls are pushed once a step, at t_k = k dt. The output at step k is u(t_k - td),
//! linearly interpolated between the two stored samples around it when td is not a multiple
//! of dt, and zero while t_k - td < 0 (nothing had been commanded yet).
//!
//! The lines share a ring of past controls (its length a power of two) in which each lane
//! stores a control `whole` slots ahead of the step it was commanded at, so that every lane's
//! control of td ago is in the same slot: one load for the block, interpolated by `frac`
//! towards the slot before.

use super::{Lanes, Mask};

/// Delays this close to a multiple of dt (relative to dt) count as that multiple, so that
/// 0.05 / 0.001 is 50 samples and not 50 and a rounding error.
const SNAP: f64 = 1e-9;

/// A delay of `td_s` ≥ 0 seconds at step `dt_s` > 0 as whole samples and the fraction of one
/// beyond them, in [0, 1).
pub fn split(td_s: f64, dt_s: f64) -> (usize, f64) {
    assert!(td_s >= 0.0 && dt_s > 0.0, "validated by the caller");
    let samples = td_s / dt_s;
    let nearest = samples.round();
    let samples = if (samples - nearest).abs() < SNAP {
        nearest
    } else {
        samples
    };
    let whole = samples.floor() as usize;
    (whole, samples - whole as f64)
}

/// The delay lines of a block on p inputs.
#[derive(Clone)]
pub(super) struct Delays<const W: usize> {
    /// Slot s, input k at s p + k.
    ring: Vec<Lanes<W>>,
    inputs: usize,
    /// Slots less one (their number is a power of two).
    wrap: usize,
    whole: [usize; W],
    frac: Lanes<W>,
    /// Pushes after which a lane reads stored controls (before, it reads 0).
    ready: Lanes<W>,
    pushes: usize,
}

impl<const W: usize> Delays<W> {
    /// Lines of each lane's delay, `td_s` at step `dt_s`, on `inputs` inputs.
    pub fn new(td_s: [f64; W], dt_s: f64, inputs: usize) -> Self {
        let (mut whole, mut frac) = ([0usize; W], [0.0; W]);
        for (i, td) in td_s.iter().enumerate() {
            (whole[i], frac[i]) = split(*td, dt_s);
        }
        let slots = (whole.iter().max().copied().unwrap_or(0) + 2).next_power_of_two();
        Delays {
            ring: vec![Lanes::splat(0.0); slots * inputs],
            inputs,
            wrap: slots - 1,
            whole,
            frac: Lanes(frac),
            ready: Lanes(std::array::from_fn(|i| {
                (whole[i] + usize::from(frac[i] > 0.0) + 1) as f64
            })),
            pushes: 0,
        }
    }

    /// Stores this step's controls `u` and writes the controls of td ago into `out`.
    #[inline(always)]
    pub fn push(&mut self, u: &[Lanes<W>], out: &mut [Lanes<W>]) {
        // The inputs from the slice (a constant where the sizes are), not from `inputs`.
        let p = u.len();
        debug_assert!(p == self.inputs && out.len() == p);
        let wrap = self.wrap;
        let newest = self.pushes;
        for (i, whole) in self.whole.iter().enumerate() {
            let slot = ((newest + whole) & wrap) * p;
            for (k, u) in u.iter().enumerate() {
                self.ring[slot + k].0[i] = u.0[i];
            }
        }
        self.pushes += 1;
        // Slot `newest` holds each lane's control of `whole` steps ago, the slot before it
        // the control of one step earlier (the ring holds at least whole + 2 slots).
        let (later_at, earlier_at) = ((newest & wrap) * p, (newest.wrapping_sub(1) & wrap) * p);
        let zero = Lanes::splat(0.0);
        let fractional = self.frac.gt(zero);
        let ready = self.ready.le(Lanes::splat(self.pushes as f64));
        for (k, out) in out.iter_mut().enumerate() {
            let later = self.ring[later_at + k];
            let earlier = self.ring[earlier_at + k];
            let between = (Lanes::splat(1.0) - self.frac) * later + self.frac * earlier;
            let value = Lanes::select(fractional, between, later);
            *out = Lanes::select(ready, value, zero);
        }
    }

    /// Moves the stored controls to `base + scale (self - base)` in every lane.
    #[inline(always)]
    pub fn blend_from(&mut self, base: &Delays<W>, scale: Lanes<W>) {
        for (own, base) in self.ring.iter_mut().zip(&base.ring) {
            *own = scale.mul_add(*own - *base, *base);
        }
    }

    /// `base`'s controls in the lanes of `m`.
    #[inline(always)]
    pub fn take_where(&mut self, m: Mask<W>, base: &Delays<W>) {
        for (own, base) in self.ring.iter_mut().zip(&base.ring) {
            *own = Lanes::select(m, *base, *own);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each lane returns its control of td ago: u(t_k - td) of a known signal, interpolated
    /// linearly between samples, zero before anything was commanded; for whole and fractional
    /// delays, zero, one shorter than a step, and the longest of the block, on two inputs,
    /// through many wraps of the ring.
    #[test]
    fn each_lane_returns_its_control_of_td_ago() {
        const W: usize = 16;
        let dt = 0.001;
        let delays: [f64; W] = std::array::from_fn(|i| {
            [0.0, 0.0004, 0.001, 0.0025, 0.05, 0.0317, 0.1, 0.0999][i % 8] * (1 + i / 8) as f64
        });
        let signal = |k: i64, i: usize, input: usize| {
            if k < 0 {
                0.0
            } else {
                ((k * 7 + i as i64 * 13 + input as i64 * 5) as f64 * 0.37).sin()
            }
        };
        let mut block = Delays::<W>::new(delays, dt, 2);
        let mut out = [Lanes::splat(0.0); 2];
        for k in 0..1000i64 {
            let u: [Lanes<W>; 2] =
                std::array::from_fn(|input| Lanes(std::array::from_fn(|i| signal(k, i, input))));
            block.push(&u, &mut out);
            for (i, td) in delays.iter().enumerate() {
                let (whole, frac) = split(*td, dt);
                let back = k - whole as i64;
                for (input, out) in out.iter().enumerate() {
                    let later = signal(back, i, input);
                    // Zero while t_k - td < 0.
                    let want = if back < 0 || (frac > 0.0 && back < 1) {
                        0.0
                    } else if frac > 0.0 {
                        (1.0 - frac) * later + frac * signal(back - 1, i, input)
                    } else {
                        later
                    };
                    assert!(
                        (out.0[i] - want).abs() <= 1e-15,
                        "push {k}, lane {i} (td = {td} s), input {input}: {} against {want}",
                        out.0[i]
                    );
                }
            }
        }
    }

    #[test]
    fn delays_snap_to_whole_steps() {
        assert_eq!(split(0.05, 0.001), (50, 0.0));
        let (whole, frac) = split(0.0317, 0.001);
        assert_eq!(whole, 31);
        assert!((frac - 0.7).abs() < 1e-9);
    }

    /// One lane's line on one input, fed `inputs`.
    fn run(td: f64, dt: f64, inputs: &[f64]) -> Vec<f64> {
        let mut line = Delays::<1>::new([td], dt, 1);
        let mut out = [Lanes::splat(0.0)];
        inputs
            .iter()
            .map(|u| {
                line.push(&[Lanes([*u])], &mut out);
                out[0].0[0]
            })
            .collect()
    }

    #[test]
    fn zero_delay_passes_through() {
        assert_eq!(run(0.0, 0.01, &[1.0, 2.0, 3.0]), vec![1.0, 2.0, 3.0]);
    }

    #[test]
    fn a_delay_of_a_rounded_multiple_is_whole() {
        let out = run(0.05, 0.001, &(0..60).map(f64::from).collect::<Vec<_>>());
        assert_eq!(out[49], 0.0);
        assert_eq!(out[50], 0.0);
        assert_eq!(out[51], 1.0);
        assert_eq!(out[59], 9.0);
    }

    proptest::proptest! {
        #[test]
        fn returns_the_input_of_td_ago(
            whole in 0usize..40,
            inputs in proptest::collection::vec(-10.0f64..10.0, 1..120),
        ) {
            let dt = 0.001;
            let out = run(whole as f64 * dt, dt, &inputs);
            for (k, y) in out.iter().enumerate() {
                let expected = if k >= whole { inputs[k - whole] } else { 0.0 };
                proptest::prop_assert_eq!(*y, expected);
            }
        }

        #[test]
        fn interpolates_between_samples(
            whole in 0usize..40,
            frac in 0.05f64..0.95,
            inputs in proptest::collection::vec(-10.0f64..10.0, 1..120),
        ) {
            let dt = 0.002;
            let td = (whole as f64 + frac) * dt;
            let out = run(td, dt, &inputs);
            for (k, y) in out.iter().enumerate() {
                // u(t_k - td) with u linear between samples and zero before t = 0.
                let s = k as f64 - (whole as f64 + frac);
                let expected = if s < 0.0 {
                    0.0
                } else {
                    let j = s.floor() as usize;
                    let f = s - j as f64;
                    (1.0 - f) * inputs[j] + f * inputs.get(j + 1).copied().unwrap_or(0.0)
                };
                proptest::prop_assert!((y - expected).abs() < 1e-9, "k {} got {} want {}", k, y, expected);
            }
        }
    }
}
