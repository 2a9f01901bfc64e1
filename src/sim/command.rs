//! Pilot commands r(t): the pitch-attitude signal the reference model is asked to follow.

use std::f64::consts::TAU;

/// A scalar command signal; multi-input plants receive it on their first input.
#[derive(Clone, Debug, PartialEq)]
pub enum Command {
    /// r = amplitude from `start_s` on.
    Step { amplitude: f64, start_s: f64 },
    /// +amplitude for `width_s`, then -amplitude for `width_s`, then 0.
    Doublet {
        amplitude: f64,
        start_s: f64,
        width_s: f64,
    },
    /// ±amplitude alternating every half period from `start_s` on, positive first.
    Square {
        amplitude: f64,
        start_s: f64,
        period_s: f64,
    },
    /// amplitude · sin(2π f (t - start)) from `start_s` on.
    Sine {
        amplitude: f64,
        start_s: f64,
        frequency_hz: f64,
    },
    /// A linear frequency sweep from `f0_hz` to `f1_hz` over `sweep_s`, then 0.
    Chirp {
        amplitude: f64,
        start_s: f64,
        f0_hz: f64,
        f1_hz: f64,
        sweep_s: f64,
    },
    /// Piecewise-constant holds like a pilot's stick inputs: `(from_s, value)` sorted by time,
    /// 0 before the first.
    Holds(Vec<(f64, f64)>),
}

impl Command {
    /// A step of `amplitude` at t = 0.
    pub fn step(amplitude: f64) -> Command {
        Command::Step {
            amplitude,
            start_s: 0.0,
        }
    }

    /// The largest |r(t)| the command reaches.
    pub fn peak(&self) -> f64 {
        match self {
            Command::Step { amplitude, .. }
            | Command::Doublet { amplitude, .. }
            | Command::Square { amplitude, .. }
            | Command::Sine { amplitude, .. }
            | Command::Chirp { amplitude, .. } => amplitude.abs(),
            Command::Holds(holds) => holds.iter().map(|(_, v)| v.abs()).fold(0.0, f64::max),
        }
    }

    /// The fundamental frequency of a periodic command (sine, square), in Hz.
    pub fn fundamental_hz(&self) -> Option<f64> {
        match *self {
            Command::Sine { frequency_hz, .. } => Some(frequency_hz).filter(|f| *f > 0.0),
            Command::Square { period_s, .. } => Some(1.0 / period_s),
            _ => None,
        }
    }

    /// The command at time `t` (seconds).
    pub fn value(&self, t: f64) -> f64 {
        match *self {
            Command::Step { amplitude, start_s } => {
                if t >= start_s {
                    amplitude
                } else {
                    0.0
                }
            }
            Command::Doublet {
                amplitude,
                start_s,
                width_s,
            } => {
                let tau = t - start_s;
                if tau < 0.0 || tau >= 2.0 * width_s {
                    0.0
                } else if tau < width_s {
                    amplitude
                } else {
                    -amplitude
                }
            }
            Command::Square {
                amplitude,
                start_s,
                period_s,
            } => {
                let tau = t - start_s;
                if tau < 0.0 {
                    0.0
                } else if (tau / period_s).fract() < 0.5 {
                    amplitude
                } else {
                    -amplitude
                }
            }
            Command::Sine {
                amplitude,
                start_s,
                frequency_hz,
            } => {
                let tau = t - start_s;
                if tau < 0.0 {
                    0.0
                } else {
                    amplitude * (TAU * frequency_hz * tau).sin()
                }
            }
            Command::Chirp {
                amplitude,
                start_s,
                f0_hz,
                f1_hz,
                sweep_s,
            } => {
                let tau = t - start_s;
                if tau < 0.0 || tau > sweep_s {
                    0.0
                } else {
                    let phase = f0_hz * tau + 0.5 * (f1_hz - f0_hz) * tau * tau / sweep_s;
                    amplitude * (TAU * phase).sin()
                }
            }
            Command::Holds(ref holds) => {
                let i = holds.partition_point(|(from, _)| *from <= t);
                if i == 0 { 0.0 } else { holds[i - 1].1 }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signals_take_their_defined_values() {
        assert_eq!(Command::step(0.1).value(0.0), 0.1);
        let doublet = Command::Doublet {
            amplitude: 1.0,
            start_s: 1.0,
            width_s: 0.5,
        };
        let d: Vec<f64> = [0.9, 1.0, 1.4, 1.5, 1.9, 2.0]
            .map(|t| doublet.value(t))
            .to_vec();
        assert_eq!(d, vec![0.0, 1.0, 1.0, -1.0, -1.0, 0.0]);
        let square = Command::Square {
            amplitude: 2.0,
            start_s: 0.0,
            period_s: 4.0,
        };
        assert_eq!([1.0, 3.0, 5.0].map(|t| square.value(t)), [2.0, -2.0, 2.0]);
        let holds = Command::Holds(vec![(1.0, 0.2), (3.0, -0.1)]);
        assert_eq!(
            [0.5, 1.0, 2.9, 3.0, 99.0].map(|t| holds.value(t)),
            [0.0, 0.2, 0.2, -0.1, -0.1]
        );
        let chirp = Command::Chirp {
            amplitude: 1.0,
            start_s: 0.0,
            f0_hz: 0.1,
            f1_hz: 1.0,
            sweep_s: 10.0,
        };
        assert_eq!(chirp.value(10.5), 0.0);
        assert!((chirp.value(1.0) - (TAU * (0.1 + 0.045)).sin()).abs() < 1e-12);
    }
}
