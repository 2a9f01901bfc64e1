//! Resolution: the campaign file's structs turned into checked settings once, every error
//! naming the file, the line, the key and the fix. Nothing downstream checks again.

use std::ops::Range;

use nalgebra::DMatrix;
use sha2::{Digest, Sha256};
use toml::Spanned;

use super::CampaignError;
use super::dist::Dist;
use super::file::{
    CampaignFile, CommandSection, DispersionSection, FailureSection, GateSpec, Param, PlantSection,
};
use super::sampler::SamplerKind;
use super::scenario::{COMMAND_KINDS, CommandKind};
use crate::law::Controller;
use crate::margin::Search;
use crate::metrics::{Outcome, RunMetrics};
use crate::model::{Basis, Design, Model, Plant, gtm_pitch, gtm_pitch_design};
use crate::sim::{Integrator, SimConfig};
use crate::text::count;

/// A campaign ready to run.
#[derive(Clone, Debug)]
pub struct Campaign {
    pub name: String,
    pub description: Option<String>,
    pub samples: usize,
    pub seed: u64,
    pub sampler: SamplerKind,
    /// Confidence of the summary's failure-rate bounds.
    pub confidence: f64,
    pub nightly: bool,
    pub sim: SimConfig,
    /// The plant with its nominal Θ* and the nominal design.
    pub model: Model,
    pub controllers: Vec<NamedController>,
    pub dispersion: Dispersion,
    pub command: CommandPlan,
    pub failure: FailureCriteria,
    /// The delay-margin search run for every (scenario, controller), when asked for.
    pub delay_margin: Option<Search>,
    /// The campaign's acceptance rules as written, resolved by [`crate::gate`].
    pub gates: Vec<Spanned<GateSpec>>,
    /// Settings that are allowed but outside the paper's theory, to print.
    pub warnings: Vec<String>,
    /// The campaign file's text, its name and SHA-256 (hex).
    pub source: String,
    pub source_name: String,
    pub sha256: String,
}

/// A controller with its name in the result tables.
#[derive(Clone, Debug, PartialEq)]
pub struct NamedController {
    pub name: String,
    pub controller: Controller,
}

/// The dispersed parameters of a scenario; absent ones are not sampled.
#[derive(Clone, Debug, PartialEq)]
pub struct Dispersion {
    pub theta_star_scale: Dist,
    /// Per component of Θ* (m × p, column-major), replacing the plant's nominal Θ*.
    pub theta_star: Option<Vec<Dist>>,
    pub delay_ms: Dist,
    pub step_rad: Dist,
    pub reset_threshold: Option<Dist>,
    pub x0: Option<Vec<Dist>>,
    pub xm0: Option<Vec<Dist>>,
    pub uncertainty_onset_s: Dist,
    pub change_at_s: Option<Dist>,
    pub change_scale: Dist,
    pub position_limit_rad: Option<Dist>,
    pub rate_limit_rad_s: Option<Dist>,
    pub noise_std: Option<Vec<Dist>>,
}

/// The command family and its (possibly dispersed) shape parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct CommandPlan {
    pub kind: CommandKind,
    pub start_s: Dist,
    /// The kind's own parameters, by name, in a fixed order.
    pub shape: Vec<(&'static str, Dist)>,
}

