//! Drawing one [`Scene`] into an RGB buffer with plotters' bitmap backend.
//!
//! Layout: the upper 68 % of the frame is the side view, true to scale in x and z (so a 6 cm
//! bump is a few pixels high, as it is beside a 2 m tall vehicle), the road datum at 80 % of
//! its height, the camera following the vehicle; the lower part holds two strip charts over the
//! scene's history window, speed (km/h) above vertical acceleration (m/s^2). Each strip column
//! shows the min-max envelope of the samples that fall in it, so short acceleration peaks stay
//! visible whatever the sample rate.

use std::ops::RangeInclusive;
use std::sync::OnceLock;

use plotters::backend::RGBPixel;
use plotters::prelude::*;
use plotters::style::FontStyle;
use thiserror::Error;

use crate::scene::{Scene, WheelPose};

/// Default frame width (px): a multiple of 16, as video encoders want.
pub const DEFAULT_WIDTH: u32 = 640;
/// Default frame height (px): a multiple of 16.
pub const DEFAULT_HEIGHT: u32 = 384;
/// Allowed frame widths (px).
pub const FRAME_WIDTH_RANGE: RangeInclusive<u32> = 160..=4096;
/// Allowed frame heights (px).
pub const FRAME_HEIGHT_RANGE: RangeInclusive<u32> = 120..=4096;

/// Text uses DejaVu Sans, embedded and registered with plotters' ab_glyph backend, so no
/// system font is needed. The one copy of the file lives with the study's plots.
const FONT: &[u8] = include_bytes!("../../baselines/study/assets/DejaVuSans.ttf");
const FAMILY: &str = "sans-serif";

/// Why a frame could not be drawn.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum RenderError {
    /// The frame size is outside the allowed range.
    #[error(
        "frame size {width}x{height}: width must be in {FRAME_WIDTH_RANGE:?} and height in {FRAME_HEIGHT_RANGE:?} px"
    )]
    FrameSize {
        /// The width asked for (px).
        width: u32,
        /// The height asked for (px).
        height: u32,
    },
    /// The buffer does not hold `width x height x 3` bytes.
    #[error(
        "RGB buffer of {got} bytes for a {width}x{height} frame: must be {expected} (height x width x 3)"
    )]
    BufferSize {
        /// Frame width (px).
        width: u32,
        /// Frame height (px).
        height: u32,
        /// Bytes needed.
        expected: usize,
        /// Bytes given.
        got: usize,
    },
    /// The scene cannot be drawn (too few road samples, a non-finite value).
    #[error("scene: {0}")]
    Scene(String),
    /// The backend failed.
    #[error("drawing: {0}")]
    Draw(String),
}

const SKY: RGBColor = RGBColor(233, 240, 248);
const ROAD: RGBColor = RGBColor(96, 96, 102);
const SURFACE: RGBColor = RGBColor(35, 35, 38);
const FAR_SURFACE: RGBColor = RGBColor(150, 150, 160);
const OBSTACLE: RGBColor = RGBColor(235, 140, 25);
const FAR_OBSTACLE: RGBColor = RGBColor(240, 190, 130);
const TICK: RGBColor = RGBColor(175, 175, 182);
const BODY: RGBColor = RGBColor(52, 101, 164);
const BODY_EDGE: RGBColor = RGBColor(25, 50, 90);
const WINDOW: RGBColor = RGBColor(185, 210, 235);
const TYRE: RGBColor = RGBColor(28, 28, 30);
const RIM: RGBColor = RGBColor(175, 178, 185);
const FAR_WHEEL: RGBColor = RGBColor(120, 122, 130);
const CG_MARK: RGBColor = RGBColor(250, 250, 250);
const PANEL: RGBColor = RGBColor(250, 250, 250);
const PANEL_EDGE: RGBColor = RGBColor(200, 200, 205);
const SPEED_LINE: RGBColor = RGBColor(35, 105, 200);
const ACCEL_LINE: RGBColor = RGBColor(200, 45, 45);
const TEXT: RGBColor = RGBColor(20, 20, 20);

fn font_family() -> Result<&'static str, RenderError> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        plotters::style::register_font(FAMILY, FontStyle::Normal, FONT)
            .map_err(|_| "embedded font is invalid".to_string())
    })
    .clone()
    .map(|()| FAMILY)
    .map_err(RenderError::Draw)
}

fn draw_err<E: std::fmt::Debug>(e: E) -> RenderError {
    RenderError::Draw(format!("{e:?}"))
}

