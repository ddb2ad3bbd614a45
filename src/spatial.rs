//! Spatial algebra: rigid transforms, spatial motions, forces and inertias.
//!
//! Conventions (the crate's, see its top-level docs; shared with Pinocchio):
//! - a spatial **motion** is `(linear, angular)`, a spatial **force** is `(force, torque)`,
//!   both expressed at the origin of the frame they are written in;
//! - `Se3 { rotation: R, translation: p }` written `aMb` maps coordinates in frame `b` to frame
//!   `a`: a point `x_b` becomes `R x_b + p`, so `p` is the origin of `b` seen from `a`;
//! - `Matrix6` forms use the same ordering, linear block first.

use nalgebra::{Matrix3, Matrix6, Rotation3, Unit, Vector3, Vector6};

/// Skew-symmetric matrix `[a]x` such that `[a]x b = a x b`.
#[inline]
pub fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// A rigid transform `aMb` (see the module conventions).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Se3 {
    /// Rotation `aRb`.
    pub rotation: Matrix3<f64>,
    /// Origin of `b` expressed in `a`, in metres.
    pub translation: Vector3<f64>,
}

impl Default for Se3 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Se3 {
    /// The identity transform.
    pub fn identity() -> Self {
        Self { rotation: Matrix3::identity(), translation: Vector3::zeros() }
    }

    /// A transform from its rotation and translation.
    pub fn new(rotation: Matrix3<f64>, translation: Vector3<f64>) -> Self {
        Self { rotation, translation }
    }

    /// A transform from URDF `<origin xyz rpy>`: `R = Rz(yaw) Ry(pitch) Rx(roll)`.
    pub fn from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Self {
        let rotation = Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]).into_inner();
        Self { rotation, translation: Vector3::from(xyz) }
    }

    /// A pure rotation of `angle` radians about the unit `axis`.
    pub fn rotation_about(axis: &Unit<Vector3<f64>>, angle: f64) -> Self {
        Self { rotation: Rotation3::from_axis_angle(axis, angle).into_inner(), translation: Vector3::zeros() }
    }

    /// A pure translation.
    pub fn translation(p: Vector3<f64>) -> Self {
        Self { rotation: Matrix3::identity(), translation: p }
    }

    /// Composition `aMc = aMb * bMc`.
    #[inline]
    pub fn compose(&self, other: &Se3) -> Se3 {
        Se3 {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
        }
    }

    /// Inverse `bMa` of `aMb`.
    #[inline]
    pub fn inverse(&self) -> Se3 {
        let rt = self.rotation.transpose();
        Se3 { rotation: rt, translation: -(rt * self.translation) }
    }

    /// A point in `b` coordinates mapped to `a`.
    #[inline]
    pub fn act_point(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * x + self.translation
    }

    /// A motion in `b` mapped to `a`.
    #[inline]
    pub fn act_motion(&self, m: &Motion) -> Motion {
        let angular = self.rotation * m.angular;
        Motion { linear: self.rotation * m.linear + self.translation.cross(&angular), angular }
    }

    /// A motion in `a` mapped to `b` (action of the inverse, without forming it).
    #[inline]
    pub fn inv_act_motion(&self, m: &Motion) -> Motion {
        let rt = self.rotation.transpose();
        Motion { linear: rt * (m.linear - self.translation.cross(&m.angular)), angular: rt * m.angular }
    }

    /// A force in `b` mapped to `a`.
    #[inline]
    pub fn act_force(&self, f: &Force) -> Force {
        let linear = self.rotation * f.linear;
        Force { linear, angular: self.rotation * f.angular + self.translation.cross(&linear) }
    }

    /// The 6x6 matrix of [`Se3::act_motion`].
    pub fn motion_matrix(&self) -> Matrix6<f64> {
        let mut x = Matrix6::zeros();
        x.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation);
        x.fixed_view_mut::<3, 3>(0, 3).copy_from(&(skew(&self.translation) * self.rotation));
        x.fixed_view_mut::<3, 3>(3, 3).copy_from(&self.rotation);
        x
    }
}

/// A spatial motion (twist or spatial acceleration), linear part first.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Motion {
    /// Linear velocity (m/s) or acceleration (m/s^2) of the frame origin.
    pub linear: Vector3<f64>,
    /// Angular velocity (rad/s) or acceleration (rad/s^2).
    pub angular: Vector3<f64>,
}

