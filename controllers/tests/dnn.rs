//! Paper A eqs. (9)–(17), (23): the network, the back-propagated `Λⱼᵀ w` and the projection.
//! Heap matrices (DMatrix) are allowed here to build the explicit Kronecker products.

use controllers::dnn::{Dnn, DnnParams, PaperDnn, project_ball};
use nalgebra::{DMatrix, DVector, SMatrix, SVector};

type Small = Dnn<3, 4, 5, 2>;

fn small_params() -> DnnParams {
    DnnParams {
        init_scale: 0.8,
        init_seed: 42,
        ..DnnParams::default()
    }
}

/// Column-major vec(·) of a fixed matrix as a DVector.
fn vec_of<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> DVector<f64> {
    DVector::from_iterator(R * C, m.iter().copied())
}

fn dmat<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> DMatrix<f64> {
    DMatrix::from_iterator(R, C, m.iter().copied())
}

fn dvec<const N: usize>(v: &SVector<f64, N>) -> DVector<f64> {
    DVector::from_iterator(N, v.iter().copied())
}

fn tanh_jacobian(act: &DVector<f64>) -> DMatrix<f64> {
    DMatrix::from_diagonal(&act.map(|a| 1.0 - a * a))
}

#[test]
fn forward_matches_eq_9_written_out() {
    let net = Small::new(small_params());
    let x = SVector::<f64, 3>::new(0.3, -1.2, 0.7);
    let fwd = net.forward(&x);
    // Φ̂ = V₂ᵀ tanh(V₁ᵀ tanh(V₀ᵀ x)), computed with heap matrices.
    let h1 = (dmat(net.v0()).transpose() * dvec(&x)).map(f64::tanh);
    let h2 = (dmat(net.v1()).transpose() * &h1).map(f64::tanh);
    let out = dmat(net.v2()).transpose() * &h2;
    for i in 0..2 {
        assert!((fwd.output[i] - out[i]).abs() < 1e-14);
    }
    assert!(fwd.output.norm() > 1e-3, "non-trivial output");
}

#[test]
fn backprop_equals_explicit_kronecker_construction_eq_17() {
    let net = Small::new(small_params());
    let x = SVector::<f64, 3>::new(0.5, -0.4, 1.1);
    let w = SVector::<f64, 2>::new(0.9, -1.7);
    let fwd = net.forward(&x);
    let prod = net.backprop(&fwd, &w);

    let v1 = dmat(net.v1());
    let v2 = dmat(net.v2());
    let phi1 = dvec(&fwd.act1); // φ̂₁ (L1)
    let phi2 = dvec(&fwd.act2); // φ̂₂ (L2)
    let d1 = tanh_jacobian(&phi1);
    let d2 = tanh_jacobian(&phi2);
    // Ξ_j = ∏_{l=j+1}^{←k} V̂_lᵀ φ̂'_l ; Ξ₂ = I.
    let xi2 = DMatrix::<f64>::identity(2, 2);
    let xi1 = v2.transpose() * &d2;
    let xi0 = &xi1 * v1.transpose() * &d1;
    // Λ_j = Ξ_j (I_{L_{j+1}} ⊗ φ̂_jᵀ), Λ₀ = Ξ₀ (I_{L1} ⊗ xᵀ).
    let lam0 = &xi0 * DMatrix::<f64>::identity(4, 4).kronecker(&dvec(&x).transpose());
    let lam1 = &xi1 * DMatrix::<f64>::identity(5, 5).kronecker(&phi1.transpose());
    let lam2 = &xi2 * DMatrix::<f64>::identity(2, 2).kronecker(&phi2.transpose());
    assert_eq!(lam0.shape(), (2, 12));
    assert_eq!(lam1.shape(), (2, 20));
    assert_eq!(lam2.shape(), (2, 10));
    let wd = dvec(&w);
    let cases = [
        (lam0.transpose() * &wd, vec_of(&prod.layer0)),
        (lam1.transpose() * &wd, vec_of(&prod.layer1)),
        (lam2.transpose() * &wd, vec_of(&prod.layer2)),
    ];
    for (explicit, fast) in cases {
        let err = (&explicit - &fast).amax();
        assert!(err < 1e-13, "Kronecker vs backprop mismatch {err}");
        assert!(explicit.amax() > 1e-3);
    }
    // Eq. (15) identity: Ṽᵀ φ̂ = (I ⊗ φ̂ᵀ) vec(Ṽ).
    let lhs = v2.transpose() * &phi2;
    let rhs = DMatrix::<f64>::identity(2, 2).kronecker(&phi2.transpose()) * vec_of(net.v2());
    assert!((lhs - rhs).amax() < 1e-14);
}

#[test]
fn lambda_is_the_jacobian_of_the_output_wrt_the_weights() {
    // Λⱼ = ∂Φ̂/∂vec(V̂ⱼ): check wᵀΛⱼ against central finite differences of wᵀΦ̂.
    let params = small_params();
    let net = Small::new(params.clone());
    let x = SVector::<f64, 3>::new(-0.2, 0.8, 0.4);
    let w = SVector::<f64, 2>::new(1.3, 0.6);
    let prod = net.backprop(&net.forward(&x), &w);
    let h = 1e-6;
    let f = |n: &Small| w.dot(&n.forward(&x).output);
    for idx in 0..12 {
        let (mut p, mut m) = (*net.v0(), *net.v0());
        p[idx] += h;
        m[idx] -= h;
        let np = Small::with_weights(params.clone(), p, *net.v1(), *net.v2());
        let nm = Small::with_weights(params.clone(), m, *net.v1(), *net.v2());
        let fd = (f(&np) - f(&nm)) / (2.0 * h);
        assert!((fd - prod.layer0[idx]).abs() < 1e-8, "layer0[{idx}]");
    }
    for idx in 0..20 {
        let (mut p, mut m) = (*net.v1(), *net.v1());
        p[idx] += h;
        m[idx] -= h;
        let np = Small::with_weights(params.clone(), *net.v0(), p, *net.v2());
        let nm = Small::with_weights(params.clone(), *net.v0(), m, *net.v2());
        let fd = (f(&np) - f(&nm)) / (2.0 * h);
        assert!((fd - prod.layer1[idx]).abs() < 1e-8, "layer1[{idx}]");
    }
}