/// What makes a run a failure.
#[derive(Clone, Debug, PartialEq)]
pub struct FailureCriteria {
    /// Runs that are not stable (growing oscillation, undecided, diverged, non-finite,
    /// integrator limit) fail.
    pub require_bounded: bool,
    /// A limit cycle fails when its amplitude in the tracked state exceeds this (rad).
    pub limit_cycle_max_amplitude_rad: f64,
    /// Upper limits on metrics, by metric name.
    pub limits: Vec<(&'static str, f64)>,
}

impl FailureCriteria {
    /// The first criterion the run breaks: its outcome when it is not stable or a limit cycle
    /// above the amplitude limit, or the name of the metric over its limit; `None` when the
    /// run passes.
    pub fn evaluate(&self, m: &RunMetrics) -> Option<String> {
        if self.require_bounded && !m.outcome.is_stable() {
            return Some(m.outcome.as_str().to_string());
        }
        if m.outcome == Outcome::LimitCycle
            && (m.limit_cycle_amplitude_rad.is_nan()
                || m.limit_cycle_amplitude_rad > self.limit_cycle_max_amplitude_rad)
        {
            return Some(m.outcome.as_str().to_string());
        }
        self.limits
            .iter()
            .find(|(name, limit)| m.get(name).is_none_or(|v| v.is_nan() || v > *limit))
            .map(|(name, _)| name.to_string())
    }
}

/// Defaults of a campaign that leaves them out.
const DURATION_S: f64 = 40.0;
const DT_S: f64 = 0.001;
const CONFIDENCE: f64 = 0.95;
const STEP_RAD: f64 = 0.1;
/// Largest limit cycle that passes (rad): MIL-F-8785C 3.2.2.1.3 calls residual pitch
/// oscillations above 3 mils excessive for Levels 1 and 2.
pub const LIMIT_CYCLE_MAX_AMPLITUDE_RAD: f64 = 0.003;

/// Context for errors: the file name and its text.
struct Ctx<'a> {
    file: &'a str,
    text: &'a str,
}

impl Ctx<'_> {
    fn err(&self, span: Option<Range<usize>>, message: impl Into<String>) -> CampaignError {
        CampaignError::new(self.file, self.text, span, message.into())
    }
}

impl Campaign {
    /// Parses and resolves a campaign from its TOML text; `file` names it in errors.
    pub fn from_toml(file: &str, text: &str) -> Result<Campaign, CampaignError> {
        let ctx = Ctx { file, text };
        let raw: CampaignFile = toml::from_str(text).map_err(|e| {
            let message = e.message().trim().to_string();
            ctx.err(e.span(), message)
        })?;
        resolve(&ctx, raw)
    }

    /// Number of runs: every controller flies every scenario.
    pub fn runs(&self) -> usize {
        self.samples * self.controllers.len()
    }
}

