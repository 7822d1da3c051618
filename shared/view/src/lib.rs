//! What Foxglove shows of the stack: trackdrop's messages turned into Foxglove's well-known
//! ones, the same for the flight log (the recorder) and the live view (the ground station).
//!
//! - `foxglove/uav`, `foxglove/target`, `foxglove/impact`: `foxglove.LocationFix` for the Map
//!   panel (the target's with its covariance, east-north-up as the schema wants it);
//! - `foxglove/tf`: `foxglove.FrameTransforms`, the tree `world` (east-north-up, so that the 3D
//!   panel's up is up) -> `ned` (the stack's local frame) -> `body` (FRD) -> `camera` (the
//!   optical frame: x right, y down, z out of the lens), the gimbal's joints in the last;
//! - `foxglove/camera`: the ground's camera thumbnails as `foxglove.CompressedImage` (frame
//!   `camera`, so the 3D panel can lay the image in the camera's frustum);
//! - `foxglove/camera_calibration`: the camera's intrinsics as `foxglove.CameraCalibration`
//!   (once a second, when the view is given the camera), which the 3D panel draws as the
//!   camera's frustum reaching the ground;
//! - `foxglove/detections`: each frame's detections as `foxglove.ImageAnnotations` (boxes and
//!   confidences), stamped with the frame's capture time as the images are (the log's
//!   `camera/image`, the thumbnails), so the Image panel lays them on their frame; in the
//!   thumbnails' pixels once the view has seen one, else the frame's;
//! - `foxglove/log`: every service's log lines as `foxglove.Log` (the Log panel), the service
//!   as its name, the module as its file;
//! - `foxglove/target_ellipse`, `foxglove/impact_cep`, `foxglove/geofence`:
//!   `foxglove.SceneUpdate` in `ned`, the target's 2-sigma covariance ellipse, the predicted
//!   CEP50 circle around the predicted impact, and the geofence when known (once a second), each
//!   on its own topic so that a viewer jumping to a moment finds each one's latest.
//!
//! Geodetic positions come from the UAV's own: the NED origin is where the UAV's latitude and
//! longitude put it less its NED position (what the display needs, not a survey).

use std::any::Any;

