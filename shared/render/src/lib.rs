//! The simulator's camera: renders what a gimbal camera over flat ground would see, with
//! OpenCV, so that the real detector has pixels to work on.
//!
//! The ground is a textured plane, so the whole ground image is one homography of the texture
//! (`warp_perspective`); the sky above the horizon is painted over; targets and distractors are
//! coloured footprints projected with the same pinhole the geolocator inverts; lens distortion
//! is one `remap` of the ideal image; motion blur is a line kernel as long as the image moves
//! during the exposure; sensor noise is a window of a noise field four frames large, drawn once
//! from the seed, at an offset drawn per frame, so the same scene and seed give the same bytes.
//! Every pixel's noise is still Gaussian and independent of its neighbours', and two frames
//! share a pixel's noise only when their offsets coincide (about one pair in 300,000 at VGA),
//! for a fraction of the cost of drawing each frame's anew (a quarter of an engagement's time).

mod blur;
mod sim_camera;
mod texture;

use std::sync::Arc;

use nalgebra::{Matrix3, UnitQuaternion, Vector2, Vector3};
use opencv::core::{
    self, Mat, Point, Rect, Scalar, Size, Vector, CV_16SC2, CV_16SC3, CV_32FC2, CV_8UC3,
};
use opencv::imgproc;
use opencv::prelude::*;
use trackdrop_geometry::ground::Ground;
use trackdrop_geometry::{CameraModel, Geolocator, GimbalJoints, Mount, Pose};

pub use sim_camera::{SimCamera, SimCameraError};
pub use texture::GroundTexture;

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error(
        "the camera is not above the ground (down {camera_down_m} m, ground {ground_down_m} m)"
    )]
    BelowGround {
        camera_down_m: f64,
        ground_down_m: f64,
    },
    #[error("the pose is not finite")]
    NonFinitePose,
}

/// A coloured footprint on the ground: a target or a distractor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Patch {
    pub corners_ned_m: [Vector3<f64>; 4],
    pub colour_bgr: [u8; 3],
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderSettings {
    pub exposure_s: f64,
    /// One-sigma sensor noise in grey levels.
    pub noise_sigma: f64,
    /// Seeds the noise and, unless the ground is given, the texture.
    pub seed: u64,
}

const SKY_BGR: [u8; 3] = [235, 206, 160];

/// Has OpenCV run each call on its calling thread alone, for the whole process: for campaigns
/// that already keep every core busy with a run each, where OpenCV's own pool only contends
/// with them (200 drops 8% faster on two cores). The pixels are the same either way.
pub fn one_thread_per_call() -> Result<(), RenderError> {
    core::set_num_threads(1)?;
    Ok(())
}

pub struct Renderer {
    geolocator: Geolocator,
    ground_down_m: f64,
    texture: Arc<GroundTexture>,
    settings: RenderSettings,
    /// For each output pixel, the ideal-pinhole pixel it shows (distorted cameras only).
    distortion_map: Option<FixedPointMap>,
    ideal: Mat,
    blurred: Mat,
    /// Twice the frame's size each way, drawn on first use; each frame adds a window of it.
    noise_field: Mat,
    noisy: Mat,
}

fn scalar(bgr: [u8; 3]) -> Scalar {
    Scalar::new(f64::from(bgr[0]), f64::from(bgr[1]), f64::from(bgr[2]), 0.0)
}

impl Renderer {
    /// A renderer over the ground texture of `settings.seed`.
    pub fn new(
        camera: CameraModel,
        mount: Mount,
        ground_down_m: f64,
        settings: RenderSettings,
    ) -> Result<Self, RenderError> {
        let texture = Arc::new(GroundTexture::generate(settings.seed)?);
        Self::with_ground(camera, mount, ground_down_m, settings, texture)
    }