#[test]
fn adaptation_moves_the_output_against_w() {
    // Eq. (23) with the Lyapunov sign: Φ̂ changes, to first order, by −dt Σ ΛⱼΓΛⱼᵀ w, so wᵀΔΦ̂ < 0.
    let mut net = PaperDnn::new(DnnParams::default());
    let x = SVector::<f64, 14>::from_fn(|i, _| 0.1 * i as f64 - 0.6);
    let w = SVector::<f64, 7>::from_column_slice(&[0.5, -1.0, 0.2, 0.8, -0.3, 0.1, 0.4]);
    let before = net.forward(&x);
    net.adapt(&before, &w, 1e-4);
    let after = net.forward(&x);
    let change = w.dot(&(after.output - before.output));
    assert!(change < -1e-6, "wᵀΔΦ̂ = {change}");
}

#[test]
fn projection_is_identity_inside_and_tangent_on_the_boundary() {
    let theta = SMatrix::<f64, 2, 2>::new(3.0, 0.0, 4.0, 0.0); // ‖θ‖ = 5
    let outward = SMatrix::<f64, 2, 2>::new(1.0, 1.0, 1.0, 0.0);
    // Inside (bound 6): unchanged.
    assert_eq!(project_ball(&theta, &outward, 6.0), outward);
    // On the boundary (bound 5), pointing outward: the normal component is removed.
    let p = project_ball(&theta, &outward, 5.0);
    assert!(theta.dot(&p).abs() < 1e-14);
    assert!((p - outward).norm() > 0.1);
    // Pointing inward on the boundary: unchanged.
    let inward = -outward;
    assert_eq!(project_ball(&theta, &inward, 5.0), inward);
}

#[test]
fn projection_keeps_every_layer_inside_the_ball() {
    let params = DnnParams {
        weight_bound: 2.0,
        init_scale: 0.5,
        ..DnnParams::default()
    };
    let mut net = PaperDnn::new(params);
    let x = SVector::<f64, 14>::from_fn(|i, _| (i as f64).sin());
    let w = SVector::<f64, 7>::from_element(-50.0);
    let mut reached = [false; 3];
    for _ in 0..5000 {
        let fwd = net.forward(&x);
        net.adapt(&fwd, &w, 1e-3);
        for (j, n) in net.weight_norms().into_iter().enumerate() {
            assert!(n <= 2.0 + 1e-12, "layer {j} norm {n}");
            if n > 2.0 - 1e-6 {
                reached[j] = true;
            }
        }
    }
    assert!(reached[2], "the output layer was driven to the bound");
}

#[test]
fn initial_weights_are_deterministic_and_nonzero() {
    let a = PaperDnn::new(DnnParams::default());
    let b = PaperDnn::new(DnnParams::default());
    assert_eq!(a, b);
    let c = PaperDnn::new(DnnParams {
        init_seed: 7,
        ..DnnParams::default()
    });
    assert_ne!(a, c);
    for n in a.weight_norms() {
        assert!(n > 0.1 && n < 10.0);
    }
}

#[test]
fn adaptation_gain_bound_bounds_the_explicit_gain() {
    // ‖Σⱼ γⱼ ΛⱼΛⱼᵀ‖₂ ≤ Dnn::adaptation_gain_bound, with Λⱼ built from Kronecker products.
    let params = DnnParams {
        learning_rates: [0.5, 2.0, 1.5],
        ..small_params()
    };
    let net = Small::new(params.clone());
    for x in [
        SVector::<f64, 3>::new(0.5, -0.4, 1.1),
        SVector::<f64, 3>::new(-2.0, 0.1, 0.3),
    ] {
        let fwd = net.forward(&x);
        let (v1, v2) = (dmat(net.v1()), dmat(net.v2()));
        let (phi1, phi2) = (dvec(&fwd.act1), dvec(&fwd.act2));
        let xi1 = v2.transpose() * tanh_jacobian(&phi2);
        let xi0 = &xi1 * v1.transpose() * tanh_jacobian(&phi1);
        let lam0 = &xi0 * DMatrix::<f64>::identity(4, 4).kronecker(&dvec(&x).transpose());
        let lam1 = &xi1 * DMatrix::<f64>::identity(5, 5).kronecker(&phi1.transpose());
        let lam2 = DMatrix::<f64>::identity(2, 2).kronecker(&phi2.transpose());
        let [g0, g1, g2] = params.learning_rates;
        let gain = &lam0 * lam0.transpose() * g0
            + &lam1 * lam1.transpose() * g1
            + &lam2 * lam2.transpose() * g2;
        let exact = gain.symmetric_eigenvalues().max();
        let bound = net.adaptation_gain_bound(&fwd);
        assert!(exact > 0.0 && exact <= bound, "{exact} > {bound}");
    }
}
