//! Offscreen MuJoCo rendering of the agent's segments, for the person who labels them (the
//! labeler's human page) and for `deploy/rlhps render`.
//!
//! # Layout
//! - [`ClipRenderer`]: one robot's model, data and offscreen renderer (EGL + Mesa on the CPU).
//!   Replays a segment's qpos with `mj_forward` (no physics) and draws every [`frame_stride`]-th
//!   step with the robot's Gymnasium v5 camera ([`camera_for`]) into a vertical strip of frames,
//!   encoded as one JPEG ([`ClipStrip`]).
//! - [`RenderSize`]: the size a frame is shown at (render only what is shown).
//!
//! `MjRenderer` is not `Send`: build and use a [`ClipRenderer`] on one dedicated thread.
//!
//! Why one JPEG strip per clip: measured on this machine kind, frames drawn into a canvas from
//! one `requestAnimationFrame` clock play both clips in exact step (a shared frame index), at a
//! steady rate and any slow-down, and one strip per clip loads in ~50 ms against ~230 ms for the
//! frames as separate JPEGs; JPEG encodes in ~1 ms a frame (an H.264 video costs 3x that and two
//! `<video>` elements drift and drop frames).

use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;
use mujoco_rs::wrappers::mj_model::MjtObjBase;
use mujoco_rs::wrappers::mj_visualization::MjvCamera;
use tracing::debug;

use rlhps_shared::envs::{self, Robot, RobotSpec};

/// Frames per second of real time a clip is drawn at, at most: every [`frame_stride`]-th step.
pub const TARGET_FPS: f64 = 30.0;
/// JPEG quality of the strips (34-36 dB PSNR measured at 75-85).
pub const JPEG_QUALITY: u8 = 80;
/// JPEG's largest dimension.
const MAX_JPEG_SIDE: usize = 65_535;

/// Why rendering failed, with the fix.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// The model could not be loaded.
    #[error("loading the {robot} model for rendering: {message} (run deploy/rlhps setup)")]
    Model {
        /// The robot.
        robot: String,
        /// What failed.
        message: String,
    },
    /// The offscreen GL context could not be made (no EGL / Mesa).
    #[error(
        "the offscreen renderer cannot start: {0} (install Debian's libegl1 libegl-mesa0 libgl1-mesa-dri, as deploy/rlhps setup does)"
    )]
    Start(String),
    /// Drawing a frame failed.
    #[error("rendering a frame: {0}")]
    Frame(String),
    /// The size is zero or larger than the offscreen buffer.
    #[error("render size {width}x{height} is invalid: each side must be 16..=1024 pixels")]
    Size {
        /// Width asked.
        width: usize,
        /// Height asked.
        height: usize,
    },
    /// The qpos does not fit the model.
    #[error("qpos has {got} values, not a multiple of the model's nq = {nq}")]
    Qpos {
        /// Values given.
        got: usize,
        /// The model's nq.
        nq: usize,
    },
    /// JPEG encoding failed.
    #[error("encoding JPEG: {0}")]
    Encode(String),
}

/// The size of one frame as shown on the page.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RenderSize {
    /// Pixels across.
    pub width: usize,
    /// Pixels down.
    pub height: usize,
}

impl Default for RenderSize {
    fn default() -> Self {
        Self {
            width: 320,
            height: 240,
        }
    }
}

/// A robot's camera: Gymnasium v5's `DEFAULT_CAMERA_CONFIG` (distance, elevation; azimuth is
/// MuJoCo's default 90 degrees), as a camera tracking the torso so that the robot stays in view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraConfig {
    /// Distance from the tracked point (m); `None` is the model's extent (Gymnasium's fallback).
    pub distance: Option<f64>,
    /// Elevation (degrees, negative looks down).
    pub elevation: f64,
    /// Azimuth (degrees).
    pub azimuth: f64,
}

/// Gymnasium v5's camera for `robot` (`hopper_v5.py` ... `ant_v5.py`, `DEFAULT_CAMERA_CONFIG`;
/// Swimmer has none: the model's extent, as `MujocoRenderer._init_camera` uses).
pub fn camera_for(robot: Robot) -> CameraConfig {
    let (distance, elevation) = match robot {
        Robot::Hopper => (Some(3.0), -20.0),
        Robot::Walker2d => (Some(4.0), -20.0),
        Robot::HalfCheetah | Robot::Ant => (Some(4.0), -45.0),
        Robot::Swimmer => (None, -45.0),
    };
    CameraConfig {
        distance,
        elevation,
        azimuth: 90.0,
    }
}

