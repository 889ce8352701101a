//! A serial chain of 7 revolute joints, each rotating about its own local +z axis after a fixed
//! origin transform from the previous link (the URDF form; Craig modified DH is a special case).
//! Forward kinematics, geometric Jacobians, recursive Newton–Euler and the composite rigid body
//! algorithm, all on the stack.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use super::{Jacobian, JointMatrix, Joints, OriginInertia};

/// A rigid transform as a rotation matrix and a translation (faster to chain than quaternions).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Xf {
    /// Rotation, child axes in parent axes.
    pub r: Matrix3<f64>,
    /// Child origin in parent coordinates.
    pub p: Vector3<f64>,
}

impl Xf {
    /// Identity.
    pub fn identity() -> Self {
        Self {
            r: Matrix3::identity(),
            p: Vector3::zeros(),
        }
    }

    /// Pure translation.
    pub fn translation(x: f64, y: f64, z: f64) -> Self {
        Self {
            r: Matrix3::identity(),
            p: Vector3::new(x, y, z),
        }
    }

    /// URDF `<origin xyz rpy>`: translation, then R = Rz(yaw)·Ry(pitch)·Rx(roll).
    pub fn urdf(xyz: [f64; 3], rpy: [f64; 3]) -> Self {
        let (sr, cr) = rpy[0].sin_cos();
        let (sp, cp) = rpy[1].sin_cos();
        let (sy, cy) = rpy[2].sin_cos();
        let rz = Matrix3::new(cy, -sy, 0.0, sy, cy, 0.0, 0.0, 0.0, 1.0);
        let ry = Matrix3::new(cp, 0.0, sp, 0.0, 1.0, 0.0, -sp, 0.0, cp);
        let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, cr, -sr, 0.0, sr, cr);
        Self {
            r: rz * ry * rx,
            p: Vector3::new(xyz[0], xyz[1], xyz[2]),
        }
    }

    /// Composition `self · o`.
    pub fn mul(&self, o: &Self) -> Self {
        Self {
            r: self.r * o.r,
            p: self.r * o.p + self.p,
        }
    }

    /// `self · Rz(q)`, cheaper than a general product.
    pub fn mul_rot_z(&self, q: f64) -> Self {
        let (s, c) = q.sin_cos();
        let r = &self.r;
        let c0 = r.column(0) * c + r.column(1) * s;
        let c1 = r.column(1) * c - r.column(0) * s;
        Self {
            r: Matrix3::from_columns(&[c0, c1, r.column(2).into_owned()]),
            p: self.p,
        }
    }

    /// As an nalgebra isometry.
    pub fn to_isometry(self) -> Isometry3<f64> {
        let rot = Rotation3::from_matrix_unchecked(self.r);
        Isometry3::from_parts(
            Translation3::from(self.p),
            UnitQuaternion::from_rotation_matrix(&rot),
        )
    }
}

/// The fixed part of a 7-joint chain: `origins[i]` is link i's joint frame in link i-1's frame
/// (link 0 = base) before the joint rotation Rz(q_i).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Chain {
    pub origins: [Xf; 7],
}

impl Chain {
    /// Link-to-parent transforms at `q`: `local[i]` = origins[i] · Rz(q_i).
    pub fn local(&self, q: &Joints) -> [Xf; 7] {
        let mut out = [Xf::identity(); 7];
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.origins[i].mul_rot_z(q[i]);
        }
        out
    }

    /// Base-to-link transforms at `q` (link frames 1..7).
    pub fn frames(&self, q: &Joints) -> [Xf; 7] {
        let local = self.local(q);
        let mut out = [Xf::identity(); 7];
        let mut acc = Xf::identity();
        for i in 0..7 {
            acc = acc.mul(&local[i]);
            out[i] = acc;
        }
        out
    }
}

/// Geometric Jacobian of a point `p` (base coordinates) rigidly attached to link 7, in base axes.
pub(crate) fn jacobian_of_point(frames: &[Xf; 7], p: &Vector3<f64>) -> Jacobian {
    let mut j = Jacobian::zeros();
    for (i, f) in frames.iter().enumerate() {
        let z = f.r.column(2).into_owned();
        let v = z.cross(&(p - f.p));
        j.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
        j.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
    }
    j
}

