//! The tandem-cam enveloping tyre (`ridegym_core::enveloping`) against independent references:
//! the rigid disc's exact contact geometry in the single-circular-cam limit, and a plane road's
//! analytic resting height; and the vehicle over a pothole with both contact models.

use ridegym_core::enveloping::TandemCam;
use ridegym_core::road::{Road, Side};
use ridegym_core::sim::{Integrator, SimSettings, Simulation};
use ridegym_core::vehicle::VehicleConfig;

const R: f64 = 0.3495;

/// The highest wheel-centre height z (m) at which `touches(z)` holds, between a centre 5 cm
/// into the profile at `profile_z` (m) and 20 cm above its free height: the zero-load height
/// of the tyre (bisection to 1e-12 m).
fn zero_load_height(profile_z: f64, touches: impl Fn(f64) -> bool) -> f64 {
    let (mut lo, mut hi) = (profile_z + R - 0.05, profile_z + R + 0.2);
    assert!(touches(lo) && !touches(hi));
    while hi - lo > 1e-12 {
        let mid = 0.5 * (lo + hi);
        if touches(mid) { lo = mid } else { hi = mid }
    }
    lo
}

fn pothole_road(length_m: f64, depth_m: f64) -> Road {
    Road::from_toml_str(&format!(
        "[[obstacle]]\ntype = \"pothole\"\ncentre_x_m = 20.0\ndepth_m = {depth_m}\nlength_m = {length_m}\n"
    ))
    .expect("pothole road")
}

/// One circular cam of the disc's radius (a_e = b_e = r, c_e = 2, l_s = 0) rests exactly where
/// the rigid disc touches the exact profile, so the zero-load height of the wheel centre must be
/// the disc's at every x: over the paper's arc bump (a smooth arc with two edges) and over a
/// pothole with vertical walls (the disc bridges it, resting on both edges), including the
/// kinks where the support jumps from one profile point to another. Tolerance 1e-5 m: on a
/// smooth stretch the 2 mm lattice leaves (1 mm)^2 / 2 times the curvature of w - f
/// (1/r + 1/R_bump = 5.6 1/m: 2.8 um); a tenth of a millimetre would already be 3% of the
/// stiff tyre's 3.5 mm static deflection.
#[test]
fn single_circular_cam_rests_where_the_rigid_disc_touches() {
    let circle = TandemCam {
        cam_half_length_m: R,
        cam_half_height_m: R,
        cam_exponent: 2.0,
        cam_spacing_m: 0.0,
    };
    let paper = Road::paper_default();
    let first = paper.bumps()[0];
    for (name, road, lo, hi) in [
        (
            "paper bump",
            paper.clone(),
            first.start_x() - 0.5,
            first.end_x() + 0.5,
        ),
        ("0.3 m pothole", pothole_road(0.3, 0.05), 19.3, 20.7),
        ("1.0 m pothole", pothole_road(1.0, 0.05), 19.0, 21.0),
    ] {
        let cam = road.with_enveloping(&circle);
        let mut worst: f64 = 0.0;
        let n = 400;
        for i in 0..=n {
            let x = lo + (hi - lo) * i as f64 / n as f64;
            let w = road.height_on(Side::Left, x);
            let disc = zero_load_height(w, |z| road.disc_contact_on(Side::Left, x, z, R).is_some());
            let env = zero_load_height(w, |z| {
                cam.enveloped_contact_on(Side::Left, x, z, R).is_some()
            });
            worst = worst.max((disc - env).abs());
        }
        eprintln!("{name}: worst difference {worst:.3e} m");
        assert!(worst < 1e-5, "{name}: worst difference {worst:.3e} m");
    }
}

