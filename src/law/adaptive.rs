//! The adaptive law as a unit: a small trait ([`AdaptiveLaw`]) that each law implements once,
//! in its own file, and that the closed loop flies on SIMD lanes ([`crate::sim::kernel`]): one
//! run, a campaign and a margin search alike.
//!
//! Every law updates Θ by Θ̇ = -Γn (Φ gᵀ + c Θ): the law gives the error signal g (one a
//! control input) and the leakage c from what it sees at a state ([`Tracking`]), and a bound
//! on how stiff it makes the loop. Its parameters are a list ([`Param`]) from which the CLI's
//! flags and the campaign files' keys are made.

use std::ops::{Add, Div, Mul, Neg, Sub};

use super::LawError;
use crate::metrics::{RunMetrics, Width};
use crate::sim::{Flight, Observer, SimConfig};

/// The most parameters a law may have.
pub const MAX_PARAMS: usize = 4;

/// The numbers a law and a gain adjustment compute with: a block's lanes in the kernel, `f64`
/// in unit tests. Only operations that round the same on every width (IEEE operations, and
/// the fused multiply-add, rounded once: an FMA instruction, or `f64::mul_add`), so that every
/// width gets the same bits.
pub trait Real:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Send
    + Sync
    + 'static
{
    /// A condition on each number: `bool` for `f64`, a mask for lanes.
    type Cond: Cond;
    fn splat(v: f64) -> Self;
    fn abs(self) -> Self;
    fn sqrt(self) -> Self;
    /// self · a + b, rounded once.
    fn mul_add(self, a: Self, b: Self) -> Self;
    /// `f64::max`: the number where the other is NaN.
    fn max(self, other: Self) -> Self;
    fn min(self, other: Self) -> Self;
    fn gt(self, other: Self) -> Self::Cond;
    fn le(self, other: Self) -> Self::Cond;
    /// `a` where `c` holds, `b` elsewhere.
    fn select(c: Self::Cond, a: Self, b: Self) -> Self;
}

/// A condition on each number of a [`Real`].
pub trait Cond: Copy + Send + Sync + 'static {
    fn and(self, other: Self) -> Self;
    fn or(self, other: Self) -> Self;
    fn not(self) -> Self;
    /// Whether it holds anywhere.
    fn any(self) -> bool;
}

impl Cond for bool {
    #[inline(always)]
    fn and(self, other: Self) -> Self {
        self && other
    }
    #[inline(always)]
    fn or(self, other: Self) -> Self {
        self || other
    }
    #[inline(always)]
    fn not(self) -> Self {
        !self
    }
    #[inline(always)]
    fn any(self) -> bool {
        self
    }
}

impl Real for f64 {
    type Cond = bool;
    #[inline(always)]
    fn splat(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        f64::mul_add(self, a, b)
    }
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        f64::max(self, other)
    }
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        f64::min(self, other)
    }
    #[inline(always)]
    fn gt(self, other: Self) -> bool {
        self > other
    }
    #[inline(always)]
    fn le(self, other: Self) -> bool {
        self <= other
    }
    #[inline(always)]
    fn select(c: bool, a: Self, b: Self) -> Self {
        if c { a } else { b }
    }
}

/// What a law sees at a state, for e = xm - x of the measured state and input k of p.
pub trait Tracking<T: Real> {
    /// (Bᵀ P e)_k, MRAC's error signal.
    fn s(&self, k: usize) -> T;
    /// ‖Bᵀ P e‖ over every input.
    fn s_norm(&self) -> T;
    /// (Wᵀ Θᵀ Φ)_k with W = Bᵀ P Am⁻¹ B: the direction of OCM's modification (eq. 9).
    fn w_theta_phi(&self, k: usize) -> T;
}

/// The size of the gain the law uses, for its stiffness bound.
#[derive(Clone, Copy, Debug)]
pub struct GainSize<T> {
    /// ‖Γn‖_F, Γn the (possibly normalized) gain.
    pub norm: T,
    /// Φᵀ Γn Φ.
    pub phi_gamma_phi: T,
    /// The spectral radius of W = Bᵀ P Am⁻¹ B.
    pub w: f64,
}

/// What values a parameter may take.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rule {
    /// A finite number ≥ 0.
    NonNegative,
    /// A finite number > 0.
    Positive,
}

impl Rule {
    pub fn check(self, name: &'static str, value: f64) -> Result<(), LawError> {
        let (ok, rule) = match self {
            Rule::NonNegative => (value >= 0.0, "a finite number >= 0"),
            Rule::Positive => (value > 0.0, "a finite number > 0"),
        };
        if ok && value.is_finite() {
            Ok(())
        } else {
            Err(LawError::Rule { name, rule, value })
        }
    }
}

/// A law's parameter: its flag (`--name`) and campaign key (`name = ...`).
#[derive(Clone, Copy, Debug)]
pub struct Param {
    pub name: &'static str,
    /// One line for `--help`, starting with a capital.
    pub help: &'static str,
    /// The value taken when a controller switches to the law without giving one; `None`
    /// makes the parameter required.
    pub default: Option<f64>,
    pub rule: Rule,
}

