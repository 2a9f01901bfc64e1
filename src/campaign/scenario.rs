//! Scenarios: the values one sample of a campaign takes, and the closed loops they fly.
//!
//! A scenario's numbers come from the sampler's point for (seed, index) alone, one coordinate a
//! parameter in a fixed order, so that any thread count or split of the work gives the same
//! scenarios; every controller flies the same scenario (common random numbers).

use nalgebra::DMatrix;
use rand::{Rng, RngExt};

use super::Campaign;
use super::dist::Dist;
use super::sampler::{Sampler, stream};
use crate::sim::{Actuator, Command, Flight, SensorNoise, UncertaintyChange};

/// Names of the command kinds in campaign files.
pub const COMMAND_KINDS: [&str; 6] = ["step", "doublet", "square", "sine", "chirp", "pilot"];

/// Random streams of a scenario besides its sampled point.
const STREAM_PILOT: u64 = 1;
const STREAM_NOISE: u64 = 2;

/// The family of the pitch-attitude command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CommandKind {
    Step,
    Doublet,
    Square,
    Sine,
    Chirp,
    /// Random piecewise-constant holds, like a pilot's stick inputs.
    Pilot,
}

impl CommandKind {
    pub fn from_name(name: &str) -> Option<Self> {
        Some(match name {
            "step" => CommandKind::Step,
            "doublet" => CommandKind::Doublet,
            "square" => CommandKind::Square,
            "sine" => CommandKind::Sine,
            "chirp" => CommandKind::Chirp,
            "pilot" => CommandKind::Pilot,
            _ => return None,
        })
    }

    pub fn name(self) -> &'static str {
        COMMAND_KINDS[self as usize]
    }

    /// The kind's shape parameters besides start_s, with their defaults.
    pub fn parameters(self, duration_s: f64) -> Vec<(&'static str, f64)> {
        match self {
            CommandKind::Step => vec![],
            CommandKind::Doublet => vec![("width_s", 1.0)],
            CommandKind::Square => vec![("period_s", 4.0)],
            CommandKind::Sine => vec![("frequency_hz", 0.2)],
            CommandKind::Chirp => vec![("f0_hz", 0.05), ("f1_hz", 1.0), ("sweep_s", duration_s)],
            CommandKind::Pilot => vec![("hold_min_s", 1.0), ("hold_max_s", 4.0)],
        }
    }
}

/// One scenario's values.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    pub index: usize,
    pub theta_star_scale: f64,
    /// The Θ* flown (m × p, column-major): the scale times the dispersed or nominal Θ*.
    pub theta_star: Vec<f64>,
    pub delay_ms: f64,
    /// Command amplitude (rad).
    pub step_rad: f64,
    /// The dispersed reset threshold, for controllers with a gain reset.
    pub reset_threshold: Option<f64>,
    pub x0: Vec<f64>,
    pub xm0: Vec<f64>,
    pub uncertainty_onset_s: f64,
    pub change_at_s: Option<f64>,
    pub change_scale: Option<f64>,
    pub position_limit_rad: Option<f64>,
    pub rate_limit_rad_s: Option<f64>,
    pub noise_std: Option<Vec<f64>>,
    pub command_start_s: f64,
    /// The command's shape parameters, by name.
    pub command_shape: Vec<(&'static str, f64)>,
    pub command: Command,
    /// Seed of the scenario's sensor noise.
    pub noise_seed: u64,
}

impl Scenario {
    /// A hash of everything the scenario was flown with (its index too): 16 hex digits of
    /// the SHA-256 of its debug form, in which every float prints exactly (shortest
    /// round-trip). Equal fingerprints mean the same flight conditions; a change to the
    /// scenario's fields in a later adaptmc changes every fingerprint, which only unpairs
    /// runs from before it.
    pub fn fingerprint(&self) -> String {
        use sha2::{Digest, Sha256};
        let digest = Sha256::digest(format!("{self:?}").as_bytes());
        digest[..8].iter().map(|b| format!("{b:02x}")).collect()
    }