/// On a ramp of slope s much longer than the cam, the cam's lowest point rests at the profile
/// height plus max_u (s u - f(u)), which for MF-Swift's default cam (a_e = b_e = 0.35 m,
/// c_e = 1.8) and s = 0.01 is 4.8 um (from f(u) ~ (b_e / c_e) |u / a_e|^c_e near the bottom);
/// the tandem's average of two cams on one plane is the plane: the effective road is the
/// profile within 2e-5 m, and its slope is s within 1e-3.
#[test]
fn effective_road_is_the_profile_on_long_wavelengths() {
    let road = Road::from_toml_str(
        "[[obstacle]]\ntype = \"hump\"\ncentre_x_m = 30.0\nheight_m = 0.05\nramp_length_m = 5.0\ntop_length_m = 2.0\n",
    )
    .unwrap();
    let cam = road.with_enveloping(&TandemCam::swift_default(0.35, 0.1));
    // The ramp rises from x = 24 to 29: points farther than a_e + l_s / 2 from its corners.
    for x in [24.5, 25.0, 26.0, 27.0, 28.0, 28.5] {
        let profile = road.height_on(Side::Left, x);
        let z = 0.3;
        let c = cam
            .enveloped_contact_on(Side::Left, x, z, R)
            .expect("in contact");
        let slope = -c.normal_x / c.normal_z;
        let height = z - R + c.penetration / c.normal_z;
        assert!(
            (height - profile).abs() < 2e-5,
            "x = {x}: {height} against {profile}"
        );
        assert!((slope - 0.01).abs() < 1e-3, "x = {x}: slope {slope}");
    }
}

fn peaks_over(road: &Road, cfg: &VehicleConfig, kmh: f64) -> (f64, f64) {
    // Heun at the default 1 ms (the CLI's and SpeedBumps-v1's method).
    let s = SimSettings {
        initial_speed_m_per_s: kmh / 3.6,
        integrator: Integrator::Heun2,
        ..SimSettings::default()
    };
    let mut sim = Simulation::new(cfg, road, &s).expect("vehicle assembles");
    let (mut accel, mut load): (f64, f64) = (0.0, 0.0);
    while !sim.past_road_end() && sim.outputs().time < 20.0 {
        sim.step(0.0).expect("finite");
        let o = sim.outputs();
        accel = accel.max(o.cg_accel_z.abs());
        load = o.tyre_load.iter().fold(load, |m, &l| m.max(l));
    }
    assert!(sim.past_road_end(), "the run reaches the road's end");
    (accel, load)
}

/// The vehicle crosses a pothole with the enveloping tyre: the run reaches the road's end with
/// finite outputs and the tyre carries load. It prints the figures of the README's tyre
/// paragraph, disc against tandem cam (--nocapture); they are a comparison of two models, not
/// a validation (MF-Swift's measurements would be the reference).
#[test]
fn vehicle_crosses_a_pothole_with_the_tandem_cam() {
    for (name, base) in [
        ("stiff tyre", VehicleConfig::paper_default()),
        ("realistic tyre", VehicleConfig::paper_realistic_tyre()),
    ] {
        let static_deflection = 7030.0 / base.tyre.radial_stiffness_n_per_m;
        let contact_length = 2.0 * (2.0 * R * static_deflection).sqrt();
        let mut cam_cfg = base.clone();
        cam_cfg.tyre.enveloping = Some(TandemCam::swift_default(R, contact_length));
        for (len, depth) in [(0.3, 0.05), (0.6, 0.05)] {
            let road = pothole_road(len, depth);
            let (a_disc, f_disc) = peaks_over(&road, &base, 25.0);
            let (a_cam, f_cam) = peaks_over(&road, &cam_cfg, 25.0);
            eprintln!(
                "{name}, {len} m x {depth} m pothole, 25 km/h: peak CG accel disc {a_disc:.2} / \
                 tandem cam {a_cam:.2} m/s^2, peak tyre load disc {f_disc:.0} / cam {f_cam:.0} N"
            );
            assert!(a_cam.is_finite() && f_cam.is_finite() && f_cam > 0.0);
        }
    }
}

/// The `[tyre.enveloping]` table of a vehicle file: read into the tyre, and a value out of range
/// is refused with its full key, its value and its range.
#[test]
fn vehicle_file_enveloping_table_is_read_and_checked() {
    let base = include_str!("../data/paper-vehicle-realistic-tyre.toml");
    let table = |exponent: f64| {
        let t = format!(
            "{base}\n[tyre.enveloping]\ncam_half_length_m = 0.3495\ncam_half_height_m = 0.3495\n\
             cam_exponent = {exponent}\ncam_spacing_m = 0.22\n"
        );
        VehicleConfig::from_toml_str(&t)
    };
    let cfg = table(1.8).expect("valid file");
    assert_eq!(
        cfg.tyre.enveloping,
        Some(TandemCam {
            cam_spacing_m: 0.22,
            ..TandemCam::swift_default(0.3495, 0.0)
        })
    );
    let e = table(0.5)
        .and_then(|c| c.validate().map(|_| c))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("tyre.enveloping.cam_exponent") && e.contains("0.5"),
        "{e}"
    );
}
