//! Integration tests of roverloc-terrain: analytic attitudes through a GeoTIFF round trip,
//! the search against its brute-force reference, degenerate inputs, ranking.

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use roverloc_geom::rover::RoverModel;
use roverloc_terrain::dem::{Dem, Georef};
use roverloc_terrain::io::geotiff::{decode_dem, encode_dem};
use roverloc_terrain::settle::four_wheel::predict_four_wheel;
use roverloc_terrain::settle::rocker_bogie::predict_rocker_bogie;
use roverloc_terrain::settle::{RoverGeometry, SuspensionOptions};
use roverloc_terrain::sites::rank::{RankOptions, rank};
use roverloc_terrain::sites::search::{
    CellStatus, Model, PoseEval, SearchOptions, SearchResult, brute_force, search,
};
use roverloc_terrain::sites::{Limits, SitesError};

fn geom() -> RoverGeometry {
    RoverGeometry::from_model(&RoverModel::yutu2_like(), &SuspensionOptions::default()).unwrap()
}

fn via_geotiff(dem: Dem) -> Dem {
    decode_dem(&encode_dem(&dem).unwrap()).unwrap()
}

/// A 4 m × 4 m DEM at 2 cm centred on the origin.
fn grid() -> Georef {
    Georef {
        north_edge: 2.0,
        west_edge: -2.0,
        cell: 0.02,
    }
}

#[test]
fn tilted_planes_give_the_analytic_attitude_at_any_heading() {
    let g = geom();
    for (gx, gy) in [(0.1, 0.0), (0.0, -0.08), (0.06, 0.05), (-0.12, 0.03)] {
        let dem = via_geotiff(
            Dem::from_fn(200, 200, grid(), |x, y| Some(1.5 + gx * x + gy * y)).unwrap(),
        );
        for yaw_deg in [0.0, 37.0, 90.0, 165.0, 200.0, -123.0] {
            let yaw = f64::to_radians(yaw_deg);
            let (fwd, right) = ([yaw.cos(), yaw.sin()], [-yaw.sin(), yaw.cos()]);
            let want_p = (gx * fwd[0] + gy * fwd[1]).atan();
            let want_r = (-(gx * right[0] + gy * right[1])).atan();
            let p4 = predict_four_wheel(&dem, &g, 0.1, -0.05, yaw, 4).unwrap();
            assert!(
                (p4.pitch - want_p).abs() < 1e-6,
                "4w pitch {} {want_p}",
                p4.pitch
            );
            assert!(
                (p4.roll - want_r).abs() < 1e-6,
                "4w roll {} {want_r}",
                p4.roll
            );
            let rb = predict_rocker_bogie(&dem, &g, 0.1, -0.05, yaw, 4).unwrap();
            assert!(
                (rb.pitch - want_p).abs() < 1e-3,
                "rb pitch {} {want_p}",
                rb.pitch
            );
            assert!(
                (rb.roll - want_r).abs() < 1e-3,
                "rb roll {} {want_r}",
                rb.roll
            );
            assert!(rb.contact_residual_m.unwrap() < 2e-3);
        }
    }
}

#[test]
fn steps_give_the_analytic_attitude_at_any_heading() {
    let g = geom();
    let h = 0.05;
    for yaw_deg in [0.0, 30.0, 135.0, 250.0] {
        let yaw = f64::to_radians(yaw_deg);
        let (fwd, right) = ([yaw.cos(), yaw.sin()], [-yaw.sin(), yaw.cos()]);
        // Front half raised: tan γp = H/L.
        let front = via_geotiff(
            Dem::from_fn(200, 200, grid(), |x, y| {
                Some(if x * fwd[0] + y * fwd[1] > 0.0 {
                    h
                } else {
                    0.0
                })
            })
            .unwrap(),
        );
        let p = predict_four_wheel(&front, &g, 0.0, 0.0, yaw, 4).unwrap();
        assert!(
            (p.pitch - (h / (2.0 * g.half_wheelbase)).atan()).abs() < 1e-6,
            "{}",
            p.pitch
        );
        assert!(p.roll.abs() < 1e-6);
        // Left half raised: right side down, tan γr = H/W.
        let left = via_geotiff(
            Dem::from_fn(200, 200, grid(), |x, y| {
                Some(if x * right[0] + y * right[1] < 0.0 {
                    h
                } else {
                    0.0
                })
            })
            .unwrap(),
        );
        let p = predict_four_wheel(&left, &g, 0.0, 0.0, yaw, 4).unwrap();
        assert!(
            (p.roll - (h / (2.0 * g.half_track)).atan()).abs() < 1e-6,
            "{}",
            p.roll
        );
        assert!(p.pitch.abs() < 1e-6);
        // The rocker-bogie puts the wheels on the step too: same sign, roll of the pivots.
        let rb = predict_rocker_bogie(&left, &g, 0.0, 0.0, yaw, 4).unwrap();
        assert!(
            (rb.roll - (h / (2.0 * g.half_track)).asin()).abs() < 2e-3,
            "{}",
            rb.roll
        );
    }
}