/// Checks the frame size and the buffer length for [`draw_frame`].
fn check_buffer(len: usize, width: u32, height: u32) -> Result<(), RenderError> {
    if !FRAME_WIDTH_RANGE.contains(&width) || !FRAME_HEIGHT_RANGE.contains(&height) {
        return Err(RenderError::FrameSize { width, height });
    }
    let expected = width as usize * height as usize * 3;
    if len != expected {
        return Err(RenderError::BufferSize {
            width,
            height,
            expected,
            got: len,
        });
    }
    Ok(())
}

fn check_scene(scene: &Scene) -> Result<(), RenderError> {
    let n = scene.road_x_m.len();
    if n < 2 || scene.road_z_m.len() != n {
        return Err(RenderError::Scene(format!(
            "road_x_m and road_z_m must have the same length, at least 2 (got {} and {})",
            n,
            scene.road_z_m.len()
        )));
    }
    if !scene.far_road_z_m.is_empty() && scene.far_road_z_m.len() != n {
        return Err(RenderError::Scene(format!(
            "far_road_z_m must be empty or as long as road_x_m ({n}), got {}",
            scene.far_road_z_m.len()
        )));
    }
    let (x0, x1) = (scene.road_x_m[0], scene.road_x_m[n - 1]);
    if !(x0.is_finite() && x1.is_finite() && x1 > x0) {
        return Err(RenderError::Scene(format!(
            "road_x_m must increase (from {x0} to {x1})"
        )));
    }
    let c = scene.chassis;
    if ![c.cg_x_m, c.cg_z_m, c.pitch_rad, scene.time_s]
        .iter()
        .all(|v| v.is_finite())
    {
        return Err(RenderError::Scene(
            "chassis pose and time must be finite".into(),
        ));
    }
    Ok(())
}

/// Pixel mapping of the side view: true scale, x to the right, z up, datum at `ground_y`.
#[derive(Clone, Copy)]
struct View {
    x0: f64,
    px_per_m: f64,
    ground_y: f64,
}

impl View {
    fn px(&self, x: f64, z: f64) -> (i32, i32) {
        (
            ((x - self.x0) * self.px_per_m).round() as i32,
            (self.ground_y - z * self.px_per_m).round() as i32,
        )
    }

    fn len(&self, m: f64) -> i32 {
        (m * self.px_per_m).round().max(1.0) as i32
    }
}

type Area<'a> = DrawingArea<BitMapBackend<'a, RGBPixel>, plotters::coord::Shift>;

/// Draws `scene` into `rgb`, a `height x width x 3` row-major RGB buffer (the layout of a
/// numpy `(H, W, 3)` uint8 array). Deterministic: the same scene gives the same pixels.
pub fn draw_frame(
    scene: &Scene,
    rgb: &mut [u8],
    width: u32,
    height: u32,
) -> Result<(), RenderError> {
    check_buffer(rgb.len(), width, height)?;
    check_scene(scene)?;
    let family = font_family()?;
    let backend = BitMapBackend::<RGBPixel>::with_buffer_and_format(rgb, (width, height))
        .map_err(draw_err)?;
    let root = backend.into_drawing_area();
    root.fill(&SKY).map_err(draw_err)?;
    let view_h = (f64::from(height) * 0.68).round() as i32;
    side_view(&root, scene, width as i32, view_h, family)?;
    let strip_top = view_h + 2;
    let strip_h = (height as i32 - strip_top) / 2;
    strip(
        &root,
        scene,
        Strip {
            top: strip_top,
            height: strip_h - 2,
            width: width as i32,
            colour: SPEED_LINE,
            label: "speed",
            unit: "km/h",
            scale: 3.6,
            now: scene.speed_m_per_s,
            symmetric: false,
        },
        &scene.speed_history_m_per_s,
        family,
    )?;
    strip(
        &root,
        scene,
        Strip {
            top: strip_top + strip_h,
            height: strip_h - 2,
            width: width as i32,
            colour: ACCEL_LINE,
            label: "a_z (CG)",
            unit: "m/s\u{b2}",
            scale: 1.0,
            now: scene.accel_z_m_per_s2,
            symmetric: true,
        },
        &scene.accel_z_history_m_per_s2,
        family,
    )?;
    root.present().map_err(draw_err)?;
    Ok(())
}

