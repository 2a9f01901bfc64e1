//! The right-hand side of the closed loop over one step, and how stiff the adaptive law makes
//! it.
//!
//! Over a step the plant input u(t - td), Θ* and the measurement noise are held; the
//! integrator advances x, xm, Θ and Γ together.

use nalgebra::{DMatrix, DMatrixView};

use super::{Command, Flight, System};
use crate::law::gain::{dot, gamma_times, norm2, quadratic};
use crate::law::{Covariance, GainSize, Law, Scalar, normalization};
use crate::model::Basis;

/// Offsets of x, xm, Θ and Γ in the flat state vector.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Layout {
    pub n: usize,
    pub m: usize,
    pub p: usize,
}

impl Layout {
    pub fn theta(&self) -> usize {
        2 * self.n
    }
    pub fn gamma(&self) -> usize {
        2 * self.n + self.m * self.p
    }
    pub fn len(&self) -> usize {
        self.gamma() + self.m * self.m
    }
}

/// Constants of the stiffness estimate, computed once a flight.
#[derive(Clone, Debug)]
struct StiffnessConstants {
    /// Spectral radius of W = Bᵀ P Am⁻¹ B (the OCM term's weighting).
    w: f64,
    /// Largest eigenvalue of Bᵀ P B (the adaptive loop's stiffness).
    bt_p_b: f64,
    /// A bound on the spectral radius of the plant and the reference model.
    plant: f64,
}

/// The closed loop's right-hand side, with its held inputs and scratch space.
#[derive(Clone, Debug)]
pub(crate) struct Dynamics {
    pub dims: Layout,
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    am: DMatrix<f64>,
    bm0: Vec<f64>,
    pb: DMatrix<f64>,
    w: DMatrix<f64>,
    pub basis: Basis,
    law: Law,
    covariance: Option<Covariance<f64>>,
    pub normalization_r: Option<f64>,
    command: Command,
    stiffness: StiffnessConstants,
    /// Held over the step: the delayed control, Θ* (zero before the onset) and the noise.
    pub u_plant: Vec<f64>,
    pub theta_star: DMatrix<f64>,
    pub noise: Option<Vec<f64>>,
    /// The covariance update runs at this fraction of its rate (projection, eq. 38).
    pub gamma_rate: f64,
    /// Φ of the true state (the plant's uncertainty) and of the measured one (the law's).
    phi_true: Vec<f64>,
    pub x_meas: Vec<f64>,
    pub phi: Vec<f64>,
    up: Vec<f64>,
    e: Vec<f64>,
    theta_phi: Vec<f64>,
    w_theta_phi: Vec<f64>,
    s: Vec<f64>,
    g: Vec<f64>,
    gphi: Vec<f64>,
}

/// Γ of state `y`, entry by entry (column-major, and symmetric).
fn gamma_at(dims: Layout, y: &[f64]) -> impl Fn(usize, usize) -> f64 + Copy + '_ {
    let (g0, m) = (dims.gamma(), dims.m);
    move |i, j| y[g0 + i + j * m]
}

