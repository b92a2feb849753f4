//! Spatial (6D) vector algebra after Featherstone, *Rigid Body Dynamics Algorithms* (2008), ch. 2,
//! written here so that the plant shares no kinematics code with the host's D-H synthesis.
//!
//! Conventions: Plücker coordinates, **angular part first**. A motion vector is `(ω, v_O)` (angular
//! velocity, velocity of the body-fixed point at the frame origin), a force vector `(n_O, f)` (moment
//! about the origin, force). A transform `^B X_A` maps motion vectors from frame A to frame B; for
//! a frame B whose pose in A is the isometry `(R, p)` it is `E = Rᵀ`, `r = p` (RBDA eq. 2.24).

use nalgebra::{Isometry3, Matrix3, Matrix6, Vector3, Vector6};

/// Skew-symmetric cross-product matrix: `skew(a) b = a × b`.
#[inline]
pub fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// Spatial motion vector `(ω, v)`: velocity (rad/s, m/s) or acceleration (rad/s², m/s²).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Motion {
    pub ang: Vector3<f64>,
    pub lin: Vector3<f64>,
}

/// Spatial force vector `(n, f)`: moment about the frame origin (N·m) and force (N), or momentum.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Force {
    pub ang: Vector3<f64>,
    pub lin: Vector3<f64>,
}

impl Motion {
    pub const ZERO: Motion = Motion { ang: Vector3::new(0.0, 0.0, 0.0), lin: Vector3::new(0.0, 0.0, 0.0) };

    pub fn new(ang: Vector3<f64>, lin: Vector3<f64>) -> Self {
        Motion { ang, lin }
    }
    pub fn to_vector(&self) -> Vector6<f64> {
        Vector6::new(self.ang.x, self.ang.y, self.ang.z, self.lin.x, self.lin.y, self.lin.z)
    }
    /// Motion cross product `self ×m m` (RBDA eq. 2.31).
    #[inline]
    pub fn cross_motion(&self, m: &Motion) -> Motion {
        Motion { ang: self.ang.cross(&m.ang), lin: self.ang.cross(&m.lin) + self.lin.cross(&m.ang) }
    }
    /// Force cross product `self ×* f` (RBDA eq. 2.32).
    #[inline]
    pub fn cross_force(&self, f: &Force) -> Force {
        Force { ang: self.ang.cross(&f.ang) + self.lin.cross(&f.lin), lin: self.ang.cross(&f.lin) }
    }
    /// Scalar product with a force: power, W.
    #[inline]
    pub fn dot(&self, f: &Force) -> f64 {
        self.ang.dot(&f.ang) + self.lin.dot(&f.lin)
    }
    #[inline]
    pub fn add(&self, o: &Motion) -> Motion {
        Motion { ang: self.ang + o.ang, lin: self.lin + o.lin }
    }
}

impl Force {
    pub const ZERO: Force = Force { ang: Vector3::new(0.0, 0.0, 0.0), lin: Vector3::new(0.0, 0.0, 0.0) };

    pub fn from_vector(v: &Vector6<f64>) -> Self {
        Force { ang: Vector3::new(v[0], v[1], v[2]), lin: Vector3::new(v[3], v[4], v[5]) }
    }
    #[inline]
    pub fn add(&self, o: &Force) -> Force {
        Force { ang: self.ang + o.ang, lin: self.lin + o.lin }
    }
    #[inline]
    pub fn sub(&self, o: &Force) -> Force {
        Force { ang: self.ang - o.ang, lin: self.lin - o.lin }
    }
}

/// Plücker transform `^B X_A`, stored as rotation `E` (A coordinates → B coordinates) and the
/// position `r` of B's origin in A coordinates (RBDA §2.8).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Xform {
    pub e: Matrix3<f64>,
    pub r: Vector3<f64>,
}

