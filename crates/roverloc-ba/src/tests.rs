//! Engine tests on small seeded synthetic scenes: Jacobians against central differences,
//! convergence (dense and sparse), robust losses, covariance against the dense normal matrix,
//! Monte-Carlo precision, pose priors, rigs and determinism.

use nalgebra::{DMatrix, Matrix2, Matrix2x3, Matrix2x6, Matrix6, Vector2, Vector3, Vector6};
use roverloc_geom::lie::Se3;

use crate::layout::{Layout, opt};
use crate::residual::{BalCamera, CameraModel, pose_prior, reprojection};
use crate::testing::{perturb, scene};
use crate::*;

#[test]
fn bal_model_jacobians_match_central_differences() {
    let m = BalCamera;
    let params = [480.0, -0.12, 0.03];
    let p_cam = Vector3::new(0.3, -0.2, -4.0);
    let mut J = Matrix2x3::zeros();
    let mut Jk = [0.0; 6];
    m.project(&params, &p_cam, Some((&mut J, &mut Jk)));
    let h = 1e-6;
    for c in 0..3 {
        let mut a = p_cam;
        let mut b = p_cam;
        a[c] += h;
        b[c] -= h;
        let fd = (m.project(&params, &a, None) - m.project(&params, &b, None)) / (2.0 * h);
        assert!(
            (fd - J.column(c)).norm() < 1e-6 * (1.0 + fd.norm()),
            "p_cam {c}"
        );
    }
    for k in 0..3 {
        let hk = h * params[k].abs().max(1.0);
        let mut a = params;
        let mut b = params;
        a[k] += hk;
        b[k] -= hk;
        let fd = (m.project(&a, &p_cam, None) - m.project(&b, &p_cam, None)) / (2.0 * hk);
        let an = Vector2::new(Jk[2 * k], Jk[2 * k + 1]);
        assert!((fd - an).norm() < 1e-6 * (1.0 + fd.norm()), "param {k}");
    }
}

#[test]
fn reprojection_jacobians_match_central_differences_through_plus() {
    let m = BalCamera;
    let params = [480.0, -0.12, 0.03];
    let T_ref_world = Se3::exp(&Vector6::new(0.2, -0.1, 0.3, 0.1, 0.4, -0.2));
    let T_cam_ref = Se3::exp(&Vector6::new(0.3, 0.0, 0.05, 0.02, -0.03, 0.01));
    let p_world = T_ref_world
        .inverse()
        .transform_point(&Vector3::new(0.4, 0.2, -5.0));
    let pixel = Vector2::new(10.0, -7.0);
    let W = Matrix2::new(1.3, 0.2, 0.0, 0.8);
    for rig in [None, Some(&T_cam_ref)] {
        let mut Jp = Matrix2x6::zeros();
        let mut Jx = Matrix2x3::zeros();
        let mut Jk = [0.0; 6];
        let eval = |T: &Se3, p: &Vector3<f64>, k: &[f64]| {
            reprojection::evaluate(&m, k, T, rig, p, &pixel, Some(&W), None)
        };
        reprojection::evaluate(
            &m,
            &params,
            &T_ref_world,
            rig,
            &p_world,
            &pixel,
            Some(&W),
            Some((&mut Jp, &mut Jx, &mut Jk)),
        );
        let h = 1e-6;
        for c in 0..6 {
            let mut d = Vector6::zeros();
            d[c] = h;
            let fd = (eval(&T_ref_world.plus(&d), &p_world, &params)
                - eval(&T_ref_world.plus(&-d), &p_world, &params))
                / (2.0 * h);
            assert!(
                (fd - Jp.column(c)).norm() < 1e-5 * (1.0 + fd.norm()),
                "pose {c}"
            );
        }
        for c in 0..3 {
            let mut d = Vector3::zeros();
            d[c] = h;
            let fd = (eval(&T_ref_world, &(p_world + d), &params)
                - eval(&T_ref_world, &(p_world - d), &params))
                / (2.0 * h);
            assert!(
                (fd - Jx.column(c)).norm() < 1e-5 * (1.0 + fd.norm()),
                "point {c}"
            );
        }
        for k in 0..3 {
            let hk = h * params[k].abs().max(1.0);
            let mut a = params;
            let mut b = params;
            a[k] += hk;
            b[k] -= hk;
            let fd =
                (eval(&T_ref_world, &p_world, &a) - eval(&T_ref_world, &p_world, &b)) / (2.0 * hk);
            let an = Vector2::new(Jk[2 * k], Jk[2 * k + 1]);
            assert!((fd - an).norm() < 1e-5 * (1.0 + fd.norm()), "param {k}");
        }
    }
}

