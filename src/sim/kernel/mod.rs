//! The batched kernel: blocks of closed loops flown in lockstep, one SIMD lane a run, with the
//! same steps, twin and decisions as the readable scalar simulator ([`super::closed_loop`]),
//! which stays as the oracle the kernel is tested against.
//!
//! The kernel flies single-input loops of the paper's size (3 states, with the state basis or
//! the state and a bias); other sizes fly in the scalar simulator.

mod block;
mod lanes;
mod watch;

pub(crate) use block::fly;
pub(crate) use lanes::{Lanes, Mask, Sym};
pub(crate) use watch::{Block, Watch, send_samples};

use super::Flight;

/// The instruction set the kernel runs on, picked at run time, and its block width.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// AVX-512 (F, DQ and VL, which its kernel is compiled for) with FMA: blocks of 8 lanes.
    Avx512,
    /// AVX2 with FMA: blocks of 4 lanes.
    Avx2,
    /// Whatever the target has (on x86-64 without FMA, fused multiply-adds run in software):
    /// blocks of 2 lanes.
    Portable,
}

impl Isa {
    /// The widest instruction set this machine has.
    pub fn widest() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512dq")
                && std::arch::is_x86_feature_detected!("avx512vl")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Isa::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Isa::Avx2;
            }
        }
        Isa::Portable
    }

    /// The instruction set the kernel flies on unless told otherwise: the widest. Built as one
    /// codegen unit (Cargo.toml), AVX-512's blocks of 8 lanes do 20 % more run-steps a second
    /// than AVX2's 4 on two threads (README: Speed); every width flies the same runs bit for bit.
    pub fn preferred() -> Isa {
        Isa::widest()
    }

    /// Lanes of a block.
    pub fn width(self) -> usize {
        match self {
            Isa::Avx512 => 8,
            Isa::Avx2 => 4,
            Isa::Portable => 2,
        }
    }

    /// Every instruction set, widest first.
    pub const ALL: [Isa; 3] = [Isa::Avx512, Isa::Avx2, Isa::Portable];

    /// The instruction set of that name, if this machine has it.
    pub fn available(name: &str) -> Result<Isa, String> {
        let widest = Isa::widest();
        let names = || Isa::ALL.map(Isa::name).join(", ");
        let isa = Isa::ALL
            .into_iter()
            .find(|i| i.name() == name)
            .ok_or_else(|| {
                format!(
                    "unknown instruction set {name:?}; choose one of {}",
                    names()
                )
            })?;
        if isa.width() > widest.width() {
            return Err(format!(
                "this machine has no {name}; the widest it has is {}",
                widest.name()
            ));
        }
        Ok(isa)
    }

    pub fn name(self) -> &'static str {
        match self {
            Isa::Avx512 => "avx512",
            Isa::Avx2 => "avx2",
            Isa::Portable => "portable",
        }
    }
}

/// Whether the kernel flies loops of this size.
pub fn supported(flight: &Flight) -> bool {
    let plant = &flight.model.plant;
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

/// Work for a block of the paper's size: flies it (with [`fly`]) for a block width W, M
/// basis functions and G = M (M + 1) / 2 entries of Γ's triangle ([`Sym`]), in code compiled
/// for the instruction set [`run`] picked.
pub(crate) trait Job {
    type Output;
    /// Must be `#[inline(always)]`, so that its body is compiled for the instruction set.
    fn fly<const W: usize, const M: usize, const G: usize>(self) -> Self::Output;
}

/// Runs `job` compiled for `isa` (which must be this machine's or narrower), with M = 4
/// basis functions (the state and a bias) when `bias`, else 3. Each width and size is a
/// function of its own: one function holding two kernels optimizes each worse (it ran the
/// 3-basis kernel at 0.7x the speed of the kernel alone).
pub(crate) fn run<J: Job>(isa: Isa, bias: bool, job: J) -> J::Output {
    match (isa, bias) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Isa::widest` found these features on this machine.
        (Isa::Avx512, true) => unsafe { run_avx512::<J, 4, 10>(job) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        (Isa::Avx512, false) => unsafe { run_avx512::<J, 3, 6>(job) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        (Isa::Avx2, true) => unsafe { run_avx2::<J, 4, 10>(job) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        (Isa::Avx2, false) => unsafe { run_avx2::<J, 3, 6>(job) },
        (_, true) => run_portable::<J, 4, 10>(job),
        (_, false) => run_portable::<J, 3, 6>(job),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2,fma")]
#[inline(never)]
unsafe fn run_avx512<J: Job, const M: usize, const G: usize>(job: J) -> J::Output {
    job.fly::<8, M, G>()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline(never)]
unsafe fn run_avx2<J: Job, const M: usize, const G: usize>(job: J) -> J::Output {
    job.fly::<4, M, G>()
}

#[inline(never)]
fn run_portable<J: Job, const M: usize, const G: usize>(job: J) -> J::Output {
    job.fly::<2, M, G>()
}
