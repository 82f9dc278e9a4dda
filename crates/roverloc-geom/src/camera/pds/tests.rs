//! Tests of the PDS3 / Mars 2020 readers, including round trips on the real mission models in
//! `shared/data/vo` (skipped with a message when the folder is absent).

use std::path::Path;

use nalgebra::{UnitQuaternion, Vector2, Vector3};

use super::*;
use crate::camera::linearize::{Coverage, LinearizeOptions};
use crate::camera::{CameraModel, grid_round_trip, numeric_jacobian, shared_data_dir};

/// A trimmed MSL label, with a value wrapped onto a continuation line.
const MSL_LABEL: &str = r#"PDS_VERSION_ID                    = PDS3
/* CAMERA_MODEL DATA ELEMENTS */
GROUP                             = GEOMETRIC_CAMERA_MODEL_PARMS
  MODEL_TYPE                      = CAHVOR
  MODEL_COMPONENT_ID              = ("C","A","H","V","O","R")
  MODEL_COMPONENT_1               = (0.920061,0.344876,-1.88112)
  MODEL_COMPONENT_2               = (0.880773,-0.00456061,
                                     0.473499)
  MODEL_COMPONENT_3               = (112.837,305.601,59.7532)
  MODEL_COMPONENT_4               = (-34.6375,0.211975,329.032)
  MODEL_COMPONENT_5               = (0.880773,-0.00456361,0.473499)
  MODEL_COMPONENT_6               = (0.0,0.000130128,0.00637786)
  REFERENCE_COORD_SYSTEM_NAME     = "ROVER_NAV_FRAME"
END_GROUP                         = GEOMETRIC_CAMERA_MODEL_PARMS
GROUP                             = SUBFRAME_REQUEST_PARMS
  LINES                           = 1024
  LINE_SAMPLES                    = 1024
END_GROUP                         = SUBFRAME_REQUEST_PARMS
OBJECT                            = IMAGE
  LINES                           = 256
  LINE_SAMPLES                    = 256
END_OBJECT                        = IMAGE
END
"#;

#[test]
fn parses_msl_label_with_continuation_lines() {
    let m = parse_pds_label(MSL_LABEL, Path::new("x.LBL")).unwrap();
    assert_eq!(m.reference_frame.as_deref(), Some("ROVER_NAV_FRAME"));
    assert_eq!(m.group, "GEOMETRIC_CAMERA_MODEL_PARMS");
    let Camera::Cahvor(c) = &m.camera else {
        panic!("not CAHVOR")
    };
    assert_eq!((c.width, c.height), (256, 256));
    assert_eq!(c.a.z, 0.473499);
    assert_eq!(c.r.z, 0.00637786);
}

#[test]
fn parses_cahvore_label_type_and_parameter() {
    let text = MSL_LABEL
        .replace(
            "MODEL_TYPE                      = CAHVOR",
            "MODEL_TYPE = CAHVORE",
        )
        .replace(
            "  REFERENCE_COORD_SYSTEM_NAME",
            "  MODEL_COMPONENT_7 = (0.001,0.002,-0.003)\n  MODEL_COMPONENT_8 = 3\n  \
             MODEL_COMPONENT_9 = 0.25\n  REFERENCE_COORD_SYSTEM_NAME",
        );
    let m = parse_pds_label(&text, Path::new("x.LBL")).unwrap();
    let Camera::Cahvore(c) = &m.camera else {
        panic!("not CAHVORE")
    };
    assert_eq!(c.cahvore_type, CahvoreType::General);
    assert_eq!(c.linearity, 0.25);
    assert_eq!(c.e.z, -0.003);
    // Type 2 fixes P = 0 whatever the parameter says (JPL rule).
    let t2 = text.replace("MODEL_COMPONENT_8 = 3", "MODEL_COMPONENT_8 = 2");
    let Camera::Cahvore(c) = parse_pds_label(&t2, Path::new("x.LBL")).unwrap().camera else {
        panic!()
    };
    assert_eq!((c.cahvore_type, c.linearity), (CahvoreType::Fisheye, 0.0));
    let bad = text.replace("MODEL_COMPONENT_8 = 3", "MODEL_COMPONENT_8 = 7");
    let err = parse_pds_label(&bad, Path::new("x.LBL")).unwrap_err();
    assert!(format!("{err}").contains("MODEL_COMPONENT_8"), "{err}");
}