    /// The value of a command shape parameter, if the command kind has it.
    pub fn shape(&self, name: &str) -> Option<f64> {
        self.command_shape
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, v)| *v)
    }
}

impl Campaign {
    /// Number of sampled coordinates of a scenario.
    pub fn dimensions(&self) -> usize {
        let mut count = 0;
        self.walk(&mut |_| {
            count += 1;
            0.0
        });
        count
    }

    /// The sampler of this campaign.
    pub fn sampler(&self) -> Result<Sampler, super::sampler::SamplerError> {
        Sampler::new(self.sampler, self.seed, self.samples, self.dimensions())
    }

    /// Scenario `index`, drawn from `sampler` (which must be [`Campaign::sampler`]).
    pub fn scenario(&self, sampler: &Sampler, index: usize) -> Scenario {
        let mut u = vec![0.0; self.dimensions()];
        sampler.point(index, &mut u);
        let mut coords = u.into_iter();
        let values = self.walk(&mut |dist| dist.sample(coords.next().expect("one a dimension")));
        self.build(index, values)
    }

    /// Visits every sampled parameter in the fixed order, returning the values `draw` gives.
    fn walk(&self, draw: &mut dyn FnMut(&Dist) -> f64) -> Vec<f64> {
        let d = &self.dispersion;
        let mut values = Vec::new();
        let mut one = |dist: &Dist, values: &mut Vec<f64>| values.push(draw(dist));
        for dist in [
            &d.theta_star_scale,
            &d.delay_ms,
            &d.step_rad,
            &d.uncertainty_onset_s,
        ] {
            one(dist, &mut values);
        }
        let optional = [
            &d.reset_threshold,
            &d.change_at_s,
            &d.position_limit_rad,
            &d.rate_limit_rad_s,
        ];
        for dist in optional.into_iter().flatten() {
            one(dist, &mut values);
        }
        if d.change_at_s.is_some() {
            one(&d.change_scale, &mut values);
        }
        one(&self.command.start_s, &mut values);
        for (_, dist) in &self.command.shape {
            one(dist, &mut values);
        }
        for dists in [&d.theta_star, &d.x0, &d.xm0, &d.noise_std]
            .into_iter()
            .flatten()
        {
            for dist in dists {
                one(dist, &mut values);
            }
        }
        values
    }

