//! Readers for JPL camera models shipped with mission images: PDS3 labels (MER, MSL) and the
//! Mars 2020 raw-image metadata JSON.
//!
//! # PDS3 labels
//! The model is the `GEOMETRIC_CAMERA_MODEL` group (MSL: `GEOMETRIC_CAMERA_MODEL_PARMS`):
//! `MODEL_TYPE` = `CAHV` | `CAHVOR` | `CAHVORE`, `MODEL_COMPONENT_1..4` = C, A, H, V,
//! `_5` = O, `_6` = R, `_7` = E, `_8` = the CAHVORE type T (1, 2, 3), `_9` = its parameter P.
//! `REFERENCE_COORD_SYSTEM_NAME` names the frame of the vectors (MSL Navcam:
//! `ROVER_NAV_FRAME`). The image size is `LINE_SAMPLES` × `LINES` of `OBJECT = IMAGE` (not the
//! request groups, which describe the commanded full frame). The model is expressed for the
//! image as stored (e.g. the 4×4-averaged 256 × 256 MSL VO frames carry a 256 × 256 model).
//!
//! The parser reads the ODL subset these labels use: `KEY = VALUE` statements, values that
//! continue on following lines until parentheses and quotes balance, `/* … */` comments,
//! `GROUP`/`OBJECT` nesting, `END`. Units in angle brackets (`<rad>`) are dropped.
//!
//! # Mars 2020 raw-image metadata
//! `camera_model_component_list` = `"(C);(A);(H);(V);(O);(R);(E);T;P"` (CAHVORE; 6 parts for
//! CAHVOR, 4 for CAHV), `camera_model_type`, `dimension` = `"(width,height)"`,
//! `subframe_rect` = `[first_sample, first_line, width, height]` (1-based, full-frame
//! pixels), `scale_factor` (onboard downsampling).
//!
//! **Which pixels the model describes.** The Mars 2020 Navcam sensor is 5120 × 3840; a
//! delivered product is a `subframe_rect` of it downsampled by `scale_factor`. The model in
//! the metadata is already expressed in the pixel coordinates of the *delivered* image
//! (`dimension`), not of the full frame: for the two files in `shared/data/vo/m20_navcam_cahvore`
//! the ray of the linear (CAHV) part at the image centre ((1288−1)/2, (968−1)/2) equals the
//! metadata's `camera_vector` to 1e-4 (the full CAHVORE ray differs from it by the lens
//! distortion: 6.6° for the sol-670 corner tile), the sol-731 tile (`subframe_rect` = [2545, 1, 2576, 1936],
//! `scale_factor` = 2) has h_c ≈ 17 and h_s ≈ 1476 (half the full-frame focal length of the
//! sol-670 tile, h_s ≈ 2959, whose window is the identity at the top-left). So
//! [`read_m20_metadata`] returns the model as is, and [`M20Metadata::full_frame_camera`]
//! undoes the window to get the full-frame model. To go the other way (a full-frame model to
//! a subframe or downsampled product), use [`ImageWindow`] with `rescaled`:
//! `H_w = (H − (x0 + (s−1)/2) A)/s`, `V_w = (V − (y0 + (s−1)/2) A)/s`, where
//! `x0 = first_sample − 1`, `y0 = first_line − 1`, `s` the scale; C, A, O, R, E unchanged.
//!
//! Errors name the file, the field and (where known) the line.

use std::path::{Path, PathBuf};

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use super::cahv::ImageWindow;
use super::{Cahv, Cahvor, Cahvore, CahvoreType, Camera, CameraError, ParseProblem};

/// Full-frame size of the Mars 2020 engineering cameras (Navcam, Hazcam), pixels.
pub const M20_ECAM_FULL_FRAME: (u32, u32) = (5120, 3840);

/// A camera model read from a PDS3 label.
#[derive(Clone, Debug, PartialEq)]
pub struct PdsCameraModel {
    /// The model, in its reference frame, for the image as stored.
    pub camera: Camera,
    /// `REFERENCE_COORD_SYSTEM_NAME` of the model group, if present.
    pub reference_frame: Option<String>,
    /// Name of the group the model came from.
    pub group: String,
}

/// One `KEY = VALUE` statement of an ODL label.
#[derive(Clone, Debug)]
struct Statement {
    key: String,
    value: String,
    line: usize,
    /// Enclosing GROUP / OBJECT names, outermost first.
    scope: Vec<String>,
}