#[test]
fn label_errors_name_file_line_and_field() {
    let bad = MSL_LABEL.replace("(112.837,305.601,59.7532)", "(112.837,abc,59.7532)");
    let err = parse_pds_label(&bad, Path::new("cam.LBL")).unwrap_err();
    let msg = format!("{err}");
    assert!(
        msg.contains("cam.LBL:9") && msg.contains("MODEL_COMPONENT_3") && msg.contains("abc"),
        "{msg}"
    );
    let short = MSL_LABEL.replace("(0.0,0.000130128,0.00637786)", "(0.0,0.000130128)");
    let err = parse_pds_label(&short, Path::new("cam.LBL")).unwrap_err();
    assert!(
        matches!(
            err,
            CameraError::Parse {
                line: Some(12),
                problem: ParseProblem::WrongLength {
                    expected: 3,
                    got: 2
                },
                ..
            }
        ),
        "{err}"
    );
    let missing = MSL_LABEL.replace(
        "  MODEL_COMPONENT_5               = (0.880773,-0.00456361,0.473499)\n",
        "",
    );
    let err = parse_pds_label(&missing, Path::new("cam.LBL")).unwrap_err();
    assert!(
        format!("{err}").contains("GEOMETRIC_CAMERA_MODEL_PARMS.MODEL_COMPONENT_5"),
        "{err}"
    );
    let no_image = MSL_LABEL.replace(
        "OBJECT                            = IMAGE",
        "OBJECT = OTHER",
    );
    let err = parse_pds_label(&no_image, Path::new("cam.LBL")).unwrap_err();
    assert!(format!("{err}").contains("IMAGE.LINE_SAMPLES"), "{err}");
    let unterminated = MSL_LABEL.replace(
        "(0.920061,0.344876,-1.88112)",
        "(0.920061,0.344876,-1.88112",
    );
    let err = parse_pds_label(&unterminated, Path::new("cam.LBL")).unwrap_err();
    assert!(
        matches!(
            err,
            CameraError::Parse {
                problem: ParseProblem::Unterminated,
                ..
            }
        ),
        "{err}"
    );
    let unsupported = MSL_LABEL.replace("= CAHVOR\n", "= PSPH\n");
    let err = parse_pds_label(&unsupported, Path::new("cam.LBL")).unwrap_err();
    assert!(format!("{err}").contains("PSPH"), "{err}");
}

const M20_JSON: &str = r#"{
  "subframe_rect": [2545.0, 1.0, 2576.0, 1936.0],
  "scale_factor": 2,
  "dimension": "(1288,968)",
  "camera_model_type": "CAHVORE",
  "camera_model_component_list": "(0.57409,0.460145,-1.94506);(-0.811535,0.532626,0.240282);(-824.337,-1223.95,0.351512);(-496.164,321.169,1666.04);(-0.811482,0.533042,0.23954);(0.000000424,0.0517186,-0.0187155);(0.000000012,0.00000003,-0.000000003);2;0.0"
}"#;

#[test]
fn parses_m20_metadata_and_names_bad_fields() {
    let m = parse_m20_metadata(M20_JSON, Path::new("m.json")).unwrap();
    let Camera::Cahvore(c) = &m.camera else {
        panic!("not CAHVORE")
    };
    assert_eq!((c.width, c.height), (1288, 968));
    assert_eq!((c.cahvore_type, c.linearity), (CahvoreType::Fisheye, 0.0));
    assert_eq!(c.e.x, 0.000000012);
    let w = m.window().unwrap();
    assert_eq!(
        (w.x0, w.y0, w.scale, w.width, w.height),
        (2544.0, 0.0, 2.0, 1288, 968)
    );
    let bad = M20_JSON.replace(";2;0.0", ";9;0.0");
    let err = parse_m20_metadata(&bad, Path::new("m.json")).unwrap_err();
    let msg = format!("{err}");
    assert!(
        msg.contains("m.json:6") && msg.contains("camera_model_component_list"),
        "{msg}"
    );
    let short = M20_JSON.replace(";2;0.0", "");
    let err = parse_m20_metadata(&short, Path::new("m.json")).unwrap_err();
    assert!(matches!(
        err,
        CameraError::Parse {
            problem: ParseProblem::WrongLength {
                expected: 9,
                got: 7
            },
            ..
        }
    ));
    let no_dim = M20_JSON.replace("\"dimension\"", "\"dim\"");
    let err = parse_m20_metadata(&no_dim, Path::new("m.json")).unwrap_err();
    assert!(matches!(err, CameraError::MissingField { ref field, .. } if field == "dimension"));
}

