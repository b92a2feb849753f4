//! [`ElasticController`]: every law of the module table on one model, one estimator and the
//! virtual motors of rigid joints.

// Index loops over several parallel fixed arrays read more clearly than zipped iterators here.
#![allow(clippy::needless_range_loop)]

use super::kkf::{Kkf, KkfDesign};
use super::{ElasticError, ElasticLaw, ElasticModel};
use crate::control::trajectory::Sample;
use crate::control::{JointController, Measurement, Saturation};
use crate::model::{Model, MAX_DOF};
use crate::scalar::{sign0, Jet2};

/// Gains of the ch. 4 laws. Per-joint arrays (eq. 4.55 gives the 7R joint-wise gains); defaults
/// are §4.7.3's for every joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ElasticGains {
    /// K_ID0, K_ID1, K_ID2, K_ID3 of eq. 4.15 (§4.7.3: 10⁶, 140·10³, 7·10³, 150).
    pub k_id: [[f64; MAX_DOF]; 4],
    /// K_HY1, K_HY2, K_HY3 of eq. 4.34 (§4.7.3: 40·10³, 6.5·10³ (printed "6, 5·10³"), 150).
    pub k_hy: [[f64; MAX_DOF]; 3],
    /// Λ of eq. 4.33 (§4.7.3: 9), N·m·s/rad. The sampled law uses Λ_i capped online at
    /// `lambda_rate_max` · M'_eff,i(q) / dt (see there).
    pub lambda: [f64; MAX_DOF],
    /// κ, the largest Λ_i dt / M'_eff,i(q) the sampled laws `idpb`, `ffwd-idpb`, `epd` use
    /// (dimensionless; default 0.5), with M'_eff,i = 1/(M'⁻¹)_ii the joint's effective link-side
    /// inertia ([`ElasticModel::effective_inertia`]). Eq. 4.35, M ṙ + C r + Λ r = 0, makes r
    /// decay at the rates of M⁻¹Λ, s⁻¹; sampled every dt with the command one period late, that
    /// loop is unstable once Λ_i dt (M'⁻¹)_ii approaches 1. A joint with a small link-side inertia
    /// — the roll axes of an upright arm (mixed7 at q = 0: M'_eff = 0.125 and 0.026 kg·m² on
    /// axes 1 and 3, so eq. 4.55's Λ = 70, 40 gives rates of 560 and 1550 s⁻¹ against 1/dt =
    /// 500 s⁻¹; 5400 and 7400 s⁻¹ before the arm had side offsets) — therefore gets
    /// Λ_i = min(Λ_i, κ M'_eff,i(q)/dt). A time-varying diagonal Λ(t) > 0 keeps
    /// eq. 4.35's dissipation d/dt(½ rᵀM r) = −rᵀΛ r, so the continuous-time argument holds.
    pub lambda_rate_max: f64,
    /// Motor-side PD of `reg-pd`, `reg-pd-gravity`, `ffwd-fbk` (the thesis prints none): K_P =
    /// J ω_m², K_D = 2 ζ_m J ω_m per joint. Default ω_m = 30 rad/s.
    pub motor_omega: f64,
    /// ζ_m, default 1.
    pub motor_zeta: f64,
    /// `epb`: K_V = K_V,q = K_V,θ (eq. 4.21; must be equal), s⁻¹. Default 20.
    pub pb_kv: f64,
    /// `epb`: Λ_q, N·m·s/rad. Default 20.
    pub pb_lambda_q: f64,
    /// `epb`: Λ_θ, N·m·s/rad. Default 20.
    pub pb_lambda_theta: f64,
    /// Natural frequency ω_v of the virtual motors of rigid joints, rad/s (K_v = J_v ω_v²).
    /// Default 20. §4.8.2 and [31] leave it open. Higher is not better at 1 kHz. On the bus-free
    /// bed with the exact model (`modrob scenario e7m`, mixed7 on Tab. B.2, joints 5–7 virtual),
    /// ID/PB's max‖e‖ is 4.6e-3 rad at ω_v = 10, 20 and 30, and 0.055 rad at 100, where the
    /// virtual joints lag their reference by ≈ 13 ms. With the bus's one-period command delay
    /// and one period of prediction it is 5.3e-3, 8.6e-3, 1.6e-2 and 5.2e-2 rad. The same happens
    /// on planar2-elastic with joint 2 made stiff enough to be virtual: ID/PB's 0.093 rad at 100
    /// becomes 7.6e-4 at 30, and it diverges at 300. Feedforward/feedback gains too: 2.6e-2 →
    /// 1.7e-3 rad on e7m. Guarded in `host/tests/scenario_elastic.rs`.
    pub virtual_omega: f64,
    /// Joints whose record's stiffness K is at least this are treated as rigid (virtual motor),
    /// N·m/rad. Default 20000: §4.8.2 treats its 21000 N·m/rad joints, "in the order of the
    /// harmonic drive flexibility", as rigid.
    pub rigid_above: f64,
    /// Actuation delay compensation, in sample periods: the law is evaluated at the state and
    /// reference predicted this far ahead (q, q̇ by the Taylor series of the estimated q̈, q⁽³⁾; θ, θ̇
    /// by eq. 4.1b under the previous command; the reference by its own derivatives). 0 (default)
    /// = none, as in the thesis's ZOH simulations; the coordinator's bus applies every command at
    /// the next SYNC, one period late, and its factory sets 1.
    pub predict: f64,
}

