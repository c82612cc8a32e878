//! Time integration of the particle equations: forward Euler, the explicit midpoint rule (RK2) and
//! Williamson's (1980) low-storage third-order Runge–Kutta scheme,
//!
//! q ← A_k q + Δt f(y),  y ← y + B_k q,  A = (0, −5/9, −153/128), B = (1/3, 15/16, 8/15),
//!
//! which keeps one extra register per unknown. Before a step the strain-rate check Δt·max‖∇u‖_F
//! (the Lagrangian CFL number; ‖·‖_F bounds the spectral radius) warns above [`StepCheck::warn`]
//! and refuses above [`StepCheck::refuse`] (RK3's stability limit on the imaginary axis is √3),
//! leaving the particles untouched. After a step every position and strength is checked finite.

use vortex_fmm::Vec3;

use crate::vpm::error::VpmError;
use crate::vpm::particles::Particles;
use crate::vpm::rhs::{ExternalField, Rates, Rhs};

/// The time integrator.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Scheme {
    /// Forward Euler (first order; for tests and comparisons).
    Euler,
    /// Explicit midpoint rule (second order).
    Rk2,
    /// Williamson's low-storage RK3 (third order).
    #[default]
    Rk3,
}

impl Scheme {
    /// Right-hand-side evaluations per step.
    pub fn stages(self) -> usize {
        match self {
            Scheme::Euler => 1,
            Scheme::Rk2 => 2,
            Scheme::Rk3 => 3,
        }
    }
}

const RK3_A: [f64; 3] = [0.0, -5.0 / 9.0, -153.0 / 128.0];
const RK3_B: [f64; 3] = [1.0 / 3.0, 15.0 / 16.0, 8.0 / 15.0];

/// Limits on Δt·max‖∇u‖_F, checked on the first stage of every step (when ∇u is computed).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepCheck {
    /// Above this a warning is reported.
    pub warn: f64,
    /// Above this the step is refused.
    pub refuse: f64,
}

impl Default for StepCheck {
    fn default() -> Self {
        Self { warn: 0.5, refuse: 1.7 }
    }
}

/// What one step saw.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepReport {
    /// Δt·max‖∇u‖_F on the first stage (None without gradients).
    pub courant: Option<f64>,
    /// Warnings to show the user.
    pub warnings: Vec<String>,
}

/// A time stepper with its scratch registers (reused between steps).
#[derive(Clone, Debug, Default)]
pub struct Stepper {
    /// The scheme.
    pub scheme: Scheme,
    /// The strain-rate check.
    pub check: StepCheck,
    /// Simulation time.
    pub t: f64,
    /// Divergence relaxation time τ ([`crate::vpm::relax`]), applied at the start of each step with
    /// the first stage's ∇u (needs stretching, which computes ∇u); None: off.
    pub relax: Option<f64>,
    rates: Rates,
    qx: Vec<Vec3>,
    qa: Vec<Vec3>,
    x0: Vec<Vec3>,
    a0: Vec<Vec3>,
}

impl Stepper {
    /// A stepper at t = 0.
    pub fn new(scheme: Scheme) -> Self {
        Self {
            scheme,
            ..Self::default()
        }
    }

    /// The rates of the last stage evaluated (for Euler: at the start of the last step).
    pub fn last_rates(&self) -> &Rates {
        &self.rates
    }

    /// Advances `p` by `dt`.
    ///
    /// # Errors
    /// [`VpmError::TimeStepTooLarge`] (the particles are unchanged), engine errors, and
    /// [`VpmError::BlowUp`] if a position or strength became non-finite.
    pub fn step(
        &mut self,
        p: &mut Particles,
        dt: f64,
        rhs: &mut Rhs,
        external: Option<&dyn ExternalField>,
    ) -> Result<StepReport, VpmError> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(VpmError::InvalidSetting {
                what: "time step dt",
                value: dt,
                hint: "a finite step > 0",
            });
        }
        let mut report = StepReport::default();
        rhs.evaluate(p, external, &mut self.rates)?;
        if let Some((g, index)) = self.rates.max_gradient() {
            let courant = dt * g;
            report.courant = Some(courant);
            if !(courant <= self.check.refuse) {
                return Err(VpmError::TimeStepTooLarge {
                    dt,
                    courant,
                    limit: self.check.refuse,
                    index,
                    suggested: 0.5 * self.check.refuse / g,
                });
            }
            if courant > self.check.warn {
                report.warnings.push(format!(
                    "t = {:.4}: dt·max|∇u| = {courant:.3} exceeds {} (particle {index}); the step is \
                     stable but inaccurate, consider dt ≤ {:.3e}",
                    self.t,
                    self.check.warn,
                    self.check.warn / g
                ));
            }
        }
        self.x0.clone_from(&p.x);
        self.a0.clone_from(&p.alpha);
        if let Some(tau) = self.relax {
            crate::vpm::relax::relax(p, &self.rates.gradient, dt, tau)?;
        }
        if let Err(e) = self.advance(p, dt, rhs, external) {
            // A later stage failed: the particles go back to the start of the step.
            p.x.clone_from(&self.x0);
            p.alpha.clone_from(&self.a0);
            return Err(e);
        }
        self.t += dt;
        check_finite(p, self.t)?;
        Ok(report)
    }

    /// The stages after the first evaluation (whose rates are in `self.rates`); `x0`, `a0` hold the
    /// state at the start of the step.
    fn advance(
        &mut self,
        p: &mut Particles,
        dt: f64,
        rhs: &mut Rhs,
        external: Option<&dyn ExternalField>,
    ) -> Result<(), VpmError> {
        match self.scheme {
            Scheme::Euler => axpy(p, dt, &self.rates),
            Scheme::Rk2 => {
                axpy(p, 0.5 * dt, &self.rates);
                rhs.evaluate(p, external, &mut self.rates)?;
                p.x.clone_from(&self.x0);
                p.alpha.clone_from(&self.a0);
                axpy(p, dt, &self.rates);
            }
            Scheme::Rk3 => {
                let n = p.len();
                self.qx.clear();
                self.qx.resize(n, Vec3::zeros());
                self.qa.clear();
                self.qa.resize(n, Vec3::zeros());
                for k in 0..3 {
                    if k > 0 {
                        rhs.evaluate(p, external, &mut self.rates)?;
                    }
                    for i in 0..n {
                        self.qx[i] = self.qx[i] * RK3_A[k] + self.rates.dx[i] * dt;
                        self.qa[i] = self.qa[i] * RK3_A[k] + self.rates.dalpha[i] * dt;
                        p.x[i] += self.qx[i] * RK3_B[k];
                        p.alpha[i] += self.qa[i] * RK3_B[k];
                    }
                }
            }
        }
        Ok(())
    }
}

/// x += s·dx, α += s·dα.
fn axpy(p: &mut Particles, s: f64, r: &Rates) {
    for (x, u) in p.x.iter_mut().zip(&r.dx) {
        *x += u * s;
    }
    for (a, da) in p.alpha.iter_mut().zip(&r.dalpha) {
        *a += da * s;
    }
}

fn check_finite(p: &Particles, t: f64) -> Result<(), VpmError> {
    let finite = |v: &Vec3| v.iter().all(|c| c.is_finite());
    for (what, v) in [("position", &p.x), ("strength", &p.alpha)] {
        if let Some(index) = v.iter().position(|x| !finite(x)) {
            return Err(VpmError::BlowUp {
                what,
                index,
                value: f64::NAN,
                bound: f64::MAX,
                t,
            });
        }
    }
    Ok(())
}
