//! The input delay line: the plant receives the control computed `td` earlier.
//!
//! Controls are pushed once a step, at t_k = k dt. The output at step k is u(t_k - td), linearly
//! interpolated between the two stored samples around it when td is not a multiple of dt, and
//! zero while t_k - td < 0 (nothing had been commanded yet).

use std::collections::VecDeque;

/// A delay of `td` seconds on a p-wide control signal sampled every `dt`.
#[derive(Clone, Debug)]
pub struct DelayLine {
    width: usize,
    /// Whole samples of delay.
    whole: usize,
    /// Fraction of a sample beyond `whole`, in [0, 1).
    frac: f64,
    /// The newest `whole + 2` samples, newest at the back.
    history: VecDeque<Vec<f64>>,
}

/// Delays this close to a multiple of dt (relative to dt) count as that multiple, so that
/// 0.05 / 0.001 is 50 samples and not 50 and a rounding error.
const SNAP: f64 = 1e-9;

impl DelayLine {
    /// A delay of `td_s` ≥ 0 seconds at step `dt_s` > 0 as whole samples and the fraction
    /// of one beyond them, in [0, 1).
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

    /// A delay line for `td_s` ≥ 0 seconds at step `dt_s` > 0 on `width` channels.
    pub fn new(td_s: f64, dt_s: f64, width: usize) -> Self {
        let (whole, frac) = Self::split(td_s, dt_s);
        DelayLine {
            width,
            whole,
            frac,
            // Grows one sample a step up to `whole + 2`: a delay longer than the run never
            // allocates more than the run has steps.
            history: VecDeque::new(),
        }
    }

    /// Moves the stored controls to `base + scale (self - base)`, sample by sample; both lines
    /// must have seen the same number of pushes.
    pub fn blend_from(&mut self, base: &DelayLine, scale: f64) {
        for (own, base) in self.history.iter_mut().zip(&base.history) {
            own.iter_mut()
                .zip(base)
                .for_each(|(o, b)| *o = b + scale * (*o - b));
        }
    }

    /// Stores the control of the current step and writes into `out` the control of `td` ago.
    pub fn push(&mut self, u: &[f64], out: &mut [f64]) {
        if self.history.len() == self.whole + 2 {
            let mut oldest = self.history.pop_front().expect("non-empty");
            oldest.copy_from_slice(u);
            self.history.push_back(oldest);
        } else {
            self.history.push_back(u.to_vec());
        }
        let newest = self.history.len() - 1;
        // Sample `whole` steps back, and the one before it for the fraction.
        let at = |back: usize| newest.checked_sub(back).map(|i| &self.history[i]);
        match (at(self.whole), at(self.whole + 1)) {
            (Some(later), Some(earlier)) if self.frac > 0.0 => {
                for i in 0..self.width {
                    out[i] = (1.0 - self.frac) * later[i] + self.frac * earlier[i];
                }
            }
            (Some(later), _) if self.frac == 0.0 => out.copy_from_slice(later),
            // t_k - td < 0: before anything was commanded.
            _ => out.fill(0.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn run(td: f64, dt: f64, inputs: &[f64]) -> Vec<f64> {
        let mut line = DelayLine::new(td, dt, 1);
        let mut out = [0.0];
        inputs
            .iter()
            .map(|u| {
                line.push(&[*u], &mut out);
                out[0]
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

    proptest! {
        #[test]
        fn returns_the_input_of_td_ago(
            whole in 0usize..40,
            inputs in proptest::collection::vec(-10.0f64..10.0, 1..120),
        ) {
            let dt = 0.001;
            let out = run(whole as f64 * dt, dt, &inputs);
            for (k, y) in out.iter().enumerate() {
                let expected = if k >= whole { inputs[k - whole] } else { 0.0 };
                prop_assert_eq!(*y, expected);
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
                prop_assert!((y - expected).abs() < 1e-9, "k {} got {} want {}", k, y, expected);
            }
        }
    }
}
