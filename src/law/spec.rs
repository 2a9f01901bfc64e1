//! A controller as the user writes it, in a campaign file or as CLI flags: a preset, a law, or a
//! preset with some parameters changed. [`ControllerSpec::resolve`] turns it into a checked
//! [`Controller`].

use std::collections::BTreeMap;

use serde::Deserialize;

use super::{
    Controller, Covariance, Gain, GainUpdate, Law, LawError, NoAdaptation, Reset, law_named,
    law_names, law_params, preset,
};

/// The paper's values, used when a spec switches to a law or gain without giving them (a
/// law's own defaults are in its parameter list).
const DEFAULT_GAMMA: f64 = 3000.0;
const DEFAULT_ETA: f64 = 0.4;
const DEFAULT_R: f64 = 1000.0;

/// A controller's law and parameters; every field is optional on top of `preset`.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
pub struct ControllerSpec {
    /// The controller's name in result tables (campaign files); defaults to the preset's.
    pub name: Option<String>,
    /// One of the preset names (`none, mrac, ocm, ocm-cov, ocm-cov-beta0.5, ocm-norm`).
    pub preset: Option<String>,
    /// One of [`super::LAWS`]: `none`, `mrac`, `sigma-mod`, `e-mod` or `ocm`.
    pub law: Option<String>,
    /// Γ(0) = gamma I.
    pub gamma: Option<f64>,
    pub gain: Option<GainSpec>,
    /// The law's parameters by name (`nu = 0.2`), and any other key, which
    /// [`ControllerSpec::resolve`] refuses.
    #[serde(flatten)]
    pub params: BTreeMap<String, ParamValue>,
}

/// A law parameter's value as written: a number, or something else (an error).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum ParamValue {
    Number(f64),
    #[serde(deserialize_with = "ignore")]
    Other,
}

fn ignore<'de, D: serde::Deserializer<'de>>(d: D) -> Result<(), D::Error> {
    serde::de::IgnoredAny::deserialize(d).map(|_| ())
}

impl From<f64> for ParamValue {
    fn from(v: f64) -> Self {
        ParamValue::Number(v)
    }
}

/// The adaptive gain's adjustment.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainSpec {
    /// `fixed`, `covariance` (eq. 12) or `normalization` (eqs. 41, 42).
    pub kind: Option<String>,
    pub eta: Option<f64>,
    pub beta: Option<f64>,
    /// R = norm_r I: of the normalization, or of the normalized covariance update (eq. 39).
    pub norm_r: Option<f64>,
    /// Projection bound R0 on ‖Γ‖ (eq. 38).
    pub projection_r0: Option<f64>,
    /// Reset Γ ← Γc when ‖e‖ rises above this (eq. 40).
    pub reset_threshold: Option<f64>,
    /// Γc = gamma_c I for the reset; Γ(0) when absent.
    pub gamma_c: Option<f64>,
}

/// Names of the gain kinds.
pub const GAIN_KINDS: [&str; 3] = ["fixed", "covariance", "normalization"];

impl ControllerSpec {
    /// The controller this spec describes. Parameters that do not apply to its law or gain
    /// are errors, so a typo never goes unnoticed.
    pub fn resolve(&self) -> Result<Controller, LawError> {
        let base = match (&self.preset, &self.law) {
            (Some(name), _) => preset(name).ok_or_else(|| {
                LawError::Invalid(format!(
                    "unknown preset '{name}': use one of {}",
                    super::PRESETS.map(|(n, _)| n).join(", ")
                ))
            })?,
            (None, Some(_)) => Controller {
                law: Law::new(&NoAdaptation, &[]),
                gain: Gain::fixed(DEFAULT_GAMMA),
            },
            (None, None) => {
                return Err(LawError::Invalid(
                    "a controller needs a preset or a law (for example preset = \"ocm-cov\")"
                        .into(),
                ));
            }
        };
        let law = self.resolve_law(base.law)?;
        let mut gain = base.gain;
        if let Some(gamma) = self.gamma {
            gain.gamma0 = gamma;
        }
        if let Some(spec) = &self.gain {
            gain = spec.apply(gain)?;
        }
        Ok(Controller { law, gain })
    }