/// Steps between drawn frames for an environment step of `dt` seconds: at most
/// [`TARGET_FPS`] frames a second of real time (Hopper, dt 0.008 s: every 4th step, 31.25 fps;
/// Ant, dt 0.05 s: every step, 20 fps).
pub fn frame_stride(dt: f64) -> usize {
    if !(dt > 0.0 && dt.is_finite()) {
        return 1;
    }
    ((1.0 / (TARGET_FPS * dt)).round() as usize).max(1)
}

/// One clip drawn as a vertical strip of frames in one JPEG.
#[derive(Debug, Clone)]
pub struct ClipStrip {
    /// The JPEG bytes (`frames` frames of `width x height`, top to bottom).
    pub jpeg: Vec<u8>,
    /// Frames in the strip.
    pub frames: usize,
    /// Frame width.
    pub width: usize,
    /// Frame height.
    pub height: usize,
    /// Frames per second of real time (1 / (dt * stride)).
    pub fps: f64,
    /// Seconds of real time the clip covers.
    pub seconds: f64,
}

/// One robot's offscreen renderer. Not `Send`: keep it on one thread.
pub struct ClipRenderer {
    robot: Robot,
    // The renderer borrows nothing, but must be dropped before the GL state it made.
    renderer: MjRenderer,
    data: MjData<Box<MjModel>>,
    size: RenderSize,
    nq: usize,
    dt: f64,
    rgb: Vec<u8>,
}

impl ClipRenderer {
    /// Loads `robot`'s model and starts an offscreen renderer of `size`, with MuJoCo's shadow
    /// map at 1024 px and no multisampling (4x cheaper than the defaults, the same picture up to
    /// slight edge aliasing: `reference/rendering.md`).
    pub fn new(robot: Robot, size: RenderSize) -> Result<Self, RenderError> {
        Self::with_spec(robot, &robot.spec(), size)
    }

    /// Like [`ClipRenderer::new`] for the robot as a run's `[env_options]` make it (its own MJCF
    /// file, its frame skip).
    pub fn with_spec(
        robot: Robot,
        spec: &RobotSpec,
        size: RenderSize,
    ) -> Result<Self, RenderError> {
        if !(16..=1024).contains(&size.width) || !(16..=1024).contains(&size.height) {
            return Err(RenderError::Size {
                width: size.width,
                height: size.height,
            });
        }
        let mut model = envs::load_spec_model(spec).map_err(|e| RenderError::Model {
            robot: robot.name().into(),
            message: format!("{e} ({})", envs::model_path(spec).display()),
        })?;
        {
            let vis = model.vis_mut();
            vis.quality.offsamples = 0;
            vis.quality.shadowsize = 1024;
            vis.global.offwidth = vis.global.offwidth.max(size.width as i32);
            vis.global.offheight = vis.global.offheight.max(size.height as i32);
        }
        let cam_cfg = camera_for(robot);
        let torso = model
            .name_to_id(MjtObjBase::mjOBJ_BODY, "torso")
            .unwrap_or(1);
        let mut camera = MjvCamera::new_tracking(torso);
        camera.distance = cam_cfg.distance.unwrap_or(model.stat().extent);
        camera.elevation = cam_cfg.elevation;
        camera.azimuth = cam_cfg.azimuth;
        let renderer = MjRenderer::builder()
            .width(size.width as u32)
            .height(size.height as u32)
            .rgb(true)
            .depth(false)
            .camera(camera)
            .build(&model)
            .map_err(|e| RenderError::Start(format!("{e} ({e:?})")))?;
        let nq = model.ffi().nq as usize;
        let dt = model.ffi().opt.timestep * spec.frame_skip as f64;
        let data = MjData::new(Box::new(model));
        debug!(
            robot = robot.name(),
            size.width, size.height, "offscreen renderer started"
        );
        Ok(Self {
            robot,
            renderer,
            data,
            size,
            nq,
            dt,
            rgb: Vec::new(),
        })
    }

    /// The robot.
    pub fn robot(&self) -> Robot {
        self.robot
    }

    /// The model's nq.
    pub fn nq(&self) -> usize {
        self.nq
    }

    /// Seconds per environment step.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Frame size.
    pub fn size(&self) -> RenderSize {
        self.size
    }

    /// Draws the pose `qpos` (length nq) and returns the RGB8 frame, top row first.
    pub fn render_pose(&mut self, qpos: &[f32]) -> Result<&[u8], RenderError> {
        if qpos.len() != self.nq {
            return Err(RenderError::Qpos {
                got: qpos.len(),
                nq: self.nq,
            });
        }
        for (dst, &src) in self.data.qpos_mut().iter_mut().zip(qpos) {
            *dst = f64::from(src);
        }
        self.data.qvel_mut().fill(0.0);
        self.data.forward();
        self.renderer
            .sync_data(&mut self.data)
            .map_err(|e| RenderError::Frame(e.to_string()))?;
        self.renderer
            .render()
            .map_err(|e| RenderError::Frame(e.to_string()))?;
        self.renderer
            .rgb_flat()
            .ok_or_else(|| RenderError::Frame("no RGB buffer".into()))
    }

