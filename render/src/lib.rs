//! # ridegym-render
//!
//! Frames of a ridegym episode: a side view of the road profile with its obstacles, the chassis
//! with its pitch and heave and the wheels, and a strip chart of the recent speed and vertical
//! acceleration, drawn from a plain [`Scene`] (no simulation type inside) into a caller's RGB
//! buffer ([`draw_frame`]); and animated GIFs of such frames ([`video::GifWriter`]).
//!
//! Without the default `draw` feature the crate is the [`Scene`] type alone: the env core
//! depends on it that way to fill scenes, without the drawing stack.

mod scene;

#[cfg(feature = "draw")]
mod frame;
#[cfg(feature = "gif")]
pub mod video;

pub use scene::{BodyOutline, ChassisPose, ObstacleMark, Scene, WheelPose};

#[cfg(feature = "draw")]
pub use frame::{
    DEFAULT_HEIGHT, DEFAULT_WIDTH, FRAME_HEIGHT_RANGE, FRAME_WIDTH_RANGE, RenderError, draw_frame,
};
