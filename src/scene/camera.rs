//! The six cameras of the nuScenes rig and one camera's view of the keyframe.

use std::path::PathBuf;

use nalgebra::{Isometry3, Point3};

use crate::geometry::{Box3, Pinhole, Rect, image_box_of_points};

/// The six surround cameras, in the order saqa lists them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum CameraChannel {
    /// `CAM_FRONT`.
    Front,
    /// `CAM_FRONT_RIGHT`.
    FrontRight,
    /// `CAM_FRONT_LEFT`.
    FrontLeft,
    /// `CAM_BACK`.
    Back,
    /// `CAM_BACK_LEFT`.
    BackLeft,
    /// `CAM_BACK_RIGHT`.
    BackRight,
}

impl CameraChannel {
    /// All six, in the order saqa lists them.
    pub const ALL: [CameraChannel; 6] = [
        CameraChannel::Front,
        CameraChannel::FrontRight,
        CameraChannel::FrontLeft,
        CameraChannel::Back,
        CameraChannel::BackLeft,
        CameraChannel::BackRight,
    ];

    /// The nuScenes channel name, e.g. `CAM_FRONT_LEFT`.
    pub fn name(self) -> &'static str {
        match self {
            CameraChannel::Front => "CAM_FRONT",
            CameraChannel::FrontRight => "CAM_FRONT_RIGHT",
            CameraChannel::FrontLeft => "CAM_FRONT_LEFT",
            CameraChannel::Back => "CAM_BACK",
            CameraChannel::BackLeft => "CAM_BACK_LEFT",
            CameraChannel::BackRight => "CAM_BACK_RIGHT",
        }
    }

    /// The camera with this nuScenes channel name, or `None`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == name)
    }
}

/// Serialized as its channel name (`CAM_FRONT`, ...).
impl serde::Serialize for CameraChannel {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> serde::Deserialize<'de> for CameraChannel {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = <std::borrow::Cow<'de, str>>::deserialize(d)?;
        CameraChannel::from_name(&name).ok_or_else(|| {
            let names: Vec<&str> = CameraChannel::ALL.iter().map(|c| c.name()).collect();
            serde::de::Error::custom(format!(
                "unknown camera {name:?}, expected one of {}",
                names.join(", ")
            ))
        })
    }
}

impl std::fmt::Display for CameraChannel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

/// One camera of the keyframe.
#[derive(Debug, Clone)]
pub struct CameraView {
    /// Which camera this is.
    pub channel: CameraChannel,
    /// The intrinsics and the image size in pixels.
    pub pinhole: Pinhole,
    /// The image file, under the dataroot.
    pub image_path: PathBuf,
    /// The image file relative to the dataroot, as `sample_data.filename`
    /// gives it (`samples/CAM_FRONT/...jpg`, Lyft's `images/...jpeg`).
    pub image_file: String,
    /// The image's own timestamp (its sample_data), microseconds.
    pub timestamp_us: i64,
    /// From the SAMPLE's ego frame to this camera. It includes the ego's motion
    /// between the lidar and camera timestamps (each sample_data has its own pose).
    pub camera_from_ego: Isometry3<f64>,
}

impl CameraView {
    /// The 2D box of a box in the ego frame, as nuscenes-devkit's
    /// `export_2d_annotations_as_json` computes it: corners in front of the
    /// camera (depth > 0), projected, convex hull clipped to the image.
    pub fn image_box(&self, box_in_ego: &Box3) -> Option<Rect> {
        let box_in_camera = box_in_ego.transformed(&self.camera_from_ego);
        let projected: Vec<[f64; 2]> = box_in_camera
            .corners()
            .iter()
            .filter(|c| c.z > 0.0)
            .map(|c| self.pinhole.project(c))
            .collect();
        image_box_of_points(
            &projected,
            f64::from(self.pinhole.width_px),
            f64::from(self.pinhole.height_px),
        )
    }

    /// Pixel of a point in the ego frame, or `None` when it is behind the camera.
    pub fn project(&self, p_in_ego: &Point3<f64>) -> Option<[f64; 2]> {
        let p = self.camera_from_ego * p_in_ego;
        (p.z > 0.0).then(|| self.pinhole.project(&p))
    }

    /// The inverse of [`CameraView::project`]: the ray through `pixel`, as
    /// the camera's centre and a direction (depth 1 in the camera frame),
    /// both in the ego frame; `None` for a singular camera matrix.
    pub fn ray(&self, pixel: [f64; 2]) -> Option<(Point3<f64>, nalgebra::Vector3<f64>)> {
        let k_inv = self.pinhole.intrinsic.try_inverse()?;
        let in_camera = k_inv * nalgebra::Vector3::new(pixel[0], pixel[1], 1.0);
        let ego_from_camera = self.camera_from_ego.inverse();
        Some((
            ego_from_camera * Point3::origin(),
            ego_from_camera.rotation * in_camera,
        ))
    }
}

#[cfg(test)]
mod serde_tests {
    use super::CameraChannel;

    #[test]
    fn camera_channels_serialize_as_their_names_and_unknown_names_are_errors() {
        for c in CameraChannel::ALL {
            let json = serde_json::to_string(&c).unwrap();
            assert_eq!(json, format!("\"{}\"", c.name()));
            assert_eq!(serde_json::from_str::<CameraChannel>(&json).unwrap(), c);
        }
        let e = serde_json::from_str::<CameraChannel>("\"CAM_TOP\"").unwrap_err();
        assert!(e.to_string().contains("unknown camera \"CAM_TOP\""), "{e}");
    }
}
