//! The closed loop, written once: blocks of loops flown in lockstep, one SIMD lane a run. A
//! single run is the same code on a block of one lane ([`run_one_lane`]), so that one run, a
//! campaign and a margin search fly the same numbers on every width.
//!
//! Every plant flies here. The paper's aircraft (3 states, 1 input, with the state basis or
//! the state and a bias) has sizes known when compiled ([`Fixed`]): arrays, loops the compiler
//! unrolls. Any other plant has its sizes read at run time: the loops over states, basis
//! functions and inputs are loops, the lanes stay SIMD (lanes are runs, so the vector width
//! does not depend on the plant). Its buffers are arrays with room for 12 states and 4 inputs
//! ([`Bounded`]), or vectors for a larger plant ([`Dynamic`]). [`path`] says which a flight
//! takes.

mod block;
mod delays;
mod lanes;
mod rhs;
mod shape;
mod step;
mod twin;
mod watch;

pub(crate) use block::fly;
pub(crate) use lanes::{Lanes, Mask};
pub(crate) use shape::{Buffer, Shape};
pub use twin::{TWIN_BAND, TWIN_DISTANCE};
pub(crate) use watch::{Block, Watch, send_samples};

use shape::{Bounded, Dynamic, Fixed};

use super::Flight;
use crate::model::Plant;

/// Sub-steps are taken when dt |λ| of the stiffest mode exceeds this fraction of the
/// integrator's stability limit on the negative real axis.
pub const STIFFNESS_SAFETY: f64 = 0.9;

/// The environment variable that narrows the instruction set every command flies on
/// (`avx512`, `avx2` or `portable`); it can never widen it past what the machine has.
pub const ISA_VARIABLE: &str = "ADAPTMC_ISA";

/// An instruction set the kernel runs on, and its block width. A value can only be made by
/// detecting the machine's ([`Isa::widest`], [`Isa::available`], [`Isa::all`]) or as the
/// portable one, which every machine has: code compiled for AVX-512 or AVX2 is never entered
/// on a machine without them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Isa(Kind);

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    /// AVX-512 (F, DQ and VL, which its kernel is compiled for) with FMA: blocks of 8 lanes.
    Avx512,
    /// AVX2 with FMA: blocks of 4 lanes.
    Avx2,
    /// Whatever the target has (on x86-64 without FMA, fused multiply-adds run in software):
    /// blocks of 2 lanes.
    Portable,
}

/// An instruction set asked for that this machine does not have, or does not know.
#[derive(Debug, thiserror::Error)]
pub enum IsaError {
    #[error("unknown instruction set {0:?}; choose one of avx512, avx2, portable")]
    Unknown(String),
    #[error(
        "this machine has no {asked}: it has {have} (the processor's instruction sets, \
         narrowed by ADAPTMC_ISA where set)"
    )]
    Missing { asked: &'static str, have: String },
}

impl Isa {
    const KINDS: [Kind; 3] = [Kind::Avx512, Kind::Avx2, Kind::Portable];

    /// The instruction set every machine has.
    pub fn portable() -> Isa {
        Isa(Kind::Portable)
    }

    /// The widest instruction set this machine has, found by detection, and narrowed by
    /// [`ISA_VARIABLE`] where that names a narrower one this machine has.
    pub fn widest() -> Isa {
        let detected = Isa::detected();
        match Isa::from_env() {
            Ok(Some(isa)) => isa,
            _ => detected,
        }
    }