impl Xform {
    pub fn identity() -> Self {
        Xform { e: Matrix3::identity(), r: Vector3::zeros() }
    }
    /// `^B X_A` for a frame B whose pose in A is `pose`.
    pub fn from_pose(pose: &Isometry3<f64>) -> Self {
        Xform { e: pose.rotation.to_rotation_matrix().into_inner().transpose(), r: pose.translation.vector }
    }
    /// Frame rotated by `q` about the z axis (revolute joint, RBDA Table 4.1 `rotz`).
    #[inline]
    pub fn rot_z(q: f64) -> Self {
        let (s, c) = q.sin_cos();
        Xform { e: Matrix3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0), r: Vector3::zeros() }
    }
    /// Frame translated by `d` along the z axis (prismatic joint).
    #[inline]
    pub fn trans_z(d: f64) -> Self {
        Xform { e: Matrix3::identity(), r: Vector3::new(0.0, 0.0, d) }
    }
    /// `self · a` = `^C X_A` from `self = ^C X_B` and `a = ^B X_A`.
    #[inline]
    pub fn compose(&self, a: &Xform) -> Xform {
        Xform { e: self.e * a.e, r: a.r + a.e.transpose() * self.r }
    }
    /// `X m`: motion from A to B coordinates.
    #[inline]
    pub fn apply_motion(&self, m: &Motion) -> Motion {
        Motion { ang: self.e * m.ang, lin: self.e * (m.lin - self.r.cross(&m.ang)) }
    }
    /// `Xᵀ f`: force from B back to A coordinates (`^A X_B^*` f).
    #[inline]
    pub fn inv_apply_force(&self, f: &Force) -> Force {
        let lin = self.e.transpose() * f.lin;
        Force { ang: self.e.transpose() * f.ang + self.r.cross(&lin), lin }
    }
    /// The 6×6 motion transform matrix `[E 0; −E r× E]`.
    pub fn matrix(&self) -> Matrix6<f64> {
        let mut x = Matrix6::zeros();
        x.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.e);
        x.fixed_view_mut::<3, 3>(3, 3).copy_from(&self.e);
        x.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-self.e * skew(&self.r)));
        x
    }
    /// `Xᵀ I X`: a symmetric (articulated or rigid) inertia given in B, expressed in A (RBDA
    /// eq. 2.66). Only the symmetric part of `i` is used.
    ///
    /// Written on the 3×3 blocks of `I = [A B; Bᵀ C]`: first rotate into A axes, then shift the
    /// origin by `r`. A motion at A's origin `(ω, v_A)` has `v_B = v_A − r × ω`, so the shift is
    /// `P = [1 0; −r× 1]` and `Pᵀ I P` has blocks
    /// `A' = A − B r× + r× Bᵀ − r× C r×`, `B' = B + r× C`, `C' = C` (r× antisymmetric). The skew
    /// products are written out (18 multiplications each instead of 27) and `r× Bᵀ = −(B r×)ᵀ`.
    #[inline]
    pub fn inertia_to_parent(&self, i: &Matrix6<f64>) -> Matrix6<f64> {
        let e = &self.e;
        let et = e.transpose();
        let a: Matrix3<f64> = i.fixed_view::<3, 3>(0, 0).into_owned();
        let b: Matrix3<f64> = i.fixed_view::<3, 3>(0, 3).into_owned();
        let c: Matrix3<f64> = i.fixed_view::<3, 3>(3, 3).into_owned();
        let ar = et * (a * e);
        let br = et * (b * e);
        let cr = et * (c * e);
        let r = &self.r;
        let rc = skew_mul(r, &cr); // r× C
        let b2 = br + rc;
        let brx = mul_skew(&br, r); // B r×
        let rcrx = mul_skew(&rc, r); // r× C r×
        let a2 = ar - brx - brx.transpose() - rcrx;
        let mut out = Matrix6::zeros();
        out.fixed_view_mut::<3, 3>(0, 0).copy_from(&a2);
        out.fixed_view_mut::<3, 3>(0, 3).copy_from(&b2);
        out.fixed_view_mut::<3, 3>(3, 0).copy_from(&b2.transpose());
        out.fixed_view_mut::<3, 3>(3, 3).copy_from(&cr);
        out
    }
}

/// `M · r×` without forming `r×`: column j of the product is `M · (r× e_j)`.
#[inline]
fn mul_skew(m: &Matrix3<f64>, r: &Vector3<f64>) -> Matrix3<f64> {
    let (c0, c1, c2) = (m.column(0), m.column(1), m.column(2));
    Matrix3::from_columns(&[c1 * r.z - c2 * r.y, c2 * r.x - c0 * r.z, c0 * r.y - c1 * r.x])
}