    /// Assigns the values of [`Campaign::walk`] to a scenario.
    fn build(&self, index: usize, values: Vec<f64>) -> Scenario {
        let d = &self.dispersion;
        let plant = &self.model.plant;
        let (n, mp) = (plant.n(), plant.m() * plant.p());
        let mut v = values.into_iter();
        let mut next = || v.next().expect("walk and build agree");
        let theta_star_scale = next();
        let delay_ms = next();
        let step_rad = next();
        let uncertainty_onset_s = next();
        let mut maybe = |dist: &Option<Dist>| dist.as_ref().map(|_| next());
        let reset_threshold = maybe(&d.reset_threshold);
        let change_at_s = maybe(&d.change_at_s);
        let position_limit_rad = maybe(&d.position_limit_rad);
        let rate_limit_rad_s = maybe(&d.rate_limit_rad_s);
        let change_scale = change_at_s.map(|_| next());
        let command_start_s = next();
        let command_shape: Vec<(&'static str, f64)> = self
            .command
            .shape
            .iter()
            .map(|(name, _)| (*name, next()))
            .collect();
        let mut vector = |dists: &Option<Vec<Dist>>, len: usize| {
            dists
                .as_ref()
                .map(|_| (0..len).map(|_| next()).collect::<Vec<f64>>())
        };
        let base =
            vector(&d.theta_star, mp).unwrap_or_else(|| plant.theta_star.as_slice().to_vec());
        let x0 = vector(&d.x0, n).unwrap_or_else(|| vec![0.0; n]);
        let xm0 = vector(&d.xm0, n).unwrap_or_else(|| vec![0.0; n]);
        let noise_std = vector(&d.noise_std, n);
        let mut scenario = Scenario {
            index,
            theta_star_scale,
            theta_star: base.iter().map(|v| v * theta_star_scale).collect(),
            delay_ms,
            step_rad,
            reset_threshold,
            x0,
            xm0,
            uncertainty_onset_s,
            change_at_s,
            change_scale,
            position_limit_rad,
            rate_limit_rad_s,
            noise_std,
            command_start_s,
            command_shape,
            command: Command::step(0.0),
            noise_seed: stream(self.seed, index as u64, STREAM_NOISE).next_u64(),
        };
        scenario.command = self.signal(&scenario);
        scenario
    }

    fn signal(&self, s: &Scenario) -> Command {
        let (amplitude, start_s) = (s.step_rad, s.command_start_s);
        let shape = |name| s.shape(name).expect("the kind's parameters are resolved");
        match self.command.kind {
            CommandKind::Step => Command::Step { amplitude, start_s },
            CommandKind::Doublet => Command::Doublet {
                amplitude,
                start_s,
                width_s: shape("width_s"),
            },
            CommandKind::Square => Command::Square {
                amplitude,
                start_s,
                period_s: shape("period_s"),
            },
            CommandKind::Sine => Command::Sine {
                amplitude,
                start_s,
                frequency_hz: shape("frequency_hz"),
            },
            CommandKind::Chirp => Command::Chirp {
                amplitude,
                start_s,
                f0_hz: shape("f0_hz"),
                f1_hz: shape("f1_hz"),
                sweep_s: shape("sweep_s"),
            },
            CommandKind::Pilot => {
                let (lo, hi) = (shape("hold_min_s"), shape("hold_max_s"));
                let hi = hi.max(lo);
                let mut rng = stream(self.seed, s.index as u64, STREAM_PILOT);
                let mut holds = Vec::new();
                let mut t = start_s;
                // To the longest a run may fly, so that an extended run keeps its pilot busy.
                let until = self
                    .sim
                    .extend_until_decided_s
                    .unwrap_or(self.sim.duration_s);
                while t < until {
                    let value = amplitude * (2.0 * rng.random::<f64>() - 1.0);
                    holds.push((t, value));
                    t += lo + (hi - lo) * rng.random::<f64>();
                }
                Command::Holds(holds)
            }
        }
    }

    /// The reset threshold controller `c` uses in scenario `s`, if it resets its gain.
    pub fn reset_threshold(&self, s: &Scenario, c: usize) -> Option<f64> {
        let reset = self.controllers[c].controller.gain.reset?;
        Some(s.reset_threshold.unwrap_or(reset.threshold))
    }

    /// The closed loop controller `c` flies in scenario `s`.
    pub fn flight(&self, s: &Scenario, c: usize) -> Flight {
        let mut model = self.model.clone();
        let plant = &mut model.plant;
        let (m, p) = (plant.m(), plant.p());
        plant.theta_star = DMatrix::from_column_slice(m, p, &s.theta_star);
        let mut controller = self.controllers[c].controller;
        if let (Some(reset), Some(threshold)) =
            (controller.gain.reset.as_mut(), self.reset_threshold(s, c))
        {
            reset.threshold = threshold;
        }
        let uncertainty_changes = match (s.change_at_s, s.change_scale) {
            (Some(at_s), Some(scale)) => vec![UncertaintyChange {
                at_s,
                theta_star: &plant.theta_star * scale,
            }],
            _ => Vec::new(),
        };
        let mut flight = Flight::new(model, controller, s.delay_ms / 1e3, s.command.clone());
        flight.x0 = s.x0.clone();
        flight.xm0 = s.xm0.clone();
        flight.uncertainty_onset_s = s.uncertainty_onset_s;
        flight.uncertainty_changes = uncertainty_changes;
        flight.actuator = Actuator {
            position_limit: s.position_limit_rad,
            rate_limit: s.rate_limit_rad_s,
        };
        flight.noise = s.noise_std.as_ref().map(|std| SensorNoise {
            std: std.clone(),
            seed: s.noise_seed,
        });
        flight
    }
}