impl Motion {
    /// The zero motion.
    pub fn zero() -> Self {
        Self::default()
    }

    /// A motion from its parts.
    pub fn new(linear: Vector3<f64>, angular: Vector3<f64>) -> Self {
        Self { linear, angular }
    }

    /// `self * s` for a scalar `s`.
    #[inline]
    pub fn scale(&self, s: f64) -> Motion {
        Motion { linear: self.linear * s, angular: self.angular * s }
    }

    /// Sum of two motions.
    #[inline]
    pub fn add(&self, other: &Motion) -> Motion {
        Motion { linear: self.linear + other.linear, angular: self.angular + other.angular }
    }

    /// Motion cross product `self x m` (the derivative of a motion in a moving frame).
    #[inline]
    pub fn cross_motion(&self, m: &Motion) -> Motion {
        Motion {
            linear: self.angular.cross(&m.linear) + self.linear.cross(&m.angular),
            angular: self.angular.cross(&m.angular),
        }
    }

    /// Force cross product `self x* f`.
    #[inline]
    pub fn cross_force(&self, f: &Force) -> Force {
        Force {
            linear: self.angular.cross(&f.linear),
            angular: self.angular.cross(&f.angular) + self.linear.cross(&f.linear),
        }
    }

    /// As a 6-vector `(linear, angular)`.
    #[inline]
    pub fn to_vector(&self) -> Vector6<f64> {
        Vector6::new(self.linear.x, self.linear.y, self.linear.z, self.angular.x, self.angular.y, self.angular.z)
    }

    /// From a 6-vector `(linear, angular)`.
    #[inline]
    pub fn from_vector(v: &Vector6<f64>) -> Motion {
        Motion { linear: v.fixed_rows::<3>(0).into(), angular: v.fixed_rows::<3>(3).into() }
    }

    /// Dot product with a force (power, in W).
    #[inline]
    pub fn dot_force(&self, f: &Force) -> f64 {
        self.linear.dot(&f.linear) + self.angular.dot(&f.angular)
    }
}

/// A spatial force (wrench), force first.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Force {
    /// Force in N.
    pub linear: Vector3<f64>,
    /// Torque about the frame origin in N m.
    pub angular: Vector3<f64>,
}

impl Force {
    /// The zero force.
    pub fn zero() -> Self {
        Self::default()
    }

    /// Sum of two forces.
    #[inline]
    pub fn add(&self, other: &Force) -> Force {
        Force { linear: self.linear + other.linear, angular: self.angular + other.angular }
    }

    /// As a 6-vector `(force, torque)`.
    #[inline]
    pub fn to_vector(&self) -> Vector6<f64> {
        Motion { linear: self.linear, angular: self.angular }.to_vector()
    }

    /// From a 6-vector `(force, torque)`.
    #[inline]
    pub fn from_vector(v: &Vector6<f64>) -> Force {
        let m = Motion::from_vector(v);
        Force { linear: m.linear, angular: m.angular }
    }
}

/// Spatial inertia of a rigid body: mass, centre of mass and rotational inertia about it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertia {
    /// Mass in kg.
    pub mass: f64,
    /// Centre of mass in the body frame, in m.
    pub com: Vector3<f64>,
    /// Rotational inertia about the centre of mass, body-frame axes, in kg m^2.
    pub rotational: Matrix3<f64>,
}

impl Default for Inertia {
    fn default() -> Self {
        Self::zero()
    }
}

impl Inertia {
    /// The inertia of nothing (a massless frame).
    pub fn zero() -> Self {
        Self { mass: 0.0, com: Vector3::zeros(), rotational: Matrix3::zeros() }
    }

    /// Momentum `I v` of a body moving with `v` (both in the body frame).
    #[inline]
    pub fn apply(&self, v: &Motion) -> Force {
        let linear = (v.linear - self.com.cross(&v.angular)) * self.mass;
        Force { linear, angular: self.rotational * v.angular + self.com.cross(&linear) }
    }

