//! Theorem 1's ultimate bound ρ (eq. 13, derived in eqs. 24 to 36), reported only for runs the
//! theorem covers.
//!
//! The theorem is proved for OCM with the covariance update and no forgetting factor, on the
//! undelayed plant with the uncertainty exactly Θ*ᵀ Φ(x): no input delay, no sensor noise, no
//! actuator limits, no gain reset, and η < ν λmin(Bᵀ Am⁻ᵀ Q Am⁻¹ B). Then ε0 = 0, δ = 0 and
//! ρ = κ sqrt(λmax(Γ⁻¹) / λmin(P)) with κ of eq. 29. Γ varies, so the bound takes the largest
//! λmax(Γ⁻¹) = 1 / λmin(Γ) of the run; with β = 0 and no reset Γ̇ = -η Γ Φ Φᵀ Γ ≼ 0, so
//! λmin(Γ) only falls and its smallest value is the final one.

use nalgebra::DMatrix;

use crate::law::Covariance;
use crate::sim::Flight;

/// What the bound needs, or why the theorem does not cover a flight.
#[derive(Clone, Debug)]
pub enum Theorem {
    Applies {
        lambda_min_p: f64,
        /// κ of eq. 29, with Θ*0 the largest ‖Θ*‖ the run flies.
        kappa: f64,
    },
    /// The first of the theorem's conditions the flight breaks.
    DoesNotApply(&'static str),
}

impl Theorem {
    pub fn new(flight: &Flight) -> Self {
        match Self::inputs(flight) {
            Ok(theorem) => theorem,
            Err(why) => Theorem::DoesNotApply(why),
        }
    }

    fn inputs(flight: &Flight) -> Result<Self, &'static str> {
        let gain = &flight.controller.gain;
        let Some(nu) = flight.controller.law.ocm_nu() else {
            return Err("not the ocm law");
        };
        let Some(Covariance { eta, beta, .. }) = gain.covariance_update() else {
            return Err("not a covariance gain");
        };
        let d = &flight.model.design;
        let margin = nu * d.lambda_min_c() - eta;
        let checks = [
            (gain.normalization_r.is_some(), "gain normalization"),
            (beta != 0.0, "beta > 0"),
            (margin.is_nan() || margin <= 0.0, "eta >= nu lambda_min"),
            (flight.delay_s > 0.0, "input delay"),
            (flight.noise.is_some(), "sensor noise"),
            (
                flight.actuator.position_limit.is_some() || flight.actuator.rate_limit.is_some(),
                "actuator limits",
            ),
            (gain.reset.is_some(), "gain reset"),
        ];
        if let Some((_, why)) = checks.iter().find(|(broken, _)| *broken) {
            return Err(why);
        }
        let theta_star_0 = std::iter::once(&flight.model.plant.theta_star)
            .chain(flight.uncertainty_changes.iter().map(|c| &c.theta_star))
            .map(DMatrix::norm)
            .fold(0.0, f64::max);
        Ok(Theorem::Applies {
            lambda_min_p: d.p.clone().symmetric_eigenvalues().min(),
            kappa: 2.0 * nu * d.bt_p_aminv_b.norm() * theta_star_0 / margin,
        })
    }

    /// ρ with the run's final Γ (m × m, column-major), or why there is none.
    pub fn rho(&self, gamma: &[f64]) -> Result<f64, &'static str> {
        let (lambda_min_p, kappa) = match *self {
            Theorem::DoesNotApply(why) => return Err(why),
            Theorem::Applies {
                lambda_min_p,
                kappa,
            } => (lambda_min_p, kappa),
        };
        let m = (gamma.len() as f64).sqrt().round() as usize;
        let lambda_min_gamma = DMatrix::from_column_slice(m, m, gamma)
            .symmetric_eigenvalues()
            .min();
        Ok(if lambda_min_gamma > 0.0 {
            kappa / (lambda_min_p * lambda_min_gamma).sqrt()
        } else {
            f64::INFINITY
        })
    }
}
