//! The persisted form of a processed station: what the stages after the block adjustment
//! need of it — the station points with their covariances and descriptors, the common
//! rotation error of the Navcam block ([`StationResult::frame_rotation_covariance`]), the
//! three methods' adjusted poses with covariances — so that a mission run can resume
//! localization (and later stages) without repeating the adjustment.
//!
//! Problem: a serde form of [`StationResult`]'s products whose round trip is **bit exact**
//! (a resumed run must give the results of a fresh one). Method: plain derives where the
//! types allow; poses (`Se3`, whose rotation is a private unit quaternion) go through
//! [`se3_serde`], which writes the quaternion's stored components `[w, x, y, z]` unnormalised
//! and unflipped and reads them back without renormalising; SIFT descriptors (`[f32; 128]`,
//! beyond serde's array sizes) through [`descriptor_serde`]. The encoding (CBOR, JSON, …) is
//! the caller's choice: nothing here does I/O.
//!
//! Conventions: as [`StationResult`] (rover frame, metres, right-tangent covariances).
//! Failure modes: a descriptor of the wrong length or a quaternion that is not finite fails
//! deserialisation with a message; a quaternion is trusted to be unit (it was written by
//! [`se3_serde`] from a unit quaternion).

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use roverloc_geom::lie::{Se3, So3};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::block_adjustment::Adjustment;
use crate::pipeline::{LocalizationInput, StationResult};
use crate::station_localization::StationPoint;

/// Format version of [`StationProducts`] (bump when its fields change).
pub const PRODUCTS_VERSION: u32 = 2;

/// What later stages need of a processed station (module doc).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StationProducts {
    /// [`PRODUCTS_VERSION`] at writing.
    pub format_version: u32,
    /// Station number.
    pub index: usize,
    /// Station points (rover frame) for localization.
    pub points: Vec<StationPoint>,
    /// Covariance of a common rotation of the Navcam block (rover axes, rad²).
    pub frame_rotation_covariance: Matrix3<f64>,
    /// Pivot of that rotation (rover frame), metres.
    pub frame_pivot_rover: Vector3<f64>,
    /// The three methods' adjusted poses and statistics.
    pub adjustment: Adjustment,
    /// The station's warnings.
    pub warnings: Vec<String>,
    /// Seconds the station took.
    pub time_s: f64,
}

impl StationProducts {
    /// The products of a processed station (a copy of its parts).
    pub fn of(r: &StationResult) -> Self {
        Self {
            format_version: PRODUCTS_VERSION,
            index: r.index,
            points: r.points.clone(),
            frame_rotation_covariance: r.frame_rotation_covariance,
            frame_pivot_rover: r.frame_pivot_rover,
            adjustment: r.adjustment.clone(),
            warnings: r.warnings.clone(),
            time_s: r.time_s,
        }
    }
}

impl LocalizationInput for StationProducts {
    fn station_points(&self) -> &[StationPoint] {
        &self.points
    }
    fn frame_rotation_covariance(&self) -> Matrix3<f64> {
        self.frame_rotation_covariance
    }
    fn frame_pivot_rover(&self) -> Vector3<f64> {
        self.frame_pivot_rover
    }
    fn block_covariance(&self) -> Option<&nalgebra::DMatrix<f64>> {
        self.adjustment.block_covariance.as_ref()
    }
}

#[derive(Serialize, Deserialize)]
struct Se3Bits {
    /// Stored quaternion components, `[w, x, y, z]`, as they are.
    q_wxyz: [f64; 4],
    t: [f64; 3],
}

impl From<&Se3> for Se3Bits {
    fn from(T: &Se3) -> Self {
        let q = T.rotation.quaternion().quaternion();
        Self {
            q_wxyz: [q.w, q.i, q.j, q.k],
            t: [T.translation.x, T.translation.y, T.translation.z],
        }
    }
}

impl Se3Bits {
    fn to_se3<E: serde::de::Error>(&self) -> Result<Se3, E> {
        if !self.q_wxyz.iter().chain(&self.t).all(|v| v.is_finite()) {
            return Err(E::custom("pose with a non-finite component"));
        }
        let [w, x, y, z] = self.q_wxyz;
        let q = UnitQuaternion::new_unchecked(Quaternion::new(w, x, y, z));
        Ok(Se3::new(So3::from_quaternion(q), Vector3::from(self.t)))
    }
}

/// Bit-exact serde of `Se3`, `Option<Se3>` and `Vec<Se3>` (module doc); use with
/// `#[serde(with = "...")]`.
pub mod se3_serde {
    use super::*;

    /// Serialises one pose.
    pub fn serialize<S: Serializer>(T: &Se3, s: S) -> Result<S::Ok, S::Error> {
        Se3Bits::from(T).serialize(s)
    }