    /// Draws every [`frame_stride`]-th pose of `qpos` (`[steps, nq]`, a segment's qpos) and
    /// encodes the frames as one vertical JPEG strip.
    pub fn render_clip(&mut self, qpos: &[f32]) -> Result<ClipStrip, RenderError> {
        if qpos.is_empty() || !qpos.len().is_multiple_of(self.nq) {
            return Err(RenderError::Qpos {
                got: qpos.len(),
                nq: self.nq,
            });
        }
        let steps = qpos.len() / self.nq;
        let mut stride = frame_stride(self.dt);
        let max_frames = (MAX_JPEG_SIDE / self.size.height).max(1);
        while steps.div_ceil(stride) > max_frames {
            stride += 1;
        }
        let frames = steps.div_ceil(stride);
        let frame_bytes = self.size.width * self.size.height * 3;
        let mut rgb = std::mem::take(&mut self.rgb);
        rgb.clear();
        rgb.reserve(frames * frame_bytes);
        for f in 0..frames {
            let t = f * stride;
            let pose = &qpos[t * self.nq..(t + 1) * self.nq];
            let frame = self.render_pose(pose)?;
            rgb.extend_from_slice(&frame[..frame_bytes.min(frame.len())]);
        }
        let mut jpeg = Vec::with_capacity(frames * frame_bytes / 10);
        let encoder = jpeg_encoder::Encoder::new(&mut jpeg, JPEG_QUALITY);
        let result = encoder.encode(
            &rgb,
            self.size.width as u16,
            (frames * self.size.height) as u16,
            jpeg_encoder::ColorType::Rgb,
        );
        self.rgb = rgb;
        result.map_err(|e| RenderError::Encode(e.to_string()))?;
        let frame_dt = self.dt * stride as f64;
        Ok(ClipStrip {
            jpeg,
            frames,
            width: self.size.width,
            height: self.size.height,
            fps: 1.0 / frame_dt,
            seconds: steps as f64 * self.dt,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stride_keeps_at_most_the_target_rate() {
        assert_eq!(frame_stride(0.008), 4);
        assert_eq!(frame_stride(0.05), 1);
        assert_eq!(frame_stride(0.04), 1);
        assert_eq!(frame_stride(f64::NAN), 1);
        assert_eq!(frame_stride(0.0), 1);
    }

    #[test]
    fn sizes_out_of_range_are_refused_before_any_gl() {
        let e = ClipRenderer::new(
            Robot::Hopper,
            RenderSize {
                width: 0,
                height: 240,
            },
        )
        .err()
        .expect("zero width");
        assert!(e.to_string().contains("16..=1024"), "{e}");
    }

    /// Renders a real Hopper clip: the frames differ as the robot moves, the strip is a JPEG of
    /// the right height, a wrong qpos length is refused.
    #[test]
    fn hopper_clip_renders_and_moves() {
        let mut r = ClipRenderer::new(Robot::Hopper, RenderSize::default()).expect("renderer");
        let nq = r.nq();
        assert_eq!(nq, 6);
        let mut env = envs::Env::new(Robot::Hopper, 3).unwrap();
        let mut obs = vec![0.0; env.obs_dim()];
        env.reset(&mut obs).unwrap();
        let mut qpos = Vec::new();
        for t in 0..20 {
            let a = [0.8 * (t as f64 * 0.7).sin(), 0.5, -0.5];
            env.step(&a, &mut obs).unwrap();
            qpos.extend(env.qpos().iter().map(|&q| q as f32));
        }
        let first = r.render_pose(&qpos[..nq]).unwrap().to_vec();
        let last = r.render_pose(&qpos[19 * nq..]).unwrap().to_vec();
        assert_eq!(first.len(), 320 * 240 * 3);
        let differing = first.iter().zip(&last).filter(|(a, b)| a != b).count();
        assert!(differing > 1000, "only {differing} bytes differ");
        let strip = r.render_clip(&qpos).unwrap();
        assert_eq!(strip.frames, 5);
        assert_eq!(&strip.jpeg[..2], &[0xff, 0xd8], "JPEG magic");
        assert!((strip.fps - 31.25).abs() < 1e-9);
        assert!(r.render_clip(&qpos[1..]).is_err());
    }
}
