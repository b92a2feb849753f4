//! The elastic-joint model of eq. 4.1 as the controllers see it, for any mix of rigid and elastic
//! joints, and the model-based link acceleration and jerk of eqs. 4.38–4.39.

use super::ElasticError;
use crate::dynamics::{
    cholesky_factor, cholesky_solve_factored, mass_matrix, newton_euler, DynModel, JointTerms, LinkParams,
};
use crate::model::{Model, MAX_DOF};
use crate::scalar::{sign0, Jet2};

/// Smallest virtual rotor inertia J_v, kg·m² (kg): a rigid joint without rotor data still gets a
/// virtual motor with a finite natural frequency.
pub const MIN_VIRTUAL_INERTIA: f64 = 1e-4;

/// The whole arm written as eq. 4.1, with the missing motor sides of rigid joints realized
/// virtually (§4.8.2, [31]).
///
/// * **Link side** (eq. 4.1a): M'(q) q̈ + h'(q, q̇) = τ_e with τ_e,i = K_i (θ_i − q_i). For an elastic
///   joint the row is the record's rigid links plus its link damping D_i q̇_i (eq. 4.2). For a rigid
///   joint the drive's rotor inertia σ_r² I_m sits in M' as armature and its viscous friction
///   β_v q̇ in h' (they act on the link, not behind a spring), plus the link damping D of a
///   spring treated as rigid (below); its Coulomb friction β_c is
///   compensated separately in the drive command at sign(q̇_d).
/// * **Motor side** (eq. 4.1b): J_i θ̈_i + f_i(θ̇_i) + τ_e,i = u_i. Elastic joint: J = σ_r² I_m,
///   K from the record, f the drive's β_v θ̇ + β_c sign(·). Rigid joint: a **virtual motor** of
///   inertia J_v = max(σ_r² I_m, [`MIN_VIRTUAL_INERTIA`]) on a virtual spring
///   K_v = J_v ω_v² (ω_v the `virtual_omega` of the gains, default 20 rad/s), without friction.
///   The controller integrates θ_v, θ̇_v itself (exactly, see `VirtualMotors`) and
///   commands the real drive τ_i = K_v (θ_v − q_i) + β_c sign(q̇_d,i): the link then obeys
///   M' q̈ + h' = K_v (θ_v − q) exactly as an elastic joint would, so every law of ch. 4 applies
///   to the whole arm.
/// * A joint whose record carries a stiffness of at least `rigid_above` is treated as rigid in
///   this sense (§4.8.2: the 21000 N·m/rad joints of its 7R arm); its physical spring is then an
///   unmodelled high-frequency mode, and its link damping D (eq. 4.2) joins β_v in h'.
#[derive(Clone, Debug)]
pub struct ElasticModel {
    /// Joint geometry (the parameters live in `link` and `inertial`).
    pub(super) dm: DynModel,
    /// Link-side parameters: viscous = D (elastic) or β_v + D (rigid), Coulomb 0, rotor 0 (elastic) or
    /// σ_r² I_m (rigid), so that NEA with [`JointTerms::Drive`] is M' q̈ + h'.
    pub(super) link: [LinkParams<f64>; MAX_DOF],
    /// `link` without viscous terms: NEA*₀ with these is M' a + C(q, q̇) v.
    pub(super) inertial: [LinkParams<f64>; MAX_DOF],
    /// K_i (elastic) or K_v,i (rigid), N·m/rad (N/m).
    pub(super) k: [f64; MAX_DOF],
    /// 1/K_i.
    pub(super) kinv: [f64; MAX_DOF],
    /// J_i = σ_r² I_m (elastic) or J_v,i (rigid), kg·m² (kg).
    pub(super) j: [f64; MAX_DOF],
    /// Motor-side friction of elastic joints β_v, N·m·s/rad (0 for rigid joints).
    pub(super) motor_viscous: [f64; MAX_DOF],
    /// Motor-side Coulomb friction of elastic joints β_c, N·m (0 for rigid joints).
    pub(super) motor_coulomb: [f64; MAX_DOF],
    /// Coulomb friction of rigid joints β_c (link side), N·m (0 for elastic joints).
    pub(super) link_coulomb: [f64; MAX_DOF],
    pub(super) elastic: [bool; MAX_DOF],
    pub(super) n: usize,
}

