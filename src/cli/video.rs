//! `ridegym simulate --video PATH`: rendered frames of the episode (`ridegym_render`) written
//! as an animated GIF, or as an MP4 through `ffmpeg` when the path ends in `.mp4` and an
//! `ffmpeg` is on PATH (otherwise a message says so and a GIF is written beside it).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};

use ridegym_core::env::{Env, SceneHistory};
use ridegym_render::video::{GIF_FPS_RANGE, GifWriter};
use ridegym_render::{DEFAULT_HEIGHT, DEFAULT_WIDTH, Scene, draw_frame};

/// Where the frames go.
enum Sink {
    Gif(GifWriter<std::io::BufWriter<std::fs::File>>),
    Ffmpeg {
        child: Child,
        stdin: Option<ChildStdin>,
    },
}

/// Draws every `stride`-th physics step of an episode into a video file.
pub struct VideoRecorder {
    path: PathBuf,
    sink: Sink,
    history: Option<SceneHistory>,
    scene: Scene,
    rgb: Vec<u8>,
    step: u64,
    stride: u64,
    error: Option<String>,
}

/// Whether an `ffmpeg` runs from PATH.
fn ffmpeg_available() -> bool {
    Command::new("ffmpeg")
        .arg("-version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

impl VideoRecorder {
    /// A recorder of `fps` frames per second of simulated time into `path` (GIF unless the
    /// path ends in `.mp4` and ffmpeg is available); `physics_step_s` is the episode's step.
    /// Returns the recorder and a note for the user when the format was changed.
    pub fn create(
        path: &Path,
        fps: f64,
        physics_step_s: f64,
    ) -> Result<(Self, Option<String>), String> {
        if !(fps.is_finite() && GIF_FPS_RANGE.contains(&fps)) {
            return Err(format!(
                "--video-fps {fps}: must be in [{}, {}]",
                GIF_FPS_RANGE.start(),
                GIF_FPS_RANGE.end()
            ));
        }
        let (w, h) = (DEFAULT_WIDTH, DEFAULT_HEIGHT);
        let wants_mp4 = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("mp4"));
        let mut note = None;
        let mut path = path.to_path_buf();
        let sink = if wants_mp4 && ffmpeg_available() {
            let mut child = Command::new("ffmpeg")
                .args([
                    "-loglevel",
                    "error",
                    "-y",
                    "-f",
                    "rawvideo",
                    "-pix_fmt",
                    "rgb24",
                ])
                .args(["-s", &format!("{w}x{h}"), "-r", &format!("{fps}")])
                .args(["-i", "-", "-pix_fmt", "yuv420p", "-c:v", "libx264"])
                .arg(&path)
                .stdin(Stdio::piped())
                .spawn()
                .map_err(|e| format!("cannot start ffmpeg: {e}"))?;
            let stdin = child.stdin.take();
            Sink::Ffmpeg { child, stdin }
        } else {
            if wants_mp4 {
                path.set_extension("gif");
                note = Some(format!(
                    "--video: no mp4 encoder (ffmpeg) on PATH; writing an animated GIF to {} instead",
                    path.display()
                ));
            }
            let f = std::fs::File::create(&path)
                .map_err(|e| format!("cannot create {}: {e}", path.display()))?;
            Sink::Gif(
                GifWriter::new(std::io::BufWriter::new(f), w, h, fps)
                    .map_err(|e| format!("--video {}: {e}", path.display()))?,
            )
        };
        let stride = ((1.0 / fps) / physics_step_s).round().max(1.0) as u64;
        Ok((
            VideoRecorder {
                path,
                sink,
                history: None,
                scene: Scene::default(),
                rgb: vec![0; w as usize * h as usize * 3],
                step: 0,
                stride,
                error: None,
            },
            note,
        ))
    }

    /// Takes one physics step of `env`: records its outputs, and draws a frame every
    /// `stride` steps. The first error is kept for [`Self::finish`].
    pub fn observe(&mut self, env: &Env) {
        if self.error.is_some() {
            return;
        }
        let o = env.simulation().outputs();
        let history = self.history.get_or_insert_with(|| {
            SceneHistory::new(
                ridegym_core::env::HISTORY_WINDOW_S,
                env.episode_settings().physics_step_s,
            )
        });
        history.push(o);
        self.step += 1;
        if !self.step.is_multiple_of(self.stride) {
            return;
        }
        if let Err(e) = self.frame(env) {
            self.error = Some(e);
        }
    }

    fn frame(&mut self, env: &Env) -> Result<(), String> {
        ridegym_core::env::fill_scene(env.simulation(), self.history.as_ref(), &mut self.scene);
        draw_frame(&self.scene, &mut self.rgb, DEFAULT_WIDTH, DEFAULT_HEIGHT)
            .map_err(|e| format!("--video: {e}"))?;
        match &mut self.sink {
            Sink::Gif(g) => g.push(&self.rgb).map_err(|e| format!("--video: {e}")),
            Sink::Ffmpeg { stdin, .. } => stdin
                .as_mut()
                .ok_or_else(|| "ffmpeg's input is closed".to_string())?
                .write_all(&self.rgb)
                .map_err(|e| format!("--video: writing to ffmpeg: {e}")),
        }
    }

    /// Closes the file; returns its path and number of frames.
    pub fn finish(self) -> Result<(PathBuf, u64), String> {
        if let Some(e) = self.error {
            return Err(e);
        }
        let frames = self.step / self.stride;
        match self.sink {
            Sink::Gif(g) => {
                g.finish()
                    .map_err(|e| format!("--video {}: {e}", self.path.display()))?
                    .flush()
                    .map_err(|e| format!("--video {}: {e}", self.path.display()))?;
            }
            Sink::Ffmpeg { mut child, stdin } => {
                drop(stdin);
                let status = child.wait().map_err(|e| format!("ffmpeg: {e}"))?;
                if !status.success() {
                    return Err(format!(
                        "ffmpeg failed ({status}) writing {}",
                        self.path.display()
                    ));
                }
            }
        }
        Ok((self.path, frames))
    }
}