/// `r× · M`: column j of the product is `r × M_j`.
#[inline]
fn skew_mul(r: &Vector3<f64>, m: &Matrix3<f64>) -> Matrix3<f64> {
    Matrix3::from_columns(&[r.cross(&m.column(0)), r.cross(&m.column(1)), r.cross(&m.column(2))])
}

/// Spatial inertia (about the frame origin, angular first) of a body with mass `m`, centre of mass
/// `c` and inertia tensor `i_o` about the **origin** (RBDA eq. 2.63 with `Ī_O = Ī_C + m c×c×ᵀ`):
/// `[Ī_O  m c×; −m c×  m 1]`.
pub fn rigid_inertia(m: f64, c: &Vector3<f64>, i_o: &Matrix3<f64>) -> Matrix6<f64> {
    let h = skew(&(c * m));
    let mut s = Matrix6::zeros();
    s.fixed_view_mut::<3, 3>(0, 0).copy_from(i_o);
    s.fixed_view_mut::<3, 3>(0, 3).copy_from(&h);
    s.fixed_view_mut::<3, 3>(3, 0).copy_from(&h.transpose());
    s.fixed_view_mut::<3, 3>(3, 3).copy_from(&(Matrix3::identity() * m));
    s
}

/// `I v` for a spatial inertia and a motion vector.
#[inline]
pub fn inertia_mul(i: &Matrix6<f64>, v: &Motion) -> Force {
    Force::from_vector(&(i * v.to_vector()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn some_pose() -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::new(0.3, -0.2, 0.7), UnitQuaternion::from_euler_angles(0.4, -1.1, 2.0))
    }

    #[test]
    fn blockwise_inertia_transform_equals_matrix_product() {
        let x = Xform::from_pose(&some_pose());
        let i = rigid_inertia(
            2.5,
            &Vector3::new(0.1, 0.2, -0.3),
            &Matrix3::new(1.0, 0.1, 0.2, 0.1, 2.0, 0.3, 0.2, 0.3, 3.0),
        );
        let xm = x.matrix();
        let expected = xm.transpose() * i * xm;
        assert!((x.inertia_to_parent(&i) - expected).norm() < 1e-12);
        // And for a general symmetric (articulated) inertia with a full lower-right block.
        let mut ia = i;
        ia[(3, 4)] += 0.3;
        ia[(4, 3)] += 0.3;
        ia[(5, 5)] += 0.7;
        ia[(0, 3)] -= 0.2;
        ia[(3, 0)] -= 0.2;
        assert!((x.inertia_to_parent(&ia) - xm.transpose() * ia * xm).norm() < 1e-12);
    }

    #[test]
    fn force_transform_is_dual_of_motion_transform() {
        let x = Xform::from_pose(&some_pose());
        let m = Motion::new(Vector3::new(0.3, -1.0, 2.0), Vector3::new(1.0, 0.5, -0.2));
        let f = Force { ang: Vector3::new(-0.7, 0.2, 1.1), lin: Vector3::new(0.4, 3.0, -2.0) };
        // Power is frame invariant: (X m)·f_B = m·(Xᵀ f_B).
        assert!((x.apply_motion(&m).dot(&f) - m.dot(&x.inv_apply_force(&f))).abs() < 1e-12);
        assert!((x.matrix() * m.to_vector() - x.apply_motion(&m).to_vector()).norm() < 1e-12);
    }

    #[test]
    fn composition_matches_pose_product() {
        let a = some_pose();
        let b = Isometry3::from_parts(
            Translation3::new(-0.1, 0.4, 0.05),
            UnitQuaternion::from_euler_angles(-0.3, 0.2, 0.9),
        );
        // ^C X_A for C at pose a*b in A equals (^C X_B)(^B X_A).
        let direct = Xform::from_pose(&(a * b));
        let composed = Xform::from_pose(&b).compose(&Xform::from_pose(&a));
        assert!((direct.e - composed.e).norm() < 1e-12 && (direct.r - composed.r).norm() < 1e-12);
    }
}
