//! `roverloc solve pnp`: every PnP method of `roverloc_geom::pnp` on the harness's `pnp`
//! problems (pixels with K, isotropic σ_px). `default` is the library's default estimator
//! (P3P or SQPnP start + ML refinement, LO-RANSAC with P3P when the problem states `outlier_ratio > 0`
//! or `--ransac always`); the others are the individual solvers, each scored alone.

use std::process::ExitCode;

use anyhow::Result;
use clap::{Args, ValueEnum};
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};
use rand::SeedableRng;
use rand::rngs::StdRng;
use roverloc_geom::lie::Se3;
use roverloc_geom::pnp::{
    absolute_pose::{AbsolutePoseOptions, Observations, PnpInit, estimate_absolute_pose},
    dlt, epnp, ippe, mlpnp, pld, sqpnp, srpnp,
};
use serde_json::{Value, json};

use super::{
    Answer, BatchIo, FieldError, expect_type, field_err, mat3, run_batch, scalar, vec2_list,
    vec3_list,
};

/// PnP methods.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
#[value(rename_all = "snake_case")]
pub(super) enum PnpMethod {
    /// Default estimator: P3P start (+ its planar flip for coplanar points; SQPnP minima for
    /// n < 6 or an implausible cost) + ML refinement (LO-RANSAC + P3P with outliers).
    Default,
    /// SQPnP minima + ML refinement (RANSAC with outliers).
    SqpnpMl,
    /// The seed-003 PLD algorithm alone (DLT → alignment → Huber Lie-algebra refinement).
    Pld,
    /// Seed-003 PLD start + ML refinement (RANSAC with outliers).
    PldMl,
    /// SQPnP alone.
    Sqpnp,
    /// EPnP alone.
    Epnp,
    /// IPPE alone (coplanar points only; the lower-cost of its two poses). Not in `all`.
    Ippe,
    /// EPnP start + ML refinement.
    EpnpMl,
    /// DLT alone.
    Dlt,
    /// SRPnP alone (seed 003's "SRF").
    Srpnp,
    /// MLPnP (seed 003's "ML").
    Mlpnp,
    /// LO-RANSAC with P3P and the final ML refinement, always.
    P3pRansac,
    /// All methods.
    All,
}

impl PnpMethod {
    fn name(self) -> &'static str {
        match self {
            Self::Default => "default",
            Self::SqpnpMl => "sqpnp_ml",
            Self::Pld => "pld",
            Self::PldMl => "pld_ml",
            Self::Sqpnp => "sqpnp",
            Self::Epnp => "epnp",
            Self::Ippe => "ippe",
            Self::EpnpMl => "epnp_ml",
            Self::Dlt => "dlt",
            Self::Srpnp => "srpnp",
            Self::Mlpnp => "mlpnp",
            Self::P3pRansac => "p3p_ransac",
            Self::All => "all",
        }
    }
}

/// When to run RANSAC in the methods that support it.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum RansacWhen {
    /// When the problem's `outlier_ratio` is above zero.
    Auto,
    /// Always.
    Always,
    /// Never.
    Never,
}

/// Arguments of `roverloc solve pnp`.
#[derive(Args, Debug)]
pub(super) struct PnpArgs {
    #[command(flatten)]
    io: BatchIo,
    /// Solver(s) to run; repeat the flag or use `all`.
    #[arg(long, value_enum, default_values_t = [PnpMethod::Default])]
    method: Vec<PnpMethod>,
    /// When to use RANSAC (default, pld_ml and epnp_ml methods).
    #[arg(long, value_enum, default_value_t = RansacWhen::Auto)]
    ransac: RansacWhen,
    /// RANSAC inlier threshold in σ units (the peers use 4 σ).
    #[arg(long, default_value_t = 4.0)]
    threshold_sigmas: f64,
}