fn parse_error(path: &Path, line: usize, field: &str, problem: ParseProblem) -> CameraError {
    CameraError::Parse {
        path: path.to_path_buf(),
        line: Some(line),
        field: field.to_string(),
        problem,
    }
}

/// Removes `/* … */` comments, tracking whether a comment stays open at the end of the line.
fn strip_comments(line: &str, in_comment: &mut bool) -> String {
    let mut out = String::with_capacity(line.len());
    let mut rest = line;
    loop {
        if *in_comment {
            match rest.find("*/") {
                Some(i) => {
                    rest = &rest[i + 2..];
                    *in_comment = false;
                }
                None => return out,
            }
        } else {
            match rest.find("/*") {
                Some(i) => {
                    out.push_str(&rest[..i]);
                    rest = &rest[i + 2..];
                    *in_comment = true;
                }
                None => {
                    out.push_str(rest);
                    return out;
                }
            }
        }
    }
}

/// Whether a value is complete: brackets balanced and quotes closed.
fn is_complete(value: &str) -> bool {
    let (mut depth, mut quoted) = (0i32, false);
    for ch in value.chars() {
        match ch {
            '"' => quoted = !quoted,
            '(' | '{' if !quoted => depth += 1,
            ')' | '}' if !quoted => depth -= 1,
            _ => {}
        }
    }
    depth <= 0 && !quoted
}

/// Splits an ODL label into statements.
fn parse_odl(text: &str, path: &Path) -> Result<Vec<Statement>, CameraError> {
    let mut out: Vec<Statement> = Vec::new();
    let mut scope: Vec<String> = Vec::new();
    let mut in_comment = false;
    let mut pending: Option<Statement> = None;
    for (idx, raw) in text.lines().enumerate() {
        let line_no = idx + 1;
        let line = strip_comments(raw, &mut in_comment);
        let trimmed = line.trim();
        if let Some(mut st) = pending.take() {
            st.value.push_str(trimmed);
            if is_complete(&st.value) {
                out.push(st);
            } else {
                pending = Some(st);
            }
            continue;
        }
        if trimmed.is_empty() {
            continue;
        }
        if trimmed == "END" {
            break;
        }
        let Some((key, value)) = trimmed.split_once('=') else {
            continue; // not a statement (e.g. stray text): ignored like other ODL readers
        };
        let key = key.trim().to_string();
        let value = value.trim().to_string();
        match key.as_str() {
            "GROUP" | "OBJECT" => {
                scope.push(value.trim_matches('"').to_string());
                continue;
            }
            "END_GROUP" | "END_OBJECT" => {
                scope.pop();
                continue;
            }
            _ => {}
        }
        let st = Statement {
            key,
            value,
            line: line_no,
            scope: scope.clone(),
        };
        if is_complete(&st.value) {
            out.push(st);
        } else {
            pending = Some(st);
        }
    }
    if let Some(st) = pending {
        return Err(parse_error(
            path,
            st.line,
            &st.key,
            ParseProblem::Unterminated,
        ));
    }
    Ok(out)
}

/// A number, with quotes and a `<unit>` suffix removed.
fn parse_number(text: &str) -> Option<f64> {
    let t = text.trim();
    let t = match t.find('<') {
        Some(i) => &t[..i],
        None => t,
    };
    t.trim().trim_matches('"').trim().parse::<f64>().ok()
}

/// A parenthesised list of exactly `n` numbers.
fn parse_list(text: &str, n: usize) -> Result<Vec<f64>, ParseProblem> {
    let t = text.trim();
    let inner = t
        .strip_prefix('(')
        .and_then(|s| s.strip_suffix(')'))
        .ok_or(ParseProblem::Malformed {
            expected: "a parenthesised list of numbers",
        })?;
    let parts: Vec<&str> = inner.split(',').collect();
    if parts.len() != n {
        return Err(ParseProblem::WrongLength {
            expected: n,
            got: parts.len(),
        });
    }
    parts
        .iter()
        .map(|p| {
            parse_number(p).ok_or_else(|| ParseProblem::NotANumber {
                text: p.trim().to_string(),
            })
        })
        .collect()
}

fn vec3(v: &[f64]) -> Vector3<f64> {
    Vector3::new(v[0], v[1], v[2])
}