impl ElasticModel {
    /// From the synthesized model (records' K, σ_r² I_m, friction), the virtual motors' natural
    /// frequency `virtual_omega` (rad/s), and the stiffness `rigid_above` (N·m/rad) from which a
    /// joint with a spring is treated as rigid. Refused if no joint is elastic (below
    /// `rigid_above`), or an elastic joint has no rotor inertia (eq. 4.1b needs J > 0).
    pub fn new(model: &Model, virtual_omega: f64, rigid_above: f64) -> Result<Self, ElasticError> {
        let dm = DynModel::new(model);
        let n = dm.dof();
        let spring = |i: usize| model.links[i].elastic.filter(|e| e.stiffness < rigid_above);
        if !(0..n).any(|i| spring(i).is_some()) {
            return Err(ElasticError::NoElasticJoint);
        }
        if !(virtual_omega.is_finite() && virtual_omega > 0.0) {
            return Err(ElasticError::Gain { name: "virtual_omega", value: virtual_omega });
        }
        let mut em = ElasticModel {
            dm,
            link: [LinkParams::zero(); MAX_DOF],
            inertial: [LinkParams::zero(); MAX_DOF],
            k: [0.0; MAX_DOF],
            kinv: [0.0; MAX_DOF],
            j: [0.0; MAX_DOF],
            motor_viscous: [0.0; MAX_DOF],
            motor_coulomb: [0.0; MAX_DOF],
            link_coulomb: [0.0; MAX_DOF],
            elastic: [false; MAX_DOF],
            n,
        };
        for i in 0..n {
            let p = em.dm.links()[i];
            match spring(i) {
                Some(e) => {
                    if p.rotor <= 0.0 || p.rotor.is_nan() {
                        return Err(ElasticError::NoRotorInertia { joint: i });
                    }
                    em.elastic[i] = true;
                    em.k[i] = e.stiffness;
                    em.j[i] = p.rotor;
                    em.motor_viscous[i] = p.viscous;
                    em.motor_coulomb[i] = p.coulomb;
                    em.link[i] = LinkParams { viscous: p.link_damping, coulomb: 0.0, rotor: 0.0, ..p };
                }
                None => {
                    em.j[i] = p.rotor.max(MIN_VIRTUAL_INERTIA);
                    em.k[i] = em.j[i] * virtual_omega * virtual_omega;
                    em.link_coulomb[i] = p.coulomb;
                    // A stiff spring treated as rigid keeps its record's link damping D (eq. 4.2):
                    // with θ̇ ≈ q̇ the drive's β_v θ̇ and D q̇ add up to (β_v + D) q̇.
                    em.link[i] = LinkParams { coulomb: 0.0, viscous: p.viscous + p.link_damping, ..p };
                }
            }
            em.kinv[i] = 1.0 / em.k[i];
            em.inertial[i] = LinkParams { viscous: 0.0, ..em.link[i] };
        }
        Ok(em)
    }

    /// Number of joints N.
    pub fn dof(&self) -> usize {
        self.n
    }
    /// Whether joint i has a physical spring (else its motor side is virtual).
    pub fn is_elastic(&self, i: usize) -> bool {
        self.elastic[i]
    }
    /// K_i (physical or virtual), N·m/rad.
    pub fn stiffness(&self, i: usize) -> f64 {
        self.k[i]
    }
    /// J_i (physical or virtual), kg·m².
    pub fn motor_inertia(&self, i: usize) -> f64 {
        self.j[i]
    }

    /// M' q̈ + h' of the link side and its first two time derivatives along the trajectory
    /// (q, q̇, q̈, q⁽³⁾, q⁽⁴⁾): `(NEA, NEA', NEA'')` of §4.5, one Newton-Euler pass on jets.
    #[allow(clippy::too_many_arguments)]
    pub fn link_jets(&self, q: &[f64], qd: &[f64], qdd: &[f64], q3: &[f64], q4: &[f64], out: &mut [Jet2; MAX_DOF]) {
        crate::dynamics::elastic::jets_along(&self.dm, &self.link, JointTerms::Drive, [q, qd, qdd, q3, q4], out);
    }

    /// NEA*(q, q̇, q̇_a, q̈_a) = M' q̈_a + C(q, q̇) q̇_a + D q̇ + g of the link side, with the C of
    /// eq. 2.2, and its first two time derivatives: every argument is a jet (x, ẋ, ẍ).
    pub fn star_jets(&self, q: &[Jet2], qd: &[Jet2], qd_a: &[Jet2], qdd_a: &[Jet2], out: &mut [Jet2; MAX_DOF]) {
        let n = self.n;
        newton_euler::<true, Jet2, f64, Jet2>(
            &self.dm,
            &self.link,
            &q[..n],
            &qd[..n],
            &qd_a[..n],
            &qdd_a[..n],
            self.dm.gravity_dh0(),
            JointTerms::Drive,
            &mut out[..n],
        );
    }

    /// NEA*₀(q, q̇, v, a) = M'(q) a + C(q, q̇) v (gravity and friction off; App. A.1's NEA*₀), N·m.
    pub fn star0(&self, q: &[f64], qd: &[f64], v: &[f64], a: &[f64], out: &mut [f64]) {
        newton_euler::<true, f64, f64, f64>(&self.dm, &self.inertial, q, qd, v, a, [0.0; 3], JointTerms::Drive, out);
    }

