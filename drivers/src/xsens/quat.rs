//! Small quaternion and rotation helpers (Hamilton, (w, x, y, z), R(q) maps body to reference).

/// A quaternion (w, x, y, z).
pub type Quat = [f64; 4];
/// A 3-vector.
pub type Vec3 = [f64; 3];
/// A row-major 3×3 matrix.
pub type Mat3 = [[f64; 3]; 3];

/// The identity rotation.
pub const IDENTITY: Quat = [1.0, 0.0, 0.0, 0.0];

/// Hamilton product a ⊗ b.
pub fn mul(a: Quat, b: Quat) -> Quat {
    protocol::xbus::awinda::quat_mul(a, b)
}

/// Conjugate (the inverse of a unit quaternion).
pub fn conj(q: Quat) -> Quat {
    [q[0], -q[1], -q[2], -q[3]]
}

/// Unit quaternion with non-negative w; identity for a zero or non-finite input.
pub fn normalize(q: Quat) -> Quat {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !n.is_finite() || n < 1e-300 {
        return IDENTITY;
    }
    let s = if q[0] < 0.0 { -1.0 / n } else { 1.0 / n };
    q.map(|v| v * s)
}

/// Rotates v by q: R(q) · v.
pub fn rotate(q: Quat, v: Vec3) -> Vec3 {
    let p = mul(mul(q, [0.0, v[0], v[1], v[2]]), conj(q));
    [p[1], p[2], p[3]]
}

/// Rotates v by the inverse of q: R(q)ᵀ · v.
pub fn rotate_inv(q: Quat, v: Vec3) -> Vec3 {
    rotate(conj(q), v)
}

/// exp of a rotation vector (axis · angle, rad) as a unit quaternion.
pub fn from_rotvec(r: Vec3) -> Quat {
    let angle = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    if angle < 1e-12 {
        return normalize([1.0, r[0] / 2.0, r[1] / 2.0, r[2] / 2.0]);
    }
    let s = (angle / 2.0).sin() / angle;
    [(angle / 2.0).cos(), r[0] * s, r[1] * s, r[2] * s]
}

/// Rotation vector (log) of a unit quaternion, angle in [0, π].
pub fn to_rotvec(q: Quat) -> Vec3 {
    let q = normalize(q);
    let s = (q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if s < 1e-12 {
        return [2.0 * q[1], 2.0 * q[2], 2.0 * q[3]];
    }
    let angle = 2.0 * s.atan2(q[0]);
    let k = angle / s;
    [q[1] * k, q[2] * k, q[3] * k]
}

/// Rotation angle (rad, 0..π) between two orientations.
pub fn angle_between(a: Quat, b: Quat) -> f64 {
    let r = to_rotvec(mul(conj(a), b));
    (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt()
}

/// Spherical interpolation from a (t = 0) to b (t = 1) along the short arc.
pub fn slerp(a: Quat, b: Quat, t: f64) -> Quat {
    let d = to_rotvec(mul(conj(a), b));
    normalize(mul(a, from_rotvec(d.map(|v| v * t))))
}

/// Rotation matrix R(q).
pub fn to_matrix(q: Quat) -> Mat3 {
    let [w, x, y, z] = normalize(q);
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// Unit quaternion of a rotation matrix (Shepperd's method).
pub fn from_matrix(m: Mat3) -> Quat {
    let tr = m[0][0] + m[1][1] + m[2][2];
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [
            0.25 * s,
            (m[2][1] - m[1][2]) / s,
            (m[0][2] - m[2][0]) / s,
            (m[1][0] - m[0][1]) / s,
        ]
    } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
        let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
        [
            (m[2][1] - m[1][2]) / s,
            0.25 * s,
            (m[0][1] + m[1][0]) / s,
            (m[0][2] + m[2][0]) / s,
        ]
    } else if m[1][1] > m[2][2] {
        let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
        [
            (m[0][2] - m[2][0]) / s,
            (m[0][1] + m[1][0]) / s,
            0.25 * s,
            (m[1][2] + m[2][1]) / s,
        ]
    } else {
        let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
        [
            (m[1][0] - m[0][1]) / s,
            (m[0][2] + m[2][0]) / s,
            (m[1][2] + m[2][1]) / s,
            0.25 * s,
        ]
    };
    normalize(q)
}

/// Matrix product a · b.
pub fn mat_mul(a: Mat3, b: Mat3) -> Mat3 {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, cell) in row.iter_mut().enumerate() {
            *cell = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

/// Quaternion of intrinsic Z-Y-X angles: R = R_z(yaw) R_y(pitch) R_x(roll), radians.
pub fn from_zyx(roll: f64, pitch: f64, yaw: f64) -> Quat {
    let qz = [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()];
    let qy = [(pitch / 2.0).cos(), 0.0, (pitch / 2.0).sin(), 0.0];
    let qx = [(roll / 2.0).cos(), (roll / 2.0).sin(), 0.0, 0.0];
    mul(mul(qz, qy), qx)
}

/// Angles (roll α, pitch β, yaw γ) in radians with R = R_z(γ) R_y(β) R_x(α).
pub fn to_zyx(q: Quat) -> Vec3 {
    let m = to_matrix(q);
    let beta = (-m[2][0]).clamp(-1.0, 1.0).asin();
    let alpha = m[2][1].atan2(m[2][2]);
    let gamma = m[1][0].atan2(m[0][0]);
    [alpha, beta, gamma]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zyx_round_trip_and_matrix() {
        let q = from_zyx(0.3, -0.4, 1.2);
        let a = to_zyx(q);
        assert!((a[0] - 0.3).abs() < 1e-12 && (a[1] + 0.4).abs() < 1e-12);
        assert!((a[2] - 1.2).abs() < 1e-12);
        assert!(angle_between(from_matrix(to_matrix(q)), q) < 1e-9);
        let v = rotate(q, [1.0, 2.0, 3.0]);
        let m = to_matrix(q);
        let mv: Vec<f64> = (0..3)
            .map(|i| m[i][0] + 2.0 * m[i][1] + 3.0 * m[i][2])
            .collect();
        for i in 0..3 {
            assert!((v[i] - mv[i]).abs() < 1e-12);
        }
    }

    #[test]
    fn rotvec_and_slerp() {
        let r = [0.2, -0.1, 0.5];
        let back = to_rotvec(from_rotvec(r));
        for i in 0..3 {
            assert!((back[i] - r[i]).abs() < 1e-12);
        }
        let a = from_zyx(0.0, 0.0, 0.0);
        let b = from_zyx(0.0, 0.0, 1.0);
        let m = slerp(a, b, 0.5);
        assert!((to_zyx(m)[2] - 0.5).abs() < 1e-12);
    }
}