use foxglove::schemas::{
    points_annotation, CameraCalibration, Color, CompressedImage, CylinderPrimitive,
    FrameTransform, FrameTransforms, ImageAnnotations, LinePrimitive, LocationFix, Log, Point2,
    Point3, PointsAnnotation, Pose, Quaternion, SceneEntity, SceneUpdate, TextAnnotation,
    Timestamp, Vector3 as FoxVector3,
};
use foxglove::Encode;
use nalgebra::{Matrix3, Rotation3, SymmetricEigen, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use trackdrop_geometry::frames::{base_from_cam_rolled, GimbalJoints, Mount};
use trackdrop_geometry::geodesy::{Home, Wgs84};
use trackdrop_geometry::CameraModel;
use trackdrop_messages::{
    CameraThumbnail, Detections, GimbalState, LogLevel, LogLine, Message, PlannerState,
    ReleasePlan, Tracks, UavState,
};

pub const UAV_LOCATION: &str = "foxglove/uav";
pub const TARGET_LOCATION: &str = "foxglove/target";
pub const IMPACT_LOCATION: &str = "foxglove/impact";
pub const TRANSFORMS: &str = "foxglove/tf";
pub const TARGET_ELLIPSE: &str = "foxglove/target_ellipse";
pub const IMPACT_CEP: &str = "foxglove/impact_cep";
pub const GEOFENCE: &str = "foxglove/geofence";
pub const CAMERA_IMAGE: &str = "foxglove/camera";
pub const LOG: &str = "foxglove/log";
pub const CAMERA_CALIBRATION: &str = "foxglove/camera_calibration";
pub const DETECTIONS: &str = "foxglove/detections";

/// Every topic this view makes.
pub const TOPICS: [&str; 11] = [
    CAMERA_CALIBRATION,
    DETECTIONS,
    CAMERA_IMAGE,
    LOG,
    UAV_LOCATION,
    TARGET_LOCATION,
    IMPACT_LOCATION,
    TRANSFORMS,
    TARGET_ELLIPSE,
    IMPACT_CEP,
    GEOFENCE,
];

/// How often what never moves (the geofence, the camera's intrinsics) is sent again.
const STILL_EVERY_NS: u64 = 1_000_000_000;

/// A message in one of Foxglove's well-known schemas.
#[derive(Debug, Clone, PartialEq)]
pub enum Shown {
    Location(LocationFix),
    Transforms(FrameTransforms),
    Scene(SceneUpdate),
    Image(CompressedImage),
    Log(Log),
    Calibration(CameraCalibration),
    Annotations(ImageAnnotations),
}

impl Shown {
    /// Its schema (a protobuf file descriptor set, as the SDK ships it).
    pub fn schema(&self) -> foxglove::Schema {
        let schema = match self {
            Self::Location(_) => LocationFix::get_schema(),
            Self::Transforms(_) => FrameTransforms::get_schema(),
            Self::Scene(_) => SceneUpdate::get_schema(),
            Self::Image(_) => CompressedImage::get_schema(),
            Self::Log(_) => Log::get_schema(),
            Self::Calibration(_) => CameraCalibration::get_schema(),
            Self::Annotations(_) => ImageAnnotations::get_schema(),
        };
        schema.expect("every well-known schema ships its descriptor")
    }

    /// Protobuf, as its schema says.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::new();
        // Into a growing Vec an encoding cannot run out of room.
        let _ = match self {
            Self::Location(m) => m.encode(&mut out),
            Self::Transforms(m) => m.encode(&mut out),
            Self::Scene(m) => m.encode(&mut out),
            Self::Image(m) => m.encode(&mut out),
            Self::Log(m) => m.encode(&mut out),
            Self::Calibration(m) => m.encode(&mut out),
            Self::Annotations(m) => m.encode(&mut out),
        };
        out
    }
}

/// One message for one of [`TOPICS`].
#[derive(Debug, Clone, PartialEq)]
pub struct Update {
    pub topic: &'static str,
    pub shown: Shown,
}

/// Where under the vehicle's key prefix the gateway serves its [`VehicleSetup`].
pub const SETUP_KEY: &str = "view";

/// What the view needs to know of a vehicle that its messages do not say: the planner's
/// geofence, the geolocator's camera and its mount, from the configs the vehicle flies. The
/// recorder reads them from the deploy; the gateway serves them (`trackdrop/<vehicle>/view`,
/// JSON) for the ground's live view.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleSetup {
    pub geofence_ned_m: Vec<[f64; 2]>,
    pub camera: Option<CameraModel>,
    pub mount: Mount,
}

/// What the view knows of the vehicle (the geofence, the camera and its mount) and has seen
/// so far (where the NED origin is).
#[derive(Debug, Clone, Default)]
pub struct View {
    setup: VehicleSetup,
    home: Option<Home>,
    geofence_sent_ns: Option<u64>,
    calibration_sent_ns: Option<u64>,
    /// The thumbnails' size, once one is seen: the image the detections are drawn on.
    thumbnail_px: Option<(u32, u32)>,
}

impl View {
    /// What the view was made of.
    pub fn setup(&self) -> &VehicleSetup {
        &self.setup
    }

    /// A view of the vehicle `setup` describes (without one, `View::default()`: no geofence,
    /// an ideal camera's frame on a square mount).
    pub fn of(setup: &VehicleSetup) -> Self {
        Self {
            setup: setup.clone(),
            ..Default::default()
        }
    }