    fn resolve_law(&self, base: Law) -> Result<Law, LawError> {
        let known = law_params();
        for key in self.params.keys() {
            if !known.iter().any(|(p, _)| p.name == key) {
                let params: Vec<&str> = known.iter().map(|(p, _)| p.name).collect();
                return Err(LawError::Invalid(format!(
                    "unknown key '{key}' in a controller: use name, preset, law, gamma, gain or \
                     a law's parameter ({})",
                    params.join(", ")
                )));
            }
        }
        let def = match self.law.as_deref() {
            None => base.def(),
            Some(name) => law_named(name).ok_or_else(|| {
                LawError::Invalid(format!(
                    "unknown law '{name}': use one of {}",
                    law_names().join(", ")
                ))
            })?,
        };
        for (param, laws) in &known {
            if self.params.contains_key(param.name) && !laws.contains(&def.name()) {
                return Err(LawError::Param {
                    name: param.name,
                    message: format!(
                        "applies to the {} law, but this controller's law is {}",
                        laws.join(" or "),
                        def.name()
                    ),
                });
            }
        }
        let same = def.name() == base.name();
        let values = def
            .params()
            .iter()
            .map(|p| match self.params.get(p.name) {
                Some(ParamValue::Number(v)) => Ok(*v),
                Some(ParamValue::Other) => Err(LawError::Param {
                    name: p.name,
                    message: format!(
                        "must be a number, like {} = 0.5 ({} of the {} law)",
                        p.name,
                        p.help.to_lowercase(),
                        def.name(),
                    ),
                }),
                None if same => Ok(base.param(p.name).expect("the same law")),
                None => p.default.ok_or_else(|| needs(def.name(), p.name)),
            })
            .collect::<Result<Vec<f64>, LawError>>()?;
        Ok(Law::new(def, &values))
    }
}

fn needs(law: &str, parameter: &str) -> LawError {
    LawError::Invalid(format!("the {law} law needs a value for {parameter}"))
}

impl GainSpec {
    fn apply(&self, base: Gain) -> Result<Gain, LawError> {
        let mut gain = match self.kind.as_deref() {
            None => base,
            Some(kind) if kind == base.kind() => base,
            Some("fixed") => Gain::fixed(base.gamma0),
            Some("covariance") => Gain::covariance(base.gamma0, 0.0, DEFAULT_ETA),
            Some("normalization") => Gain::normalized(base.gamma0, DEFAULT_R),
            Some(other) => {
                return Err(LawError::Invalid(format!(
                    "unknown gain kind '{other}': use one of {}",
                    GAIN_KINDS.join(", ")
                )));
            }
        };
        let kind = gain.kind();
        let only = |name: &'static str, value: Option<f64>, kinds: &str| {
            if value.is_some() && !kinds.split(' ').any(|k| k == kind) {
                Err(LawError::Param {
                    name,
                    message: format!(
                        "applies to the {} gain, but this controller's gain is {kind}",
                        kinds.replace(' ', " or ")
                    ),
                })
            } else {
                Ok(())
            }
        };
        only("eta", self.eta, "covariance")?;
        only("beta", self.beta, "covariance")?;
        only("norm_r", self.norm_r, "covariance normalization")?;
        only("projection_r0", self.projection_r0, "covariance")?;
        only("reset_threshold", self.reset_threshold, "covariance")?;
        only("gamma_c", self.gamma_c, "covariance")?;
        if let Some(Covariance {
            beta,
            eta,
            normalized_r,
        }) = gain.covariance_update()
        {
            gain.update = GainUpdate::Covariance(Covariance {
                beta: self.beta.unwrap_or(beta),
                eta: self.eta.unwrap_or(eta),
                normalized_r: self.norm_r.or(normalized_r),
            });
        } else if self.norm_r.is_some() {
            gain.normalization_r = self.norm_r;
        }
        if self.projection_r0.is_some() {
            gain.projection_r0 = self.projection_r0;
        }
        if self.gamma_c.is_some() && self.reset_threshold.is_none() && gain.reset.is_none() {
            return Err(LawError::Param {
                name: "gamma_c",
                message: "is the reset gain; give reset_threshold too".into(),
            });
        }
        if let Some(threshold) = self.reset_threshold {
            gain.reset = Some(Reset {
                threshold,
                gamma_c: self.gamma_c.or(gain.reset.and_then(|r| r.gamma_c)),
            });
        } else if let (Some(gc), Some(reset)) = (self.gamma_c, gain.reset.as_mut()) {
            reset.gamma_c = Some(gc);
        }
        Ok(gain)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(preset: &str) -> ControllerSpec {
        ControllerSpec {
            preset: Some(preset.into()),
            ..Default::default()
        }
    }