#[test]
fn pose_prior_jacobian_matches_central_differences() {
    let T = Se3::exp(&Vector6::new(0.5, -0.3, 0.2, 0.6, -0.4, 0.9));
    let T_prior = Se3::exp(&Vector6::new(0.4, -0.1, 0.25, 0.3, -0.2, 1.1));
    let W = Matrix6::from_fn(|i, j| {
        if i == j {
            2.0
        } else if j > i {
            0.1
        } else {
            0.0
        }
    });
    let mut J = Matrix6::zeros();
    pose_prior::evaluate(&T, &T_prior, &W, Some(&mut J));
    let h = 1e-6;
    for c in 0..6 {
        let mut d = Vector6::zeros();
        d[c] = h;
        let fd = (pose_prior::evaluate(&T.plus(&d), &T_prior, &W, None)
            - pose_prior::evaluate(&T.plus(&-d), &T_prior, &W, None))
            / (2.0 * h);
        assert!((fd - J.column(c)).norm() < 1e-7, "column {c}");
    }
}

fn rms_pose_error(a: &Problem<BalCamera>, b: &Problem<BalCamera>) -> f64 {
    a.poses
        .iter()
        .zip(&b.poses)
        .map(|(x, y)| x.T_ref_world.minus(&y.T_ref_world).norm())
        .fold(0.0, f64::max)
}

#[test]
fn converges_on_noise_free_scene_dense_and_sparse() {
    let truth = scene(5, 30, 0.0, 1);
    let mut results = Vec::new();
    for solver in [
        LinearSolver::Dense,
        LinearSolver::Sparse,
        LinearSolver::Iterative,
    ] {
        let mut p = truth.clone();
        perturb(&mut p, 0.01, 0.05, 2);
        let opts = SolverOptions {
            linear_solver: solver,
            max_iterations: 100,
            function_tolerance: 1e-12,
            ..Default::default()
        };
        let s = solve(&mut p, &opts).unwrap();
        assert_eq!(s.linear_solver, solver);
        assert!(s.initial_cost > 1e2, "{}", s.initial_cost);
        assert!(
            s.final_cost < 1e-12,
            "{solver:?}: final cost {}",
            s.final_cost
        );
        assert_eq!(s.termination, Termination::Converged);
        results.push(s.final_cost);
        // Reprojections are exact again (the gauge is free, so compare pixels, not poses).
        for o in &p.observations {
            let u = crate::testing::project(&p, o.camera, &p.points[o.point].p_world);
            assert!((u - o.pixel).norm() < 1e-6);
        }
    }
}

