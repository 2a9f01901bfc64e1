//! The paper's six configurations (Table 1) as named presets, with its parameters: Γ(0) = 3000 I,
//! ν = 0.2, η = 0.4, β ∈ {0, 0.5}, R = 1000 I.

use super::{Controller, Gain, Law, Mrac, NoAdaptation, Ocm};

/// Preset names with the Table 1 row each one is.
pub const PRESETS: [(&str, &str); 6] = [
    ("none", "No Adaptation"),
    ("mrac", "MRAC"),
    ("ocm", "OCM, No Covariance Update"),
    ("ocm-cov", "OCM, Covariance Update, beta = 0"),
    ("ocm-cov-beta0.5", "OCM, Covariance Update, beta = 0.5"),
    ("ocm-norm", "OCM, Normalization, R = 1000"),
];

const GAMMA: f64 = 3000.0;
const NU: f64 = 0.2;
const ETA: f64 = 0.4;
const R: f64 = 1000.0;

/// The preset of that name, or `None` for an unknown name.
pub fn preset(name: &str) -> Option<Controller> {
    let ocm = Law::new(&Ocm, &[NU]);
    let (law, gain) = match name {
        "none" => (Law::new(&NoAdaptation, &[]), Gain::fixed(GAMMA)),
        "mrac" => (Law::new(&Mrac, &[]), Gain::fixed(GAMMA)),
        "ocm" => (ocm, Gain::fixed(GAMMA)),
        "ocm-cov" => (ocm, Gain::covariance(GAMMA, 0.0, ETA)),
        "ocm-cov-beta0.5" => (ocm, Gain::covariance(GAMMA, 0.5, ETA)),
        "ocm-norm" => (ocm, Gain::normalized(GAMMA, R)),
        _ => return None,
    };
    Some(Controller { law, gain })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Model;

    #[test]
    fn every_preset_exists_and_is_valid() {
        let model = Model::gtm_pitch(1.0);
        for (name, _) in PRESETS {
            let c = preset(name).unwrap();
            assert_eq!(c.validate(&model).unwrap(), Vec::<String>::new(), "{name}");
        }
        assert!(preset("ocm-cov-beta0.7").is_none());
    }

    #[test]
    fn theorem_condition_is_warned_about() {
        let model = Model::gtm_pitch(1.0);
        let c = Controller {
            law: Law::new(&Ocm, &[0.1]),
            gain: Gain::covariance(GAMMA, 0.0, 0.4),
        };
        let warnings = c.validate(&model).unwrap();
        assert_eq!(warnings.len(), 1);
        assert!(warnings[0].contains("Theorem 1"), "{}", warnings[0]);
    }
}