impl Default for ElasticGains {
    fn default() -> Self {
        ElasticGains {
            k_id: [[1e6; MAX_DOF], [140e3; MAX_DOF], [7e3; MAX_DOF], [150.0; MAX_DOF]],
            k_hy: [[40e3; MAX_DOF], [6.5e3; MAX_DOF], [150.0; MAX_DOF]],
            lambda: [9.0; MAX_DOF],
            lambda_rate_max: 0.5,
            motor_omega: 30.0,
            motor_zeta: 1.0,
            pb_kv: 20.0,
            pb_lambda_q: 20.0,
            pb_lambda_theta: 20.0,
            virtual_omega: 20.0,
            rigid_above: 20_000.0,
            predict: 0.0,
        }
    }
}

impl ElasticGains {
    /// Eq. 4.55, the 7R arm's gains (joints 1–7; further joints keep the defaults), with the
    /// printed labels of K_HY1 and K_HY3 exchanged: K_HY1 = 10³ diag(60, 120, 120, 120, 2000,
    /// 2000, 2000) s⁻³, K_HY2 = 10³ diag(2, 3.5, 3.5, 3.5, 50, 50, 50) s⁻², K_HY3 = diag(50, 50,
    /// 50, 50, 375, 375, 375) s⁻¹, Λ = diag(70, 40, 40, 40, 20, 20, 20) N·m·s/rad. As printed
    /// (K_HY3 = 2·10⁶), the r → e filter of eq. 4.36, s³ + K_HY3 s² + K_HY2 s + K_HY1, has a pole
    /// at −K_HY3 (−6·10⁴ … −2·10⁶ rad/s, which no sampled controller realizes: mixed7 diverges
    /// within 10 ms bus-free even at 20 kHz) and a pair at |s| ≈ 0.03 rad/s (no tracking); §4.7.3
    /// orders its own gains the other way (K_HY1 = 40·10³ ≫ K_HY3 = 150). Exchanged, the
    /// polynomials are s³ + 50 s² + 2000 s + 60000 (joint 1) … s³ + 375 s² + 5·10⁴ s + 2·10⁶
    /// (joints 5–7), Hurwitz with poles of modulus 39–170 rad/s (joints 1–4: a pair with ζ ≈ 0.1).
    pub fn eq_4_55() -> Self {
        let mut g = Self::default();
        let hy1 = [60.0, 120.0, 120.0, 120.0, 2000.0, 2000.0, 2000.0].map(|x| x * 1e3);
        let hy2 = [2.0, 3.5, 3.5, 3.5, 50.0, 50.0, 50.0].map(|x| x * 1e3);
        let hy3 = [50.0, 50.0, 50.0, 50.0, 375.0, 375.0, 375.0];
        let lambda = [70.0, 40.0, 40.0, 40.0, 20.0, 20.0, 20.0];
        g.k_hy[0][..7].copy_from_slice(&hy1);
        g.k_hy[1][..7].copy_from_slice(&hy2);
        g.k_hy[2][..7].copy_from_slice(&hy3);
        g.lambda[..7].copy_from_slice(&lambda);
        g
    }
    /// Every gain finite and > 0 (K_HY, K_ID, Λ of the first `n` joints).
    pub fn validate(&self, n: usize) -> Result<(), ElasticError> {
        let check = |name: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ElasticError::Gain { name, value: v })
            }
        };
        for i in 0..n {
            for (k, name) in ["k_id0", "k_id1", "k_id2", "k_id3"].into_iter().enumerate() {
                check(name, self.k_id[k][i])?;
            }
            for (k, name) in ["k_hy1", "k_hy2", "k_hy3"].into_iter().enumerate() {
                check(name, self.k_hy[k][i])?;
            }
            check("lambda", self.lambda[i])?;
        }
        check("motor_omega", self.motor_omega)?;
        check("motor_zeta", self.motor_zeta)?;
        check("pb_kv", self.pb_kv)?;
        check("pb_lambda_q", self.pb_lambda_q)?;
        check("pb_lambda_theta", self.pb_lambda_theta)?;
        check("virtual_omega", self.virtual_omega)?;
        check("rigid_above", self.rigid_above)?;
        check("lambda_rate_max", self.lambda_rate_max)?;
        if !(self.predict.is_finite() && (0.0..=10.0).contains(&self.predict)) {
            return Err(ElasticError::Gain { name: "predict (0…10 periods)", value: self.predict });
        }
        Ok(())
    }
}

