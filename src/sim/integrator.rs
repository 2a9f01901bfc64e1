//! The fixed-step integrators a closed loop is flown with: classical fourth-order Runge–Kutta
//! (the default) and forward Euler (their steps are in [`super::kernel`]).

use std::fmt;
use std::str::FromStr;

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

#[cfg(test)]
mod tests {
    use super::*;

    /// One step of each method on ẏ = λ y multiplies y by its amplification factor R(h λ):
    /// 1 + z for Euler, 1 + z + z²/2 + z³/6 + z⁴/24 for RK4. |R| must stay within 1 just
    /// inside the stability limit and exceed it just outside.
    #[test]
    fn stability_limits_are_where_the_methods_stop_being_stable() {
        let amplification = |method: Integrator, z: f64| match method {
            Integrator::Euler => 1.0 + z,
            Integrator::Rk4 => 1.0 + z + z * z / 2.0 + z.powi(3) / 6.0 + z.powi(4) / 24.0,
        };
        for method in [Integrator::Rk4, Integrator::Euler] {
            let limit = method.stability_limit();
            assert!(
                amplification(method, -0.999 * limit).abs() < 1.0,
                "{method}"
            );
            assert!(
                amplification(method, -1.001 * limit).abs() > 1.0,
                "{method}"
            );
        }
    }

    #[test]
    fn names_read_back() {
        for name in Integrator::NAMES {
            assert_eq!(name.parse::<Integrator>().unwrap().to_string(), name);
        }
        assert!("rk45".parse::<Integrator>().is_err());
    }
}
