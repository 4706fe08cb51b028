//! `render` of the native envs: fills the env's [`Scene`] and draws it into a numpy
//! `(H, W, 3)` uint8 array owned by the Python side, with the GIL released.

use numpy::{PyReadwriteArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;
use ridegym_core::ErrorKind;
use ridegym_core::env::Env;
use ridegym_render::{RenderError, Scene, draw_frame};

use crate::typed_error;

/// The exception of a render error: a refused frame size is a setting (`render_width` /
/// `render_height`), a wrong array a usage error, a scene that cannot be drawn a simulation
/// error.
fn render_err(e: RenderError) -> PyErr {
    let kind = match e {
        RenderError::FrameSize { .. } => ErrorKind::InvalidSetting,
        RenderError::BufferSize { .. } => ErrorKind::Usage,
        RenderError::Scene(_) | RenderError::Draw(_) => ErrorKind::Simulation,
    };
    typed_error(kind, e.to_string())
}

/// Draws `env`'s current state into `out` (uint8, C-contiguous, shape (H, W, 3)), reusing
/// `scene`'s buffers.
pub(crate) fn render_into(
    py: Python<'_>,
    env: &Env,
    scene: &mut Scene,
    out: &mut PyReadwriteArray3<'_, u8>,
) -> PyResult<()> {
    let shape = out.shape().to_vec();
    if shape[2] != 3 {
        return Err(typed_error(
            ErrorKind::Usage,
            format!("render output must have shape (H, W, 3), got {shape:?}"),
        ));
    }
    let (h, w) = (
        u32::try_from(shape[0]).unwrap_or(u32::MAX),
        u32::try_from(shape[1]).unwrap_or(u32::MAX),
    );
    let buf = out.as_slice_mut().map_err(|_| {
        typed_error(
            ErrorKind::Usage,
            "render output must be a C-contiguous uint8 array".into(),
        )
    })?;
    py.detach(|| {
        env.scene(scene);
        draw_frame(scene, buf, w, h)
    })
    .map_err(render_err)
}