    /// The widest instruction set the processor has.
    fn detected() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512dq")
                && std::arch::is_x86_feature_detected!("avx512vl")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Isa(Kind::Avx512);
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Isa(Kind::Avx2);
            }
        }
        Isa::portable()
    }

    /// Every instruction set this machine has, widest first.
    pub fn all() -> Vec<Isa> {
        let widest = Isa::widest();
        Isa::KINDS
            .into_iter()
            .map(Isa)
            .filter(|i| i.width() <= widest.width())
            .collect()
    }

    /// The instruction set of that name, if this machine has it (and [`ISA_VARIABLE`] does
    /// not narrow it away).
    pub fn available(name: &str) -> Result<Isa, IsaError> {
        Isa::within(name, Isa::widest())
    }

    /// The instruction set of that name if it is no wider than `widest`.
    fn within(name: &str, widest: Isa) -> Result<Isa, IsaError> {
        let kind = Isa::KINDS
            .into_iter()
            .find(|k| Isa(*k).name() == name)
            .ok_or_else(|| IsaError::Unknown(name.to_string()))?;
        if Isa(kind).width() > widest.width() {
            let have: Vec<&str> = Isa::KINDS
                .into_iter()
                .map(Isa)
                .filter(|i| i.width() <= widest.width())
                .map(Isa::name)
                .collect();
            return Err(IsaError::Missing {
                asked: Isa(kind).name(),
                have: have.join(", "),
            });
        }
        Ok(Isa(kind))
    }

    /// The instruction set [`ISA_VARIABLE`] names, if it is set: an error when the
    /// processor lacks it or the name is unknown. `main` checks it before any command.
    pub fn from_env() -> Result<Option<Isa>, IsaError> {
        match std::env::var(ISA_VARIABLE) {
            Ok(name) if !name.is_empty() => Isa::within(&name, Isa::detected()).map(Some),
            _ => Ok(None),
        }
    }

    /// The instruction set the kernel flies on unless told otherwise: the widest. Every
    /// width flies the same runs bit for bit.
    pub fn preferred() -> Isa {
        Isa::widest()
    }

    /// Lanes of a block.
    pub fn width(self) -> usize {
        match self.0 {
            Kind::Avx512 => 8,
            Kind::Avx2 => 4,
            Kind::Portable => 2,
        }
    }

    pub fn name(self) -> &'static str {
        match self.0 {
            Kind::Avx512 => "avx512",
            Kind::Avx2 => "avx2",
            Kind::Portable => "portable",
        }
    }
}

/// Which code the loops of `plant` fly in, on `isa`, and why: one line for `validate`.
pub fn path(plant: &Plant, isa: Isa) -> String {
    let (n, m, p) = (plant.n(), plant.m(), plant.p());
    let lanes = format!("{} lanes of {}", isa.width(), isa.name());
    if fixed(plant) {
        format!(
            "the kernel's fixed-size path ({lanes}): the paper's size, {n} states, {m} basis \
             functions, {p} input, compiled for it"
        )
    } else {
        let room = if Bounded::fits(plant) {
            String::new()
        } else {
            format!(
                "; more than the {} states and {} inputs its arrays have room for, so kept in \
                 vectors",
                shape::BOUNDED_STATES,
                shape::BOUNDED_INPUTS
            )
        };
        format!(
            "the kernel's general path ({lanes}): {n} states, {m} basis functions, {p} \
             input{}, sizes read at run time (the fixed-size path is compiled for 3 states and \
             1 input only){room}",
            if p == 1 { "" } else { "s" }
        )
    }
}

/// Whether a plant's sizes have a path compiled for them: the paper's 3 states and 1 input,
/// with the state basis or the state and a bias.
fn fixed(plant: &Plant) -> bool {
    plant.p() == 1 && plant.n() == 3 && (plant.m() == 3 || plant.m() == 4)
}

/// Whether two flights can share a block: the same plant (but for Θ*) and design, and the
/// same kinds of law and gain adjustment; their parameters, delays, commands, noise and
/// actuators may differ.
pub fn compatible(a: &Flight, b: &Flight) -> bool {
    let (pa, pb) = (&a.model.plant, &b.model.plant);
    let kind = |f: &Flight| {
        let g = &f.controller.gain;
        (
            f.controller.law.name(),
            g.covariance_update().map(|c| c.normalized_r.is_some()),
            g.normalization_r.is_some(),
            g.projection_r0.is_some(),
            g.reset.is_some(),
        )
    };
    pa.a == pb.a
        && pa.b == pb.b
        && pa.basis == pb.basis
        && pa.tracked == pb.tracked
        && pa.rate == pb.rate
        && a.model.design == b.model.design
        && kind(a) == kind(b)
}