    /// Deserialises one pose.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Se3, D::Error> {
        Se3Bits::deserialize(d)?.to_se3()
    }

    /// `Option<Se3>`.
    pub mod option {
        use super::*;

        /// Serialises an optional pose.
        pub fn serialize<S: Serializer>(T: &Option<Se3>, s: S) -> Result<S::Ok, S::Error> {
            T.as_ref().map(Se3Bits::from).serialize(s)
        }

        /// Deserialises an optional pose.
        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Se3>, D::Error> {
            Option::<Se3Bits>::deserialize(d)?
                .map(|b| b.to_se3())
                .transpose()
        }
    }

    /// `Vec<Se3>`.
    pub mod vec {
        use super::*;

        /// Serialises poses.
        pub fn serialize<S: Serializer>(T: &[Se3], s: S) -> Result<S::Ok, S::Error> {
            T.iter().map(Se3Bits::from).collect::<Vec<_>>().serialize(s)
        }

        /// Deserialises poses.
        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Se3>, D::Error> {
            Vec::<Se3Bits>::deserialize(d)?
                .iter()
                .map(Se3Bits::to_se3)
                .collect()
        }
    }
}

/// Serde of a SIFT descriptor as a sequence of 128 `f32` (module doc).
pub mod descriptor_serde {
    use roverloc_image::sift::{DESCRIPTOR_LEN, Descriptor};
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    /// Serialises a descriptor.
    pub fn serialize<S: Serializer>(d: &Descriptor, s: S) -> Result<S::Ok, S::Error> {
        d.as_slice().serialize(s)
    }

    /// Deserialises a descriptor; fails on a wrong length.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Descriptor, D::Error> {
        let v = Vec::<f32>::deserialize(d)?;
        let n = v.len();
        v.try_into().map_err(|_| {
            serde::de::Error::custom(format!(
                "descriptor of {n} values (expected {DESCRIPTOR_LEN})"
            ))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::block_adjustment::{AdjustMethod, MethodResult, PairPose};
    use nalgebra::Matrix6;

    fn pose(a: f64) -> Se3 {
        // A rotation whose quaternion is not exactly representable after renormalisation.
        Se3::new(
            So3::exp(&Vector3::new(0.1 * a, -0.3, 0.7 / 3.0)),
            Vector3::new(1.0 / 3.0, -2.0 * a, 1e-17),
        )
    }

    fn method(m: AdjustMethod) -> MethodResult {
        MethodResult {
            method: m,
            pairs: vec![PairPose {
                index: 4,
                T_rover_navcam_l: pose(0.3),
                covariance: Some(Matrix6::from_fn(|i, j| 1e-6 / (1.0 + (i + j) as f64))),
                adjusted: true,
            }],
            T_rover_hazcam_l: Some(pose(0.1)),
            sigma0_px: Some(0.19),
            rms_px: None,
            observations: 10,
            points: 3,
            iterations: 7,
            time_s: 0.25,
        }
    }

    #[test]
    fn products_round_trip_bit_exactly() {
        let mut descriptor = [0f32; 128];
        for (k, d) in descriptor.iter_mut().enumerate() {
            *d = (k as f32 * 0.37).sin() / 7.0;
        }
        let p = StationProducts {
            format_version: PRODUCTS_VERSION,
            index: 2,
            points: vec![StationPoint {
                p_rover: Vector3::new(3.0, 1.0 / 7.0, 0.4),
                cov_rover: Matrix3::from_fn(|i, j| 1e-5 * (1 + i * j) as f64 / 3.0),
                cov_pixel_rover: Matrix3::from_fn(|i, j| 1e-6 * (1 + i * j) as f64 / 7.0),
                pose_shares: vec![(1, Matrix3::identity() * (1.0 / 3.0))],
                descriptor,
            }],
            frame_rotation_covariance: Matrix3::identity() * 1e-7 / 3.0,
            frame_pivot_rover: Vector3::new(0.1, 0.2, -1.3),
            adjustment: Adjustment {
                classical_tr: method(AdjustMethod::ClassicalTr),
                ba_geometry: None,
                hazcam_used: false,
                proposed: method(AdjustMethod::Proposed),
                rejected_observations: 1,
                T_rover_cam: vec![pose(1.0), pose(2.0)],
                pose_covariance: vec![None, Some(Matrix6::identity() * 1e-9)],
                block_covariance: Some(nalgebra::DMatrix::from_fn(12, 12, |i, j| {
                    1e-9 * (1.0 + (i * j) as f64 / 7.0) + if i == j { 1e-7 } else { 0.0 }
                })),
            },
            warnings: vec!["w".into()],
            time_s: 1.5,
        };
        // CBOR, as `roverloc run` stores it.
        let mut bytes = vec![];
        ciborium::into_writer(&p, &mut bytes).unwrap();
        let back: StationProducts = ciborium::from_reader(bytes.as_slice()).unwrap();
        assert_eq!(back, p);
        // Bit equality (PartialEq on f64 would also accept −0 == 0): the same bytes again.
        let mut again = vec![];
        ciborium::into_writer(&back, &mut again).unwrap();
        assert_eq!(again, bytes);
        // A wrong descriptor length is an error, not a panic.
        let mut json = serde_json::to_value(&p).unwrap();
        json["points"][0]["descriptor"]
            .as_array_mut()
            .unwrap()
            .pop();
        let e = serde_json::from_value::<StationProducts>(json).unwrap_err();
        assert!(e.to_string().contains("descriptor of 127 values"), "{e}");
    }
}