/// Where the link acceleration q̈ and jerk q⁽³⁾ of the trackers come from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Derivatives {
    /// From the model and τ_e, eqs. 4.38–4.39 (§4.7.3's first simulations).
    Model,
    /// A kinematic Kalman filter per joint (§4.7.2), fed with the measured q, q̇ and, if its
    /// design says so, the q̈ of eq. 4.38.
    Kkf(KkfDesign),
}

/// One elastic-joint law on an assembly (see the module table). Built once (may allocate);
/// [`JointController::step_measured`] allocates nothing.
#[derive(Clone, Debug)]
pub struct ElasticController {
    law: ElasticLaw,
    em: ElasticModel,
    g: ElasticGains,
    /// The gains at construction (what a gain schedule scales).
    base: ElasticGains,
    kp: [f64; MAX_DOF],
    kd: [f64; MAX_DOF],
    sat: Saturation,
    kkf: Option<[Kkf; MAX_DOF]>,
    virt_theta: [f64; MAX_DOF],
    virt_theta_d: [f64; MAX_DOF],
    virt_started: bool,
    /// The KKF's q̇ estimate (used instead of the measured q̇ when the filter models the drives'
    /// velocity lag), rad/s.
    qd_est: [f64; MAX_DOF],
    qdd_est: [f64; MAX_DOF],
    q3_est: [f64; MAX_DOF],
    hit: [bool; MAX_DOF],
    /// Λ as the last step used it (capped, see [`ElasticGains::lambda_rate_max`]), N·m·s/rad.
    lambda_used: [f64; MAX_DOF],
    /// M'_eff,i(q) of the Λ cap as last computed, kg·m², and the steps since (refreshed every
    /// [`M_EFF_REFRESH`] steps; `u32::MAX` = at the next step).
    m_eff: [f64; MAX_DOF],
    m_eff_age: u32,
    /// The last command u sent (for the prediction of θ), `None` after a reset.
    u_prev: Option<[f64; MAX_DOF]>,
}

/// Steps between two evaluations of M'_eff(q) for the Λ cap of `idpb`, `ffwd-idpb`, `epd`
/// ([`ElasticGains::lambda_rate_max`]; the first step after construction or a reset evaluates
/// it). The mass matrix and its factorization are a third of an ID/PB step on mixed7 (0.78 of
/// 3.05 µs, `modrob bench --assembly mixed7`); M'(q) changes little in 8 periods (≤ 0.024 rad
/// of motion at 1.5 rad/s and 500 Hz), against the cap's factor-2 margin (κ = 0.5). The step
/// that refreshes it is the worst case: `control_cycle_idpb` reports the mean over steps.
pub const M_EFF_REFRESH: u32 = 8;