fn side_view(
    root: &Area<'_>,
    scene: &Scene,
    width: i32,
    view_h: i32,
    family: &str,
) -> Result<(), RenderError> {
    let n = scene.road_x_m.len();
    let (x0, x1) = (scene.road_x_m[0], scene.road_x_m[n - 1]);
    let view = View {
        x0,
        px_per_m: f64::from(width) / (x1 - x0),
        ground_y: f64::from(view_h) * 0.8,
    };
    let surface: Vec<(i32, i32)> = scene
        .road_x_m
        .iter()
        .zip(&scene.road_z_m)
        .map(|(&x, &z)| view.px(x, if z.is_finite() { z } else { 0.0 }))
        .collect();

    // Far track first, so the near road covers it.
    if !scene.far_road_z_m.is_empty() {
        let far: Vec<(i32, i32)> = scene
            .road_x_m
            .iter()
            .zip(&scene.far_road_z_m)
            .map(|(&x, &z)| view.px(x, if z.is_finite() { z } else { 0.0 }))
            .collect();
        let lift = view.len(0.04);
        let far: Vec<(i32, i32)> = far.into_iter().map(|(x, y)| (x, y - lift)).collect();
        root.draw(&PathElement::new(far.clone(), FAR_SURFACE.stroke_width(1)))
            .map_err(draw_err)?;
        for o in scene.obstacles.iter().filter(|o| !o.near) {
            let seg = segment(&scene.road_x_m, &far, o.start_x_m, o.end_x_m);
            if seg.len() >= 2 {
                root.draw(&PathElement::new(seg, FAR_OBSTACLE.stroke_width(2)))
                    .map_err(draw_err)?;
            }
        }
    }
    for w in scene.wheels.iter().filter(|w| !w.near) {
        wheel(root, &view, w, false)?;
    }

    // The near road: filled below its profile.
    let mut ground = surface.clone();
    ground.push((width, view_h));
    ground.push((0, view_h));
    root.draw(&Polygon::new(ground, ROAD.filled()))
        .map_err(draw_err)?;
    root.draw(&PathElement::new(surface.clone(), SURFACE.stroke_width(2)))
        .map_err(draw_err)?;
    for o in scene.obstacles.iter().filter(|o| o.near) {
        let seg = segment(&scene.road_x_m, &surface, o.start_x_m, o.end_x_m);
        if seg.len() >= 2 {
            root.draw(&PathElement::new(seg, OBSTACLE.stroke_width(3)))
                .map_err(draw_err)?;
        }
    }
    // Distance ticks every metre in the road, labelled every 5 m: they show the motion.
    let label_font = (family, 11).into_font().color(&RGBColor(225, 225, 230));
    let mut m = x0.ceil();
    while m <= x1 {
        let (x, y) = view.px(m, 0.0);
        let big = (m as i64).rem_euclid(5) == 0;
        let depth = view.len(if big { 0.25 } else { 0.12 });
        root.draw(&PathElement::new(
            vec![(x, y + view.len(0.08)), (x, y + depth)],
            TICK.stroke_width(1),
        ))
        .map_err(draw_err)?;
        if big {
            root.draw(&Text::new(
                format!("{} m", m as i64),
                (x + 2, y + view.len(0.1)),
                label_font.clone(),
            ))
            .map_err(draw_err)?;
        }
        m += 1.0;
    }

    body(root, &view, scene)?;
    for w in scene.wheels.iter().filter(|w| w.near) {
        wheel(root, &view, w, true)?;
    }

    let c = scene.chassis;
    let header = format!(
        "t {:6.2} s    x {:6.1} m    {:5.1} km/h    pitch {:+5.2}\u{b0}    z_CG {:5.3} m",
        scene.time_s,
        c.cg_x_m,
        scene.speed_m_per_s * 3.6,
        c.pitch_rad.to_degrees(),
        c.cg_z_m
    );
    root.draw(&Text::new(
        header,
        (6, 4),
        (family, 14).into_font().color(&TEXT),
    ))
    .map_err(draw_err)?;
    Ok(())
}

/// The pixels of `path` (sampled at `xs`) with x in [x_start, x_end].
fn segment(xs: &[f64], path: &[(i32, i32)], x_start: f64, x_end: f64) -> Vec<(i32, i32)> {
    let a = xs.partition_point(|&x| x < x_start);
    let b = xs.partition_point(|&x| x <= x_end);
    path[a.min(b)..b].to_vec()
}