/// A PnP problem in the form every method takes (normalized observations with their
/// covariances, unit bearings with their tangent-plane σ).
pub(crate) struct PnpProblem {
    p_world: Vec<Vector3<f64>>,
    obs: Vec<Vector2<f64>>,
    cov: Vec<Matrix2<f64>>,
    bearings: Vec<Vector3<f64>>,
    sigma_rad: Vec<f64>,
    outliers: bool,
}

/// Pixels → normalized coordinates through K (with skew), and the isotropic pixel covariance
/// mapped into normalized units (`K₂⁻¹ σ² K₂⁻ᵀ`).
pub(super) fn normalize_pixels(
    K: &Matrix3<f64>,
    px: &[Vector2<f64>],
    sigma_px: f64,
) -> Result<(Vec<Vector2<f64>>, Matrix2<f64>), FieldError> {
    if !(K[(0, 0)] > 0.0
        && K[(1, 1)] > 0.0
        && K[(2, 2)] == 1.0
        && K[(1, 0)] == 0.0
        && K[(2, 0)] == 0.0
        && K[(2, 1)] == 0.0)
    {
        return Err(field_err(
            "K",
            "must be upper triangular with positive focal lengths and K[2][2] = 1",
        ));
    }
    let Some(Kinv) = K.try_inverse() else {
        return Err(field_err("K", "singular"));
    };
    let k2 = Kinv.fixed_view::<2, 2>(0, 0).into_owned();
    let cov = k2 * k2.transpose() * (sigma_px * sigma_px);
    let obs = px
        .iter()
        .map(|u| {
            let m = Kinv * Vector3::new(u.x, u.y, 1.0);
            Vector2::new(m.x / m.z, m.y / m.z)
        })
        .collect();
    Ok((obs, cov))
}

fn read_pnp(v: &Value) -> Result<PnpProblem, FieldError> {
    expect_type(v, "pnp")?;
    let K = mat3(v, "K")?;
    let p_world = vec3_list(v, "points_world")?;
    let px = vec2_list(v, "points_image")?;
    if px.len() != p_world.len() {
        return Err(field_err(
            "points_image",
            format!(
                "has {} entries but points_world has {}",
                px.len(),
                p_world.len()
            ),
        ));
    }
    let sigma_px = scalar(v, "sigma_px")?;
    if sigma_px <= 0.0 {
        return Err(field_err("sigma_px", "must be positive"));
    }
    let outlier_ratio = v
        .get("outlier_ratio")
        .map_or(Ok(0.0), |x| super::number(x, "outlier_ratio"))?;
    PnpProblem::from_pixels(&K, p_world, &px, sigma_px, outlier_ratio > 0.0)
}

impl PnpProblem {
    /// A problem from pixels of a camera with matrix `K` and isotropic pixel noise σ;
    /// `outliers` turns RANSAC on under [`RansacWhen::Auto`].
    pub(crate) fn from_pixels(
        K: &Matrix3<f64>,
        p_world: Vec<Vector3<f64>>,
        px: &[Vector2<f64>],
        sigma_px: f64,
        outliers: bool,
    ) -> Result<Self, FieldError> {
        let (obs, c) = normalize_pixels(K, px, sigma_px)?;
        let f = (K[(0, 0)] * K[(1, 1)]).sqrt();
        let n = obs.len();
        Ok(PnpProblem {
            bearings: obs
                .iter()
                .map(|m| Vector3::new(m.x, m.y, 1.0).normalize())
                .collect(),
            sigma_rad: vec![sigma_px / f; n],
            cov: vec![c; n],
            p_world,
            obs,
            outliers,
        })
    }
}

fn solve(
    method: &str,
    p: &PnpProblem,
    ransac: RansacWhen,
    threshold: f64,
) -> Result<Answer, String> {
    let use_ransac = match ransac {
        RansacWhen::Auto => p.outliers,
        RansacWhen::Always => true,
        RansacWhen::Never => false,
    };
    let T = pose_by_method(method, p, use_ransac, threshold)?;
    Ok(Answer {
        R: T.r(),
        t: T.translation,
        s: None,
        extra: vec![(
            "ransac",
            json!(
                use_ransac
                    && !matches!(
                        method,
                        "pld" | "sqpnp" | "epnp" | "ippe" | "dlt" | "srpnp" | "mlpnp"
                    )
            ),
        )],
    })
}