impl ElasticController {
    /// `law` on `model` with `gains`, q̈ and q⁽³⁾ per `derivatives`; saturation at the module
    /// limits. Refused on an assembly without elastic joints or with an invalid gain.
    pub fn new(
        model: &Model,
        law: ElasticLaw,
        gains: ElasticGains,
        derivatives: Derivatives,
    ) -> Result<Self, ElasticError> {
        gains.validate(model.dof())?;
        let em = ElasticModel::new(model, gains.virtual_omega, gains.rigid_above)?;
        let n = em.dof();
        let (mut kp, mut kd) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        for i in 0..n {
            kp[i] = em.j[i] * gains.motor_omega * gains.motor_omega;
            kd[i] = 2.0 * gains.motor_zeta * em.j[i] * gains.motor_omega;
        }
        let kkf = match derivatives {
            Derivatives::Model => None,
            Derivatives::Kkf(d) => Some([Kkf::new(&d)?; MAX_DOF]),
        };
        Ok(ElasticController {
            law,
            em,
            g: gains,
            base: gains,
            kp,
            kd,
            sat: Saturation::from_model(model),
            kkf,
            virt_theta: [0.0; MAX_DOF],
            virt_theta_d: [0.0; MAX_DOF],
            virt_started: false,
            qd_est: [0.0; MAX_DOF],
            qdd_est: [0.0; MAX_DOF],
            q3_est: [0.0; MAX_DOF],
            hit: [false; MAX_DOF],
            lambda_used: [0.0; MAX_DOF],
            m_eff: [0.0; MAX_DOF],
            m_eff_age: u32::MAX,
            u_prev: None,
        })
    }

    /// The law.
    pub fn law(&self) -> ElasticLaw {
        self.law
    }
    /// The model the law runs on.
    pub fn model(&self) -> &ElasticModel {
        &self.em
    }
    /// The gains (for a gain schedule: [`ElasticController::set_gains`]).
    pub fn gains(&self) -> &ElasticGains {
        &self.g
    }
    /// Replaces the gains online (no allocation; invalid gains are refused and the old ones kept).
    pub fn set_gains(&mut self, g: ElasticGains) -> Result<(), ElasticError> {
        g.validate(self.em.dof())?;
        if g.virtual_omega != self.g.virtual_omega || g.rigid_above != self.g.rigid_above {
            return Err(ElasticError::Gain {
                name: "virtual_omega / rigid_above (fixed at construction)",
                value: g.virtual_omega,
            });
        }
        for i in 0..self.em.dof() {
            self.kp[i] = self.em.j[i] * g.motor_omega * g.motor_omega;
            self.kd[i] = 2.0 * g.motor_zeta * self.em.j[i] * g.motor_omega;
        }
        self.g = g;
        Ok(())
    }
    /// The q̈, q⁽³⁾ estimates of the last step (0 for laws that do not use them), rad/s², rad/s³.
    pub fn estimates(&self) -> (&[f64], &[f64]) {
        let n = self.em.dof();
        (&self.qdd_est[..n], &self.q3_est[..n])
    }
    /// Λ_i = min(Λ_i, κ M'_eff,i(q)/dt) of the last step of `idpb`, `ffwd-idpb`, `epd`
    /// ([`ElasticGains::lambda_rate_max`]; 0 before the first step and for other laws), N·m·s/rad.
    pub fn lambda_used(&self) -> &[f64] {
        &self.lambda_used[..self.em.dof()]
    }
    /// The virtual motors' θ_v, θ̇_v (entries of elastic joints are unused).
    pub fn virtual_motors(&self) -> (&[f64], &[f64]) {
        let n = self.em.dof();
        (&self.virt_theta[..n], &self.virt_theta_d[..n])
    }

    /// q̈, q⁽³⁾ per [`Derivatives`].
    fn estimate(&mut self, q: &[f64], qd: &[f64], th: &[f64; MAX_DOF], thd: &[f64; MAX_DOF]) {
        let n = self.em.dof();
        let (mut qdd, mut q3) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        // Eqs. 4.38–4.39, unless a filter fed with q and q̇ only replaces them (§4.8.2's
        // implementation: no model evaluation for the estimates at all). M' is positive definite
        // for any physical record; should it not be, the model's estimates are zero (the ID-type
        // laws then degrade to their feedforward and PD parts).
        let model_based = self.kkf.as_ref().is_none_or(|f| f[0].uses_acceleration());
        if model_based && self.em.accel_jerk(q, qd, th, thd, &mut qdd, &mut q3).is_err() {
            qdd = [0.0; MAX_DOF];
            q3 = [0.0; MAX_DOF];
        }
        if let Some(f) = &mut self.kkf {
            for i in 0..n {
                let x = f[i].update([q[i], qd[i], qdd[i]]);
                self.qd_est[i] = x[1];
                qdd[i] = x[2];
                q3[i] = x[3];
            }
        }
        self.qdd_est = qdd;
        self.q3_est = q3;
    }