fn body(root: &Area<'_>, view: &View, scene: &Scene) -> Result<(), RenderError> {
    let c = scene.chassis;
    let b = scene.body;
    let (s, co) = c.pitch_rad.sin_cos();
    // Rotation about y, nose down positive: a point ahead of the CG goes down.
    let world =
        |px: f64, pz: f64| view.px(c.cg_x_m + px * co + pz * s, c.cg_z_m - px * s + pz * co);
    let (f, r, lo, hi) = (b.front_x_m, b.rear_x_m, b.bottom_z_m, b.top_z_m);
    let (len, h) = (f - r, hi - lo);
    let bonnet = lo + 0.48 * h;
    let screen_base = f - 0.2 * len;
    let roof_front = f - 0.36 * len;
    let outline = vec![
        world(r, lo),
        world(f, lo),
        world(f, bonnet - 0.06 * h),
        world(f - 0.04 * len, bonnet),
        world(screen_base, bonnet + 0.04 * h),
        world(roof_front, hi),
        world(r + 0.03 * len, hi),
        world(r, hi - 0.05 * h),
    ];
    root.draw(&Polygon::new(outline.clone(), BODY.filled()))
        .map_err(draw_err)?;
    let mut edge = outline;
    edge.push(edge[0]);
    root.draw(&PathElement::new(edge, BODY_EDGE.stroke_width(1)))
        .map_err(draw_err)?;
    let glass_lo = bonnet + 0.1 * h;
    let glass_hi = hi - 0.08 * h;
    let window = vec![
        world(screen_base - 0.03 * len, glass_lo),
        world(roof_front - 0.01 * len, glass_hi),
        world(r + 0.1 * len, glass_hi),
        world(r + 0.1 * len, glass_lo),
    ];
    root.draw(&Polygon::new(window, WINDOW.filled()))
        .map_err(draw_err)?;
    // The CG, as a ringed dot.
    let cg = view.px(c.cg_x_m, c.cg_z_m);
    let r_cg = view.len(0.07).max(3);
    root.draw(&Circle::new(cg, r_cg, CG_MARK.filled()))
        .map_err(draw_err)?;
    root.draw(&Circle::new(cg, r_cg, BODY_EDGE.stroke_width(1)))
        .map_err(draw_err)?;
    Ok(())
}

fn wheel(root: &Area<'_>, view: &View, w: &WheelPose, near: bool) -> Result<(), RenderError> {
    if ![w.x_m, w.z_m, w.radius_m, w.spin_rad]
        .iter()
        .all(|v| v.is_finite())
    {
        return Ok(());
    }
    let centre = view.px(w.x_m, w.z_m);
    let r = view.len(w.radius_m);
    if !near {
        root.draw(&Circle::new(centre, r, FAR_WHEEL.filled()))
            .map_err(draw_err)?;
        return Ok(());
    }
    root.draw(&Circle::new(centre, r, TYRE.filled()))
        .map_err(draw_err)?;
    let rim = (f64::from(r) * 0.62).round() as i32;
    root.draw(&Circle::new(centre, rim, RIM.filled()))
        .map_err(draw_err)?;
    // Three spokes at the spin angle: clockwise on screen when rolling forward.
    for k in 0..3 {
        let a = w.spin_rad + f64::from(k) * std::f64::consts::TAU / 3.0;
        let end = (
            centre.0 + (f64::from(rim) * a.sin()).round() as i32,
            centre.1 - (f64::from(rim) * a.cos()).round() as i32,
        );
        root.draw(&PathElement::new(vec![centre, end], TYRE.stroke_width(2)))
            .map_err(draw_err)?;
    }
    root.draw(&Circle::new(centre, (rim / 4).max(1), TYRE.filled()))
        .map_err(draw_err)?;
    Ok(())
}

struct Strip {
    top: i32,
    height: i32,
    width: i32,
    colour: RGBColor,
    label: &'static str,
    unit: &'static str,
    /// Display units per SI unit.
    scale: f64,
    /// The value now (SI).
    now: f64,
    /// A range symmetric about zero (with a zero line), else the data's own range.
    symmetric: bool,
}

/// The smallest of 1, 2, 5 x 10^k at or above `v` (v > 0).
fn nice_ceiling(v: f64) -> f64 {
    let p = 10f64.powf(v.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p)
        .find(|&c| c >= v * (1.0 - 1e-12))
        .unwrap_or(10.0 * p)
}