/// Round trip, camera-frame form and Jacobians of one real model; returns the max error.
fn check_real_model(name: &str, cam: &Camera) -> f64 {
    let (err, n) = grid_round_trip(cam, 1, &[1.0, 20.0]).unwrap_or_else(|e| panic!("{name}: {e}"));
    let (w, h) = cam.image_size();
    println!(
        "{name}: {} {w}x{h}: max round-trip error {err:.3e} px over {n} projections",
        cam.model_name()
    );
    assert!(err < 1e-6, "{name}: {err}");
    // The camera-frame form reproduces the reference-frame projection.
    let (cam_frame, T_cam_ref) = match cam {
        Camera::Cahvor(m) => (
            Camera::Cahvor(m.to_camera_frame()),
            m.camera_pose().inverse(),
        ),
        Camera::Cahvore(m) => (
            Camera::Cahvore(m.to_camera_frame()),
            m.camera_pose().inverse(),
        ),
        Camera::Cahv(m) => (Camera::Cahv(m.to_camera_frame()), m.camera_pose().inverse()),
        _ => unreachable!(),
    };
    for px in [
        Vector2::new(0.0, 0.0),
        Vector2::new(w as f64 - 1.0, h as f64 / 2.0),
    ] {
        let p_ref = cam.unproject_ray(&px).unwrap().at(5.0);
        let back = cam_frame.project(&(T_cam_ref * p_ref)).unwrap();
        assert!(
            (back - px).norm() < 1e-6,
            "{name}: camera frame {back} vs {px}"
        );
        let (_, j) = cam.project_with_jacobian(&p_ref).unwrap();
        let jn = numeric_jacobian(cam, &p_ref, 1e-5).unwrap();
        assert!((j - jn).norm() < 1e-6 * j.norm(), "{name}: {j} vs {jn}");
    }
    // Linearization for rectification works on the real model, both coverages.
    for coverage in [Coverage::Full, Coverage::Inner] {
        let opts = LinearizeOptions {
            coverage,
            ..LinearizeOptions::default()
        };
        let lin = cam
            .linearized(&opts)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        lin.to_pinhole(1e-9)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
    }
    err
}

#[test]
fn real_msl_labels_round_trip() {
    let Some(dir) = shared_data_dir("vo/msl_curiosityvo_sol0555") else {
        return;
    };
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("lbl")))
        .collect();
    files.sort();
    assert_eq!(files.len(), 41, "expected the 41 labels of the data set");
    let mut worst: f64 = 0.0;
    for f in &files {
        let m = read_pds_label(f).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(m.reference_frame.as_deref(), Some("ROVER_NAV_FRAME"));
        assert_eq!(m.camera.image_size(), (256, 256));
        let name = f.file_name().unwrap().to_string_lossy().to_string();
        worst = worst.max(check_real_model(&name, &m.camera));
        if f == &files[0] {
            let Camera::Cahvor(c) = &m.camera else {
                panic!()
            };
            let k = c.intrinsics().unwrap();
            let skew = c.cahv().to_pinhole(f64::INFINITY).map(|_| ());
            println!(
                "{name}: h_c {:.3} v_c {:.3} h_s {:.3} v_s {:.3} H'.V' {:.2e} (pinhole: {skew:?}, strict: {})",
                k.hc,
                k.vc,
                k.hs,
                k.vs,
                k.h_dot_v(),
                c.cahv()
                    .to_pinhole(1e-6)
                    .map_or_else(|e| e.to_string(), |_| "ok".to_string())
            );
        }
        // The model is for the 256 x 256 image: principal point near its centre.
        let Camera::Cahvor(c) = &m.camera else {
            panic!("{name}: not CAHVOR")
        };
        let k = c.intrinsics().unwrap();
        assert!(
            (k.hc - 127.5).abs() < 10.0 && (k.vc - 127.5).abs() < 10.0,
            "{name}: {k:?}"
        );
    }
    println!(
        "MSL sol 555: {} labels, worst round-trip error {worst:.3e} px",
        files.len()
    );
}

#[test]
fn real_m20_metadata_round_trip() {
    let Some(dir) = shared_data_dir("vo/m20_navcam_cahvore") else {
        return;
    };
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.to_string_lossy().ends_with("-metadata.json"))
        .collect();
    files.sort();
    assert_eq!(files.len(), 2);
    for f in &files {
        let m = read_m20_metadata(f).unwrap_or_else(|e| panic!("{e}"));
        let name = f.file_name().unwrap().to_string_lossy().to_string();
        let Camera::Cahvore(c) = &m.camera else {
            panic!("{name}: not CAHVORE")
        };
        assert_eq!((c.cahvore_type, c.linearity), (CahvoreType::Fisheye, 0.0));
        assert_eq!(m.camera.image_size(), (1288, 968));
        check_real_model(&name, &m.camera);
        // The metadata model is in the delivered image's pixels: the CAHV (linear-part) ray of
        // the image centre is camera_vector.
        let centre = c.cahv().unproject(&Vector2::new(643.5, 483.5)).unwrap();
        let cv = m.camera_vector.unwrap().normalize();
        let angle = centre.angle(&cv);
        println!(
            "{name}: centre ray vs camera_vector {:.4}°",
            angle.to_degrees()
        );
        assert!(
            angle < 0.05f64.to_radians(),
            "{name}: {}°",
            angle.to_degrees()
        );
        // Undoing the window puts the principal point near the centre of the 5120 x 3840 sensor.
        let Camera::Cahvore(full) = m.full_frame_camera().unwrap() else {
            panic!()
        };
        let k = full.intrinsics().unwrap();
        println!(
            "{name}: full frame h_c {:.1} v_c {:.1} h_s {:.1} v_s {:.1}",
            k.hc, k.vc, k.hs, k.vs
        );
        assert!(
            (k.hc - 2559.5).abs() < 100.0 && (k.vc - 1919.5).abs() < 100.0,
            "{name}: {k:?}"
        );
        assert!((k.hs - 2958.0).abs() < 30.0, "{name}: {k:?}");
    }
}

