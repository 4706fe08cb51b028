//! Integration tests of the baselines: policies in the real env, the paper's protocol, and the
//! shape of the paper's result on our model.

use std::sync::OnceLock;

use ridegym_control::policy::{
    ConstantSpeed, LqrSettings, LqrSpeed, PidSettings, PidSpeed, Policy, SpeedProfile,
    corner_model, policy_by_name, run_episode, run_episode_traced, run_vec_episodes,
};
use ridegym_control::protocol::{
    Method, ProtocolConfig, ProtocolResult, Suspension, percent_change, run_protocol,
};
use ridegym_core::env::{Env, EpisodeSettings, VecEnv};

/// The protocol with traces, run once for all tests of this file (about 3 s).
fn protocol() -> &'static ProtocolResult {
    static R: OnceLock<ProtocolResult> = OnceLock::new();
    R.get_or_init(|| {
        run_protocol(&ProtocolConfig {
            keep_traces: true,
            ..ProtocolConfig::default()
        })
        .expect("protocol runs")
    })
}

/// The LQR's closed loop on the linear model is stable (Routh-Hurwitz is in lqr.rs; here the
/// eigenvalues of the Riccati solution) for the models the protocol builds from the initial
/// and the optimal suspension, over the speeds and slopes the policy schedules on.
#[test]
fn closed_loop_is_stable_for_the_protocols_corner_models() {
    for susp in [Suspension::INITIAL, Suspension::PAPER_OPTIMUM] {
        let vehicle = susp
            .apply(&EpisodeSettings::default())
            .vehicle_config()
            .unwrap();
        let mut p = LqrSpeed::new(LqrSettings::default()).unwrap();
        p.reset(&susp.apply(&EpisodeSettings::default())).unwrap();
        let design = *p.design().unwrap();
        assert_eq!(design.model, corner_model(&vehicle).unwrap());
        for v in [0.0, 2.0, 6.94, 12.5, 20.0] {
            for s in [-0.8, -0.3, -0.05, 0.0, 0.05, 0.3, 0.8] {
                let lqr = design.lqr(v, s).unwrap();
                assert!(
                    lqr.closed_loop_eigenvalues.iter().all(|z| z.re < 0.0),
                    "{susp:?} v={v} s={s}"
                );
            }
        }
    }
}

/// Started at the env's lowest speed (1 km/h, "at rest"), no policy moves the vehicle
/// backwards: the speed never goes below zero and the front axle never moves back, also for a
/// PID asked to stop (reference 0), which brakes to a standstill (the brakes oppose the
/// wheels' rotation and cannot reverse them).
#[test]
fn at_rest_no_policy_moves_the_vehicle_backwards() {
    let settings = EpisodeSettings {
        initial_speed_kmh: 1.0,
        time_limit_s: 5.0,
        ..EpisodeSettings::default()
    };
    let mut policies: Vec<Box<dyn Policy>> = vec![
        Box::new(ConstantSpeed),
        Box::new(PidSpeed::new(PidSettings::default()).unwrap()),
        Box::new(LqrSpeed::new(LqrSettings::default()).unwrap()),
        Box::new(
            PidSpeed::new(PidSettings {
                profile: SpeedProfile::Constant(0.0),
                ..PidSettings::default()
            })
            .unwrap(),
        ),
    ];
    for p in policies.iter_mut() {
        let (_, trace) = run_episode_traced(&settings, 0, p.as_mut()).unwrap();
        // 1e-6 m/s and 1e-9 m: round-off of a vehicle at rest, far below any motion.
        assert!(
            trace.iter().all(|r| r.speed_m_per_s > -1e-6),
            "{}",
            p.name()
        );
        assert!(
            trace
                .windows(2)
                .all(|w| w[1].front_axle_x_m >= w[0].front_axle_x_m - 1e-9),
            "{}",
            p.name()
        );
    }
}

/// Every method at both speeds reaches the road's end, moving forward all the way, and at no
/// point slower than 80 % of its initial speed (a controller that wins by crawling would
/// fail here).
#[test]
fn all_policies_complete_the_road_moving_forward_at_both_speeds() {
    for t in &protocol().tables {
        for r in &t.runs {
            assert!(r.completed, "{:?} at {}", r.method, t.speed_kmh);
            assert!(r.min_speed_kmh > 0.8 * t.speed_kmh, "{r:?}");
            assert!(
                r.trace
                    .windows(2)
                    .all(|w| w[1].front_axle_x_m > w[0].front_axle_x_m),
                "{:?}",
                r.method
            );
            assert_eq!(r.peaks_m_per_s2.len(), 5);
        }
    }
}

/// The tables' percentages are 100 (X - A) / A of their own peaks, recomputed here from the
/// runs, and survive the JSON round trip of `--json`.
#[test]
fn table_percentages_recompute_from_their_peaks() {
    for t in &protocol().tables {
        let a = t.run(Method::A).unwrap();
        for (m, r) in t.runs.iter().enumerate() {
            let mut row = r.peaks_m_per_s2.clone();
            row.push(r.mean_peak_m_per_s2);
            let mut arow = a.peaks_m_per_s2.clone();
            arow.push(a.mean_peak_m_per_s2);
            for i in 0..6 {
                let want = 100.0 * (row[i] - arow[i]) / arow[i];
                assert!((t.changes_pct[m][i] - want).abs() < 1e-12);
            }
            let mean = r.peaks_m_per_s2.iter().sum::<f64>() / 5.0;
            assert!((mean - r.mean_peak_m_per_s2).abs() < 1e-12);
        }
    }
    let json = serde_json::to_string(protocol()).unwrap();
    let back: ProtocolResult = serde_json::from_str(&json).unwrap();
    assert_eq!(back.tables[0].changes_pct, protocol().tables[0].changes_pct);
    assert_eq!(percent_change(1.0, 0.0), None);
}