fn strip(
    root: &Area<'_>,
    scene: &Scene,
    s: Strip,
    history: &[f64],
    family: &str,
) -> Result<(), RenderError> {
    if s.height < 8 {
        return Ok(());
    }
    let (left, right) = (4, s.width - 4);
    let (top, bottom) = (s.top, s.top + s.height);
    root.draw(&Rectangle::new(
        [(left, top), (right, bottom)],
        PANEL.filled(),
    ))
    .map_err(draw_err)?;
    root.draw(&Rectangle::new(
        [(left, top), (right, bottom)],
        PANEL_EDGE.stroke_width(1),
    ))
    .map_err(draw_err)?;

    let values = history
        .iter()
        .map(|v| v * s.scale)
        .filter(|v| v.is_finite());
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    let (lo, hi) = if !lo.is_finite() {
        if s.symmetric { (-1.0, 1.0) } else { (0.0, 1.0) }
    } else if s.symmetric {
        let a = nice_ceiling(lo.abs().max(hi.abs()).max(0.5));
        (-a, a)
    } else {
        let mid = 0.5 * (lo + hi);
        let half = (0.5 * (hi - lo)).max(1.0) * 1.15;
        (mid - half, mid + half)
    };
    let (pad_top, pad_bottom) = (3.0, 3.0);
    let y_of = |v: f64| {
        let f = (v - lo) / (hi - lo);
        (f64::from(bottom) - pad_bottom - f * (f64::from(s.height) - pad_top - pad_bottom)).round()
            as i32
    };
    if s.symmetric {
        let y0 = y_of(0.0);
        root.draw(&PathElement::new(
            vec![(left + 1, y0), (right - 1, y0)],
            PANEL_EDGE.stroke_width(1),
        ))
        .map_err(draw_err)?;
    }

    // Min-max envelope per pixel column over the history window, newest at the right edge.
    let window = scene.history_window_s.max(scene.history_dt_s).max(1e-9);
    let plot_w = f64::from(right - left - 2);
    let n = history.len();
    let mut columns: Vec<(i32, f64, f64)> = Vec::new();
    for (i, v) in history.iter().enumerate() {
        let v = v * s.scale;
        if !v.is_finite() {
            continue;
        }
        let age = (n - 1 - i) as f64 * scene.history_dt_s;
        if age > window {
            continue;
        }
        let col = left + 1 + ((1.0 - age / window) * plot_w).round() as i32;
        match columns.last_mut() {
            Some((c, a, b)) if *c == col => {
                *a = a.min(v);
                *b = b.max(v);
            }
            _ => columns.push((col, v, v)),
        }
    }
    if columns.len() >= 2 {
        let mut path = Vec::with_capacity(2 * columns.len());
        for &(c, a, b) in &columns {
            path.push((c, y_of(a)));
            if b != a {
                path.push((c, y_of(b)));
            }
        }
        root.draw(&PathElement::new(path, s.colour.stroke_width(1)))
            .map_err(draw_err)?;
    }

    let font = (family, 12).into_font().color(&TEXT);
    let small = (family, 10).into_font().color(&RGBColor(110, 110, 115));
    root.draw(&Text::new(
        format!("{} {:+.2} {}", s.label, s.now * s.scale, s.unit),
        (left + 4, top + 2),
        font,
    ))
    .map_err(draw_err)?;
    root.draw(&Text::new(
        format!("[{lo:.1}, {hi:.1}] {}, last {:.0} s", s.unit, window),
        (right - 170, top + 2),
        small,
    ))
    .map_err(draw_err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_ceiling_picks_1_2_5() {
        assert_eq!(nice_ceiling(0.7), 1.0);
        assert_eq!(nice_ceiling(1.0), 1.0);
        assert_eq!(nice_ceiling(1.3), 2.0);
        assert_eq!(nice_ceiling(3.0), 5.0);
        assert_eq!(nice_ceiling(7.0), 10.0);
        assert_eq!(nice_ceiling(12.0), 20.0);
    }

    #[test]
    fn buffer_of_the_wrong_size_is_refused_with_both_sizes() {
        let e = check_buffer(10, 640, 384).unwrap_err();
        assert_eq!(
            e,
            RenderError::BufferSize {
                width: 640,
                height: 384,
                expected: 640 * 384 * 3,
                got: 10
            }
        );
        assert!(matches!(
            check_buffer(0, 10, 384),
            Err(RenderError::FrameSize { width: 10, .. })
        ));
    }
}