/// The state of one coordinate frame in a PDS3 label (a `*_COORD_SYSTEM_PARMS` group of the
/// MSL / MER / M2020 labels, MIPL conventions): where the frame sits in its reference frame.
#[derive(Clone, Debug, PartialEq)]
pub struct PdsFrameState {
    /// `COORDINATE_SYSTEM_NAME`, e.g. `ROVER_NAV_FRAME`.
    pub name: String,
    /// `REFERENCE_COORD_SYSTEM_NAME`, e.g. `SITE_FRAME`.
    pub reference: String,
    /// `ORIGIN_OFFSET_VECTOR`: the frame's origin in the reference frame (metres).
    pub offset: Vector3<f64>,
    /// `ORIGIN_ROTATION_QUATERNION` `(s, x, y, z)` as `R_reference_frame`: it maps vectors
    /// given in the frame into the reference frame (the MIPL definition).
    pub rotation: UnitQuaternion<f64>,
}

/// Reads the state of frame `name` (e.g. `ROVER_NAV_FRAME`) from a PDS3 label file.
///
/// # Errors
/// As [`read_pds_label`]; [`CameraError::MissingField`] when no group describes the frame.
pub fn read_pds_frame(path: &Path, name: &str) -> Result<PdsFrameState, CameraError> {
    let bytes = std::fs::read(path).map_err(|source| CameraError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_pds_frame(&String::from_utf8_lossy(&bytes), path, name)
}

/// Parses the state of frame `name` from PDS3 label text (the first top-level group whose
/// `COORDINATE_SYSTEM_NAME` is `name`); `path` is used in errors only.
///
/// # Errors
/// As [`read_pds_frame`].
pub fn parse_pds_frame(text: &str, path: &Path, name: &str) -> Result<PdsFrameState, CameraError> {
    let statements = parse_odl(text, path)?;
    let unquote = |v: &str| v.trim().trim_matches('"').to_string();
    let group = statements
        .iter()
        .find(|st| {
            st.scope.len() == 1 && st.key == "COORDINATE_SYSTEM_NAME" && unquote(&st.value) == name
        })
        .map(|st| st.scope[0].clone())
        .ok_or_else(|| CameraError::MissingField {
            path: path.to_path_buf(),
            field: format!("a group with COORDINATE_SYSTEM_NAME = \"{name}\""),
        })?;
    let field = |key: &str| {
        statements
            .iter()
            .find(|st| st.scope.len() == 1 && st.scope[0] == group && st.key == key)
            .ok_or_else(|| CameraError::MissingField {
                path: path.to_path_buf(),
                field: format!("{group}.{key}"),
            })
    };
    let list = |key: &str, n: usize| -> Result<Vec<f64>, CameraError> {
        let st = field(key)?;
        parse_list(&st.value, n).map_err(|problem| parse_error(path, st.line, key, problem))
    };
    let offset = vec3(&list("ORIGIN_OFFSET_VECTOR", 3)?);
    let q = list("ORIGIN_ROTATION_QUATERNION", 4)?;
    let quaternion = Quaternion::new(q[0], q[1], q[2], q[3]);
    let norm = quaternion.norm();
    if !(norm - 1.0).abs().is_finite() || (norm - 1.0).abs() > 1e-3 {
        let st = field("ORIGIN_ROTATION_QUATERNION")?;
        return Err(parse_error(
            path,
            st.line,
            "ORIGIN_ROTATION_QUATERNION",
            ParseProblem::Malformed {
                expected: "a unit quaternion (s, x, y, z)",
            },
        ));
    }
    let reference = field("REFERENCE_COORD_SYSTEM_NAME").map(|st| unquote(&st.value))?;
    Ok(PdsFrameState {
        name: name.to_string(),
        reference,
        offset,
        rotation: UnitQuaternion::from_quaternion(quaternion),
    })
}

/// Reads the camera model of a PDS3 label file (detached `.LBL` or attached label).
///
/// # Errors
/// [`CameraError::Io`], [`CameraError::MissingField`], [`CameraError::Parse`] (with line and
/// field), [`CameraError::InvalidParameter`].
pub fn read_pds_label(path: &Path) -> Result<PdsCameraModel, CameraError> {
    let bytes = std::fs::read(path).map_err(|source| CameraError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_pds_label(&String::from_utf8_lossy(&bytes), path)
}

/// Parses the camera model of PDS3 label text; `path` is used in errors only.
///
/// # Errors
/// As [`read_pds_label`].
pub fn parse_pds_label(text: &str, path: &Path) -> Result<PdsCameraModel, CameraError> {
    let statements = parse_odl(text, path)?;
    let in_model =
        |st: &&Statement| st.scope.len() == 1 && st.scope[0].starts_with("GEOMETRIC_CAMERA_MODEL");
    let group = statements
        .iter()
        .find(in_model)
        .map(|st| st.scope[0].clone())
        .ok_or_else(|| CameraError::MissingField {
            path: path.to_path_buf(),
            field: "GEOMETRIC_CAMERA_MODEL".to_string(),
        })?;
    let get = |scope: &[&str], key: &str| -> Result<&Statement, CameraError> {
        statements
            .iter()
            .find(|st| {
                st.key == key
                    && st
                        .scope
                        .iter()
                        .map(String::as_str)
                        .eq(scope.iter().copied())
            })
            .ok_or_else(|| CameraError::MissingField {
                path: path.to_path_buf(),
                field: format!("{}.{key}", scope.join(".")),
            })
    };
    let g = [group.as_str()];
    let model_st = get(&g, "MODEL_TYPE")?;
    let model = model_st.value.trim_matches('"').trim().to_ascii_uppercase();
    let vector = |k: usize| -> Result<Vector3<f64>, CameraError> {
        let key = format!("MODEL_COMPONENT_{k}");
        let st = get(&g, &key)?;
        parse_list(&st.value, 3)
            .map(|v| vec3(&v))
            .map_err(|p| parse_error(path, st.line, &key, p))
    };
    let scalar = |k: usize| -> Result<(f64, &Statement), CameraError> {
        let key = format!("MODEL_COMPONENT_{k}");
        let st = get(&g, &key)?;
        let v = parse_number(&st.value).ok_or_else(|| {
            parse_error(
                path,
                st.line,
                &key,
                ParseProblem::NotANumber {
                    text: st.value.clone(),
                },
            )
        })?;
        Ok((v, st))
    };
    let size_of = |key: &str| -> Result<u32, CameraError> {
        let st = get(&["IMAGE"], key)?;
        parse_number(&st.value)
            .filter(|v| *v >= 1.0 && v.fract() == 0.0 && *v <= u32::MAX as f64)
            .map(|v| v as u32)
            .ok_or_else(|| {
                parse_error(
                    path,
                    st.line,
                    key,
                    ParseProblem::NotANumber {
                        text: st.value.clone(),
                    },
                )
            })
    };
    let width = size_of("LINE_SAMPLES")?;
    let height = size_of("LINES")?;
    let (c, a, h, v) = (vector(1)?, vector(2)?, vector(3)?, vector(4)?);
    let camera = match model.as_str() {
        "CAHV" => Camera::Cahv(Cahv {
            width,
            height,
            c,
            a,
            h,
            v,
        }),
        "CAHVOR" => Camera::Cahvor(Cahvor {
            width,
            height,
            c,
            a,
            h,
            v,
            o: vector(5)?,
            r: vector(6)?,
        }),
        "CAHVORE" => {
            let (code, code_st) = scalar(8)?;
            let kind = (code.fract() == 0.0)
                .then(|| CahvoreType::from_code(code as i64))
                .flatten()
                .ok_or_else(|| {
                    parse_error(
                        path,
                        code_st.line,
                        "MODEL_COMPONENT_8",
                        ParseProblem::BadCahvoreType {
                            code: code_st.value.clone(),
                        },
                    )
                })?;
            let (param, _) = scalar(9)?;
            Camera::Cahvore(Cahvore {
                width,
                height,
                c,
                a,
                h,
                v,
                o: vector(5)?,
                r: vector(6)?,
                e: vector(7)?,
                cahvore_type: kind,
                linearity: kind.linearity(param),
            })
        }
        _ => {
            return Err(parse_error(
                path,
                model_st.line,
                "MODEL_TYPE",
                ParseProblem::UnsupportedModel { model },
            ));
        }
    };
    camera.validate()?;
    let reference_frame = get(&g, "REFERENCE_COORD_SYSTEM_NAME")
        .ok()
        .map(|st| st.value.trim_matches('"').to_string());
    Ok(PdsCameraModel {
        camera,
        reference_frame,
        group,
    })
}

/// A camera model read from Mars 2020 raw-image metadata.
#[derive(Clone, Debug, PartialEq)]
pub struct M20Metadata {
    /// The file it was read from (used in errors).
    pub path: PathBuf,
    /// The model, in the rover frame of the product, for the delivered image (`dimension`).
    pub camera: Camera,
    /// `subframe_rect`: first sample, first line (1-based), width, height, in full-frame pixels.
    pub subframe_rect: Option<[f64; 4]>,
    /// `scale_factor`: onboard downsampling factor.
    pub scale_factor: Option<f64>,
    /// `camera_vector`, if present: the ray of the image centre through the model's linear
    /// (CAHV) part, in the model's frame.
    pub camera_vector: Option<Vector3<f64>>,
}

impl M20Metadata {
    /// The window of the delivered image within the full frame (from `subframe_rect` and
    /// `scale_factor`), if both are present.
    pub fn window(&self) -> Option<ImageWindow> {
        let rect = self.subframe_rect?;
        let s = self.scale_factor?;
        let (w, h) = (rect[2] / s, rect[3] / s);
        Some(ImageWindow::from_one_based(
            rect[0],
            rect[1],
            s,
            w.round() as u32,
            h.round() as u32,
        ))
    }

    /// The model in full-frame (5120 × 3840) pixel coordinates: the window undone.
    ///
    /// # Errors
    /// [`CameraError::MissingField`] without `subframe_rect`/`scale_factor`,
    /// [`CameraError::InvalidWindow`] for an invalid one.
    pub fn full_frame_camera(&self) -> Result<Camera, CameraError> {
        let missing = || CameraError::MissingField {
            path: self.path.clone(),
            field: "subframe_rect/scale_factor".to_string(),
        };
        let w = self.window().ok_or_else(missing)?;
        w.validate()?;
        let inverse = ImageWindow {
            x0: -w.x0 / w.scale,
            y0: -w.y0 / w.scale,
            scale: 1.0 / w.scale,
            width: M20_ECAM_FULL_FRAME.0,
            height: M20_ECAM_FULL_FRAME.1,
        };
        Ok(match &self.camera {
            Camera::Cahv(m) => Camera::Cahv(m.rescaled(&inverse)?),
            Camera::Cahvor(m) => Camera::Cahvor(m.rescaled(&inverse)?),
            Camera::Cahvore(m) => Camera::Cahvore(m.rescaled(&inverse)?),
            other => other.clone(),
        })
    }
}

/// 1-based line of the first occurrence of `"key"` in a JSON text.
fn json_key_line(text: &str, key: &str) -> Option<usize> {
    let needle = format!("\"{key}\"");
    text.lines()
        .position(|l| l.contains(&needle))
        .map(|i| i + 1)
}

/// Reads a Mars 2020 raw-image metadata JSON file.
///
/// # Errors
/// [`CameraError::Io`], [`CameraError::Json`], [`CameraError::MissingField`],
/// [`CameraError::Parse`] naming the field, [`CameraError::InvalidParameter`].
pub fn read_m20_metadata(path: &Path) -> Result<M20Metadata, CameraError> {
    let text = std::fs::read_to_string(path).map_err(|source| CameraError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_m20_metadata(&text, path)
}

/// Parses Mars 2020 raw-image metadata JSON text; `path` is used in errors only.
///
/// # Errors
/// As [`read_m20_metadata`].
pub fn parse_m20_metadata(text: &str, path: &Path) -> Result<M20Metadata, CameraError> {
    let root: serde_json::Value =
        serde_json::from_str(text).map_err(|source| CameraError::Json {
            path: path.to_path_buf(),
            source,
        })?;
    let err = |field: &str, problem| CameraError::Parse {
        path: path.to_path_buf(),
        line: json_key_line(text, field),
        field: field.to_string(),
        problem,
    };
    let missing = |field: &str| CameraError::MissingField {
        path: path.to_path_buf(),
        field: field.to_string(),
    };
    let as_str = |field: &str| -> Result<&str, CameraError> {
        root.get(field)
            .ok_or_else(|| missing(field))?
            .as_str()
            .ok_or_else(|| {
                err(
                    field,
                    ParseProblem::Malformed {
                        expected: "a string",
                    },
                )
            })
    };
    const LIST: &str = "camera_model_component_list";
    let list = as_str(LIST)?;
    let parts: Vec<&str> = list.split(';').map(str::trim).collect();
    let model = match root.get("camera_model_type").and_then(|v| v.as_str()) {
        Some(m) => m.trim().to_ascii_uppercase(),
        None => match parts.len() {
            4 => "CAHV".to_string(),
            6 => "CAHVOR".to_string(),
            _ => "CAHVORE".to_string(),
        },
    };
    let expected = match model.as_str() {
        "CAHV" => 4,
        "CAHVOR" => 6,
        "CAHVORE" => 9,
        _ => {
            return Err(err(
                "camera_model_type",
                ParseProblem::UnsupportedModel { model },
            ));
        }
    };
    if parts.len() != expected {
        return Err(err(
            LIST,
            ParseProblem::WrongLength {
                expected,
                got: parts.len(),
            },
        ));
    }
    let vector = |i: usize| {
        parse_list(parts[i], 3)
            .map(|v| vec3(&v))
            .map_err(|p| err(LIST, p))
    };
    let dim = as_str("dimension")?;
    let dims = parse_list(dim, 2).map_err(|p| err("dimension", p))?;
    if !dims
        .iter()
        .all(|d| *d >= 1.0 && d.fract() == 0.0 && *d <= u32::MAX as f64)
    {
        return Err(err(
            "dimension",
            ParseProblem::Malformed {
                expected: "positive integers",
            },
        ));
    }
    let (width, height) = (dims[0] as u32, dims[1] as u32);
    let (c, a, h, v) = (vector(0)?, vector(1)?, vector(2)?, vector(3)?);
    let camera = match expected {
        4 => Camera::Cahv(Cahv {
            width,
            height,
            c,
            a,
            h,
            v,
        }),
        6 => Camera::Cahvor(Cahvor {
            width,
            height,
            c,
            a,
            h,
            v,
            o: vector(4)?,
            r: vector(5)?,
        }),
        _ => {
            let code = parts[7];
            let kind = code
                .parse::<i64>()
                .ok()
                .and_then(CahvoreType::from_code)
                .ok_or_else(|| {
                    err(
                        LIST,
                        ParseProblem::BadCahvoreType {
                            code: code.to_string(),
                        },
                    )
                })?;
            let param = parse_number(parts[8]).ok_or_else(|| {
                err(
                    LIST,
                    ParseProblem::NotANumber {
                        text: parts[8].to_string(),
                    },
                )
            })?;
            Camera::Cahvore(Cahvore {
                width,
                height,
                c,
                a,
                h,
                v,
                o: vector(4)?,
                r: vector(5)?,
                e: vector(6)?,
                cahvore_type: kind,
                linearity: kind.linearity(param),
            })
        }
    };
    camera.validate()?;
    let subframe_rect = match root.get("subframe_rect") {
        None | Some(serde_json::Value::Null) => None,
        Some(val) => {
            let arr = val
                .as_array()
                .filter(|a| a.len() == 4)
                .and_then(|a| a.iter().map(|x| x.as_f64()).collect::<Option<Vec<f64>>>())
                .ok_or_else(|| {
                    err(
                        "subframe_rect",
                        ParseProblem::Malformed {
                            expected: "4 numbers",
                        },
                    )
                })?;
            Some([arr[0], arr[1], arr[2], arr[3]])
        }
    };
    let scale_factor = match root.get("scale_factor") {
        None | Some(serde_json::Value::Null) => None,
        Some(val) => Some(val.as_f64().filter(|s| *s > 0.0).ok_or_else(|| {
            err(
                "scale_factor",
                ParseProblem::Malformed {
                    expected: "a positive number",
                },
            )
        })?),
    };
    let camera_vector = root
        .get("camera_vector")
        .and_then(|v| v.as_array())
        .filter(|a| a.len() == 3)
        .and_then(|a| a.iter().map(|x| x.as_f64()).collect::<Option<Vec<f64>>>())
        .map(|v| vec3(&v));
    Ok(M20Metadata {
        path: path.to_path_buf(),
        camera,
        subframe_rect,
        scale_factor,
        camera_vector,
    })
}

#[cfg(test)]
mod tests;