    /// The law's motor command u (eq. 4.1b's input, before the virtual motors and saturation).
    fn law_command(
        &self,
        q: &[f64],
        qd: &[f64],
        th: &[f64; MAX_DOF],
        thd: &[f64; MAX_DOF],
        r: &Sample,
        u: &mut [f64; MAX_DOF],
    ) {
        let em = &self.em;
        let g = &self.g;
        let n = em.dof();
        // Reference: position, velocity, acceleration, jerk, snap.
        let [pd, vd, ad, jd, sd] = &r.derivs;
        let (qdd, q3) = (&self.qdd_est, &self.q3_est);
        let (mut e, mut de, mut dde, mut e3) = ([0.0; MAX_DOF], [0.0; MAX_DOF], [0.0; MAX_DOF], [0.0; MAX_DOF]);
        for i in 0..n {
            e[i] = pd[i] - q[i];
            de[i] = vd[i] - qd[i];
            dde[i] = ad[i] - qdd[i];
            e3[i] = jd[i] - q3[i];
        }
        // f(θ̇) at the measured θ̇, Coulomb sign at q̇_d.
        let fric = |i: usize| em.motor_friction(i, thd[i], vd[i]);
        let z = [0.0; MAX_DOF];
        let mut jets = [Jet2::constant(0.0); MAX_DOF];
        // r, q_a⁽³⁾, q_a⁽⁴⁾ of eq. 4.34.
        let hy = |i: usize| (g.k_hy[0][i], g.k_hy[1][i], g.k_hy[2][i]);
        let lambda = &self.lambda_used;
        match self.law {
            ElasticLaw::RegPd | ElasticLaw::RegPdGravity => {
                let mut gd = [0.0; MAX_DOF];
                em.gravity(&pd[..n], &mut gd);
                let mut gt = gd;
                if self.law == ElasticLaw::RegPdGravity {
                    let mut tilde = [0.0; MAX_DOF];
                    for i in 0..n {
                        tilde[i] = th[i] - em.kinv[i] * gd[i];
                    }
                    em.gravity(&tilde[..n], &mut gt);
                }
                for i in 0..n {
                    let theta_d = pd[i] + em.kinv[i] * gd[i];
                    u[i] = self.kp[i] * (theta_d - th[i]) - self.kd[i] * thd[i] + gt[i];
                }
            }
            ElasticLaw::FfwdFbk => {
                em.link_jets(&pd[..n], &vd[..n], &ad[..n], &jd[..n], &sd[..n], &mut jets);
                for i in 0..n {
                    let theta_d = pd[i] + em.kinv[i] * jets[i].v;
                    let dtheta_d = vd[i] + em.kinv[i] * jets[i].d1;
                    let ddtheta_d = ad[i] + em.kinv[i] * jets[i].d2;
                    let ud = em.j[i] * ddtheta_d + em.motor_friction(i, dtheta_d, dtheta_d) + jets[i].v;
                    u[i] = ud + self.kp[i] * (theta_d - th[i]) + self.kd[i] * (dtheta_d - thd[i]);
                }
            }
            ElasticLaw::Eid => {
                let mut y = [0.0; MAX_DOF];
                for i in 0..n {
                    let k = &g.k_id;
                    y[i] = sd[i] + k[3][i] * e3[i] + k[2][i] * dde[i] + k[1][i] * de[i] + k[0][i] * e[i];
                }
                em.link_jets(q, qd, &qdd[..n], &q3[..n], &y[..n], &mut jets);
                for i in 0..n {
                    u[i] = em.j[i] * (em.kinv[i] * jets[i].d2 + qdd[i]) + jets[i].v + fric(i);
                }
            }
            ElasticLaw::Idpb | ElasticLaw::FfwdIdpb => {
                let (mut rr, mut qa3, mut qa4) = ([0.0; MAX_DOF], [0.0; MAX_DOF], [0.0; MAX_DOF]);
                for i in 0..n {
                    let (h1, h2, h3) = hy(i);
                    let s = h3 * dde[i] + h2 * de[i] + h1 * e[i];
                    rr[i] = e3[i] + s;
                    qa3[i] = jd[i] + s;
                    qa4[i] = sd[i] + h3 * e3[i] + h2 * dde[i] + h1 * de[i];
                }
                let mut pb = [0.0; MAX_DOF];
                let mut base = [0.0; MAX_DOF];
                if self.law == ElasticLaw::Idpb {
                    // EJNEA(q, q̇, q̈, q⁽³⁾, 0) without f; NEA*₀(q, q̇, q_a⁽³⁾ − q⁽³⁾ = r, q_a⁽⁴⁾).
                    em.link_jets(q, qd, &qdd[..n], &q3[..n], &z[..n], &mut jets);
                    for i in 0..n {
                        base[i] = em.j[i] * (em.kinv[i] * jets[i].d2 + qdd[i]) + jets[i].v;
                    }
                    em.star0(q, qd, &rr[..n], &qa4[..n], &mut pb);
                } else {
                    // u_d,ID of eq. 4.37: EJNEA at the reference without f and without C_d q_d⁽³⁾.
                    em.link_jets(&pd[..n], &vd[..n], &ad[..n], &jd[..n], &z[..n], &mut jets);
                    let mut cd = [0.0; MAX_DOF];
                    em.star0(&pd[..n], &vd[..n], &jd[..n], &z[..n], &mut cd);
                    for i in 0..n {
                        base[i] = em.j[i] * (em.kinv[i] * (jets[i].d2 - cd[i]) + ad[i]) + jets[i].v;
                    }
                    em.star0(q, qd, &qa3[..n], &qa4[..n], &mut pb);
                }
                for i in 0..n {
                    u[i] = base[i] + em.j[i] * em.kinv[i] * (pb[i] + lambda[i] * rr[i]) + fric(i);
                }
            }
            ElasticLaw::Epd => {
                for i in 0..n {
                    let (h1, h2, _) = hy(i);
                    u[i] = em.j[i] * em.kinv[i] * lambda[i] * (h2 * de[i] + h1 * e[i]) + fric(i);
                }
            }
            ElasticLaw::Epb => {
                let kv = g.pb_kv;
                let c0 = Jet2::constant(0.0);
                let (mut jq, mut jqd, mut jqa, mut jqdda) =
                    ([c0; MAX_DOF], [c0; MAX_DOF], [c0; MAX_DOF], [c0; MAX_DOF]);
                let mut rq = [[0.0; 3]; MAX_DOF];
                for i in 0..n {
                    let qa1 = vd[i] + kv * e[i];
                    let qa2 = ad[i] + kv * de[i];
                    let qa3 = jd[i] + kv * dde[i];
                    let qa4 = sd[i] + kv * e3[i];
                    jq[i] = Jet2::new(q[i], qd[i], qdd[i]);
                    jqd[i] = Jet2::new(qd[i], qdd[i], q3[i]);
                    jqa[i] = Jet2::new(qa1, qa2, qa3);
                    jqdda[i] = Jet2::new(qa2, qa3, qa4);
                    rq[i] = [de[i] + kv * e[i], dde[i] + kv * de[i], e3[i] + kv * dde[i]];
                }
                em.star_jets(&jq, &jqd, &jqa, &jqdda, &mut jets);
                for i in 0..n {
                    let lq = g.pb_lambda_q;
                    let theta_d = pd[i] + em.kinv[i] * (jets[i].v + lq * rq[i][0]);
                    let dtheta_d = vd[i] + em.kinv[i] * (jets[i].d1 + lq * rq[i][1]);
                    let ddtheta_d = ad[i] + em.kinv[i] * (jets[i].d2 + lq * rq[i][2]);
                    let (e_th, de_th) = (theta_d - th[i], dtheta_d - thd[i]);
                    let r_th = de_th + kv * e_th;
                    u[i] = em.j[i] * (ddtheta_d + kv * de_th)
                        + fric(i)
                        + g.pb_lambda_theta * r_th
                        + em.k[i] * (theta_d - pd[i]);
                }
            }
        }
    }
}