/// Rotate both halves of a base-axes Jacobian into a frame with rotation `r` (frame axes in base
/// axes): `blockdiag(Rᵀ, Rᵀ)·J`.
pub(crate) fn jacobian_in_frame(j: &Jacobian, r: &Matrix3<f64>) -> Jacobian {
    let rt = r.transpose();
    let mut out = Jacobian::zeros();
    out.fixed_view_mut::<3, 7>(0, 0)
        .copy_from(&(rt * j.fixed_view::<3, 7>(0, 0)));
    out.fixed_view_mut::<3, 7>(3, 0)
        .copy_from(&(rt * j.fixed_view::<3, 7>(3, 0)));
    out
}

/// Recursive Newton–Euler inverse dynamics: joint torques for `(q, dq, ddq)` under the base
/// acceleration `gravity` (e.g. (0, 0, -9.81)). `bodies[i]` is link i+1's inertia about its own
/// frame origin.
pub(crate) fn rnea(
    chain: &Chain,
    bodies: &[OriginInertia; 7],
    q: &Joints,
    dq: &Joints,
    ddq: &Joints,
    gravity: &Vector3<f64>,
) -> Joints {
    let local = chain.local(q);
    let z = Vector3::z();
    // Forward pass: velocities and accelerations of each link frame, in its own axes.
    let mut w = Vector3::zeros();
    let mut dw = Vector3::zeros();
    // A fictitious upward acceleration of the base accounts for gravity.
    let mut a = -gravity;
    let mut f_body = [Vector3::zeros(); 7];
    let mut n_body = [Vector3::zeros(); 7];
    for i in 0..7 {
        let rt = local[i].r.transpose();
        let p = &local[i].p;
        let a_new = rt * (a + dw.cross(p) + w.cross(&w.cross(p)));
        let w_par = rt * w;
        let w_new = w_par + z * dq[i];
        let dw_new = rt * dw + w_par.cross(&z) * dq[i] + z * ddq[i];
        let b = &bodies[i];
        f_body[i] = a_new * b.m + dw_new.cross(&b.h) + w_new.cross(&w_new.cross(&b.h));
        n_body[i] = b.i_o * dw_new + w_new.cross(&(b.i_o * w_new)) + b.h.cross(&a_new);
        w = w_new;
        dw = dw_new;
        a = a_new;
    }
    // Backward pass: forces and moments transmitted by each joint.
    let mut tau = Joints::zeros();
    let mut f = Vector3::zeros();
    let mut n = Vector3::zeros();
    for i in (0..7).rev() {
        let (fc, nc) = if i + 1 < 7 {
            let r = &local[i + 1].r;
            let rf = r * f;
            (rf, r * n + local[i + 1].p.cross(&rf))
        } else {
            (Vector3::zeros(), Vector3::zeros())
        };
        f = f_body[i] + fc;
        n = n_body[i] + nc;
        tau[i] = n.z;
    }
    tau
}

/// Composite rigid body algorithm: the joint-space inertia matrix M(q), exactly symmetric.
pub(crate) fn crba(chain: &Chain, bodies: &[OriginInertia; 7], q: &Joints) -> JointMatrix {
    let local = chain.local(q);
    // Composite inertias of the subtrees, each in its own link frame.
    let mut comp = *bodies;
    for i in (0..6).rev() {
        let child = comp[i + 1].expressed_in_parent(&local[i + 1].r, &local[i + 1].p);
        comp[i] = comp[i].add(&child);
    }
    let z = Vector3::z();
    let mut m = JointMatrix::zeros();
    for i in 0..7 {
        // Spatial force needed to give subtree i a unit rate of joint i: (n, f) about origin i.
        let c = &comp[i];
        let mut f = z.cross(&c.h);
        let mut n = c.i_o * z;
        m[(i, i)] = n.z;
        for j in (0..i).rev() {
            // Move the force from frame j+1 to frame j.
            let r = &local[j + 1].r;
            let rf = r * f;
            n = r * n + local[j + 1].p.cross(&rf);
            f = rf;
            m[(i, j)] = n.z;
            m[(j, i)] = n.z;
        }
    }
    m
}