fn resolve(ctx: &Ctx<'_>, raw: CampaignFile) -> Result<Campaign, CampaignError> {
    let c = &raw.campaign;
    let name = c.name.get_ref().trim().to_string();
    if let Some(problem) = crate::text::path_name_problem(&name) {
        return Err(ctx.err(
            Some(c.name.span()),
            format!(
                "campaign.name {name:?} {problem}; it names the run's directory: use 1 to {} letters, digits, '-', '_' or '.', not first a '.'",
                crate::text::NAME_MAX
            ),
        ));
    }
    let samples = *c.samples.get_ref();
    if !(1..=super::MAX_SAMPLES as i64).contains(&samples) {
        return Err(ctx.err(
            Some(c.samples.span()),
            format!(
                "campaign.samples must be between 1 and {}, got {samples}",
                super::MAX_SAMPLES
            ),
        ));
    }
    let seed = u64::try_from(*c.seed.get_ref())
        .map_err(|_| ctx.err(Some(c.seed.span()), "campaign.seed must be >= 0"))?;
    let confidence = c.confidence.as_ref().map_or(CONFIDENCE, |v| *v.get_ref());
    if !(confidence > 0.0 && confidence < 1.0) {
        return Err(ctx.err(
            c.confidence.as_ref().map(Spanned::span),
            format!("campaign.confidence must be in (0, 1), like 0.95; got {confidence}"),
        ));
    }
    let sim = resolve_sim(ctx, &raw.sim)?;
    let model = resolve_plant(ctx, raw.plant.as_ref())?;
    let (controllers, warnings) = resolve_controllers(ctx, &raw, &model)?;
    let dispersion = resolve_dispersion(ctx, &raw, &model)?;
    let command = resolve_command(ctx, raw.command.as_ref(), sim.duration_s)?;
    let failure = resolve_failure(ctx, raw.failure.as_ref())?;
    let delay_margin = resolve_delay_margin(ctx, &raw)?;
    if dispersion.reset_threshold.is_some()
        && !controllers
            .iter()
            .any(|c| c.controller.gain.reset.is_some())
    {
        return Err(ctx.err(
            raw.dispersion.reset_threshold.as_ref().map(Spanned::span),
            "dispersion.reset_threshold is dispersed, but no controller has a gain reset; give \
             a controller `gain = { kind = \"covariance\", reset_threshold = 0.02 }` or drop it",
        ));
    }
    Ok(Campaign {
        name,
        description: c.description.clone(),
        samples: samples as usize,
        seed,
        sampler: c.sampler.unwrap_or(SamplerKind::Random),
        confidence,
        nightly: c.nightly,
        sim,
        model,
        controllers,
        dispersion,
        command,
        failure,
        delay_margin,
        gates: raw.gate.clone(),
        warnings,
        source: ctx.text.to_string(),
        source_name: ctx.file.to_string(),
        sha256: hex(&Sha256::digest(ctx.text.as_bytes())),
    })
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn resolve_sim(ctx: &Ctx<'_>, s: &super::file::SimSection) -> Result<SimConfig, CampaignError> {
    let get = |v: &Option<Spanned<f64>>, default: f64| v.as_ref().map_or(default, |v| *v.get_ref());
    let integrator = match &s.integrator {
        None => Integrator::Rk4,
        Some(name) => name
            .get_ref()
            .parse()
            .map_err(|e: String| ctx.err(Some(name.span()), format!("sim.integrator: {e}")))?,
    };
    let config = SimConfig {
        duration_s: get(&s.duration_s, DURATION_S),
        dt_s: get(&s.dt_s, DT_S),
        integrator,
        divergence_norm: get(&s.divergence_norm, SimConfig::DIVERGENCE_NORM),
        max_substeps: SimConfig::MAX_SUBSTEPS,
        extend_until_decided_s: Some(s.extend_until_decided_s.as_ref().map_or(
            SimConfig::EXTENSION_FACTOR * get(&s.duration_s, DURATION_S),
            |v| *v.get_ref(),
        )),
    };
    let config = match &s.max_substeps {
        None => config,
        Some(v) => SimConfig {
            max_substeps: u32::try_from(*v.get_ref())
                .ok()
                .filter(|n| *n >= 1)
                .ok_or_else(|| {
                    ctx.err(
                        Some(v.span()),
                        format!(
                            "sim.max_substeps must be a whole number from 1 (never split a step) \
                             to 4294967295, got {}",
                            v.get_ref()
                        ),
                    )
                })?,
            ..config
        },
    };
    config.validate().map_err(|e| {
        let span = [
            &s.extend_until_decided_s,
            &s.duration_s,
            &s.dt_s,
            &s.divergence_norm,
        ]
        .into_iter()
        .flatten()
        .map(Spanned::span)
        .next();
        ctx.err(span, format!("[sim]: {e}"))
    })?;
    Ok(config)
}

fn matrix(rows: &[Vec<f64>], what: &str) -> Result<DMatrix<f64>, String> {
    let ncols = rows.first().map_or(0, Vec::len);
    if rows.is_empty() || ncols == 0 || rows.iter().any(|r| r.len() != ncols) {
        return Err(format!(
            "plant.{what} must be a non-empty list of rows of equal length, like [[1.0, 0.0], [0.0, 1.0]]"
        ));
    }
    Ok(DMatrix::from_row_iterator(
        rows.len(),
        ncols,
        rows.iter().flatten().copied(),
    ))
}

fn resolve_plant(
    ctx: &Ctx<'_>,
    plant: Option<&Spanned<PlantSection>>,
) -> Result<Model, CampaignError> {
    let Some(spanned) = plant else {
        return Ok(Model::gtm_pitch(1.0));
    };
    let span = Some(spanned.span());
    let p = spanned.get_ref();
    let err = |m: String| ctx.err(span.clone(), m);
    let explicit = [&p.a, &p.b, &p.theta_star, &p.kx, &p.kr, &p.q]
        .iter()
        .any(|m| m.is_some())
        || p.basis.is_some()
        || p.state_names.is_some()
        || p.tracked.is_some()
        || p.rate.is_some();
    match p.preset.as_deref() {
        Some(crate::model::GTM_PITCH) => {
            if explicit {
                return Err(err(
                    "plant: the gtm-pitch preset takes only zeta and omega_n; for your own \
                     plant drop `preset` and give a, b, theta_star, kx and kr"
                        .into(),
                ));
            }
            let plant = gtm_pitch(1.0);
            let design = gtm_pitch_design(
                &plant,
                p.zeta.unwrap_or(crate::model::ZETA),
                p.omega_n.unwrap_or(crate::model::OMEGA_N),
            )
            .map_err(|e| err(format!("plant: {e}")))?;
            Ok(Model { plant, design })
        }
        Some(other) => Err(err(format!(
            "plant.preset '{other}' is unknown: use \"gtm-pitch\", or drop it and give the matrices"
        ))),
        None => {
            if p.zeta.is_some() || p.omega_n.is_some() {
                return Err(err(
                    "plant: zeta and omega_n design the gtm-pitch preset; an explicit plant \
                     gives kx and kr"
                        .into(),
                ));
            }
            let need = |m: &Option<Vec<Vec<f64>>>, name: &str| match m {
                Some(rows) => matrix(rows, name),
                None => Err(format!(
                    "plant.{name} is missing: an explicit plant needs a, b, theta_star, kx and kr"
                )),
            };
            let a = need(&p.a, "a").map_err(&err)?;
            let b = need(&p.b, "b").map_err(&err)?;
            let theta_star = need(&p.theta_star, "theta_star").map_err(&err)?;
            let kx = need(&p.kx, "kx").map_err(&err)?;
            let kr = need(&p.kr, "kr").map_err(&err)?;
            let n = a.nrows();
            let q = match &p.q {
                Some(q) => matrix(q, "q").map_err(&err)?,
                None => DMatrix::identity(n, n),
            };
            let mut plant = Plant::new(a, b, theta_star, p.basis.unwrap_or(Basis::State))
                .map_err(|e| err(format!("plant: {e}")))?;
            if let Some(names) = &p.state_names {
                if names.len() != n {
                    return Err(err(format!(
                        "plant.state_names needs {}, one a state; got {}",
                        count(n, "name"),
                        names.len()
                    )));
                }
                plant.state_names = names.clone();
            }
            for (key, value) in [("tracked", p.tracked), ("rate", p.rate)] {
                if value.is_some_and(|i| i >= n) {
                    return Err(err(format!(
                        "plant.{key} is a state index, 0 to {}; got {}",
                        n - 1,
                        value.unwrap_or(0)
                    )));
                }
            }
            plant.tracked = p.tracked.unwrap_or(plant.tracked);
            plant.rate = p.rate.unwrap_or(plant.rate);
            let design = Design::new(&plant, kx, kr, q).map_err(|e| err(format!("plant: {e}")))?;
            Ok(Model { plant, design })
        }
    }
}

fn resolve_controllers(
    ctx: &Ctx<'_>,
    raw: &CampaignFile,
    model: &Model,
) -> Result<(Vec<NamedController>, Vec<String>), CampaignError> {
    if raw.controller.is_empty() {
        return Err(ctx.err(
            None,
            "the campaign has no controller: add a [[controller]] table, like \
             [[controller]] name = \"ocm-cov\" preset = \"ocm-cov\"",
        ));
    }
    let mut controllers: Vec<NamedController> = Vec::new();
    let mut warnings = Vec::new();
    for spanned in &raw.controller {
        let spec = spanned.get_ref();
        let span = Some(spanned.span());
        let controller = spec
            .resolve()
            .map_err(|e| ctx.err(span.clone(), format!("[[controller]]: {e}")))?;
        let name = spec
            .name
            .clone()
            .or_else(|| spec.preset.clone())
            .or_else(|| spec.law.clone())
            .unwrap_or_default();
        if let Some(problem) = crate::text::path_name_problem(&name) {
            return Err(ctx.err(
                span,
                format!(
                    "[[controller]] name {name:?} {problem}; it names files and rows of the results: use 1 to {} letters, digits, '-', '_' or '.', not first a '.'",
                    crate::text::NAME_MAX
                ),
            ));
        }
        if controllers.iter().any(|c| c.name == name) {
            return Err(ctx.err(
                span,
                format!(
                    "[[controller]]: two controllers are named '{name}'; give each a unique name"
                ),
            ));
        }
        let notes = controller
            .validate(model)
            .map_err(|e| ctx.err(span.clone(), format!("[[controller]] {name}: {e}")))?;
        warnings.extend(notes.into_iter().map(|w| format!("controller {name}: {w}")));
        controllers.push(NamedController { name, controller });
    }
    Ok((controllers, warnings))
}

/// What values a dispersed parameter may take.
#[derive(Clone, Copy)]
enum Support {
    Any,
    NonNegative,
    Positive,
}

fn check(ctx: &Ctx<'_>, key: &str, param: &Param, range: Support) -> Result<Dist, CampaignError> {
    let dist = param.get_ref().clone();
    let span = Some(param.span());
    dist.validate()
        .map_err(|e| ctx.err(span.clone(), format!("{key}: {e}")))?;
    let (low, _) = dist.support();
    let bad = match range {
        Support::Any => None,
        Support::NonNegative if low < 0.0 => Some(">= 0"),
        Support::Positive if low <= 0.0 => Some("> 0"),
        _ => None,
    };
    if let Some(rule) = bad {
        return Err(ctx.err(
            span,
            format!(
                "{key} must be {rule}, but this distribution reaches {low}; bound it (for \
                 example dist = \"truncated-normal\" with low, or a uniform low)"
            ),
        ));
    }
    Ok(dist)
}

fn check_opt(
    ctx: &Ctx<'_>,
    key: &str,
    param: &Option<Param>,
    range: Support,
) -> Result<Option<Dist>, CampaignError> {
    param
        .as_ref()
        .map(|p| check(ctx, key, p, range))
        .transpose()
}

fn check_vec(
    ctx: &Ctx<'_>,
    key: &str,
    params: &Option<Vec<Param>>,
    len: usize,
    range: Support,
    what: &str,
) -> Result<Option<Vec<Dist>>, CampaignError> {
    let Some(params) = params else {
        return Ok(None);
    };
    if params.len() != len {
        return Err(ctx.err(
            params.first().map(Spanned::span),
            format!(
                "{key} needs {} ({what}), got {}",
                count(len, "entry"),
                params.len()
            ),
        ));
    }
    params
        .iter()
        .enumerate()
        .map(|(i, p)| check(ctx, &format!("{key}[{i}]"), p, range))
        .collect::<Result<Vec<_>, _>>()
        .map(Some)
}

fn fixed(value: f64) -> Dist {
    Dist::Fixed { value }
}

fn resolve_dispersion(
    ctx: &Ctx<'_>,
    raw: &CampaignFile,
    model: &Model,
) -> Result<Dispersion, CampaignError> {
    let d: &DispersionSection = &raw.dispersion;
    let plant = &model.plant;
    let (n, m, p) = (plant.n(), plant.m(), plant.p());
    let or = |v: Option<Dist>, default: f64| v.unwrap_or_else(|| fixed(default));
    let noise = raw.noise.as_ref().map(|s| &s.get_ref().std).cloned();
    Ok(Dispersion {
        theta_star_scale: or(
            check_opt(
                ctx,
                "dispersion.theta_star_scale",
                &d.theta_star_scale,
                Support::Any,
            )?,
            1.0,
        ),
        theta_star: check_vec(
            ctx,
            "dispersion.theta_star",
            &d.theta_star,
            m * p,
            Support::Any,
            "one a component of theta*, column by column",
        )?,
        delay_ms: or(
            check_opt(
                ctx,
                "dispersion.delay_ms",
                &d.delay_ms,
                Support::NonNegative,
            )?,
            0.0,
        ),
        step_rad: or(
            check_opt(ctx, "dispersion.step_rad", &d.step_rad, Support::Any)?,
            STEP_RAD,
        ),
        reset_threshold: check_opt(
            ctx,
            "dispersion.reset_threshold",
            &d.reset_threshold,
            Support::Positive,
        )?,
        x0: check_vec(ctx, "dispersion.x0", &d.x0, n, Support::Any, "one a state")?,
        xm0: check_vec(
            ctx,
            "dispersion.xm0",
            &d.xm0,
            n,
            Support::Any,
            "one a state",
        )?,
        uncertainty_onset_s: or(
            check_opt(
                ctx,
                "dispersion.uncertainty_onset_s",
                &d.uncertainty_onset_s,
                Support::NonNegative,
            )?,
            0.0,
        ),
        change_at_s: check_opt(
            ctx,
            "dispersion.change_at_s",
            &d.change_at_s,
            Support::NonNegative,
        )?,
        change_scale: match (&d.change_scale, &d.change_at_s) {
            (Some(p), None) => {
                return Err(ctx.err(
                    Some(p.span()),
                    "dispersion.change_scale needs change_at_s, the time of the change",
                ));
            }
            _ => or(
                check_opt(
                    ctx,
                    "dispersion.change_scale",
                    &d.change_scale,
                    Support::Any,
                )?,
                1.0,
            ),
        },
        position_limit_rad: check_opt(
            ctx,
            "actuator.position_limit_rad",
            &raw.actuator.position_limit_rad,
            Support::Positive,
        )?,
        rate_limit_rad_s: check_opt(
            ctx,
            "actuator.rate_limit_rad_s",
            &raw.actuator.rate_limit_rad_s,
            Support::Positive,
        )?,
        noise_std: check_vec(
            ctx,
            "noise.std",
            &noise,
            n,
            Support::NonNegative,
            "one a state",
        )?,
    })
}

fn resolve_command(
    ctx: &Ctx<'_>,
    section: Option<&Spanned<CommandSection>>,
    duration_s: f64,
) -> Result<CommandPlan, CampaignError> {
    let default = CommandSection::default();
    let (c, span) = match section {
        Some(s) => (s.get_ref(), Some(s.span())),
        None => (&default, None),
    };
    let kind_name = c.kind.as_deref().unwrap_or("step");
    let kind = CommandKind::from_name(kind_name).ok_or_else(|| {
        ctx.err(
            span.clone(),
            format!(
                "command.kind '{kind_name}' is unknown: use one of {}",
                COMMAND_KINDS.join(", ")
            ),
        )
    })?;
    let all: [(&'static str, &Option<Param>, Support); 9] = [
        ("width_s", &c.width_s, Support::Positive),
        ("period_s", &c.period_s, Support::Positive),
        ("frequency_hz", &c.frequency_hz, Support::NonNegative),
        ("f0_hz", &c.f0_hz, Support::NonNegative),
        ("f1_hz", &c.f1_hz, Support::NonNegative),
        ("sweep_s", &c.sweep_s, Support::Positive),
        ("hold_min_s", &c.hold_min_s, Support::Positive),
        ("hold_max_s", &c.hold_max_s, Support::Positive),
        ("start_s", &c.start_s, Support::NonNegative),
    ];
    let own = kind.parameters(duration_s);
    let mut shape = Vec::new();
    for (name, param, range) in all {
        let value = check_opt(ctx, &format!("command.{name}"), param, range)?;
        if name == "start_s" {
            continue;
        }
        match own.iter().find(|(n, _)| *n == name) {
            Some((_, default)) => shape.push((name, value.unwrap_or_else(|| fixed(*default)))),
            None if param.is_some() => {
                let expected: Vec<&str> = own.iter().map(|(n, _)| *n).collect();
                return Err(ctx.err(
                    param.as_ref().map(Spanned::span),
                    format!(
                        "command.{name} does not apply to kind = \"{kind_name}\"; it takes start_s{}{}",
                        if expected.is_empty() { "" } else { ", " },
                        expected.join(", ")
                    ),
                ));
            }
            None => {}
        }
    }
    Ok(CommandPlan {
        kind,
        start_s: check_opt(ctx, "command.start_s", &c.start_s, Support::NonNegative)?
            .unwrap_or_else(|| fixed(0.0)),
        shape,
    })
}

fn resolve_failure(
    ctx: &Ctx<'_>,
    section: Option<&Spanned<FailureSection>>,
) -> Result<FailureCriteria, CampaignError> {
    let Some(s) = section else {
        return Ok(FailureCriteria {
            require_bounded: true,
            limit_cycle_max_amplitude_rad: LIMIT_CYCLE_MAX_AMPLITUDE_RAD,
            limits: Vec::new(),
        });
    };
    let f = s.get_ref();
    let candidates = [
        ("max_abs_e", f.max_abs_e),
        ("max_abs_theta_error_rad", f.max_abs_theta_error_rad),
        ("max_abs_q", f.max_abs_q),
        ("max_abs_u", f.max_abs_u),
        ("l2_e", f.l2_e),
        ("ise_theta", f.ise_theta),
    ];
    let mut limits = Vec::new();
    for (name, value) in candidates {
        if let Some(v) = value {
            if !(v.is_finite() && v > 0.0) {
                return Err(ctx.err(
                    Some(s.span()),
                    format!(
                        "failure.{name} is the largest acceptable value, a number > 0; got {v}"
                    ),
                ));
            }
            limits.push((name, v));
        }
    }
    let limit_cycle_max_amplitude_rad = f
        .limit_cycle_max_amplitude_rad
        .unwrap_or(LIMIT_CYCLE_MAX_AMPLITUDE_RAD);
    if limit_cycle_max_amplitude_rad.is_nan() || limit_cycle_max_amplitude_rad <= 0.0 {
        return Err(ctx.err(
            Some(s.span()),
            format!(
                "failure.limit_cycle_max_amplitude_rad is the largest acceptable limit cycle, a \
                 number > 0 (inf lets every limit cycle pass); got {limit_cycle_max_amplitude_rad}"
            ),
        ));
    }
    Ok(FailureCriteria {
        require_bounded: f.require_bounded.unwrap_or(true),
        limit_cycle_max_amplitude_rad,
        limits,
    })
}

fn resolve_delay_margin(
    ctx: &Ctx<'_>,
    raw: &CampaignFile,
) -> Result<Option<Search>, CampaignError> {
    let Some(spanned) = &raw.metrics.delay_margin else {
        return Ok(None);
    };
    let d = spanned.get_ref();
    let grid_ms = d.grid_ms.unwrap_or(10.0_f64.min(d.max_ms));
    let search = Search {
        max_s: d.max_ms / 1e3,
        grid_s: grid_ms / 1e3,
        resolution_s: d.resolution_ms / 1e3,
    };
    search.validate().map_err(|e| {
        ctx.err(
            Some(spanned.span()),
            format!("metrics.delay_margin: {e} (max_ms, grid_ms and resolution_ms are in ms)"),
        )
    })?;
    Ok(Some(search))
}