    /// What `message` shows, stamped `time_ns` (ns since the Unix epoch, as the log's time);
    /// nothing for the types it does not draw, or before it can place them.
    pub fn take<M: Message>(&mut self, message: &M, time_ns: u64) -> Vec<Update> {
        let any = message as &dyn Any;
        let stamp = timestamp(time_ns);
        if let Some(uav) = any.downcast_ref::<UavState>() {
            let mut out = self.uav(uav, stamp);
            if self.setup.geofence_ned_m.len() >= 3 && due(&mut self.geofence_sent_ns, time_ns) {
                out.push(self.geofence(stamp));
            }
            out
        } else if let Some(gimbal) = any.downcast_ref::<GimbalState>() {
            let mut out = vec![camera(gimbal, &self.setup.mount, stamp)];
            if let Some(model) = self.setup.camera {
                if due(&mut self.calibration_sent_ns, time_ns) {
                    out.push(calibration(&model, stamp));
                }
            }
            out
        } else if let Some(detections) = any.downcast_ref::<Detections>() {
            // A frame without a detection has nothing to draw: the Image panel matches
            // annotations to their frame by time, so no box outlives its frame.
            if detections.detections.is_empty() {
                Vec::new()
            } else {
                vec![annotations(detections, self.thumbnail_px)]
            }
        } else if let Some(tracks) = any.downcast_ref::<Tracks>() {
            self.target(tracks, stamp)
        } else if let Some(plan) = any.downcast_ref::<ReleasePlan>() {
            self.impact(plan, stamp)
        } else if let Some(line) = any.downcast_ref::<LogLine>() {
            vec![Update {
                topic: LOG,
                shown: Shown::Log(log(line, stamp)),
            }]
        } else if let Some(thumbnail) = any.downcast_ref::<CameraThumbnail>() {
            self.thumbnail_px = Some((thumbnail.width_px, thumbnail.height_px));
            vec![Update {
                topic: CAMERA_IMAGE,
                shown: Shown::Image(CompressedImage {
                    // The frame's capture time, as its detections are stamped.
                    timestamp: Some(timestamp(thumbnail.header.stamp_ns)),
                    frame_id: "camera".into(),
                    data: thumbnail.jpeg.as_slice().to_vec().into(),
                    format: "jpeg".into(),
                }),
            }]
        } else {
            Vec::new()
        }
    }

    fn uav(&mut self, uav: &UavState, stamp: Timestamp) -> Vec<Update> {
        let position = Vector3::from(uav.position_ned_m);
        let [w, x, y, z] = uav.ned_from_body_wxyz;
        let attitude = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        let ned_to_body = FrameTransform {
            timestamp: Some(stamp),
            parent_frame_id: "ned".into(),
            child_frame_id: "body".into(),
            translation: Some(vector(&position)),
            rotation: Some(quaternion(&attitude)),
        };
        let mut out = vec![Update {
            topic: TRANSFORMS,
            shown: Shown::Transforms(FrameTransforms {
                transforms: vec![world_to_ned(stamp), ned_to_body],
            }),
        }];
        let geodetic = [uav.latitude_deg, uav.longitude_deg, uav.altitude_amsl_m];
        if geodetic.iter().all(|v| v.is_finite()) {
            let here = Home(Wgs84 {
                latitude_deg: uav.latitude_deg,
                longitude_deg: uav.longitude_deg,
                altitude_m: uav.altitude_amsl_m,
            });
            self.home = Some(Home(here.to_wgs84(&-position)));
            let (_, _, yaw) = attitude.euler_angles();
            let velocity = Vector3::from(uav.velocity_ned_m_s);
            out.push(Update {
                topic: UAV_LOCATION,
                shown: Shown::Location(LocationFix {
                    timestamp: Some(stamp),
                    frame_id: "body".into(),
                    latitude: uav.latitude_deg,
                    longitude: uav.longitude_deg,
                    altitude: uav.altitude_amsl_m,
                    heading: Some(yaw),
                    velocity: Some(vector(&enu_from_ned(&velocity))),
                    color: Some(BLUE),
                    ..Default::default()
                }),
            });
        }
        out
    }