/// The rover-frame group of an MSL label (trimmed), and a site group after it.
const MSL_FRAMES: &str = r#"PDS_VERSION_ID                    = PDS3
GROUP                             = ROVER_COORD_SYSTEM_PARMS
  COORDINATE_SYSTEM_NAME          = "ROVER_NAV_FRAME"
  ORIGIN_OFFSET_VECTOR            = (-54.2933,-14.2779,-0.605081)
  ORIGIN_ROTATION_QUATERNION      = (0.994417,0.0430043,-0.0164292,
                                     0.094946)
  REFERENCE_COORD_SYSTEM_NAME     = "SITE_FRAME"
END_GROUP                         = ROVER_COORD_SYSTEM_PARMS
GROUP                             = SITE_COORD_SYSTEM_PARMS
  COORDINATE_SYSTEM_NAME          = "SITE_FRAME"
  ORIGIN_OFFSET_VECTOR            = (-160.251,-227.231,0.527351)
  ORIGIN_ROTATION_QUATERNION      = (1.0,0.0,0.0,0.0)
  REFERENCE_COORD_SYSTEM_NAME     = "SITE_FRAME"
END_GROUP                         = SITE_COORD_SYSTEM_PARMS
END
"#;

#[test]
fn parses_frame_states() {
    let p = Path::new("x.LBL");
    let rover = parse_pds_frame(MSL_FRAMES, p, "ROVER_NAV_FRAME").unwrap();
    assert_eq!(rover.reference, "SITE_FRAME");
    assert_eq!(rover.offset, Vector3::new(-54.2933, -14.2779, -0.605081));
    let q = rover.rotation.quaternion();
    assert!((q.w - 0.994417).abs() < 1e-5 && (q.k - 0.094946).abs() < 1e-5);
    // R_site_rover maps the rover's x axis: a yaw of 2·atan2(0.095, 0.994) ≈ 10.9° east of
    // site north, a few degrees of pitch and roll.
    let (roll, pitch, yaw) = rover.rotation.euler_angles();
    assert!(
        (yaw.to_degrees() - 10.9).abs() < 0.3,
        "yaw {}",
        yaw.to_degrees()
    );
    assert!(roll.abs() < 0.1 && pitch.abs() < 0.1);
    let site = parse_pds_frame(MSL_FRAMES, p, "SITE_FRAME").unwrap();
    assert_eq!(site.rotation, UnitQuaternion::identity());
}

#[test]
fn frame_errors_name_the_field() {
    let p = Path::new("x.LBL");
    let missing = parse_pds_frame(MSL_FRAMES, p, "RSM_HEAD_FRAME").unwrap_err();
    assert!(missing.to_string().contains("RSM_HEAD_FRAME"), "{missing}");
    let short = MSL_FRAMES.replace("(1.0,0.0,0.0,0.0)", "(1.0,0.0,0.0)");
    let e = parse_pds_frame(&short, p, "SITE_FRAME").unwrap_err();
    assert!(e.to_string().contains("ORIGIN_ROTATION_QUATERNION"), "{e}");
    let not_unit = MSL_FRAMES.replace("(1.0,0.0,0.0,0.0)", "(2.0,0.0,0.0,0.0)");
    let e = parse_pds_frame(&not_unit, p, "SITE_FRAME").unwrap_err();
    assert!(e.to_string().contains("unit quaternion"), "{e}");
    let no_ref = MSL_FRAMES.replace("  REFERENCE_COORD_SYSTEM_NAME     = \"SITE_FRAME\"\nEND_GROUP                         = ROVER", "END_GROUP                         = ROVER");
    let e = parse_pds_frame(&no_ref, p, "ROVER_NAV_FRAME").unwrap_err();
    assert!(e.to_string().contains("REFERENCE_COORD_SYSTEM_NAME"), "{e}");
}