    /// The effective link-side inertia of each joint, 1 / (M'(q)⁻¹)_ii: the inertia joint i
    /// moves when the other joints are free, unactuated (≤ M'_ii; rigid joints with their drive's
    /// armature σ_r² I_m), kg·m² (kg). Entries beyond N are left unchanged; M' not positive
    /// definite (no physical record) gives the diagonal M'_ii. Allocates nothing.
    pub fn effective_inertia(&self, q: &[f64], out: &mut [f64; MAX_DOF]) {
        let n = self.n;
        let mut m = [[0.0; MAX_DOF]; MAX_DOF];
        mass_matrix(&self.dm, q, &mut m);
        add_rotor_inertia_of(&self.link, n, &mut m);
        for i in 0..n {
            out[i] = m[i][i];
        }
        if cholesky_factor(n, &mut m).is_err() {
            return;
        }
        // M' = L Lᵀ, so (M'⁻¹)_ii = Σ_{k ≥ i} (L⁻¹)_ki²: one triangular inverse (n³/6
        // multiply-adds) instead of n solves (n³). X = L⁻¹ overwrites the upper triangle of `m`
        // transposed (X_ki in m[i][k], k ≥ i), so L stays readable below the diagonal.
        for j in 0..n {
            m[j][j] = 1.0 / m[j][j];
            for i in j + 1..n {
                let mut s = 0.0;
                for k in j..i {
                    // L_ik (k < i: lower triangle) times X_kj (at m[j][k]; X_jj on the diagonal).
                    s += m[i][k] * m[j][k];
                }
                // Column i is inverted later: m[i][i] still holds L_ii.
                m[j][i] = -s / m[i][i];
            }
        }
        for i in 0..n {
            let mut d = m[i][i] * m[i][i];
            for k in i + 1..n {
                d += m[i][k] * m[i][k];
            }
            if d > 0.0 {
                out[i] = 1.0 / d;
            }
        }
    }

    /// g(q) of the link side, N·m.
    pub fn gravity(&self, q: &[f64], out: &mut [f64]) {
        let z = [0.0; MAX_DOF];
        newton_euler::<false, f64, f64, f64>(
            &self.dm,
            &self.inertial,
            q,
            &z,
            &z,
            &z,
            self.dm.gravity_dh0(),
            JointTerms::Drive,
            out,
        );
    }

    /// Motor-side friction f_i = β_v θ̇_i + β_c sign(s_i) of an elastic joint (0 for a virtual
    /// motor), with the Coulomb sign taken at `s` (the controllers pass q̇_d: sign(θ̇) of a noisy
    /// θ̇ would switch ±β_c on every zero crossing, cf. [`crate::control::CoulombSign`]).
    pub fn motor_friction(&self, i: usize, theta_d: f64, s: f64) -> f64 {
        self.motor_viscous[i] * theta_d + self.motor_coulomb[i] * sign0(s)
    }

    /// Link acceleration and jerk from the model, eqs. 4.38–4.39:
    /// q̈ = M'⁻¹(τ_e − NEA(q, q̇, 0)), q⁽³⁾ = M'⁻¹(τ̇_e − NEA'(q, q̇, q̈, 0)) with τ_e = K(θ − q),
    /// τ̇_e = K(θ̇ − q̇) (θ of rigid joints: their virtual motors).
    pub fn accel_jerk(
        &self,
        q: &[f64],
        qd: &[f64],
        theta: &[f64],
        theta_d: &[f64],
        qdd: &mut [f64; MAX_DOF],
        q3: &mut [f64; MAX_DOF],
    ) -> Result<(), crate::dynamics::NotPositiveDefinite> {
        let n = self.n;
        let mut m = [[0.0; MAX_DOF]; MAX_DOF];
        mass_matrix(&self.dm, q, &mut m);
        add_rotor_inertia_of(&self.link, n, &mut m);
        cholesky_factor(n, &mut m)?;
        let z = [0.0; MAX_DOF];
        // NEA(q, q̇, 0) of the link side.
        let mut h = [0.0; MAX_DOF];
        newton_euler::<false, f64, f64, f64>(
            &self.dm,
            &self.link,
            q,
            qd,
            qd,
            &z,
            self.dm.gravity_dh0(),
            JointTerms::Drive,
            &mut h,
        );
        for i in 0..n {
            qdd[i] = self.k[i] * (theta[i] - q[i]) - h[i];
        }
        let mut jets = [Jet2::constant(0.0); MAX_DOF];
        cholesky_solve_factored(n, &m, &mut qdd[..]);
        // NEA'(q, q̇, q̈, 0): d1 of the jets with q⁽³⁾ = 0.
        self.link_jets(q, qd, &qdd[..], &z, &z, &mut jets);
        for i in 0..n {
            q3[i] = self.k[i] * (theta_d[i] - qd[i]) - jets[i].d1;
        }
        cholesky_solve_factored(n, &m, &mut q3[..]);
        Ok(())
    }
}

/// M' = M + diag(rotor) for the `params` of the link side (rotor 0 on elastic joints).
fn add_rotor_inertia_of(params: &[LinkParams<f64>; MAX_DOF], n: usize, m: &mut crate::dynamics::JointMatrix) {
    for i in 0..n {
        m[i][i] += params[i].rotor;
    }
}