    fn target(&self, tracks: &Tracks, stamp: Timestamp) -> Vec<Update> {
        let (Some(home), Some(track)) = (self.home, tracks.primary()) else {
            return Vec::new();
        };
        let position = Vector3::from(track.position_ned_m);
        let cov_ned = Matrix3::from_row_slice(&track.position_cov_m2);
        let at = home.to_wgs84(&position);
        let enu = ENU_FROM_NED * cov_ned * ENU_FROM_NED.transpose();
        let location = LocationFix {
            timestamp: Some(stamp),
            frame_id: "target".into(),
            latitude: at.latitude_deg,
            longitude: at.longitude_deg,
            altitude: at.altitude_m,
            position_covariance: enu.transpose().iter().copied().collect(),
            // ROS's COVARIANCE_TYPE_KNOWN, which the schema follows.
            position_covariance_type: 3,
            color: Some(RED),
            ..Default::default()
        };
        let ellipse = two_sigma_ellipse(&position, &cov_ned);
        vec![
            Update {
                topic: TARGET_LOCATION,
                shown: Shown::Location(location),
            },
            scene(TARGET_ELLIPSE, stamp, |e| e.cylinders.push(ellipse)),
        ]
    }

    fn impact(&self, plan: &ReleasePlan, stamp: Timestamp) -> Vec<Update> {
        let point = Vector3::from(plan.predicted_impact_ned_m);
        let planned = !matches!(plan.state, PlannerState::Idle) && plan.track_id != 0;
        let (Some(home), true) = (self.home, planned && point.iter().all(|v| v.is_finite())) else {
            return Vec::new();
        };
        let at = home.to_wgs84(&point);
        let mut out = vec![Update {
            topic: IMPACT_LOCATION,
            shown: Shown::Location(LocationFix {
                timestamp: Some(stamp),
                frame_id: "impact".into(),
                latitude: at.latitude_deg,
                longitude: at.longitude_deg,
                altitude: at.altitude_m,
                color: Some(YELLOW),
                ..Default::default()
            }),
        }];
        if plan.predicted_cep_m.is_finite() && plan.predicted_cep_m > 0.0 {
            let d = 2.0 * plan.predicted_cep_m;
            let circle = flat_cylinder(&point, d, d, 0.0, YELLOW);
            out.push(scene(IMPACT_CEP, stamp, |e| e.cylinders.push(circle)));
        }
        out
    }

    fn geofence(&self, stamp: Timestamp) -> Update {
        let mut points: Vec<Point3> = self
            .setup
            .geofence_ned_m
            .iter()
            .map(|[n, e]| Point3 {
                x: *n,
                y: *e,
                z: 0.0,
            })
            .collect();
        points.push(points[0]);
        let line = LinePrimitive {
            // LINE_STRIP.
            r#type: 0,
            pose: Some(identity_pose()),
            thickness: 2.0,
            scale_invariant: true,
            points,
            color: Some(RED),
            ..Default::default()
        };
        scene(GEOFENCE, stamp, |e| e.lines.push(line))
    }
}

const BLUE: Color = Color {
    r: 0.2,
    g: 0.4,
    b: 1.0,
    a: 1.0,
};
const RED: Color = Color {
    r: 1.0,
    g: 0.2,
    b: 0.2,
    a: 0.6,
};
const YELLOW: Color = Color {
    r: 1.0,
    g: 0.85,
    b: 0.1,
    a: 0.5,
};

/// East-north-up from north-east-down: a proper rotation (half a turn about north-east).
const ENU_FROM_NED: Matrix3<f64> = Matrix3::new(
    0.0, 1.0, 0.0, //
    1.0, 0.0, 0.0, //
    0.0, 0.0, -1.0,
);