    /// A renderer over a texture others share (a campaign's runs over one field).
    pub fn with_ground(
        camera: CameraModel,
        mount: Mount,
        ground_down_m: f64,
        settings: RenderSettings,
        texture: Arc<GroundTexture>,
    ) -> Result<Self, RenderError> {
        let distortion_map = if camera.distortion == Default::default() {
            None
        } else {
            Some(FixedPointMap::of(&distortion_map(&camera)?)?)
        };
        Ok(Self {
            geolocator: Geolocator {
                camera,
                mount,
                ground: Ground::Flat {
                    down_m: ground_down_m,
                },
                horizon_margin_rad: 0.0,
            },
            ground_down_m,
            texture,
            settings,
            distortion_map,
            ideal: Mat::default(),
            blurred: Mat::default(),
            noise_field: Mat::default(),
            noisy: Mat::default(),
        })
    }

    pub fn camera(&self) -> &CameraModel {
        &self.geolocator.camera
    }

    /// The ideal pinhole's intrinsics (the camera's without its distortion).
    fn k(&self) -> Matrix3<f64> {
        let c = &self.geolocator.camera;
        Matrix3::new(c.fx_px, 0.0, c.cx_px, 0.0, c.fy_px, c.cy_px, 0.0, 0.0, 1.0)
    }

    /// Where the ideal pinhole sees `point_ned_m`: `K cam_from_ned (point - camera)`.
    fn ideal_pixel(&self, pose: &Pose, point_ned_m: &Vector3<f64>) -> Option<Vector2<f64>> {
        let cam_from_ned = self.geolocator.ned_from_cam(pose).inverse();
        let in_cam = cam_from_ned * (point_ned_m - self.geolocator.camera_position_ned_m(pose));
        (in_cam.z > 1e-6).then(|| {
            let h = self.k() * in_cam;
            Vector2::new(h.x / h.z, h.y / h.z)
        })
    }

    /// Renders the scene seen from `pose` into a BGR8 image of the camera's size; the returned
    /// image is valid until the next call.
    pub fn render(
        &mut self,
        pose: &Pose,
        patches: &[Patch],
        frame_index: u64,
    ) -> Result<&Mat, RenderError> {
        self.check(pose)?;
        let whole = self.frame();
        let blur_px = self.image_motion_px(pose);
        self.draw_region(pose, patches, whole, blur_px)?;
        if let Some(map) = &self.distortion_map {
            imgproc::remap(
                &self.blurred,
                &mut self.ideal,
                &map.pixels,
                &map.fractions,
                imgproc::INTER_LINEAR,
                core::BORDER_REPLICATE,
                Scalar::default(),
            )?;
            std::mem::swap(&mut self.ideal, &mut self.blurred);
        }
        self.add_noise(frame_index, whole)?;
        Ok(&self.blurred)
    }

    /// Renders only the parts of the frame where a patch shows: each patch's box, grown by
    /// twice the motion blur's reach (its smear, and the bare ground that smear mixes in) and
    /// by `margin_px`, boxes that meet merged into one. Each part holds the pixels `render`
    /// gives there, for detectors that find nothing on bare ground and look no further than
    /// `margin_px` around what they find (a colour detector's opening). A distorted camera
    /// gets its whole frame, as one part.
    pub fn render_regions(
        &mut self,
        pose: &Pose,
        patches: &[Patch],
        frame_index: u64,
        margin_px: i32,
    ) -> Result<Vec<(Rect, Mat)>, RenderError> {
        if self.distortion_map.is_some() {
            let whole = self.frame();
            return Ok(vec![(
                whole,
                self.render(pose, patches, frame_index)?.clone(),
            )]);
        }
        self.check(pose)?;
        let blur_px = self.image_motion_px(pose);
        let reach = 2 * blur::reach_px(blur_px) + margin_px.max(0);
        let mut parts = Vec::new();
        for region in self.regions(pose, patches, reach) {
            self.draw_region(pose, patches, region, blur_px)?;
            self.add_noise(frame_index, region)?;
            parts.push((region, self.blurred.clone()));
        }
        Ok(parts)
    }

    fn check(&self, pose: &Pose) -> Result<(), RenderError> {
        let finite = pose.position_ned_m.iter().all(|v| v.is_finite())
            && pose.ned_from_body.coords.iter().all(|v| v.is_finite())
            && pose.joints.yaw_rad.is_finite()
            && pose.joints.tilt_rad.is_finite();
        if !finite {
            return Err(RenderError::NonFinitePose);
        }
        let camera = self.geolocator.camera_position_ned_m(pose);
        if camera.z >= self.ground_down_m {
            return Err(RenderError::BelowGround {
                camera_down_m: camera.z,
                ground_down_m: self.ground_down_m,
            });
        }
        Ok(())
    }