/// Rough terrain with bumps and holes on a 5 cm grid.
fn rough_dem(seed: u64, rows: usize, cols: usize, holes: usize) -> Dem {
    let mut rng = StdRng::seed_from_u64(seed);
    let g = Georef {
        north_edge: 0.0,
        west_edge: 0.0,
        cell: 0.05,
    };
    let waves: Vec<[f64; 4]> = (0..6)
        .map(|_| {
            [
                rng.random_range(0.5..3.0),
                rng.random_range(0.5..3.0),
                rng.random_range(0.0..6.3),
                rng.random_range(0.005..0.04),
            ]
        })
        .collect();
    let mut dem = Dem::from_fn(rows, cols, g, |x, y| {
        Some(
            0.04 * x
                + waves
                    .iter()
                    .map(|w| w[3] * (w[0] * x + w[1] * y + w[2]).sin())
                    .sum::<f64>(),
        )
    })
    .unwrap();
    let mut e = dem.elevation().to_vec();
    for _ in 0..holes {
        let k = rng.random_range(0..e.len());
        e[k] = f32::NAN;
    }
    dem = Dem::new(rows, cols, g, e).unwrap();
    dem
}

fn same_pose(a: &PoseEval, b: &PoseEval) -> bool {
    a.heading == b.heading
        && a.tan_pitch.to_bits() == b.tan_pitch.to_bits()
        && a.tan_roll.to_bits() == b.tan_roll.to_bits()
        && a.h_ref.to_bits() == b.h_ref.to_bits()
        && a.clearance.to_bits() == b.clearance.to_bits()
        && a.wing_angle.to_bits() == b.wing_angle.to_bits()
        && a.margin.to_bits() == b.margin.to_bits()
}

fn assert_same(a: &SearchResult, b: &SearchResult) {
    assert_eq!(a.status, b.status);
    assert_eq!(a.feasible_headings, b.feasible_headings);
    for (x, y) in a.best.iter().zip(&b.best) {
        match (x, y) {
            (None, None) => {}
            (Some(x), Some(y)) => assert!(same_pose(x, y), "{x:?} {y:?}"),
            _ => panic!("best differs: {x:?} {y:?}"),
        }
    }
}

#[test]
fn search_equals_brute_force_exactly() {
    let g = geom();
    let cases = [
        (
            1,
            Limits {
                max_roughness_m: 0.2,
                max_slope_deg: 30.0,
                min_clearance_m: 0.15,
                ..Limits::default()
            },
        ),
        (
            2,
            Limits {
                yaw_deg: [0.0, 359.0],
                yaw_step_deg: 17.0,
                pitch_deg: [-3.0, 3.0],
                roll_deg: [-1.0, 2.0],
                max_roughness_m: 0.2,
                max_slope_deg: 30.0,
                sun_azimuth_deg: Some(95.0),
                sun_elevation_deg: Some(3.0),
                ..Limits::default()
            },
        ),
    ];
    for (seed, lim) in cases {
        let dem = rough_dem(seed, 76, 84, 4);
        let limits = lim.validate().unwrap();
        let opts = SearchOptions::default();
        let fast = search(&dem, &g, &limits, &opts).unwrap();
        let (slow, all) = brute_force(&dem, &g, &limits, &opts).unwrap();
        assert_same(&fast, &slow);
        let feasible = fast.feasible_cells();
        let masked = fast
            .status
            .iter()
            .filter(|s| **s == CellStatus::Masked)
            .count();
        let none = fast
            .status
            .iter()
            .filter(|s| **s == CellStatus::NoHeading)
            .count();
        // A mixed outcome, so the comparison means something.
        assert!(
            feasible > 50 && none > 50 && masked > 100,
            "{feasible} {none} {masked}"
        );
        assert_eq!(fast.feasible_poses(), all.len() as u64);
        // Any feasible pose re-evaluated by the per-pose model at the cell centre agrees
        // (continuous sampling: to rounding).
        for &(idx, ev) in all.iter().step_by(97) {
            let (x, y) = dem.cell_centre(idx / dem.cols(), idx % dem.cols());
            let p = predict_four_wheel(
                &dem,
                &g,
                x,
                y,
                limits.headings[ev.heading as usize],
                fast.clearance_half_window,
            )
            .unwrap();
            assert!((p.pitch - ev.tan_pitch.atan()).abs() < 1e-9);
            assert!((p.roll - ev.tan_roll.atan()).abs() < 1e-9);
            assert!(
                (p.clearance_m - ev.clearance).abs() < 1e-6,
                "{} {}",
                p.clearance_m,
                ev.clearance
            );
        }
    }
}