#[test]
fn robust_losses_downweight_outliers() {
    let truth = scene(4, 40, 0.0, 3);
    for loss in [Loss::Huber(1.0), Loss::Cauchy(1.0), Loss::SoftL1(1.0)] {
        let mut p = truth.clone();
        p.poses[0].constant = true;
        p.points[0].constant = true;
        // Gross outliers on 5 % of the observations.
        for (i, o) in p.observations.iter_mut().enumerate() {
            if i % 20 == 7 {
                o.pixel += Vector2::new(40.0, -30.0);
            }
        }
        let mut l2 = p.clone();
        perturb(&mut p, 0.002, 0.01, 4);
        perturb(&mut l2, 0.002, 0.01, 4);
        let robust = solve(
            &mut p,
            &SolverOptions {
                loss,
                max_iterations: 100,
                ..Default::default()
            },
        )
        .unwrap();
        solve(
            &mut l2,
            &SolverOptions {
                max_iterations: 100,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(robust.final_cost < robust.initial_cost);
        // The robust solution is much closer to the truth than the least-squares one.
        let (er, el) = (rms_pose_error(&p, &truth), rms_pose_error(&l2, &truth));
        assert!(er < 0.2 * el, "{loss:?}: robust {er:e} vs l2 {el:e}");
    }
}

/// A gauge-fixed scene: priors on cameras 0 and 1 (σ 1 cm / 1 mrad).
fn gauge_fixed_scene(sigma_px: f64, seed: u64) -> (Problem<BalCamera>, Problem<BalCamera>) {
    let truth = scene(4, 12, 0.0, seed);
    let mut p = scene(4, 12, sigma_px, seed);
    let cov = Matrix6::from_diagonal(&Vector6::new(1e-4, 1e-4, 1e-4, 1e-6, 1e-6, 1e-6));
    for c in 0..2 {
        p.pose_priors
            .push(PosePrior::new(c, truth.poses[c].T_ref_world, &cov).unwrap());
    }
    (truth, p)
}

/// Dense Jacobian of all residuals over all unknowns, in the layout's order (cameras, points).
fn dense_jacobian(p: &Problem<BalCamera>) -> DMatrix<f64> {
    let layout = Layout::new(p);
    let n = layout.n_unknowns();
    let m = 2 * p.observations.len() + 6 * p.pose_priors.len();
    let mut J = DMatrix::zeros(m, n);
    for (o, obs) in p.observations.iter().enumerate() {
        let cam = &p.cameras[obs.camera];
        let mut Jp = Matrix2x6::zeros();
        let mut Jx = Matrix2x3::zeros();
        let mut Jk = [0.0; 6];
        reprojection::evaluate(
            &BalCamera,
            &p.intrinsics[cam.intrinsics].params,
            &p.poses[cam.pose].T_ref_world,
            cam.T_cam_ref.as_ref(),
            &p.points[obs.point].p_world,
            &obs.pixel,
            obs.sqrt_info.as_ref(),
            Some((&mut Jp, &mut Jx, &mut Jk)),
        );
        if let Some(v) = opt(layout.pose_var[cam.pose]) {
            J.view_mut((2 * o, layout.var_offset[v]), (2, 6))
                .copy_from(&Jp);
        }
        if let Some(v) = opt(layout.intr_var[cam.intrinsics]) {
            let base = layout.var_offset[v] + layout.intr_sub[cam.intrinsics];
            for k in 0..3 {
                J[(2 * o, base + k)] = Jk[2 * k];
                J[(2 * o + 1, base + k)] = Jk[2 * k + 1];
            }
        }
        if let Some(j) = opt(layout.point_var[obs.point]) {
            J.view_mut((2 * o, layout.n_cam_scalar + 3 * j), (2, 3))
                .copy_from(&Jx);
        }
    }
    let r0 = 2 * p.observations.len();
    for (i, pr) in p.pose_priors.iter().enumerate() {
        let mut Jr = Matrix6::zeros();
        pose_prior::evaluate(
            &p.poses[pr.pose].T_ref_world,
            &pr.T_ref_world,
            &pr.sqrt_info,
            Some(&mut Jr),
        );
        if let Some(v) = opt(layout.pose_var[pr.pose]) {
            J.view_mut((r0 + 6 * i, layout.var_offset[v]), (6, 6))
                .copy_from(&Jr);
        }
    }
    J
}

#[test]
fn camera_covariance_matches_inverse_of_dense_normal_matrix() {
    let (_, mut p) = gauge_fixed_scene(0.5, 5);
    solve(&mut p, &SolverOptions::default()).unwrap();
    let prec = covariance(
        &p,
        &CovarianceOptions {
            scale_by_variance_factor: false,
            ..Default::default()
        },
    )
    .unwrap();
    let J = dense_jacobian(&p);
    let N = J.transpose() * &J;
    let Ninv = N.cholesky().expect("normal matrix SPD").inverse();
    let layout = Layout::new(&p);
    for (i, c) in prec.poses.iter().enumerate() {
        let c = c.unwrap();
        let o = layout.var_offset[layout.pose_var[i] as usize];
        let reference = Ninv.view((o, o), (6, 6)).into_owned();
        let rel = (c - &reference).norm() / reference.norm();
        assert!(rel < 1e-6, "pose {i}: relative difference {rel:e}");
    }
    for (i, c) in prec.intrinsics.iter().enumerate() {
        let c = c.as_ref().unwrap();
        let o = layout.var_offset[layout.intr_var[i] as usize] + layout.intr_sub[i];
        let reference = Ninv.view((o, o), (3, 3)).into_owned();
        let rel = (c - &reference).norm() / reference.norm();
        assert!(rel < 1e-6, "intrinsics {i}: relative difference {rel:e}");
    }
    let points = point_covariances(
        &p,
        &CovarianceOptions {
            scale_by_variance_factor: false,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(points.len(), p.points.len());
    for (i, c) in points.iter().enumerate() {
        let c = c.unwrap();
        let o = layout.n_cam_scalar + 3 * layout.point_var[i] as usize;
        let reference = Ninv.view((o, o), (3, 3)).into_owned();
        let rel = (c - &reference).norm() / reference.norm();
        assert!(rel < 1e-6, "point {i}: relative difference {rel:e}");
    }
    // The joint pose covariance holds the same marginals and the cross blocks of N⁻¹.
    let (offsets, joint) = crate::joint_pose_covariance(
        &p,
        &CovarianceOptions {
            scale_by_variance_factor: false,
            ..Default::default()
        },
    )
    .unwrap();
    for (i, oi) in offsets.iter().enumerate() {
        for (k, ok) in offsets.iter().enumerate() {
            let (Some(oi), Some(ok)) = (oi, ok) else {
                assert!(prec.poses[i].is_none() || prec.poses[k].is_none());
                continue;
            };
            let (ri, rk) = (
                layout.var_offset[layout.pose_var[i] as usize],
                layout.var_offset[layout.pose_var[k] as usize],
            );
            let reference = Ninv.view((ri, rk), (6, 6)).into_owned();
            let got = joint.view((*oi, *ok), (6, 6)).into_owned();
            let rel = (got - &reference).norm() / Ninv.view((ri, ri), (6, 6)).norm();
            assert!(rel < 1e-6, "poses {i}, {k}: relative difference {rel:e}");
        }
    }
    // σ̂0² is 2F/(m − n).
    let scaled = covariance(&p, &CovarianceOptions::default()).unwrap();
    assert!(scaled.redundancy > 0);
    assert!(scaled.variance_factor > 0.05 && scaled.variance_factor < 1.0);
}

#[test]
fn monte_carlo_spread_matches_predicted_sigma() {
    // 100 noisy replicas (σ = 1 px) of one scene (priors on cameras 0 and 1 fix the datum,
    // intrinsics known): the sample covariance of camera 3's pose error matches the predicted
    // a-priori covariance (σ0 = 1) in trace to within sampling error.
    let trials = 100;
    let mut truth = scene(4, 40, 0.0, 9);
    for k in truth.intrinsics.iter_mut() {
        k.constant = true;
    }
    let cov = Matrix6::from_diagonal(&Vector6::new(1e-4, 1e-4, 1e-4, 1e-6, 1e-6, 1e-6));
    for c in 0..2 {
        truth
            .pose_priors
            .push(PosePrior::new(c, truth.poses[c].T_ref_world, &cov).unwrap());
    }
    let mut sample = Matrix6::zeros();
    let mut predicted = Matrix6::zeros();
    for t in 0..trials {
        let mut p = truth.clone();
        p.observations = scene_with_noise(&truth, 1.0, 5000 + t);
        // The priors are observations too: draw them from their covariance.
        let mut rng = <rand::rngs::StdRng as rand::SeedableRng>::seed_from_u64(9000 + t);
        let n = rand_distr::Normal::new(0.0, 1.0).unwrap();
        for pr in p.pose_priors.iter_mut() {
            let z = Vector6::from_fn(|i, _| {
                rand_distr::Distribution::sample(&n, &mut rng) * cov[(i, i)].sqrt()
            });
            pr.T_ref_world = truth.poses[pr.pose].T_ref_world.plus(&z);
        }
        let opts = SolverOptions {
            function_tolerance: 1e-12,
            ..Default::default()
        };
        solve(&mut p, &opts).unwrap();
        if t == 0 {
            let c = CovarianceOptions {
                scale_by_variance_factor: false,
                ..Default::default()
            };
            predicted = covariance(&p, &c).unwrap().poses[3].unwrap();
        }
        let e = p.poses[3].T_ref_world.minus(&truth.poses[3].T_ref_world);
        sample += e * e.transpose();
    }
    sample /= trials as f64;
    let ratio = sample.trace() / predicted.trace();
    assert!(ratio > 0.7 && ratio < 1.3, "spread / predicted = {ratio}");
}

fn scene_with_noise(truth: &Problem<BalCamera>, sigma: f64, seed: u64) -> Vec<Observation> {
    use rand::SeedableRng;
    use rand_distr::Distribution;
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let n = rand_distr::Normal::new(0.0, sigma).unwrap();
    truth
        .observations
        .iter()
        .map(|o| {
            let mut o = *o;
            o.pixel += Vector2::new(n.sample(&mut rng), n.sample(&mut rng));
            o
        })
        .collect()
}

/// Gauge fixed by constant camera 0 and constant point 0 (scale); noisy observations.
fn datum_scene() -> Problem<BalCamera> {
    let mut p = scene(5, 25, 0.5, 11);
    p.poses[0].constant = true;
    p.points[0].constant = true;
    p.points[1].constant = true;
    p
}

#[test]
fn pose_prior_with_huge_sigma_reproduces_free_solution_and_tiny_sigma_pins() {
    let base = datum_scene();
    let mut free = base.clone();
    let tight = SolverOptions {
        function_tolerance: 1e-14,
        max_iterations: 100,
        ..Default::default()
    };
    solve(&mut free, &tight).unwrap();
    let T_prior = base.poses[2]
        .T_ref_world
        .plus(&Vector6::new(0.05, -0.02, 0.03, 0.01, 0.02, -0.01));
    // σ → ∞.
    let mut loose = base.clone();
    let cov = Matrix6::identity() * 1e12;
    loose
        .pose_priors
        .push(PosePrior::new(2, T_prior, &cov).unwrap());
    solve(&mut loose, &tight).unwrap();
    let d = rms_pose_error(&loose, &free);
    assert!(d < 1e-7, "loose prior moved the solution by {d:e}");
    // σ → 0.
    let mut pinned = base.clone();
    let cov = Matrix6::identity() * 1e-16;
    pinned
        .pose_priors
        .push(PosePrior::new(2, T_prior, &cov).unwrap());
    solve(&mut pinned, &tight).unwrap();
    let d = pinned.poses[2].T_ref_world.minus(&T_prior).norm();
    assert!(d < 1e-7, "tight prior left the pose {d:e} from the prior");
}

#[test]
fn rig_keeps_relative_pose() {
    // Two stereo rigs (left/right 0.3 apart) plus a lone camera; rig members share a pose block.
    let mut p = scene(3, 30, 0.3, 21);
    let T_r_l = Se3::exp(&Vector6::new(-0.3, 0.0, 0.01, 0.0, 0.02, 0.0)); // T_right_rig
    let n_pts = p.points.len();
    for rig in 0..2 {
        let c = p.cameras.len();
        p.cameras.push(Camera {
            pose: rig,
            intrinsics: rig,
            T_cam_ref: Some(T_r_l),
        });
        for j in 0..n_pts {
            let u = crate::testing::project(&p, c, &p.points[j].p_world);
            p.observations
                .push(Observation::new(c, j, u + Vector2::new(0.2, -0.1)));
        }
    }
    p.poses[2].constant = true;
    p.points[0].constant = true;
    perturb(&mut p, 0.005, 0.02, 22);
    let s = solve(&mut p, &SolverOptions::default()).unwrap();
    assert!(s.final_cost < s.initial_cost);
    for (left, right) in [(0, 3), (1, 4)] {
        let rel = p.T_cam_world(right) * p.T_cam_world(left).inverse();
        let d = rel.minus(&T_r_l).norm();
        assert!(d < 1e-9, "relative pose drifted by {d:e}");
    }
}

#[test]
fn shared_and_constant_intrinsics() {
    // All cameras share one intrinsics block; the engine handles several entries per block.
    let truth = scene(4, 20, 0.0, 31);
    let mut p = truth.clone();
    for c in p.cameras.iter_mut() {
        c.intrinsics = 0;
    }
    for o in 0..p.observations.len() {
        let ob = p.observations[o];
        p.observations[o].pixel =
            crate::testing::project(&p, ob.camera, &p.points[ob.point].p_world);
    }
    let exact = p.clone();
    perturb(&mut p, 0.005, 0.02, 32);
    let s = solve(
        &mut p,
        &SolverOptions {
            max_iterations: 100,
            function_tolerance: 1e-12,
            ..Default::default()
        },
    )
    .unwrap();
    assert!(s.final_cost < 1e-10, "{}", s.final_cost);
    assert!((p.intrinsics[0].params[0] - exact.intrinsics[0].params[0]).abs() < 1e-3 * 500.0);
    // Constant intrinsics stay bit-identical.
    let mut q = exact.clone();
    q.intrinsics[0].constant = true;
    perturb(&mut q, 0.005, 0.02, 33);
    let f0 = q.intrinsics[0].params.clone();
    solve(&mut q, &SolverOptions::default()).unwrap();
    assert_eq!(q.intrinsics[0].params, f0);
}

#[test]
fn same_bits_for_any_thread_count() {
    let mut base = scene(6, 300, 0.5, 41);
    perturb(&mut base, 0.01, 0.05, 42);
    let mut runs = Vec::new();
    for threads in [1, 2, 3] {
        let mut p = base.clone();
        let s = solve(
            &mut p,
            &SolverOptions {
                num_threads: threads,
                loss: Loss::Huber(1.0),
                ..Default::default()
            },
        )
        .unwrap();
        runs.push((s.final_cost.to_bits(), p));
    }
    for r in &runs[1..] {
        assert_eq!(r.0, runs[0].0);
        assert_eq!(r.1, runs[0].1);
    }
}

#[test]
fn invalid_input_is_an_error() {
    let mut p = scene(2, 3, 0.0, 51);
    p.observations[1].point = 99;
    assert!(matches!(
        solve(&mut p, &SolverOptions::default()),
        Err(SolveError::Problem(ProblemError::IndexOutOfRange {
            index: 1,
            ..
        }))
    ));
    let mut p = scene(2, 3, 0.0, 51);
    p.points[2].p_world.x = f64::NAN;
    assert!(solve(&mut p, &SolverOptions::default()).is_err());
    let mut p = scene(2, 3, 0.0, 51);
    assert!(matches!(
        solve(
            &mut p,
            &SolverOptions {
                loss: Loss::Huber(-1.0),
                ..Default::default()
            }
        ),
        Err(SolveError::InvalidOptions { .. })
    ));
    assert!(PosePrior::new(0, Se3::identity(), &(-Matrix6::identity())).is_err());
    // Gauge freedom: covariance reports a singular system instead of garbage.
    let p = scene(3, 10, 0.0, 52);
    assert!(covariance(&p, &CovarianceOptions::default()).is_err());
}

#[test]
fn angle_axis_parameterization_reaches_the_same_minimum_with_priors() {
    // Gauge fixed by pose priors, so the minimum is unique: both parameterizations (and their
    // prior Jacobians mapped by the chain rule) must end at the same cost and poses.
    let (_, base) = gauge_fixed_scene(0.5, 31);
    let mut ends = Vec::new();
    for kind in [
        PoseParameterization::RightSe3,
        PoseParameterization::AngleAxisTranslation,
    ] {
        let mut p = base.clone();
        perturb(&mut p, 0.01, 0.05, 32);
        let s = solve(
            &mut p,
            &SolverOptions {
                pose_parameterization: kind,
                function_tolerance: 1e-15,
                max_iterations: 200,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(
            s.final_cost < s.initial_cost * 1e-2,
            "{kind:?}: {} -> {} ({:?})",
            s.initial_cost,
            s.final_cost,
            s.termination
        );
        ends.push((s.final_cost, p));
    }
    let (c0, p0) = &ends[0];
    let (c1, p1) = &ends[1];
    assert!((c0 - c1).abs() <= 1e-9 * c0, "costs {c0} vs {c1}");
    let d = rms_pose_error(p0, p1);
    assert!(d < 1e-6, "poses differ by {d:e}");
}

#[test]
fn iterative_solver_reaches_the_dense_minimum_on_a_noisy_scene() {
    let (_, base) = gauge_fixed_scene(0.7, 41);
    let mut costs = Vec::new();
    for solver in [LinearSolver::Dense, LinearSolver::Iterative] {
        let mut p = base.clone();
        perturb(&mut p, 0.005, 0.02, 42);
        let s = solve(
            &mut p,
            &SolverOptions {
                linear_solver: solver,
                function_tolerance: 1e-14,
                max_iterations: 200,
                pcg: PcgOptions {
                    tolerance: 1e-10,
                    max_iterations: 1000,
                },
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(s.linear_solver, solver);
        assert!(s.final_cost < 0.05 * s.initial_cost, "{solver:?}: {s:?}");
        costs.push(s.final_cost);
    }
    assert!(
        (costs[0] - costs[1]).abs() <= 1e-8 * costs[0],
        "dense {} vs iterative {}",
        costs[0],
        costs[1]
    );
}