    fn frame(&self) -> Rect {
        let c = &self.geolocator.camera;
        Rect::new(0, 0, c.width_px as i32, c.height_px as i32)
    }

    /// The boxes around each patch the camera sees, grown by `reach_px` within the frame,
    /// boxes that overlap merged.
    fn regions(&self, pose: &Pose, patches: &[Patch], reach_px: i32) -> Vec<Rect> {
        let frame = self.frame();
        let mut boxes: Vec<Rect> = patches
            .iter()
            .filter_map(|patch| {
                let corners = self.patch_pixels(pose, patch)?;
                let (lo, hi) = corners.iter().fold(
                    (
                        Vector2::repeat(f64::INFINITY),
                        Vector2::repeat(f64::NEG_INFINITY),
                    ),
                    |(lo, hi), p| (lo.inf(p), hi.sup(p)),
                );
                // The anti-aliased edge reaches a pixel past the polygon.
                let (x0, y0) = (lo.x.floor() as i32 - 1, lo.y.floor() as i32 - 1);
                let (x1, y1) = (hi.x.ceil() as i32 + 1, hi.y.ceil() as i32 + 1);
                let grown = Rect::new(
                    x0 - reach_px,
                    y0 - reach_px,
                    x1 - x0 + 2 * reach_px,
                    y1 - y0 + 2 * reach_px,
                ) & frame;
                (grown.area() > 0).then_some(grown)
            })
            .collect();
        // Merged until no two meet: a blob is then inside one box, never cut by two.
        while let Some((i, j)) = (0..boxes.len())
            .flat_map(|i| (i + 1..boxes.len()).map(move |j| (i, j)))
            .find(|&(i, j)| (boxes[i] & boxes[j]).area() > 0)
        {
            boxes[i] = boxes[i] | boxes[j];
            boxes.swap_remove(j);
        }
        boxes
    }

    /// Ground, sky and patches of `region` of the frame into `ideal`, then blurred into
    /// `blurred`.
    fn draw_region(
        &mut self,
        pose: &Pose,
        patches: &[Patch],
        region: Rect,
        blur_px: Vector2<f64>,
    ) -> Result<(), RenderError> {
        self.draw_ground(pose, region)?;
        self.draw_sky(pose, region)?;
        for patch in patches {
            self.draw_patch(pose, patch, region.tl())?;
        }
        blur::apply(&self.ideal, &mut self.blurred, blur_px)?;
        Ok(())
    }

    fn draw_ground(&mut self, pose: &Pose, region: Rect) -> Result<(), RenderError> {
        let cam_from_ned = self.geolocator.ned_from_cam(pose).inverse();
        let camera = self.geolocator.camera_position_ned_m(pose);
        let m = cam_from_ned.matrix();
        // A ground point (n, e, d0) is at cam_from_ned ((n, e, d0) - camera) in the camera.
        let offset = m * (Vector3::new(0.0, 0.0, self.ground_down_m) - camera);
        let ground_to_cam =
            Matrix3::from_columns(&[m.column(0).into(), m.column(1).into(), offset]);
        // Pixels of the region, from the frame's: a translation, the identity for the frame.
        let region_from_frame = Matrix3::new(
            1.0,
            0.0,
            -f64::from(region.x),
            0.0,
            1.0,
            -f64::from(region.y),
            0.0,
            0.0,
            1.0,
        );
        let texture_to_image =
            region_from_frame * self.k() * ground_to_cam * self.texture.ground_from_texture();
        let h = Mat::from_slice_2d(&[
            texture_to_image.row(0).iter().copied().collect::<Vec<_>>(),
            texture_to_image.row(1).iter().copied().collect::<Vec<_>>(),
            texture_to_image.row(2).iter().copied().collect::<Vec<_>>(),
        ])?;
        imgproc::warp_perspective(
            self.texture.image(),
            &mut self.ideal,
            &h,
            region.size(),
            imgproc::INTER_LINEAR,
            core::BORDER_CONSTANT,
            scalar(GroundTexture::BEYOND_BGR),
        )?;
        Ok(())
    }