impl JointController for ElasticController {
    fn dof(&self) -> usize {
        self.em.dof()
    }
    fn gains_text(&self) -> String {
        let g = &self.g;
        let n = self.em.dof();
        let ax = super::super::fmt_axes;
        let laws = match self.law {
            ElasticLaw::Eid => format!(
                "K_ID0..3 = {}, {}, {}, {}",
                ax(&g.k_id[0], n),
                ax(&g.k_id[1], n),
                ax(&g.k_id[2], n),
                ax(&g.k_id[3], n)
            ),
            ElasticLaw::Idpb | ElasticLaw::FfwdIdpb => format!(
                "K_HY1..3 = {}, {}, {}, Λ = {}",
                ax(&g.k_hy[0], n),
                ax(&g.k_hy[1], n),
                ax(&g.k_hy[2], n),
                ax(&g.lambda, n)
            ),
            ElasticLaw::Epb => {
                format!("K_V = {} s⁻¹, Λ_q = {}, Λ_θ = {} N·m·s/rad", g.pb_kv, g.pb_lambda_q, g.pb_lambda_theta)
            }
            _ => format!("motor-side PD K_P = {}, K_D = {}", ax(&self.kp, n), ax(&self.kd, n)),
        };
        let cap = match self.law {
            ElasticLaw::Idpb | ElasticLaw::FfwdIdpb | ElasticLaw::Epd => {
                format!(" (Λ_i ≤ {} M'_eff,i(q)/dt)", g.lambda_rate_max)
            }
            _ => String::new(),
        };
        format!("{} (ch. 4): {laws}{cap}; delay compensation {} period(s)", self.law.name(), g.predict)
    }
    /// Without a motor-side measurement: θ = q, θ̇ = q̇ is assumed for every elastic joint (no
    /// deflection). Only for tests of a stiff arm: the run loop calls
    /// [`JointController::step_measured`].
    fn step(&mut self, q: &[f64], qd: &[f64], reference: &Sample, dt: f64, tau: &mut [f64]) -> usize {
        self.step_measured(&Measurement::rigid(q, qd), reference, dt, tau)
    }
    fn reset(&mut self) {
        self.virt_started = false;
        self.m_eff_age = u32::MAX;
        if let Some(f) = &mut self.kkf {
            f.iter_mut().for_each(Kkf::reset);
        }
        self.qdd_est = [0.0; MAX_DOF];
        self.q3_est = [0.0; MAX_DOF];
        self.u_prev = None;
    }
    fn uses_motor_side(&self) -> bool {
        true
    }
    /// Names: `lambda`, `k_hy1`, `k_hy2`, `k_hy3`, `k_id0`…`k_id3` (per joint, all joints
    /// scaled), `motor_omega`, `pb_kv`, `pb_lambda_q`, `pb_lambda_theta`.
    fn scale_gain(&mut self, name: &str, factor: f64) -> Result<(), String> {
        if !(factor.is_finite() && factor > 0.0) {
            return Err(format!("gain {name}: factor {factor} must be finite and > 0"));
        }
        let (b, mut g) = (self.base, self.g);
        let per_joint = |dst: &mut [f64; MAX_DOF], src: &[f64; MAX_DOF]| {
            for i in 0..MAX_DOF {
                dst[i] = src[i] * factor;
            }
        };
        match name {
            "lambda" => per_joint(&mut g.lambda, &b.lambda),
            "k_hy1" => per_joint(&mut g.k_hy[0], &b.k_hy[0]),
            "k_hy2" => per_joint(&mut g.k_hy[1], &b.k_hy[1]),
            "k_hy3" => per_joint(&mut g.k_hy[2], &b.k_hy[2]),
            "k_id0" => per_joint(&mut g.k_id[0], &b.k_id[0]),
            "k_id1" => per_joint(&mut g.k_id[1], &b.k_id[1]),
            "k_id2" => per_joint(&mut g.k_id[2], &b.k_id[2]),
            "k_id3" => per_joint(&mut g.k_id[3], &b.k_id[3]),
            "motor_omega" => g.motor_omega = b.motor_omega * factor,
            "pb_kv" => g.pb_kv = b.pb_kv * factor,
            "pb_lambda_q" => g.pb_lambda_q = b.pb_lambda_q * factor,
            "pb_lambda_theta" => g.pb_lambda_theta = b.pb_lambda_theta * factor,
            _ => {
                return Err(format!(
                    "{} has no gain {name:?} (lambda, k_hy1, k_hy2, k_hy3, k_id0…k_id3, motor_omega, pb_kv, pb_lambda_q, pb_lambda_theta)",
                    self.law.name()
                ))
            }
        }
        self.set_gains(g).map_err(|e| e.to_string())
    }
    fn step_measured(&mut self, m: &Measurement, r: &Sample, dt: f64, tau: &mut [f64]) -> usize {
        let n = self.em.dof();
        let (q, qd) = (&m.q[..n], &m.qd[..n]);
        if !self.virt_started {
            // Virtual motors start deflected by the static load: K_v(θ_v − q) = g(q).
            let mut g = [0.0; MAX_DOF];
            self.em.gravity(q, &mut g);
            for i in 0..n {
                self.virt_theta[i] = q[i] + self.em.kinv[i] * g[i];
                self.virt_theta_d[i] = qd[i];
            }
            self.virt_started = true;
        }
        let (mut th, mut thd) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        for i in 0..n {
            (th[i], thd[i]) = if self.em.elastic[i] {
                (m.theta[i], m.theta_d[i])
            } else {
                (self.virt_theta[i], self.virt_theta_d[i])
            };
        }
        let h = self.g.predict * dt;
        let estimated = self.law.needs_jerk() || h > 0.0;
        if estimated {
            self.estimate(q, qd, &th, &thd);
        }
        let (mut qp, mut qdp) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        qp[..n].copy_from_slice(q);
        qdp[..n].copy_from_slice(qd);
        if estimated && self.kkf.as_ref().is_some_and(|f| f[0].models_velocity_lag()) {
            // The measured q̇ lags (the drives' filter); the filter's estimate is the present one.
            qdp[..n].copy_from_slice(&self.qd_est[..n]);
        }
        let qdm = qdp;
        let qd = &qdm[..n];
        let mut rp = *r;
        if h > 0.0 {
            // Where the arm and the reference will be when this command starts to act.
            let (a, j) = (self.qdd_est, self.q3_est);
            for i in 0..n {
                qp[i] = q[i] + h * (qd[i] + h / 2.0 * (a[i] + h / 3.0 * j[i]));
                qdp[i] = qd[i] + h * (a[i] + h / 2.0 * j[i]);
                if self.em.elastic[i] {
                    let u_prev = self.u_prev.map_or(
                        // No command yet: assume the motor at rest relative to its load.
                        self.em.k[i] * (th[i] - q[i]) + self.em.motor_friction(i, thd[i], r.derivs[1][i]),
                        |u| u[i],
                    );
                    let thdd =
                        (u_prev - self.em.motor_friction(i, thd[i], r.derivs[1][i]) - self.em.k[i] * (th[i] - q[i]))
                            / self.em.j[i];
                    th[i] += h * (thd[i] + h / 2.0 * thdd);
                    thd[i] += h * thdd;
                }
                self.qdd_est[i] = a[i] + h * j[i];
            }
            for k in 0..5 {
                for i in 0..n {
                    let mut x = 0.0;
                    let mut c = 1.0;
                    for (p, d) in r.derivs[k..].iter().enumerate() {
                        if p > 0 {
                            c *= h / p as f64;
                        }
                        x += c * d[i];
                    }
                    rp.derivs[k][i] = x;
                }
            }
        }
        let (q, qd) = (&qp[..n], &qdp[..n]);
        let r = &rp;
        if matches!(self.law, ElasticLaw::Idpb | ElasticLaw::FfwdIdpb | ElasticLaw::Epd) {
            // Λ_i ≤ κ M'_eff,i(q)/dt (ElasticGains::lambda_rate_max), M'_eff refreshed every
            // M_EFF_REFRESH steps; Λ itself (scheduled gains) is read every step.
            if self.m_eff_age >= M_EFF_REFRESH - 1 {
                self.em.effective_inertia(q, &mut self.m_eff);
                self.m_eff_age = 0;
            } else {
                self.m_eff_age += 1;
            }
            for i in 0..n {
                self.lambda_used[i] = self.g.lambda[i].min(self.g.lambda_rate_max * self.m_eff[i] / dt);
            }
        }
        let mut u = [0.0; MAX_DOF];
        self.law_command(q, qd, &th, &thd, r, &mut u);
        for i in 0..n {
            if self.em.elastic[i] {
                tau[i] = u[i];
            } else {
                // The real drive transmits the virtual spring's torque (plus its Coulomb friction,
                // which the link model leaves out); the virtual rotor J_v θ̈_v = u − K_v(θ_v − q)
                // is integrated exactly over the sample with u and q held.
                let (k, j) = (self.em.k[i], self.em.j[i]);
                tau[i] = k * (self.virt_theta[i] - q[i]) + self.em.link_coulomb[i] * sign0(r.derivs[1][i]);
                let w = (k / j).sqrt();
                let (s, c) = (w * dt).sin_cos();
                let eq = q[i] + u[i] / k;
                let x = self.virt_theta[i] - eq;
                let v = self.virt_theta_d[i];
                self.virt_theta[i] = eq + x * c + v / w * s;
                self.virt_theta_d[i] = -x * w * s + v * c;
            }
        }
        let k = self.sat.apply(&mut tau[..n], &mut self.hit);
        let mut sent = [0.0; MAX_DOF];
        sent[..n].copy_from_slice(&tau[..n]);
        self.u_prev = Some(sent);
        k
    }
}
