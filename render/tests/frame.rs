//! Frames drawn from hand-made scenes: where things land in pixels (checked against the
//! layout's own rule, computed here independently), determinism, and typed refusals.

use ridegym_render::{
    BodyOutline, ChassisPose, DEFAULT_HEIGHT, DEFAULT_WIDTH, ObstacleMark, RenderError, Scene,
    WheelPose, draw_frame,
};

const W: u32 = DEFAULT_WIDTH;
const H: u32 = DEFAULT_HEIGHT;

/// A 10 m view from x = 0, flat but for an arc-like bump of 8 cm at 6-7 m, the CG at x = 4 m,
/// 1.2 m up, a wheel under each axle.
fn scene(pitch_rad: f64) -> Scene {
    let xs: Vec<f64> = (0..=1000).map(|i| f64::from(i) * 0.01).collect();
    let bump = |x: f64| {
        if (6.0..=7.0).contains(&x) {
            0.08 * (1.0 - (2.0 * (x - 6.5)).powi(2))
        } else {
            0.0
        }
    };
    let zs: Vec<f64> = xs.iter().map(|&x| bump(x)).collect();
    let wheel = |x: f64, near| WheelPose {
        x_m: x,
        z_m: 0.35,
        radius_m: 0.35,
        spin_rad: 0.3,
        near,
    };
    Scene {
        time_s: 1.5,
        far_road_z_m: vec![0.0; xs.len()],
        road_x_m: xs,
        road_z_m: zs,
        obstacles: vec![ObstacleMark {
            start_x_m: 6.0,
            end_x_m: 7.0,
            height_m: 0.08,
            near: true,
        }],
        chassis: ChassisPose {
            cg_x_m: 4.0,
            cg_z_m: 1.2,
            pitch_rad,
        },
        body: BodyOutline::default(),
        wheels: vec![
            wheel(5.767, true),
            wheel(1.667, true),
            wheel(5.767, false),
            wheel(1.667, false),
        ],
        speed_m_per_s: 7.0,
        accel_z_m_per_s2: 0.5,
        history_dt_s: 0.001,
        history_window_s: 5.0,
        speed_history_m_per_s: (0..3000).map(|i| 7.0 - 1e-4 * f64::from(i)).collect(),
        accel_z_history_m_per_s2: (0..3000).map(|i| (f64::from(i) * 0.01).sin()).collect(),
    }
}

fn render(s: &Scene) -> Vec<u8> {
    let mut rgb = vec![0u8; (W * H * 3) as usize];
    draw_frame(s, &mut rgb, W, H).expect("draws");
    rgb
}

fn pixel(rgb: &[u8], x: i32, y: i32) -> [u8; 3] {
    let i = (y as usize * W as usize + x as usize) * 3;
    [rgb[i], rgb[i + 1], rgb[i + 2]]
}

/// The side view's pixel of (x, z) by the layout rule of the crate docs: 68 % of the height,
/// datum at 80 % of it, true scale over the road samples' x range (here 10 m over 640 px).
fn to_px(x: f64, z: f64) -> (i32, i32) {
    let view_h = (f64::from(H) * 0.68).round();
    let s = f64::from(W) / 10.0;
    (
        (x * s).round() as i32,
        (view_h * 0.8 - z * s).round() as i32,
    )
}