    #[test]
    fn a_preset_resolves_to_itself() {
        assert_eq!(
            spec("ocm-cov").resolve().unwrap(),
            preset("ocm-cov").unwrap()
        );
    }

    #[test]
    fn overrides_change_only_what_they_name() {
        let c = ControllerSpec {
            params: BTreeMap::from([("nu".into(), 0.5.into())]),
            gamma: Some(100.0),
            gain: Some(GainSpec {
                eta: Some(0.1),
                ..Default::default()
            }),
            ..spec("ocm-cov")
        }
        .resolve()
        .unwrap();
        assert_eq!(c.law, Law::new(&super::super::Ocm, &[0.5]));
        assert_eq!(c.gain, Gain::covariance(100.0, 0.0, 0.1));
    }

    #[test]
    fn switching_gain_kind_takes_the_paper_defaults() {
        let c = ControllerSpec {
            gain: Some(GainSpec {
                kind: Some("covariance".into()),
                beta: Some(0.5),
                ..Default::default()
            }),
            ..spec("mrac")
        }
        .resolve()
        .unwrap();
        assert_eq!(c.gain, Gain::covariance(3000.0, 0.5, 0.4));
    }

    #[test]
    fn parameters_of_another_law_are_errors() {
        let err = ControllerSpec {
            params: BTreeMap::from([("nu".into(), 0.2.into())]),
            ..spec("mrac")
        }
        .resolve()
        .unwrap_err();
        assert!(
            err.to_string().contains("nu applies to the ocm law"),
            "{err}"
        );
        let err = ControllerSpec {
            gain: Some(GainSpec {
                eta: Some(0.2),
                ..Default::default()
            }),
            ..spec("ocm")
        }
        .resolve()
        .unwrap_err();
        assert!(
            err.to_string()
                .contains("eta applies to the covariance gain"),
            "{err}"
        );
    }

    #[test]
    fn unknown_names_list_the_choices() {
        let err = spec("ocm-covariance").resolve().unwrap_err().to_string();
        assert!(err.contains("unknown preset 'ocm-covariance'") && err.contains("ocm-norm"));
        let err = ControllerSpec {
            law: Some("lqr".into()),
            ..Default::default()
        }
        .resolve()
        .unwrap_err()
        .to_string();
        assert!(err.contains("unknown law 'lqr'"), "{err}");
    }

    #[test]
    fn law_parameters_are_keys_from_the_laws_lists() {
        let file = "preset = \"mrac\"\nlaw = \"sigma-mod\"\nsigma = 1\n";
        let c = toml::from_str::<ControllerSpec>(file)
            .unwrap()
            .resolve()
            .unwrap();
        assert_eq!(c.law, Law::new(&super::super::SigmaMod, &[1.0]));
        let error = |file: &str| {
            toml::from_str::<ControllerSpec>(file)
                .unwrap()
                .resolve()
                .unwrap_err()
                .to_string()
        };
        let err = error("preset = \"mrac\"\nlaw = \"sigma-mod\"\n");
        assert!(
            err.contains("the sigma-mod law needs a value for sigma"),
            "{err}"
        );
        let err = error("preset = \"ocm\"\nnu = \"high\"\n");
        assert!(err.contains("nu must be a number"), "{err}");
        let err = error("preset = \"ocm\"\ngama = 3\n");
        assert!(
            err.contains("unknown key 'gama'") && err.contains("sigma, mu, nu"),
            "{err}"
        );
    }
}