/// Largest |λ| of a square matrix.
fn spectral_radius(m: &DMatrix<f64>) -> f64 {
    m.clone()
        .complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

impl Dynamics {
    pub fn new(flight: &Flight) -> Self {
        let plant = &flight.model.plant;
        let design = &flight.model.design;
        let (n, m, p) = (plant.n(), plant.m(), plant.p());
        let gain = &flight.controller.gain;
        let theta_star_norm = std::iter::once(&plant.theta_star)
            .chain(flight.uncertainty_changes.iter().map(|c| &c.theta_star))
            .map(DMatrix::norm)
            .fold(0.0, f64::max);
        let bt_p_b = plant.b.transpose() * &design.pb;
        let stiffness = StiffnessConstants {
            w: spectral_radius(&design.bt_p_aminv_b),
            bt_p_b: spectral_radius(&bt_p_b),
            // ρ(A + B Θ*ᵀ) ≤ ‖A‖ + ‖B‖ ‖Θ*‖ in any norm, the Frobenius one here.
            plant: spectral_radius(&design.am)
                .max(plant.a.norm() + plant.b.norm() * theta_star_norm),
        };
        Dynamics {
            dims: Layout { n, m, p },
            a: plant.a.clone(),
            b: plant.b.clone(),
            am: design.am.clone(),
            bm0: design.bm.column(0).iter().copied().collect(),
            pb: design.pb.clone(),
            w: design.bt_p_aminv_b.clone(),
            basis: plant.basis,
            law: flight.controller.law,
            covariance: gain.covariance_update(),
            normalization_r: gain.normalization_r,
            command: flight.command.clone(),
            stiffness,
            u_plant: vec![0.0; p],
            theta_star: DMatrix::zeros(m, p),
            noise: flight.noise.as_ref().map(|_| vec![0.0; n]),
            gamma_rate: 1.0,
            phi_true: vec![0.0; m],
            x_meas: vec![0.0; n],
            phi: vec![0.0; m],
            up: vec![0.0; p],
            e: vec![0.0; n],
            theta_phi: vec![0.0; p],
            w_theta_phi: vec![0.0; p],
            s: vec![0.0; p],
            g: vec![0.0; p],
            gphi: vec![0.0; m],
        }
    }

    /// What the law sees at state `y` from `self.x_meas` when `measured`, else from x itself
    /// (with `self.phi` its basis): s = Bᵀ P e and Wᵀ Θᵀ Φ, in `self.s` and `self.w_theta_phi`.
    fn track(&mut self, y: &[f64], measured: bool) {
        let Layout { n, m, p } = self.dims;
        let x = if measured { &self.x_meas[..] } else { &y[..n] };
        for (e, (xm, x)) in self.e.iter_mut().zip(y[n..2 * n].iter().zip(x)) {
            *e = xm - x;
        }
        let theta = &y[2 * n..2 * n + m * p];
        for k in 0..p {
            // s = Bᵀ P e and Θᵀ Φ, fused multiply-adds in the kernel's order.
            self.s[k] = dot(n, |i| (self.e[i], self.pb[(i, k)]));
            self.theta_phi[k] = dot(m, |j| (theta[j + k * m], self.phi[j]));
        }
        for k in 0..p {
            self.w_theta_phi[k] = if p == 1 {
                self.w[(0, 0)] * self.theta_phi[0]
            } else {
                (0..p).fold(0.0, |s, l| self.w[(l, k)].mul_add(self.theta_phi[l], s))
            };
        }
    }

    /// The bound on the plant's and the reference model's own |λ|.
    pub fn plant_stiffness(&self) -> f64 {
        self.stiffness.plant
    }

    /// ⟨Γ, Γ̇⟩_F of the covariance update at state `y`: positive when the update raises
    /// ‖Γ‖_F. Uses the held noise and overwrites the measured-state scratch.
    pub fn gamma_update_direction(&mut self, y: &[f64]) -> f64 {
        let Some(cov) = self.covariance else {
            return 0.0;
        };
        let n = self.dims.n;
        self.x_meas.copy_from_slice(&y[..n]);
        if let Some(v) = &self.noise {
            self.x_meas.iter_mut().zip(v).for_each(|(x, v)| *x += v);
        }
        self.basis.eval(&self.x_meas, &mut self.phi);
        let gamma = gamma_at(self.dims, y);
        gamma_times(gamma, &self.phi, &mut self.gphi);
        let weight = cov.weight(&self.phi);
        cov.direction(
            weight,
            norm2(gamma, self.dims.m),
            quadratic(gamma, &self.gphi),
        )
    }

    /// An estimate of the largest |λ| of the closed loop's Jacobian at state `y`, from the
    /// fast modes the adaptive law adds (with c = Φᵀ Γn Φ, Γn the gain the law uses):
    /// - the adaptive loop, z̈ ≈ -c Bᵀ P B z for z = Θ̃ᵀ Φ: |λ| ≈ sqrt(c λmax(Bᵀ P B));
    /// - the law's own terms ([`crate::law::AdaptiveLaw::stiffness`]): OCM's damping of Θ by
    ///   ν Γn Φ Φᵀ Θ W, ν c ρ(W); σ- and e-modification's leakage, σ ‖Γn‖ and μ ‖Bᵀ P e‖ ‖Γn‖;
    /// - the covariance update's own decay, 2 η Φᵀ Γ Φ / (1 + Φᵀ R Φ);
    /// - and the plant's and reference model's own.
    ///
    /// Needs `self.phi` of the step's measured state.
    pub fn stiffness(&mut self, y: &[f64]) -> f64 {
        let k = &self.stiffness;
        if !self.law.adapts() {
            return k.plant;
        }
        let gamma = gamma_at(self.dims, y);
        let phi_gamma_phi = quadratic(gamma, &self.phi).max(0.0);
        let scale = normalization::factor(self.normalization_r, &self.phi);
        let c = scale * phi_gamma_phi;
        let mut rho = k.plant.max((c * k.bt_p_b).sqrt());
        let gain = GainSize {
            norm: scale * norm2(gamma, self.dims.m).sqrt(),
            phi_gamma_phi: c,
            w: k.w,
        };
        self.track(y, true);
        let at = Scalar {
            s: &self.s,
            w_theta_phi: &self.w_theta_phi,
        };
        rho = rho.max(self.law.def().stiffness(self.law.values(), &at, &gain));
        if let Some(cov) = self.covariance {
            rho = rho.max(cov.stiffness(cov.weight(&self.phi), phi_gamma_phi));
        }
        rho
    }
}

impl System for Dynamics {
    fn derivative(&mut self, t: f64, y: &[f64], dy: &mut [f64]) {
        let Layout { n, m, p } = self.dims;
        let (x, xm) = (&y[..n], &y[n..2 * n]);
        let theta = &y[2 * n..2 * n + m * p];
        let gamma = DMatrixView::from_slice(&y[2 * n + m * p..], m, m);
        let (dx, rest) = dy.split_at_mut(n);
        let (dxm, rest) = rest.split_at_mut(n);
        let (dtheta, dgamma) = rest.split_at_mut(m * p);
        self.basis.eval(&y[..n], &mut self.phi_true);

        // Plant: ẋ = A x + B [u(t - td) + Θ*ᵀ Φ(x)], fused multiply-adds in the kernel's order.
        for k in 0..p {
            self.up[k] = (0..m).fold(self.u_plant[k], |s, j| {
                self.theta_star[(j, k)].mul_add(self.phi_true[j], s)
            });
        }
        // Reference model: ẋm = Am xm + Bm r, the command on the first input.
        let r = self.command.value(t);
        for i in 0..n {
            let ax = dot(n, |j| (x[j], self.a[(i, j)]));
            dx[i] = (0..p).fold(ax, |s, k| self.up[k].mul_add(self.b[(i, k)], s));
            let amxm = dot(n, |j| (xm[j], self.am[(i, j)]));
            dxm[i] = r.mul_add(self.bm0[i], amxm);
        }

        if !self.law.adapts() {
            dtheta.fill(0.0);
            dgamma.fill(0.0);
            return;
        }

        // The law sees the measured state.
        match &self.noise {
            Some(noise) => {
                for ((xm, x), v) in self.x_meas.iter_mut().zip(&y[..n]).zip(noise) {
                    *xm = x + v;
                }
                self.basis.eval(&self.x_meas, &mut self.phi);
            }
            None => self.phi.copy_from_slice(&self.phi_true),
        }
        self.track(y, self.noise.is_some());

        // The law's error signal g and leakage c.
        let at = Scalar {
            s: &self.s,
            w_theta_phi: &self.w_theta_phi,
        };
        let (law, values) = (self.law.def(), self.law.values());
        for (k, g) in self.g.iter_mut().enumerate() {
            *g = law.signal(values, &at, k);
        }
        let leakage = if law.leaks() {
            law.leakage(values, &at)
        } else {
            0.0
        };

        // Θ̇ = -Γn (Φ gᵀ + c Θ), Γn the (possibly normalized) gain, c the leakage.
        gamma_times(gamma_at(self.dims, y), &self.phi, &mut self.gphi);
        let scale = normalization::factor(self.normalization_r, &self.phi);
        for k in 0..p {
            let scaled = -(scale * self.g[k]);
            for i in 0..m {
                let mut d = self.gphi[i] * scaled;
                if law.leaks() {
                    let gt = dot(m, |j| (gamma[(i, j)], theta[j + k * m]));
                    d = (-(scale * leakage)).mul_add(gt, d);
                }
                dtheta[i + k * m] = d;
            }
        }

        // Γ̇ of the covariance update (eq. 12 or 39), at the rate projection (eq. 38) set; its
        // upper triangle, mirrored, so that Γ stays symmetric to the bit.
        let Some(cov) = self.covariance else {
            dgamma.fill(0.0);
            return;
        };
        let weight = cov.weight(&self.phi);
        for i in 0..m {
            let row = cov.row(weight, self.gphi[i]);
            for j in i..m {
                let v = cov.gamma_dot(self.gamma_rate, row, gamma[(i, j)], self.gphi[j]);
                dgamma[i + j * m] = v;
                dgamma[j + i * m] = v;
            }
        }
    }
}