#[test]
fn things_land_where_the_layout_puts_them() {
    let rgb = render(&scene(0.0));
    // The CG mark is white; the body around it (0.3 m ahead, inside the outline) body blue.
    let (cx, cy) = to_px(4.0, 1.2);
    assert_eq!(pixel(&rgb, cx, cy), [250, 250, 250]);
    let (bx, by) = to_px(4.3, 1.2);
    assert_eq!(pixel(&rgb, bx, by), [52, 101, 164]);
    // Above the roof (CG + 0.7 m) is sky; below the datum is road.
    let (sx, sy) = to_px(4.0, 2.1);
    assert_eq!(pixel(&rgb, sx, sy), [233, 240, 248]);
    let (rx, ry) = to_px(3.5, -0.3);
    assert_eq!(pixel(&rgb, rx, ry), [96, 96, 102]);
    // The near wheel's tyre (between rim and tread) is tyre black.
    let (wx, wy) = to_px(1.667, 0.35 - 0.3);
    assert_eq!(pixel(&rgb, wx, wy), [28, 28, 30]);
    // The bump's crest is drawn in the obstacle colour, 8 cm (5 px) above the datum.
    let (ox, oy) = to_px(6.5, 0.08);
    let column: Vec<[u8; 3]> = (oy - 2..=oy + 2).map(|y| pixel(&rgb, ox, y)).collect();
    assert!(column.contains(&[235, 140, 25]), "{column:?}");
    // The strip charts sit below the view and carry their line colours.
    let view_h = (f64::from(H) * 0.68).round() as usize;
    let below = &rgb[view_h * W as usize * 3..];
    let has = |c: [u8; 3]| below.chunks(3).any(|p| p == c);
    assert!(has([35, 105, 200]), "speed line");
    assert!(has([200, 45, 45]), "acceleration line");
}

#[test]
fn the_same_scene_gives_the_same_pixels() {
    assert_eq!(render(&scene(0.02)), render(&scene(0.02)));
}

#[test]
fn pitch_moves_the_nose_down_and_the_tail_up() {
    let level = render(&scene(0.0));
    let pitched = render(&scene(0.05));
    // 0.05 rad nose down (ISO 8855): 2.4 m ahead of the CG the body drops 12 cm (7.7 px) and
    // 3.1 m behind it rises 15 cm, so the topmost body pixel of those columns moves by more
    // than 4 px (the outline's slope there adds less than a pixel).
    let top_of_body = |rgb: &[u8], x: i32| {
        (0..H as i32)
            .find(|&y| pixel(rgb, x, y) == [52, 101, 164])
            .expect("body in this column")
    };
    let (nose_x, _) = to_px(4.0 + 2.4, 0.0);
    let (tail_x, _) = to_px(4.0 - 3.1, 0.0);
    assert!(top_of_body(&pitched, nose_x) > top_of_body(&level, nose_x) + 4);
    assert!(top_of_body(&pitched, tail_x) + 4 < top_of_body(&level, tail_x));
}

#[test]
fn bad_buffers_and_scenes_are_refused_with_what_is_wrong() {
    let s = scene(0.0);
    let mut short = vec![0u8; 100];
    assert_eq!(
        draw_frame(&s, &mut short, W, H),
        Err(RenderError::BufferSize {
            width: W,
            height: H,
            expected: (W * H * 3) as usize,
            got: 100
        })
    );
    let mut tiny = vec![0u8; 3 * 10 * 10];
    assert!(matches!(
        draw_frame(&s, &mut tiny, 10, 10),
        Err(RenderError::FrameSize {
            width: 10,
            height: 10
        })
    ));
    let mut rgb = vec![0u8; (W * H * 3) as usize];
    let mut bad = s.clone();
    bad.road_z_m.pop();
    let e = draw_frame(&bad, &mut rgb, W, H).unwrap_err();
    assert!(e.to_string().contains("road_z_m"), "{e}");
    let mut bad = s;
    bad.chassis.pitch_rad = f64::NAN;
    assert!(matches!(
        draw_frame(&bad, &mut rgb, W, H),
        Err(RenderError::Scene(_))
    ));
}

#[test]
fn other_frame_sizes_draw() {
    let s = scene(0.0);
    for (w, h) in [(160u32, 120u32), (1280, 720)] {
        let mut rgb = vec![0u8; (w * h * 3) as usize];
        draw_frame(&s, &mut rgb, w, h).expect("draws");
        assert!(rgb.chunks(3).any(|p| p == [52, 101, 164]));
    }
}