fn enu_from_ned(v: &Vector3<f64>) -> Vector3<f64> {
    ENU_FROM_NED * v
}

fn timestamp(time_ns: u64) -> Timestamp {
    let sec = u32::try_from(time_ns / 1_000_000_000).unwrap_or(u32::MAX);
    Timestamp::new(sec, (time_ns % 1_000_000_000) as u32)
}

fn vector(v: &Vector3<f64>) -> FoxVector3 {
    FoxVector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

fn quaternion(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

fn identity_pose() -> Pose {
    Pose {
        position: Some(FoxVector3::default()),
        orientation: Some(quaternion(&UnitQuaternion::identity())),
    }
}

/// `ned` as a child of `world`: where NED's axes point in east-north-up.
fn world_to_ned(stamp: Timestamp) -> FrameTransform {
    let rotation = Rotation3::from_matrix_unchecked(ENU_FROM_NED);
    FrameTransform {
        timestamp: Some(stamp),
        parent_frame_id: "world".into(),
        child_frame_id: "ned".into(),
        translation: Some(FoxVector3::default()),
        rotation: Some(quaternion(&UnitQuaternion::from_rotation_matrix(&rotation))),
    }
}

/// Whether something sent at `sent_ns` is due again at `now_ns`; if so, it is sent now.
fn due(sent_ns: &mut Option<u64>, now_ns: u64) -> bool {
    let due = sent_ns.is_none_or(|at| now_ns >= at + STILL_EVERY_NS);
    if due {
        *sent_ns = Some(now_ns);
    }
    due
}

/// The camera on the body: the mount, then the gimbal's joints.
fn camera(gimbal: &GimbalState, mount: &Mount, stamp: Timestamp) -> Update {
    let joints = GimbalJoints {
        yaw_rad: gimbal.yaw_rad,
        tilt_rad: gimbal.tilt_rad,
    };
    let body_from_cam =
        mount.body_from_base.to_rotation_matrix() * base_from_cam_rolled(joints, gimbal.roll_rad);
    Update {
        topic: TRANSFORMS,
        shown: Shown::Transforms(FrameTransforms {
            transforms: vec![FrameTransform {
                timestamp: Some(stamp),
                parent_frame_id: "body".into(),
                child_frame_id: "camera".into(),
                translation: Some(vector(&mount.lever_arm_in_body_m)),
                rotation: Some(quaternion(&UnitQuaternion::from_rotation_matrix(
                    &body_from_cam,
                ))),
            }],
        }),
    }
}

/// A disc on the ground (NED's horizontal plane) of diameters `along` and `across`, the first
/// turned `heading_rad` from north.
fn flat_cylinder(
    centre: &Vector3<f64>,
    along: f64,
    across: f64,
    heading_rad: f64,
    color: Color,
) -> CylinderPrimitive {
    let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), heading_rad);
    CylinderPrimitive {
        pose: Some(Pose {
            position: Some(vector(centre)),
            orientation: Some(quaternion(&turn)),
        }),
        size: Some(FoxVector3 {
            x: along,
            y: across,
            z: 0.05,
        }),
        bottom_scale: 1.0,
        top_scale: 1.0,
        color: Some(color),
    }
}

/// The horizontal 2-sigma ellipse of a position covariance (NED), as a disc.
fn two_sigma_ellipse(centre: &Vector3<f64>, cov_ned: &Matrix3<f64>) -> CylinderPrimitive {
    let horizontal = cov_ned.fixed_view::<2, 2>(0, 0).into_owned();
    let eigen = SymmetricEigen::new(horizontal);
    let (major, minor) = if eigen.eigenvalues[0] >= eigen.eigenvalues[1] {
        (0, 1)
    } else {
        (1, 0)
    };
    let axis = eigen.eigenvectors.column(major);
    let sigma = |i: usize| eigen.eigenvalues[i].max(0.0).sqrt();
    flat_cylinder(
        centre,
        4.0 * sigma(major),
        4.0 * sigma(minor),
        axis.y.atan2(axis.x),
        RED,
    )
}

