//! Animated GIFs of frames, through the `gif` crate (image-rs), looping forever. Each frame
//! gets its own 256-colour palette (NeuQuant): the frames are flat colours with few shades.

use std::io::Write;

use thiserror::Error;

use crate::frame::{FRAME_HEIGHT_RANGE, FRAME_WIDTH_RANGE, RenderError};

/// Frame rates a GIF can carry: its delay is in hundredths of a second, 1 to 100.
pub const GIF_FPS_RANGE: std::ops::RangeInclusive<f64> = 1.0..=100.0;

/// NeuQuant's sampling factor (1 best, 30 fastest); 10 is the crate's recommendation.
const QUANTISER_SPEED: i32 = 10;

/// Why a GIF could not be written.
#[derive(Debug, Error)]
pub enum VideoError {
    /// The frame size is refused, or a frame has the wrong number of bytes.
    #[error(transparent)]
    Frame(#[from] RenderError),
    /// The frame rate is outside what a GIF can carry.
    #[error("frame rate {fps} fps: must be finite, in {GIF_FPS_RANGE:?} for a GIF")]
    FrameRate {
        /// The rate asked for (frames/s).
        fps: f64,
    },
    /// The encoder or the writer failed.
    #[error("GIF encoder: {0}")]
    Encode(#[from] gif::EncodingError),
}

/// Writes RGB frames of one size as an animated GIF.
pub struct GifWriter<W: Write> {
    encoder: gif::Encoder<W>,
    width: u32,
    height: u32,
    delay_cs: u16,
    frames: usize,
}

impl<W: Write> GifWriter<W> {
    /// A GIF of `width x height` frames shown at `fps` frames per second (rounded to the
    /// GIF's hundredths of a second), written to `out`.
    pub fn new(out: W, width: u32, height: u32, fps: f64) -> Result<Self, VideoError> {
        if !FRAME_WIDTH_RANGE.contains(&width) || !FRAME_HEIGHT_RANGE.contains(&height) {
            return Err(RenderError::FrameSize { width, height }.into());
        }
        if !(fps.is_finite() && GIF_FPS_RANGE.contains(&fps)) {
            return Err(VideoError::FrameRate { fps });
        }
        // Frame sizes are at most 4096, so they fit the GIF's u16.
        let mut encoder = gif::Encoder::new(out, width as u16, height as u16, &[])?;
        encoder.set_repeat(gif::Repeat::Infinite)?;
        Ok(GifWriter {
            encoder,
            width,
            height,
            delay_cs: (100.0 / fps).round().clamp(1.0, 100.0) as u16,
            frames: 0,
        })
    }

    /// Appends one frame, `height x width x 3` RGB bytes.
    pub fn push(&mut self, rgb: &[u8]) -> Result<(), VideoError> {
        let expected = self.width as usize * self.height as usize * 3;
        if rgb.len() != expected {
            return Err(RenderError::BufferSize {
                width: self.width,
                height: self.height,
                expected,
                got: rgb.len(),
            }
            .into());
        }
        let mut frame =
            gif::Frame::from_rgb_speed(self.width as u16, self.height as u16, rgb, QUANTISER_SPEED);
        frame.delay = self.delay_cs;
        self.encoder.write_frame(&frame)?;
        self.frames += 1;
        Ok(())
    }

    /// Number of frames written.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Finishes the file (the trailer) and returns the writer.
    pub fn finish(self) -> Result<W, VideoError> {
        Ok(self.encoder.into_inner()?)
    }
}
