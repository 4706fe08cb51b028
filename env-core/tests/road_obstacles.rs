//! Discrete obstacles on one track or both: shapes against their closed forms, the rigid
//! disc's envelope of a pothole, typed errors, and roll excited by a one-sided obstacle only.

use ridegym_core::CoreError;
use ridegym_core::iso8608::{self, Iso8608Spec, RoadClass};
use ridegym_core::road::{Road, Side};
use ridegym_core::sim::{SimSettings, Simulation};
use ridegym_core::vehicle::VehicleConfig;

const R: f64 = 0.3495;

fn road(text: &str) -> Road {
    Road::from_toml_str(text).unwrap_or_else(|e| panic!("{e}\n{text}"))
}

fn field_of(r: Result<Road, CoreError>) -> String {
    match r {
        Err(CoreError::InvalidValue { field, .. }) => field,
        other => panic!("expected InvalidValue, got {other:?}"),
    }
}

/// Rigid-wheel centre height at `x` on `side` (penetration 0), by bisection on z.
fn centre_height(road: &Road, side: Side, x: f64) -> f64 {
    let (mut lo, mut hi) = (-1.0, 1.0); // lo: in contact, hi: free
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if road.disc_contact_on(side, x, mid, R).is_some() {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

const HUMP: &str = "end_x_m = 30.0\n[[obstacle]]\ntype = \"hump\"\ncentre_x_m = 10.0\n\
                    height_m = 0.075\nramp_length_m = 0.9\ntop_length_m = 2.5\n";

#[test]
fn trapezoidal_hump_profile_matches_its_shape() {
    let r = road(HUMP);
    // Independent closed form: starts at 10 - 2.15 = 7.85, top from 8.75 to 11.25, ends 12.15.
    let expected = |x: f64| {
        if x <= 7.85 || x >= 12.15 {
            0.0
        } else if x < 8.75 {
            0.075 * (x - 7.85) / 0.9
        } else if x <= 11.25 {
            0.075
        } else {
            0.075 * (12.15 - x) / 0.9
        }
    };
    for i in 0..=600 {
        let x = 7.0 + i as f64 * 0.01;
        for side in [Side::Left, Side::Right] {
            // Linear interpolation between the shape's own breakpoints: exact to rounding.
            assert!(
                (r.height_on(side, x) - expected(x)).abs() < 1e-12,
                "x = {x}"
            );
        }
    }
    let o = r.bumps()[0];
    assert!((o.start_x() - 7.85).abs() < 1e-12 && (o.end_x() - 12.15).abs() < 1e-12);
    // On the flat top the rigid disc rides at h + r; on flat ground at r.
    assert!((centre_height(&r, Side::Left, 10.0) - (0.075 + R)).abs() < 1e-12);
    assert!((centre_height(&r, Side::Left, 3.0) - R).abs() < 1e-12);
}

#[test]
fn obstacles_superpose_on_the_random_profile() {
    let iso = "[iso8608]\nclass = \"D\"\nseed = 5\nlength_m = 60.0\n";
    let plain = road(iso);
    let text = format!(
        "{iso}[[obstacle]]\ntype = \"hump\"\ncentre_x_m = 30.0\nheight_m = 0.05\n\
         ramp_length_m = 0.5\ntop_length_m = 1.0\ntracks = \"left\"\n"
    );
    let with_hump = road(&text);
    let hump = road(
        "end_x_m = 60.0\n[[obstacle]]\ntype = \"hump\"\ncentre_x_m = 30.0\nheight_m = 0.05\n\
         ramp_length_m = 0.5\ntop_length_m = 1.0\n",
    );
    for i in 0..=4000 {
        let x = 27.0 + i as f64 * 0.0015;
        let d = with_hump.height_on(Side::Left, x) - plain.height_on(Side::Left, x);
        // Both profiles are piecewise linear with breakpoints in the merged polyline: the sum
        // is exact up to rounding of mm-scale heights.
        assert!((d - hump.height(x)).abs() < 1e-12, "x = {x}: {d}");
        assert_eq!(
            with_hump.height_on(Side::Right, x),
            plain.height_on(Side::Right, x),
            "the right track has no hump"
        );
    }
    // The random profile on the grid is the generator's samples (faded in over 10 m, 1 past).
    let samples = iso8608::generate(
        &Iso8608Spec {
            class: RoadClass::D,
            seed: 5,
            length_m: 60.0,
        },
        1.70,
    )
    .unwrap();
    for j in [0, 100, 200, 700, 1100] {
        let x = j as f64 * iso8608::GRID_STEP_M;
        assert!((plain.height_on(Side::Left, x) - samples.left[j]).abs() < 1e-15);
        assert!((plain.height_on(Side::Right, x) - samples.right[j]).abs() < 1e-15);
    }
    assert!(
        samples.left[700] != samples.right[700],
        "two tracks, not one"
    );
}

#[test]
fn rigid_disc_bridges_a_short_pothole_and_drops_into_a_long_one() {
    // Short: 0.3 m long, 0.1 m deep. The disc hangs on the two edges, its centre on the larger
    // of the circles of radius r about the edge corners (7.85, 0) and (8.15, 0); the deepest
    // dip, midway, is r - sqrt(r^2 - 0.15^2) = 34 mm, less than the depth.
    let short = road(
        "end_x_m = 20.0\n[[obstacle]]\ntype = \"pothole\"\ncentre_x_m = 8.0\ndepth_m = 0.1\n\
         length_m = 0.3\n",
    );
    let corner = |x: f64, cx: f64| {
        let d = x - cx;
        if d.abs() < R {
            (R * R - d * d).sqrt()
        } else {
            f64::NEG_INFINITY
        }
    };
    for i in -40..=40 {
        let x = 8.0 + i as f64 * 0.01;
        // Over flat ground the disc rests on it; over the hole, on the corners.
        let expected = if x <= 7.85 || x >= 8.15 {
            R
        } else {
            corner(x, 7.85).max(corner(x, 8.15))
        };
        let z = centre_height(&short, Side::Left, x);
        // Bisection to 1e-16 m; the closed form is exact.
        assert!((z - expected).abs() < 1e-9, "x = {x}: {z} vs {expected}");
    }
    let dip = R - centre_height(&short, Side::Left, 8.0);
    assert!((dip - (R - (R * R - 0.15f64 * 0.15).sqrt())).abs() < 1e-9);
    assert!(dip < 0.1, "bridged: {dip}");
    // Long: 1.2 m, 40 mm deep. The disc reaches the bottom: centre at r - depth mid-hole.
    let long = road(
        "end_x_m = 20.0\n[[obstacle]]\ntype = \"pothole\"\ncentre_x_m = 8.0\ndepth_m = 0.04\n\
         length_m = 1.2\ntracks = \"right\"\n",
    );
    assert!((centre_height(&long, Side::Right, 8.0) - (R - 0.04)).abs() < 1e-9);
    assert!((centre_height(&long, Side::Left, 8.0) - R).abs() < 1e-12);
    assert_eq!(long.height_on(Side::Right, 8.0), -0.04);
    assert_eq!(long.bumps()[0].height, -0.04);
}

#[test]
fn cushion_touches_the_tracks_within_its_width() {
    let cushion = |cy: f64, wy: f64| {
        format!(
            "end_x_m = 20.0\n[[obstacle]]\ntype = \"cushion\"\ncentre_x_m = 8.0\nheight_m = \
             0.07\nramp_length_m = 0.4\ntop_length_m = 1.5\ncentre_y_m = {cy}\nwidth_y_m = {wy}\n"
        )
    };
    // Wheel paths at y = +/-0.85 m (track width 1.70 m).
    let left = road(&cushion(0.85, 1.0));
    assert_eq!(left.height_on(Side::Left, 8.0), 0.07);
    assert_eq!(left.height_on(Side::Right, 8.0), 0.0);
    let both = road(&cushion(0.0, 1.8));
    assert_eq!(both.height_on(Side::Right, 8.0), 0.07);
    let right = road(&cushion(-0.6, 0.6));
    assert_eq!(right.height_on(Side::Right, 8.0), 0.07);
    assert_eq!(right.height_on(Side::Left, 8.0), 0.0);
    // A bus-straddle cushion between the wheel paths touches neither: refused.
    assert_eq!(
        field_of(Road::from_toml_str(&cushion(0.0, 1.6))),
        "obstacle[0].centre_y_m"
    );
}

#[test]
fn bad_obstacles_name_the_field() {
    let one = |body: &str| format!("end_x_m = 50.0\n[[obstacle]]\n{body}");
    let f = |body: &str| field_of(Road::from_toml_str(&one(body)));
    assert_eq!(
        f("type = \"pothole\"\ncentre_x_m = 5.0\ndepth_m = -0.05\nlength_m = 0.4\n"),
        "obstacle[0].depth_m"
    );
    assert_eq!(
        f(
            "type = \"hump\"\ncentre_x_m = 5.0\nheight_m = 0.4\nramp_length_m = 1\n\
           top_length_m = 1\n"
        ),
        "obstacle[0].height_m"
    );
    assert_eq!(
        f(
            "type = \"hump\"\ncentre_x_m = 5.0\nheight_m = 0.1\nramp_length_m = 0.0\n\
           top_length_m = 1\n"
        ),
        "obstacle[0].ramp_length_m"
    );
    assert_eq!(
        f("type = \"arc\"\ncentre_x_m = nan\nheight_m = 0.06\nwidth_m = 0.4\n"),
        "obstacle[0].centre_x_m"
    );
    // Overlap on one track is refused; the same place on the other track is not.
    let two = |tracks: &str| {
        format!(
            "end_x_m = 50.0\n[[obstacle]]\ntype = \"arc\"\ncentre_x_m = 10.0\nheight_m = 0.06\n\
             width_m = 0.4\ntracks = \"left\"\n[[obstacle]]\ntype = \"pothole\"\ncentre_x_m = \
             10.1\ndepth_m = 0.03\nlength_m = 0.5\ntracks = \"{tracks}\"\n"
        )
    };
    assert_eq!(field_of(Road::from_toml_str(&two("both"))), "obstacle[1]");
    assert!(Road::from_toml_str(&two("right")).is_ok());
    // Overlap with the paper's series is named too.
    let series = "[series]\ncount = 2\nheight_m = 0.06\nwidth_m = 0.4\nspacing_m = 10.0\n\
                  first_bump_x_m = 15.0\n[[obstacle]]\ntype = \"pothole\"\ncentre_x_m = 25.1\n\
                  depth_m = 0.03\nlength_m = 0.4\n";
    assert_eq!(field_of(Road::from_toml_str(series)), "obstacle[0]");
    // Unknown keys and types are parse errors naming them.
    for (body, word) in [
        (
            "type = \"hump\"\ncentre_x_m = 5.0\nheight_m = 0.1\nramp_length_m = 1\n\
          top_length_m = 1\nwidth_m = 3\n",
            "width_m",
        ),
        ("type = \"kerb\"\ncentre_x_m = 5.0\n", "kerb"),
    ] {
        match Road::from_toml_str(&one(body)) {
            Err(CoreError::Parse { message, .. }) => {
                assert!(message.contains(word), "{message}")
            }
            other => panic!("{other:?}"),
        }
    }
    assert_eq!(
        field_of(Road::from_toml_str(
            "[iso8608]\nclass = \"C\"\nseed = 1\nlength_m = 1.0\n"
        )),
        "iso8608.length_m"
    );
    assert!(matches!(
        Road::from_toml_str("[iso8608]\nclass = \"J\"\nseed = 1\nlength_m = 100.0\n"),
        Err(CoreError::Parse { .. })
    ));
}

/// Roll angle (rad, about x) and roll rate (rad/s) of the chassis at the current state.
fn roll(sim: &Simulation) -> (f64, f64) {
    let vm = sim.vehicle();
    let ch = vm.bodies().chassis;
    let rot = vm.model().body_rotation(ch);
    let m = rot.matrix();
    (
        m[(2, 1)].atan2(m[(2, 2)]),
        vm.model().angular_velocity(ch).x,
    )
}

/// Largest |roll| and |roll rate| while driving over `road` at 25 km/h with the cruise torque.
fn max_roll(road: &Road) -> (f64, f64) {
    let (angle, rate, _) = drive(&VehicleConfig::paper_default(), road);
    (angle, rate)
}

/// Largest |roll| (rad) and |roll rate| (rad/s) of `vehicle` driven over `road` at 25 km/h
/// with the cruise torque, and its CG vertical acceleration trace (m/s^2).
fn drive(vehicle: &VehicleConfig, road: &Road) -> (f64, f64, Vec<f64>) {
    let (angle, rate, accel, _) = drive_travel(vehicle, road);
    (angle, rate, accel)
}

/// As [`drive`], with the largest |left - right| suspension travel at the front and the rear
/// axle (m).
fn drive_travel(vehicle: &VehicleConfig, road: &Road) -> (f64, f64, Vec<f64>, [f64; 2]) {
    let settings = SimSettings {
        run_in_m: 5.0,
        ..SimSettings::default()
    };
    let mut sim = Simulation::new(vehicle, road, &settings).unwrap();
    let mut accel = Vec::new();
    let mut differential = [0.0f64; 2];
    let (mut angle, mut rate): (f64, f64) = (0.0, 0.0);
    // 12 m past the start at 6.9 m/s: both axles over the obstacle, and a roll period after.
    for _ in 0..2500 {
        sim.step(0.0).unwrap();
        let (a, r) = roll(&sim);
        angle = angle.max(a.abs());
        rate = rate.max(r.abs());
        let o = sim.outputs();
        accel.push(o.cg_accel_z);
        let t = o.suspension_travel;
        differential[0] = differential[0].max((t[0] - t[1]).abs());
        differential[1] = differential[1].max((t[2] - t[3]).abs());
    }
    (angle, rate, accel, differential)
}

#[test]
fn one_sided_obstacle_excites_roll_symmetric_does_not() {
    let arc = |tracks: &str| {
        road(&format!(
            "end_x_m = 40.0\n[[obstacle]]\ntype = \"arc\"\ncentre_x_m = 10.0\nheight_m = 0.06\n\
             width_m = 0.4\ntracks = \"{tracks}\"\n"
        ))
    };
    let hump_left = road(&HUMP.replace(
        "top_length_m = 2.5\n",
        "top_length_m = 2.5\ntracks = \"left\"\n",
    ));
    let (sym_angle, sym_rate) = max_roll(&arc("both"));
    // The model is mirror-symmetric and so is the road: roll stays at rounding level (the
    // state is O(1); 1e-9 rad leaves many orders for summation-order asymmetry).
    assert!(
        sym_angle < 1e-9 && sym_rate < 1e-9,
        "{sym_angle} {sym_rate}"
    );
    let (sym_hump, _) = max_roll(&road(HUMP));
    eprintln!("symmetric arc: {sym_angle:e} rad, {sym_rate:e} rad/s; hump {sym_hump:e} rad");
    assert!(sym_hump < 1e-9, "{sym_hump}");
    for (name, r) in [("arc", arc("left")), ("hump", hump_left)] {
        let (angle, rate) = max_roll(&r);
        eprintln!("one-sided {name}: {angle:e} rad, {rate:e} rad/s");
        // A 60-75 mm step under one wheel path 1.7 m wide: an order of 10 mrad of roll at
        // least (a quasi-static 0.06 / 1.7 = 35 mrad for the axle, less for the body).
        assert!(
            angle > 1e-3 && rate > 1e-2,
            "{name}: {angle} rad, {rate} rad/s"
        );
    }
}

#[test]
fn anti_roll_bars_resist_one_sided_travel_and_leave_heave_alone() {
    let bars = |front: f64, rear: f64| {
        let mut v = VehicleConfig::paper_default();
        v.front.anti_roll_bar_n_m_per_rad = front;
        v.rear.anti_roll_bar_n_m_per_rad = rear;
        v.validate().unwrap();
        v
    };
    let plain = VehicleConfig::paper_default();
    // About the leaf springs' own roll stiffness (21 kN m/rad), and 4 times the torsion bars'.
    let (front_bar, rear_bar) = (bars(20_000.0, 0.0), bars(0.0, 20_000.0));
    // Symmetric hump: the bars' twist stays zero, so the response is the plain vehicle's
    // (to rounding: the twist is theta_l + theta_r of mirrored arms).
    let sym = road(HUMP);
    let (_, _, a_plain) = drive(&plain, &sym);
    for v in [&front_bar, &rear_bar] {
        let (_, _, a_bars) = drive(v, &sym);
        let diff = a_plain
            .iter()
            .zip(&a_bars)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        let peak = a_plain.iter().map(|a| a.abs()).fold(0.0, f64::max);
        assert!(
            peak > 1.0 && diff < 1e-9 * peak,
            "peak {peak}, difference {diff}"
        );
    }
    // One-sided hump: a bar resists the left-right travel difference at its axle. (It also
    // makes the body follow the road's roll more closely: roll stiffness is no comfort aid
    // on one-sided inputs.) Quasi-statically, with one axle's wheels on a one-sided step
    // theta, that axle's roll deflection is theta K_other / (K_own + K_other). With roll
    // stiffnesses K_f ~ 58 kN m/rad (wheel rate k_f / 0.35^2 over a 1.7 m track) and K_r =
    // 21 kN m/rad (leaves), the rear bar (+20 kN m/rad) should cut the rear deflection to
    // about 0.8 of the plain one, the front bar (about 4x the torsion bars) the front one to
    // well under 0.5; measured (dynamic) 0.87 and 0.33. The checks ask for the direction with
    // a margin far above rounding: at least 5%.
    let one_sided = road(&HUMP.replace(
        "top_length_m = 2.5\n",
        "top_length_m = 2.5\ntracks = \"left\"\n",
    ));
    let (roll_plain, _, _, d_plain) = drive_travel(&plain, &one_sided);
    let (roll_front, _, _, d_front) = drive_travel(&front_bar, &one_sided);
    let (roll_rear, _, _, d_rear) = drive_travel(&rear_bar, &one_sided);
    eprintln!(
        "one-sided hump: roll {roll_plain:.4} / {roll_front:.4} / {roll_rear:.4} rad, \
         front travel difference {:.4} / {:.4} m, rear {:.4} / {:.4} m (plain / front bar / \
         rear bar)",
        d_plain[0], d_front[0], d_plain[1], d_rear[1]
    );
    assert!(d_front[0] < 0.95 * d_plain[0], "{d_front:?} vs {d_plain:?}");
    assert!(d_rear[1] < 0.95 * d_plain[1], "{d_rear:?} vs {d_plain:?}");
    let mut bad = VehicleConfig::paper_default();
    bad.front.anti_roll_bar_n_m_per_rad = -1.0;
    match bad.validate() {
        Err(CoreError::InvalidValue { field, .. }) => {
            assert_eq!(field, "front.anti_roll_bar_n_m_per_rad")
        }
        other => panic!("{other:?}"),
    }
}

/// `Road::is_flat_between` (the obstacle physics schedule's question) against the profiles
/// themselves: wherever it says flat, both tracks' heights are 0 on a fine grid of the interval
/// (to 1e-12 m: a sampled arc's end vertex carries its closed form's rounding, 2.8e-15 m here,
/// which the flat ground beyond it continues); and it says not flat for intervals that reach into an obstacle (overlapping ones
/// too, whose ends are not in start order), and always on a random road.
#[test]
fn flat_between_agrees_with_the_profiles() {
    // A long hump on the left overlapping a short pothole's start on the right: the second
    // obstacle ends before the first does.
    let r = road(
        "end_x_m = 60.0\n[[obstacle]]\ntype = \"hump\"\ncentre_x_m = 20.0\nheight_m = 0.05\n\
         ramp_length_m = 2.0\ntop_length_m = 6.0\ntracks = \"left\"\n\
         [[obstacle]]\ntype = \"pothole\"\ncentre_x_m = 17.0\ndepth_m = 0.03\nlength_m = 0.4\n\
         tracks = \"right\"\n[[obstacle]]\ntype = \"arc\"\ncentre_x_m = 40.0\nheight_m = 0.06\n\
         width_m = 0.4\n",
    );
    // The hump spans [15, 25], the pothole [16.8, 17.2], the arc [39.8, 40.2].
    let profile_flat = |x0: f64, x1: f64| {
        (0..=2000).all(|i| {
            let x = x0 + (x1 - x0) * i as f64 / 2000.0;
            r.height_on(Side::Left, x).abs() < 1e-12 && r.height_on(Side::Right, x).abs() < 1e-12
        })
    };
    for (x0, x1, flat) in [
        (0.0, 14.9, true),
        (0.0, 15.1, false),
        (17.1, 18.0, false),
        (24.9, 30.0, false),
        (25.1, 39.7, true),
        (39.7, 39.9, false),
        (40.3, 70.0, true),
        (-5.0, 100.0, false),
    ] {
        assert_eq!(r.is_flat_between(x0, x1), flat, "[{x0}, {x1}]");
        if flat {
            let worst = (0..=2000)
                .map(|i| x0 + (x1 - x0) * i as f64 / 2000.0)
                .map(|x| (x, r.height_on(Side::Left, x), r.height_on(Side::Right, x)))
                .find(|p| p.1.abs() >= 1e-12 || p.2.abs() >= 1e-12);
            assert!(
                profile_flat(x0, x1),
                "[{x0}, {x1}] is not flat ground: {worst:?}"
            );
        }
    }
    let iso = road("[iso8608]\nclass = \"A\"\nseed = 1\nlength_m = 60.0\n");
    assert!(
        !iso.is_flat_between(1.0, 2.0),
        "a random road is rough everywhere"
    );
    assert!(
        Road::flat(100.0)
            .expect("valid")
            .is_flat_between(-10.0, 200.0)
    );
}