/// The pinhole and its distortion as ROS's `plumb_bob` (k1, k2, p1, p2, k3), which the
/// schema's frustum needs.
fn calibration(model: &CameraModel, stamp: Timestamp) -> Update {
    let (fx, fy, cx, cy) = (model.fx_px, model.fy_px, model.cx_px, model.cy_px);
    let d = &model.distortion;
    Update {
        topic: CAMERA_CALIBRATION,
        shown: Shown::Calibration(CameraCalibration {
            timestamp: Some(stamp),
            frame_id: "camera".into(),
            width: model.width_px,
            height: model.height_px,
            distortion_model: "plumb_bob".into(),
            d: vec![d.k1, d.k2, d.p1, d.p2, d.k3],
            k: vec![fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
            r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: vec![fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        }),
    }
}

/// Each detection's box and confidence, at its frame's capture time, in the pixels of an
/// image of `image_px` (the frame's own without it).
fn annotations(detections: &Detections, image_px: Option<(u32, u32)>) -> Update {
    let stamp = timestamp(detections.header.stamp_ns);
    let (frame_w, frame_h) = (detections.image_width_px, detections.image_height_px);
    let (sx, sy) = match image_px {
        Some((w, h)) if frame_w > 0 && frame_h > 0 => (
            f64::from(w) / f64::from(frame_w),
            f64::from(h) / f64::from(frame_h),
        ),
        _ => (1.0, 1.0),
    };
    let green = Color {
        r: 0.1,
        g: 1.0,
        b: 0.3,
        a: 1.0,
    };
    let mut shown = ImageAnnotations::default();
    for d in detections.detections.as_slice() {
        let scaled = |[x, y]: [f32; 2]| [f64::from(x) * sx, f64::from(y) * sy];
        let ([x0, y0], [x1, y1]) = (scaled(d.min_px), scaled(d.max_px));
        let corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)];
        shown.points.push(PointsAnnotation {
            timestamp: Some(stamp),
            r#type: points_annotation::Type::LineLoop as i32,
            points: corners.iter().map(|&(x, y)| Point2 { x, y }).collect(),
            outline_color: Some(green),
            thickness: 2.0,
            ..Default::default()
        });
        shown.texts.push(TextAnnotation {
            timestamp: Some(stamp),
            position: Some(Point2 { x: x0, y: y0 - 4.0 }),
            text: format!("{:.2}", d.confidence),
            font_size: 14.0,
            text_color: Some(green),
            ..Default::default()
        });
    }
    Update {
        topic: DETECTIONS,
        shown: Shown::Annotations(shown),
    }
}

fn log(line: &LogLine, stamp: Timestamp) -> Log {
    // Foxglove's levels: 1 debug, 2 info, 3 warning, 4 error.
    let level = match line.level {
        LogLevel::Debug => 1,
        LogLevel::Info => 2,
        LogLevel::Warn => 3,
        LogLevel::Error => 4,
    };
    Log {
        timestamp: Some(stamp),
        level,
        message: line.message.as_str().into(),
        name: line.header.source.as_str().into(),
        file: line.target.as_str().into(),
        line: 0,
    }
}

/// One entity on its topic, named after it.
fn scene(topic: &'static str, stamp: Timestamp, fill: impl FnOnce(&mut SceneEntity)) -> Update {
    let mut entity = SceneEntity {
        timestamp: Some(stamp),
        frame_id: "ned".into(),
        id: topic.trim_start_matches("foxglove/").into(),
        ..Default::default()
    };
    fill(&mut entity);
    Update {
        topic,
        shown: Shown::Scene(SceneUpdate {
            deletions: Vec::new(),
            entities: vec![entity],
        }),
    }
}

#[cfg(test)]
mod tests;