    /// Paints the half plane of pixels whose rays do not come down to the ground.
    fn draw_sky(&mut self, pose: &Pose, region: Rect) -> Result<(), RenderError> {
        let ned_from_cam = self.geolocator.ned_from_cam(pose);
        let k_inv = self.k().try_inverse().expect("a pinhole's K is invertible");
        // The ground is seen where a pixel's ray points down; within about a degree of the
        // horizon the texture is too far away to mean anything, so the sky starts there.
        let down = |u: f64, v: f64| {
            let ray = ned_from_cam.matrix() * k_inv * Vector3::new(u, v, 1.0);
            ray.z - 0.02 * ray.norm()
        };
        let (x0, y0) = (f64::from(region.x), f64::from(region.y));
        let (x1, y1) = (x0 + f64::from(region.width), y0 + f64::from(region.height));
        let corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)];
        let mut sky = Vector::<Point>::new();
        for i in 0..4 {
            let (a, b) = (corners[i], corners[(i + 1) % 4]);
            let (da, db) = (down(a.0, a.1), down(b.0, b.1));
            if da <= 0.0 {
                sky.push(Point::new(a.0 as i32, a.1 as i32) - region.tl());
            }
            if (da <= 0.0) != (db <= 0.0) {
                let s = da / (da - db);
                sky.push(
                    Point::new(
                        (a.0 + s * (b.0 - a.0)).round() as i32,
                        (a.1 + s * (b.1 - a.1)).round() as i32,
                    ) - region.tl(),
                );
            }
        }
        if sky.len() >= 3 {
            imgproc::fill_convex_poly(&mut self.ideal, &sky, scalar(SKY_BGR), imgproc::LINE_8, 0)?;
        }
        Ok(())
    }

    /// Where the ideal pinhole sees each corner of `patch`; none if one is behind the camera
    /// or too far off the frame to draw.
    fn patch_pixels(&self, pose: &Pose, patch: &Patch) -> Option<[Vector2<f64>; 4]> {
        let mut pixels = [Vector2::zeros(); 4];
        for (pixel, corner) in pixels.iter_mut().zip(&patch.corners_ned_m) {
            *pixel = self
                .ideal_pixel(pose, corner)
                .filter(|p| p.abs().max() <= 1e5)?;
        }
        Some(pixels)
    }

    /// Draws `patch` into `ideal`, whose pixel (0, 0) is the frame's `origin`.
    fn draw_patch(&mut self, pose: &Pose, patch: &Patch, origin: Point) -> Result<(), RenderError> {
        // Sub-pixel vertices: OpenCV takes them in fixed point with this many fraction bits.
        const SHIFT: i32 = 4;
        let Some(corners) = self.patch_pixels(pose, patch) else {
            return Ok(());
        };
        let scale = f64::from(1 << SHIFT);
        // OpenCV's fixed-point fill puts pixel centres at integers, as our camera model; the
        // origin moves every vertex by whole pixels, so a region is drawn as the frame is.
        let polygon: Vector<Point> = corners
            .iter()
            .map(|p| {
                Point::new(
                    (p.x * scale).round() as i32 - (origin.x << SHIFT),
                    (p.y * scale).round() as i32 - (origin.y << SHIFT),
                )
            })
            .collect();
        imgproc::fill_convex_poly(
            &mut self.ideal,
            &polygon,
            scalar(patch.colour_bgr),
            imgproc::LINE_AA,
            SHIFT,
        )?;
        Ok(())
    }

    /// How far the image centre moves during the exposure, from the pose's rates. One kernel
    /// for the whole image: a spin about the optical axis, which smears the corners but not
    /// the centre, is not modelled.
    fn image_motion_px(&self, pose: &Pose) -> Vector2<f64> {
        let t = self.settings.exposure_s;
        let earlier = Pose {
            position_ned_m: pose.position_ned_m - pose.velocity_ned_m_s * t,
            ned_from_body: pose.ned_from_body
                * UnitQuaternion::from_scaled_axis(-pose.body_rates_rad_s * t),
            joints: GimbalJoints {
                yaw_rad: pose.joints.yaw_rad - pose.joint_rates_rad_s.0 * t,
                tilt_rad: pose.joints.tilt_rad - pose.joint_rates_rad_s.1 * t,
            },
            ..*pose
        };
        let c = &self.geolocator.camera;
        let centre = Vector2::new(c.cx_px, c.cy_px);
        // A point on the optical axis, on the ground or 100 m out.
        let axis = self.geolocator.ned_from_cam(pose) * Vector3::z();
        let camera = self.geolocator.camera_position_ned_m(pose);
        let range = if axis.z > 1e-3 {
            ((self.ground_down_m - camera.z) / axis.z).min(1e4)
        } else {
            100.0
        };
        self.ideal_pixel(&earlier, &(camera + axis * range))
            .map_or(Vector2::zeros(), |p| p - centre)
    }

    /// Adds the frame's noise to `blurred`, which holds `region` of the frame.
    fn add_noise(&mut self, frame_index: u64, region: Rect) -> Result<(), RenderError> {
        if self.settings.noise_sigma <= 0.0 {
            return Ok(());
        }
        let frame = self.frame().size();
        let field = Size::new(2 * frame.width, 2 * frame.height);
        if self.noise_field.size()? != field {
            self.noise_field = Mat::new_size_with_default(field, CV_16SC3, Scalar::default())?;
            core::RNG::new(frame_seed(self.settings.seed, u64::MAX))?.fill(
                &mut self.noise_field,
                core::RNG_NORMAL,
                &Scalar::all(0.0),
                &Scalar::all(self.settings.noise_sigma),
                false,
            )?;
        }
        let offset = frame_seed(self.settings.seed, frame_index);
        let window = Rect::new(
            (offset % frame.width as u64) as i32 + region.x,
            ((offset >> 32) % frame.height as u64) as i32 + region.y,
            region.width,
            region.height,
        );
        core::add(
            &self.blurred,
            &Mat::roi(&self.noise_field, window)?,
            &mut self.noisy,
            &core::no_array(),
            CV_8UC3,
        )?;
        std::mem::swap(&mut self.blurred, &mut self.noisy);
        Ok(())
    }
}