/// The paper's D (LQR with the optimal suspension) is at least as good as its B (LQR with the
/// initial one); on our model too, at both speeds: the two differ only in the suspension.
#[test]
fn shape_d_at_least_as_good_as_b() {
    for t in &protocol().tables {
        let b = t.run(Method::B).unwrap().mean_peak_m_per_s2;
        let d = t.run(Method::D).unwrap().mean_peak_m_per_s2;
        assert!(d <= b, "{} km/h: D {d} vs B {b}", t.speed_kmh);
    }
}

/// The paper's claim "B reduces the mean peak against A at 25 km/h" does NOT hold on our model
/// (B is +1.8 %; see the report). What we can justify, and test, is why: the peak of each bump
/// is the rear axle's impact, the LQR is idle before it (threshold rule) and blind to the
/// bump within a 100 ms update, so B's peaks differ from A's only through the speed at which
/// the rear axle meets the bump. Fit peak = c v^p on A's five (rear-axle arrival speed, peak)
/// pairs at 25 km/h (log-log least squares), predict B's peaks from B's arrival speeds: each
/// within 1.5 %. (Residual ~0.5 %; the bound leaves room for the small differences in the
/// body's state at arrival, but not for a controller effect of the size the paper reports,
/// 7-50 %.) If a change to the LQR makes it act on the impact, this test fails: revisit the
/// report's explanation then.
#[test]
fn b_differs_from_a_only_through_the_arrival_speed_at_25_kmh() {
    let t = protocol()
        .tables
        .iter()
        .find(|t| t.speed_kmh == 25.0)
        .unwrap();
    // The env's geometry: bump k starts at 10 + 10 k m; the wheel centre meets the arc 0.086 m
    // before the start (lqr.rs BumpArc); the rear axle is 4.1 m behind the front.
    let arrival = |m: Method| -> Vec<f64> {
        let r = t.run(m).unwrap();
        (0..5)
            .map(|k| {
                let x = 10.0 + 10.0 * k as f64 + 4.1 - 0.086;
                r.trace
                    .iter()
                    .find(|row| row.front_axle_x_m >= x)
                    .unwrap()
                    .speed_m_per_s
            })
            .collect()
    };
    let (va, vb) = (arrival(Method::A), arrival(Method::B));
    let pa = &t.run(Method::A).unwrap().peaks_m_per_s2;
    let pb = &t.run(Method::B).unwrap().peaks_m_per_s2;
    let xs: Vec<f64> = va.iter().map(|v| v.ln()).collect();
    let ys: Vec<f64> = pa.iter().map(|p| p.ln()).collect();
    let (xm, ym) = (xs.iter().sum::<f64>() / 5.0, ys.iter().sum::<f64>() / 5.0);
    let p = xs
        .iter()
        .zip(&ys)
        .map(|(x, y)| (x - xm) * (y - ym))
        .sum::<f64>()
        / xs.iter().map(|x| (x - xm).powi(2)).sum::<f64>();
    assert!(p > 0.0 && p < 2.0, "exponent {p}");
    for k in 0..5 {
        let predicted = (ym + p * (vb[k].ln() - xm)).exp();
        assert!(
            (predicted / pb[k] - 1.0).abs() < 0.015,
            "bump {k}: predicted {predicted} vs {} (p = {p})",
            pb[k]
        );
    }
}

/// The Env and VecEnv runners agree with each other and with the traced runner (same
/// command sequence, so the same peaks, bit for bit).
#[test]
fn runners_agree() {
    let s = EpisodeSettings::default();
    let mut env = Env::new(s.clone(), 0).unwrap();
    let mut a = policy_by_name("lqr").unwrap();
    let single = run_episode(&mut env, a.as_mut()).unwrap();
    let mut b = policy_by_name("lqr").unwrap();
    let (traced, _) = run_episode_traced(&s, 0, b.as_mut()).unwrap();
    assert_eq!(
        single.bump_accel_peaks_m_per_s2,
        traced.bump_accel_peaks_m_per_s2
    );
    assert_eq!(single.traverse_time_s, traced.traverse_time_s);
    let mut vec_env = VecEnv::uniform(s, 2, 0).unwrap();
    let mut ps = vec![
        policy_by_name("constant").unwrap(),
        policy_by_name("lqr").unwrap(),
    ];
    let out = run_vec_episodes(&mut vec_env, &mut ps, Some(0)).unwrap();
    assert_eq!(
        out[1].bump_accel_peaks_m_per_s2,
        single.bump_accel_peaks_m_per_s2
    );
    assert_ne!(
        out[0].bump_accel_peaks_m_per_s2,
        single.bump_accel_peaks_m_per_s2
    );
    assert!(run_vec_episodes(&mut vec_env, &mut ps[..1], None).is_err());
}