/// An adaptive law, written once. `p` holds the law's parameter values in the order of
/// [`AdaptiveLaw::PARAMS`], as `f64` or as lanes.
///
/// ```
/// use adaptmc::law::{AdaptiveLaw, Param, Real, Rule, Tracking};
///
/// /// σ-modification written again: Θ̇ = -Γ (Φ eᵀ P B + σ Θ).
/// struct Leaky;
///
/// impl AdaptiveLaw for Leaky {
///     const NAME: &'static str = "leaky";
///     const ABOUT: &'static str = "σ-modification";
///     const PARAMS: &'static [Param] = &[Param {
///         name: "sigma",
///         help: "Leakage σ",
///         default: None,
///         rule: Rule::NonNegative,
///     }];
///     const LEAKS: bool = true;
///     fn leakage<T: Real>(p: &[T], _at: &impl Tracking<T>) -> T {
///         p[0]
///     }
/// }
/// ```
pub trait AdaptiveLaw: Send + Sync + 'static {
    /// The name the CLI and campaign files use.
    const NAME: &'static str;
    /// One line: what the law is and where the paper has it.
    const ABOUT: &'static str;
    const PARAMS: &'static [Param] = &[];
    /// False for a law under which Θ never moves (the nominal controller).
    const ADAPTS: bool = true;
    /// False when the leakage c is always 0 (the Γ Θ product is skipped).
    const LEAKS: bool = false;

    /// The error signal g_k of input k; MRAC's Bᵀ P e by default.
    #[inline(always)]
    fn signal<T: Real>(p: &[T], at: &impl Tracking<T>, k: usize) -> T {
        let _ = p;
        at.s(k)
    }

    /// The leakage c; 0 by default.
    #[inline(always)]
    fn leakage<T: Real>(p: &[T], at: &impl Tracking<T>) -> T {
        let _ = (p, at);
        T::splat(0.0)
    }

    /// A bound on the rate (1/s) at which the law's own terms pull Θ: the largest |λ| of
    /// ∂Θ̇/∂Θ beyond MRAC's, for the integrator's stiffness estimate. 0 by default.
    #[inline(always)]
    fn stiffness<T: Real>(p: &[T], at: &impl Tracking<T>, gain: &GainSize<T>) -> T {
        if Self::LEAKS {
            Self::leakage(p, at) * gain.norm
        } else {
            T::splat(0.0)
        }
    }
}

/// An [`AdaptiveLaw`] with its types erased, so that a controller can hold any law; every
/// `AdaptiveLaw` is one.
pub trait LawDef: Send + Sync + 'static {
    fn name(&self) -> &'static str;
    fn about(&self) -> &'static str;
    fn params(&self) -> &'static [Param];
    fn adapts(&self) -> bool;
    /// Flies a block of compatible flights of this law in the batched kernel (see
    /// [`crate::metrics::measure_block`]).
    fn measure_block(
        &self,
        width: Width,
        flights: &[&Flight],
        config: &SimConfig,
        observers: Vec<&mut dyn Observer>,
    ) -> Vec<RunMetrics>;
}

impl<L: AdaptiveLaw> LawDef for L {
    fn name(&self) -> &'static str {
        L::NAME
    }
    fn about(&self) -> &'static str {
        L::ABOUT
    }
    fn params(&self) -> &'static [Param] {
        L::PARAMS
    }
    fn adapts(&self) -> bool {
        L::ADAPTS
    }
    fn measure_block(
        &self,
        width: Width,
        flights: &[&Flight],
        config: &SimConfig,
        observers: Vec<&mut dyn Observer>,
    ) -> Vec<RunMetrics> {
        crate::metrics::measure_block::<L>(width, flights, config, observers)
    }
}

/// A law with its parameter values: what a controller flies.
#[derive(Clone, Copy)]
pub struct Law {
    def: &'static dyn LawDef,
    values: [f64; MAX_PARAMS],
}

impl Law {
    /// `def` with `values` in the order of its parameters (checked by
    /// [`super::Controller::validate`]).
    ///
    /// # Panics
    /// If `values` is not one a parameter.
    pub fn new(def: &'static dyn LawDef, values: &[f64]) -> Law {
        assert_eq!(
            values.len(),
            def.params().len(),
            "{} takes {} parameters",
            def.name(),
            def.params().len()
        );
        let mut v = [0.0; MAX_PARAMS];
        v[..values.len()].copy_from_slice(values);
        Law { def, values: v }
    }

    pub fn def(&self) -> &'static dyn LawDef {
        self.def
    }

    pub fn name(&self) -> &'static str {
        self.def.name()
    }

    /// The parameter values, in the order of the law's parameters.
    pub fn values(&self) -> &[f64] {
        &self.values[..self.def.params().len()]
    }

    /// The value of the parameter `name`, if the law has it.
    pub fn param(&self, name: &str) -> Option<f64> {
        let i = self.def.params().iter().position(|p| p.name == name)?;
        Some(self.values[i])
    }

    /// Whether Θ moves under this law.
    pub fn adapts(&self) -> bool {
        self.def.adapts()
    }

    /// OCM's weighting ν when the law is the optimal control modification.
    pub fn ocm_nu(&self) -> Option<f64> {
        (self.name() == super::Ocm::NAME)
            .then(|| self.param("nu"))
            .flatten()
    }

    pub(super) fn validate(&self) -> Result<(), LawError> {
        for (p, v) in self.def.params().iter().zip(self.values()) {
            p.rule.check(p.name, *v)?;
        }
        Ok(())
    }
}

impl PartialEq for Law {
    fn eq(&self, other: &Law) -> bool {
        self.name() == other.name() && self.values() == other.values()
    }
}

impl std::fmt::Debug for Law {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut s = f.debug_struct(self.name());
        for (p, v) in self.def.params().iter().zip(self.values()) {
            s.field(p.name, v);
        }
        s.finish()
    }
}

impl std::fmt::Display for Law {
    /// `ocm (nu 0.2)`, `mrac`, `none (no adaptation)`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())?;
        if !self.adapts() {
            return f.write_str(" (no adaptation)");
        }
        let params = self.def.params();
        if params.is_empty() {
            return Ok(());
        }
        let list: Vec<String> = params
            .iter()
            .zip(self.values())
            .map(|(p, v)| format!("{} {v}", p.name))
            .collect();
        write!(f, " ({})", list.join(", "))
    }
}