    /// The same body seen from frame `a`, given `aMb` with `self` expressed in `b`.
    pub fn transformed(&self, a_m_b: &Se3) -> Inertia {
        Inertia {
            mass: self.mass,
            com: a_m_b.act_point(&self.com),
            rotational: a_m_b.rotation * self.rotational * a_m_b.rotation.transpose(),
        }
    }

    /// Two rigidly joined bodies (both expressed in the same frame) as one.
    pub fn combined(&self, other: &Inertia) -> Inertia {
        let mass = self.mass + other.mass;
        if mass <= 0.0 {
            return Inertia { mass: 0.0, com: Vector3::zeros(), rotational: self.rotational + other.rotational };
        }
        let com = (self.com * self.mass + other.com * other.mass) / mass;
        let shift = |i: &Inertia| {
            let d = skew(&(i.com - com));
            i.rotational - d * d * i.mass
        };
        Inertia { mass, com, rotational: shift(self) + shift(other) }
    }

    /// The 6x6 matrix of [`Inertia::apply`].
    pub fn matrix(&self) -> Matrix6<f64> {
        let c = skew(&self.com);
        let m = self.mass;
        let mut out = Matrix6::zeros();
        out.fixed_view_mut::<3, 3>(0, 0).copy_from(&(Matrix3::identity() * m));
        out.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-c * m));
        out.fixed_view_mut::<3, 3>(3, 0).copy_from(&(c * m));
        out.fixed_view_mut::<3, 3>(3, 3).copy_from(&(self.rotational - c * c * m));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn sample_se3() -> Se3 {
        Se3::from_xyz_rpy([0.1, -0.2, 0.3], [0.4, -0.5, 0.6])
    }

    #[test]
    fn inverse_composes_to_identity() {
        let m = sample_se3();
        let id = m.compose(&m.inverse());
        assert_relative_eq!(id.rotation, Matrix3::identity(), epsilon = 1e-15);
        assert_relative_eq!(id.translation, Vector3::zeros(), epsilon = 1e-15);
    }

    #[test]
    fn motion_action_matches_its_matrix_and_inverse() {
        let m = sample_se3();
        let v = Motion::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(-0.3, 0.2, 0.7));
        let a = m.act_motion(&v);
        assert_relative_eq!(a.to_vector(), m.motion_matrix() * v.to_vector(), epsilon = 1e-14);
        assert_relative_eq!(m.inv_act_motion(&a).to_vector(), v.to_vector(), epsilon = 1e-14);
    }

    #[test]
    fn force_action_is_dual_of_motion_action() {
        // Power is frame independent: (aMb v) . (aMb f) = v . f.
        let m = sample_se3();
        let v = Motion::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(-0.3, 0.2, 0.7));
        let f = Force { linear: Vector3::new(0.5, -1.0, 2.0), angular: Vector3::new(0.1, 0.0, -0.4) };
        assert_relative_eq!(m.act_motion(&v).dot_force(&m.act_force(&f)), v.dot_force(&f), epsilon = 1e-13);
    }

    #[test]
    fn inertia_matrix_matches_apply_and_transform() {
        let i = Inertia {
            mass: 2.5,
            com: Vector3::new(0.1, -0.05, 0.2),
            rotational: Matrix3::new(0.3, 0.01, 0.02, 0.01, 0.4, -0.03, 0.02, -0.03, 0.5),
        };
        let v = Motion::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(-0.3, 0.2, 0.7));
        assert_relative_eq!(i.apply(&v).to_vector(), i.matrix() * v.to_vector(), epsilon = 1e-13);
        // Transforming the body is the congruence X^-T I X^-1.
        let m = sample_se3();
        let x_inv = m.inverse().motion_matrix();
        let expected = x_inv.transpose() * i.matrix() * x_inv;
        assert_relative_eq!(i.transformed(&m).matrix(), expected, epsilon = 1e-13);
    }

    #[test]
    fn combined_inertia_adds_matrices() {
        let a = Inertia { mass: 1.0, com: Vector3::new(0.1, 0.0, 0.0), rotational: Matrix3::identity() * 0.1 };
        let b = Inertia { mass: 3.0, com: Vector3::new(0.0, 0.2, -0.1), rotational: Matrix3::identity() * 0.2 };
        assert_relative_eq!(a.combined(&b).matrix(), a.matrix() + b.matrix(), epsilon = 1e-14);
    }
}