/// One number per frame, mixed from the run seed (splitmix64), never 0 (OpenCV would replace
/// it as an RNG state).
fn frame_seed(seed: u64, frame_index: u64) -> u64 {
    let mut z = seed ^ frame_index.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    (z ^ (z >> 31)).max(1)
}

/// A `remap` map in OpenCV's fixed-point form: each pixel's whole source pixel and the index of
/// its fraction in the interpolation tables. `remap` turns a float map into this form on every
/// call, rounding the same way, so converting it once gives the same pixels for about half the
/// remap's time.
struct FixedPointMap {
    pixels: Mat,
    fractions: Mat,
}

impl FixedPointMap {
    fn of(map: &Mat) -> Result<Self, RenderError> {
        let (mut pixels, mut fractions) = (Mat::default(), Mat::default());
        imgproc::convert_maps(
            map,
            &core::no_array(),
            &mut pixels,
            &mut fractions,
            CV_16SC2,
            false,
        )?;
        Ok(Self { pixels, fractions })
    }
}

/// For every pixel of the distorted image, the ideal-pinhole pixel that lands there.
fn distortion_map(camera: &CameraModel) -> Result<Mat, RenderError> {
    let (w, h) = (camera.width_px as i32, camera.height_px as i32);
    let mut map = Mat::new_rows_cols_with_default(h, w, CV_32FC2, Scalar::default())?;
    for v in 0..h {
        for u in 0..w {
            let ideal = camera
                .ray_in_cam(Vector2::new(f64::from(u), f64::from(v)))
                .map(|ray| {
                    Vector2::new(
                        camera.fx_px * ray.x / ray.z + camera.cx_px,
                        camera.fy_px * ray.y / ray.z + camera.cy_px,
                    )
                })
                .unwrap_or(Vector2::new(-1.0, -1.0));
            *map.at_2d_mut::<core::Vec2f>(v, u)? =
                core::Vec2f::from([ideal.x as f32, ideal.y as f32]);
        }
    }
    Ok(map)
}

#[cfg(test)]
mod tests;
