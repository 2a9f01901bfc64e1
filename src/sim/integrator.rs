//! Fixed-step integrators over a flat state vector: classical fourth-order Runge–Kutta (the
//! default) and forward Euler.

use std::fmt;
use std::str::FromStr;

/// A system ẏ = f(t, y) written into `dy`.
pub trait System {
    fn derivative(&mut self, t: f64, y: &[f64], dy: &mut [f64]);
}

/// Which fixed-step method advances the state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Integrator {
    #[default]
    Rk4,
    Euler,
}

impl Integrator {
    pub const NAMES: [&'static str; 2] = ["rk4", "euler"];

    /// Largest h |λ| for which the method is stable on ẏ = λ y with real λ < 0.
    pub fn stability_limit(self) -> f64 {
        match self {
            Integrator::Rk4 => 2.785,
            Integrator::Euler => 2.0,
        }
    }
}

impl fmt::Display for Integrator {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Integrator::Rk4 => "rk4",
            Integrator::Euler => "euler",
        })
    }
}

impl FromStr for Integrator {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "rk4" => Ok(Integrator::Rk4),
            "euler" => Ok(Integrator::Euler),
            _ => Err(format!("unknown integrator '{s}': use rk4 or euler")),
        }
    }
}

/// An integrator with its scratch buffers, so a step allocates nothing.
#[derive(Clone, Debug)]
pub struct Stepper {
    method: Integrator,
    k: [Vec<f64>; 4],
    tmp: Vec<f64>,
}

impl Stepper {
    pub fn new(method: Integrator, len: usize) -> Self {
        Stepper {
            method,
            k: std::array::from_fn(|_| vec![0.0; len]),
            tmp: vec![0.0; len],
        }
    }

    /// Advances `y` from `t` to `t + h`.
    pub fn step(&mut self, sys: &mut impl System, t: f64, y: &mut [f64], h: f64) {
        let [k1, k2, k3, k4] = &mut self.k;
        let tmp = &mut self.tmp;
        sys.derivative(t, y, k1);
        if self.method == Integrator::Euler {
            y.iter_mut()
                .zip(k1.iter())
                .for_each(|(y, k)| *y = h.mul_add(*k, *y));
            return;
        }
        let half = 0.5 * h;
        combine(tmp, y, half, k1);
        sys.derivative(t + half, tmp, k2);
        combine(tmp, y, half, k2);
        sys.derivative(t + half, tmp, k3);
        combine(tmp, y, h, k3);
        sys.derivative(t + h, tmp, k4);
        let sixth = h * (1.0 / 6.0);
        for i in 0..y.len() {
            let total = 2.0f64.mul_add(k2[i] + k3[i], k1[i]) + k4[i];
            y[i] = sixth.mul_add(total, y[i]);
        }
    }
}

/// out = y + h k
fn combine(out: &mut [f64], y: &[f64], h: f64, k: &[f64]) {
    for ((o, y), k) in out.iter_mut().zip(y).zip(k) {
        *o = h.mul_add(*k, *y);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The harmonic oscillator ÿ = -ω² y with the exact solution y = cos ωt.
    struct Oscillator(f64);

    impl System for Oscillator {
        fn derivative(&mut self, _t: f64, y: &[f64], dy: &mut [f64]) {
            dy[0] = y[1];
            dy[1] = -self.0 * self.0 * y[0];
        }
    }

    /// Error at t = 2 of the oscillator integrated with `steps` steps.
    fn error(method: Integrator, steps: usize) -> f64 {
        let omega = 3.0;
        let (t_end, h) = (2.0, 2.0 / steps as f64);
        let mut y = [1.0, 0.0];
        let mut stepper = Stepper::new(method, 2);
        for k in 0..steps {
            stepper.step(&mut Oscillator(omega), k as f64 * h, &mut y, h);
        }
        (y[0] - (omega * t_end).cos()).hypot(y[1] + omega * (omega * t_end).sin())
    }

    #[test]
    fn rk4_converges_with_order_four() {
        for steps in [50, 100, 200] {
            let order = (error(Integrator::Rk4, steps) / error(Integrator::Rk4, 2 * steps)).log2();
            assert!((order - 4.0).abs() < 0.1, "order {order} at {steps} steps");
        }
    }

    #[test]
    fn euler_converges_with_order_one() {
        let order = (error(Integrator::Euler, 2000) / error(Integrator::Euler, 4000)).log2();
        assert!((order - 1.0).abs() < 0.05, "order {order}");
    }

    #[test]
    fn stability_limits_are_where_the_methods_stop_being_stable() {
        // ẏ = λ y, λ < 0: |y| must not grow at h λ just inside the limit, and must outside.
        struct Decay(f64);
        impl System for Decay {
            fn derivative(&mut self, _t: f64, y: &[f64], dy: &mut [f64]) {
                dy[0] = self.0 * y[0];
            }
        }
        for method in [Integrator::Rk4, Integrator::Euler] {
            let grows = |h_lambda: f64| {
                let mut y = [1.0];
                let mut stepper = Stepper::new(method, 1);
                for _ in 0..1000 {
                    stepper.step(&mut Decay(-1000.0), 0.0, &mut y, h_lambda / 1000.0);
                }
                y[0].abs() > 1.0
            };
            let limit = method.stability_limit();
            assert!(!grows(0.999 * limit) && grows(1.001 * limit), "{method}");
        }
    }

    #[test]
    fn time_reaches_the_derivative() {
        // ẏ = t has the exact solution y = t²/2, which RK4 integrates exactly.
        struct Ramp;
        impl System for Ramp {
            fn derivative(&mut self, t: f64, _y: &[f64], dy: &mut [f64]) {
                dy[0] = t;
            }
        }
        let mut y = [0.0];
        let mut stepper = Stepper::new(Integrator::Rk4, 1);
        for k in 0..10 {
            stepper.step(&mut Ramp, k as f64 * 0.1, &mut y, 0.1);
        }
        assert!((y[0] - 0.5).abs() < 1e-14);
    }
}