#[test]
fn holes_mask_cells_and_degenerate_inputs_are_errors() {
    let g = geom();
    let limits = Limits {
        max_roughness_m: 0.2,
        max_slope_deg: 30.0,
        ..Limits::default()
    }
    .validate()
    .unwrap();
    // A hole in the middle masks the cells whose footprint covers it, not the others.
    let mut dem = rough_dem(3, 70, 70, 0);
    let mut e = dem.elevation().to_vec();
    e[35 * 70 + 35] = f32::NAN;
    dem = Dem::new(70, 70, dem.georef(), e).unwrap();
    let r = search(&dem, &g, &limits, &SearchOptions::default()).unwrap();
    assert_eq!(r.status[35 * 70 + 35], CellStatus::Masked);
    assert!(r.status.iter().any(|s| *s != CellStatus::Masked));
    // All holes: everything masked, no panic.
    let all_nan = Dem::new(70, 70, dem.georef(), vec![f32::NAN; 4900]).unwrap();
    let r = search(&all_nan, &g, &limits, &SearchOptions::default()).unwrap();
    assert!(r.status.iter().all(|s| *s == CellStatus::Masked));
    // A rover larger than the DEM.
    let tiny = rough_dem(3, 20, 20, 0);
    assert!(matches!(
        search(&tiny, &g, &limits, &SearchOptions::default()),
        Err(SitesError::RoverLargerThanDem {
            rows: 20,
            cols: 20,
            ..
        })
    ));
    assert!(predict_four_wheel(&tiny, &g, 0.5, 0.5, 0.0, 2).is_err());
    // Limits with min > max.
    assert!(matches!(
        Limits {
            roll_deg: [1.5, -2.0],
            ..Limits::default()
        }
        .validate(),
        Err(SitesError::BadRange {
            field: "roll_deg",
            ..
        })
    ));
    // The rocker-bogie search on a four-wheel rover is an error.
    let mut four = RoverModel::yutu2_like();
    four.wheels.contacts.drain(2..4);
    let g4 = RoverGeometry::from_model(&four, &SuspensionOptions::default()).unwrap();
    assert!(
        search(
            &dem,
            &g4,
            &limits,
            &SearchOptions {
                model: Model::RockerBogie,
                ..Default::default()
            }
        )
        .is_err()
    );
}

#[test]
fn ranking_returns_distinct_reachable_sites_in_score_order() {
    let g = geom();
    let dem = rough_dem(5, 90, 90, 0);
    let limits = Limits {
        max_roughness_m: 0.2,
        max_slope_deg: 30.0,
        min_clearance_m: 0.1,
        ..Limits::default()
    }
    .validate()
    .unwrap();
    let res = search(&dem, &g, &limits, &SearchOptions::default()).unwrap();
    let start = dem.cell_centre(45, 45);
    let opts = RankOptions {
        k: 4,
        ..Default::default()
    };
    let ranking = rank(&dem, &g, &limits, &res, (start.0, start.1, 0.0), &opts).unwrap();
    assert!(!ranking.sites.is_empty());
    for w in ranking.sites.windows(2) {
        assert!(w[0].score <= w[1].score);
    }
    for (i, a) in ranking.sites.iter().enumerate() {
        assert_eq!(a.rank, i + 1);
        assert!(a.rocker_bogie.is_some());
        assert!(!a.path.is_empty());
        let last = a.path.last().unwrap();
        assert!((last[0] - a.x).hypot(last[1] - a.y) < 0.1);
        for b in &ranking.sites[i + 1..] {
            assert!((a.x - b.x).hypot(a.y - b.y) >= opts.min_separation_m);
        }
        let yaw_deg = a.yaw.to_degrees();
        assert!((161.0 - 1e-9..=169.0 + 1e-9).contains(&yaw_deg));
    }
    assert!(matches!(
        rank(&dem, &g, &limits, &res, (100.0, 0.0, 0.0), &opts),
        Err(SitesError::StartOffDem { .. })
    ));
}