/// Work for a block: flies it (with [`fly`]) for a block width W and the block's sizes `S`,
/// in code compiled for the instruction set [`run`] picked.
pub(crate) trait Job {
    type Output;
    /// Must be `#[inline(always)]`, so that its body is compiled for the instruction set.
    fn fly<const W: usize, S: Shape<W>>(self, shape: S) -> Self::Output;
}

/// The paper's sizes: 3 states, the state basis (M = 3, Γ's triangle 6) or with a bias
/// (M = 4, triangle 10), and the state's length 2 N + M + M (M + 1) / 2.
type Paper = Fixed<3, 3, 15>;
type PaperBias = Fixed<3, 4, 20>;

/// Runs `job` for a block of flights like `flight`, compiled for `isa`. Each width and size
/// is a function of its own: one function holding two kernels optimizes each worse (it ran
/// the 3-basis kernel at 0.7x the speed of the kernel alone).
pub(crate) fn run<J: Job>(isa: Isa, flight: &Flight, job: J) -> J::Output {
    let bias = flight.model.plant.m() == 4;
    let dynamic = Dynamic::of(flight);
    let bounded = Bounded::of(flight);
    match (isa.0, fixed(&flight.model.plant), bias, bounded) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: an `Isa` of AVX-512 is only made where detection found these features.
        (Kind::Avx512, true, true, _) => unsafe { run_avx512::<J, PaperBias>(job, Fixed) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        (Kind::Avx512, true, false, _) => unsafe { run_avx512::<J, Paper>(job, Fixed) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        (Kind::Avx512, false, _, Some(b)) => unsafe { run_avx512::<J, Bounded>(job, b) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        (Kind::Avx512, false, _, None) => unsafe { run_avx512::<J, Dynamic>(job, dynamic) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: an `Isa` of AVX2 is only made where detection found AVX2 and FMA.
        (Kind::Avx2, true, true, _) => unsafe { run_avx2::<J, PaperBias>(job, Fixed) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        (Kind::Avx2, true, false, _) => unsafe { run_avx2::<J, Paper>(job, Fixed) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        (Kind::Avx2, false, _, Some(b)) => unsafe { run_avx2::<J, Bounded>(job, b) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        (Kind::Avx2, false, _, None) => unsafe { run_avx2::<J, Dynamic>(job, dynamic) },
        // The portable width flies every size on the general path: a check that the fixed
        // and the general path fly the same numbers, and fewer kernels to compile.
        _ => run_portable(job, dynamic),
    }
}

/// Runs `job` on a block of one lane: the closed loop of one run, as plain as it gets.
pub(crate) fn run_one_lane<J: Job>(flight: &Flight, job: J) -> J::Output {
    job.fly::<1, Dynamic>(Dynamic::of(flight))
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2,fma")]
#[inline(never)]
unsafe fn run_avx512<J: Job, S: Shape<8>>(job: J, shape: S) -> J::Output {
    job.fly::<8, S>(shape)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline(never)]
unsafe fn run_avx2<J: Job, S: Shape<4>>(job: J, shape: S) -> J::Output {
    job.fly::<4, S>(shape)
}

#[inline(never)]
fn run_portable<J: Job>(job: J, shape: Dynamic) -> J::Output {
    job.fly::<2, Dynamic>(shape)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_instruction_set_here_is_available_by_name_and_no_other() {
        let widest = Isa::widest();
        for isa in Isa::all() {
            assert_eq!(Isa::available(isa.name()).unwrap(), isa);
            assert!(isa.width() <= widest.width());
        }
        for name in ["avx512", "avx2", "portable"] {
            let here = Isa::all().iter().any(|i| i.name() == name);
            match Isa::available(name) {
                Ok(_) => assert!(here, "{name}"),
                Err(e) => {
                    assert!(!here, "{name}");
                    assert!(e.to_string().contains("this machine has no"), "{e}");
                }
            }
        }
        let err = Isa::available("neon").unwrap_err().to_string();
        assert!(err.contains("unknown instruction set \"neon\""), "{err}");
    }
}