/// `T_cam_world` by the method named as in `--method` (`"default"`, `"pld"`, …; anything
/// unknown is MLPnP); `use_ransac` applies to the methods built on the default estimator.
pub(crate) fn pose_by_method(
    method: &str,
    p: &PnpProblem,
    use_ransac: bool,
    threshold: f64,
) -> Result<Se3, String> {
    // A fixed seed per call: results do not depend on the order of the problems.
    let mut rng = StdRng::seed_from_u64(0x524f_5645);
    let obs = Observations::Normalized {
        obs: &p.obs,
        cov: &p.cov,
    };
    let estimator = |init: PnpInit, robust: bool| {
        let mut o = if robust {
            AbsolutePoseOptions::robust(threshold)
        } else {
            AbsolutePoseOptions::default()
        };
        o.init = init;
        o
    };
    let (b, w) = (&p.bearings, &p.p_world);
    let sigma = p.sigma_rad[0];
    let T: Se3 = match method {
        "default" => {
            estimate_absolute_pose(w, obs, &estimator(PnpInit::Auto, use_ransac), &mut rng)
                .map(|e| e.estimate.T_cam_world)
        }
        "sqpnp_ml" => {
            estimate_absolute_pose(w, obs, &estimator(PnpInit::Sqpnp, use_ransac), &mut rng)
                .map(|e| e.estimate.T_cam_world)
        }
        "pld_ml" => estimate_absolute_pose(w, obs, &estimator(PnpInit::Pld, use_ransac), &mut rng)
            .map(|e| e.estimate.T_cam_world),
        "epnp_ml" => {
            estimate_absolute_pose(w, obs, &estimator(PnpInit::Epnp, use_ransac), &mut rng)
                .map(|e| e.estimate.T_cam_world)
        }
        "p3p_ransac" => estimate_absolute_pose(w, obs, &estimator(PnpInit::Sqpnp, true), &mut rng)
            .map(|e| e.estimate.T_cam_world),
        "pld" => pld::pld_pnp(
            b,
            w,
            &pld::PldOptions {
                sigma_rad: sigma,
                ..pld::PldOptions::default()
            },
        )
        .map(|e| e.T_cam_world),
        "sqpnp" => sqpnp::sqpnp(b, w).map(|e| e.T_cam_world),
        "epnp" => epnp::epnp(b, w).map(|e| e.T_cam_world),
        "ippe" => ippe::ippe(b, w).map(|c| c[0].T_cam_world),
        "dlt" => dlt::dlt(b, w).map(|e| e.T_cam_world),
        "srpnp" => srpnp::srpnp(b, w).map(|e| e.T_cam_world),
        _ => mlpnp::mlpnp(
            b,
            w,
            None,
            &mlpnp::MlpnpOptions {
                sigma_rad: sigma,
                ..mlpnp::MlpnpOptions::default()
            },
        )
        .map(|e| e.T_cam_world),
    }
    .map_err(|e| e.to_string())?;
    Ok(T)
}

/// Runs `roverloc solve pnp`.
pub(super) fn run(args: &PnpArgs) -> Result<ExitCode> {
    let methods: Vec<&'static str> = if args.method.contains(&PnpMethod::All) {
        vec![
            "default",
            "pld",
            "pld_ml",
            "sqpnp",
            "epnp",
            "epnp_ml",
            "dlt",
            "srpnp",
            "mlpnp",
            "p3p_ransac",
        ]
    } else {
        args.method.iter().map(|m| m.name()).collect()
    };
    anyhow::ensure!(
        args.threshold_sigmas.is_finite() && args.threshold_sigmas > 0.0,
        "--threshold-sigmas must be positive"
    );
    run_batch(&args.io, &methods, read_pnp, |m, p| {
        solve(m, p, args.ransac, args.threshold_sigmas)
    })
}
