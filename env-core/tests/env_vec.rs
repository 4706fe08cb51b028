//! VecEnv against N single Envs: determinism across thread counts and NEXT_STEP autoreset.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ridegym_core::env::{Env, EpisodeSettings, OBS_DIM, VecEnv};

/// Short, randomised episodes so a few hundred steps cross several autoresets.
fn short_settings(i: usize) -> EpisodeSettings {
    EpisodeSettings {
        n_bumps: 1 + i % 3,
        first_bump_x_m: 4.0,
        bump_spacing_m: 3.0,
        bump_height_range_m: Some([0.03, 0.08]),
        initial_speed_range_kmh: Some([15.0, 40.0]),
        run_out_m: 1.0,
        time_limit_s: 2.0 + i as f64,
        ..EpisodeSettings::default()
    }
}

/// One step of all sub-envs: observations, rewards, terminated, truncated.
type Row<T> = (Vec<T>, Vec<T>, Vec<bool>, Vec<bool>);
type Trace = Vec<Row<f32>>;

fn actions(steps: usize, n: usize) -> Vec<Vec<f32>> {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    (0..steps)
        .map(|_| (0..n).map(|_| rng.random_range(-1.0f32..=1.0)).collect())
        .collect()
}

fn run_vec(n: usize, threads: usize, acts: &[Vec<f32>]) -> Trace {
    let mut v = VecEnv::new((0..n).map(short_settings).collect(), 7).expect("settings are valid");
    v.set_num_threads(threads).expect("pool builds");
    let mut obs = vec![0.0; n * OBS_DIM];
    v.reset(Some(7), None, &mut obs).expect("reset");
    let (mut r, mut te, mut tr) = (vec![0.0; n], vec![false; n], vec![false; n]);
    let mut trace = vec![(obs.clone(), r.clone(), te.clone(), tr.clone())];
    for a in acts {
        v.step(a, &mut obs, &mut r, &mut te, &mut tr)
            .expect("finite actions");
        trace.push((obs.clone(), r.clone(), te.clone(), tr.clone()));
    }
    trace
}

/// The reference: N independent single envs seeded `7 + i`, autoreset by hand.
fn run_singles(n: usize, acts: &[Vec<f32>]) -> Trace {
    let mut envs: Vec<Env> = (0..n)
        .map(|i| Env::new(short_settings(i), 7 + i as u64).expect("valid"))
        .collect();
    let mut obs = vec![0.0; n * OBS_DIM];
    for (i, e) in envs.iter_mut().enumerate() {
        let o = e.reset(Some(7 + i as u64), None).expect("reset");
        obs[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(&o);
    }
    let (mut r, mut te, mut tr) = (vec![0.0; n], vec![false; n], vec![false; n]);
    let mut trace = vec![(obs.clone(), r.clone(), te.clone(), tr.clone())];
    for a in acts {
        for (i, e) in envs.iter_mut().enumerate() {
            let row = &mut obs[i * OBS_DIM..(i + 1) * OBS_DIM];
            if e.is_ended() {
                row.copy_from_slice(&e.reset(None, None).expect("reset"));
                (r[i], te[i], tr[i]) = (0.0, false, false);
            } else {
                let s = e.step(a[i]).expect("step");
                row.copy_from_slice(e.observation());
                (r[i], te[i], tr[i]) = (s.reward, s.terminated, s.truncated);
            }
        }
        trace.push((obs.clone(), r.clone(), te.clone(), tr.clone()));
    }
    trace
}

fn bits(t: &Trace) -> Vec<Row<u32>> {
    t.iter()
        .map(|(o, r, te, tr)| {
            (
                o.iter().map(|x| x.to_bits()).collect(),
                r.iter().map(|x| x.to_bits()).collect(),
                te.clone(),
                tr.clone(),
            )
        })
        .collect()
}

#[test]
fn vec_env_equals_single_envs_bit_for_bit_on_1_and_2_threads() {
    let n = 5;
    let acts = actions(120, n);
    let reference = bits(&run_singles(n, &acts));
    // Several episodes must end for the autoreset path to be exercised.
    let ends: usize = run_singles(n, &acts)
        .iter()
        .map(|(_, _, te, tr)| te.iter().zip(tr).filter(|(a, b)| **a || **b).count())
        .sum();
    assert!(ends >= 2 * n, "only {ends} episode ends in the trace");
    for threads in [1, 2, 0] {
        assert_eq!(
            bits(&run_vec(n, threads, &acts)),
            reference,
            "threads = {threads}"
        );
    }
}

#[test]
fn next_step_autoreset_returns_first_observation_with_zero_reward() {
    let s = short_settings(0);
    let mut v = VecEnv::uniform(s.clone(), 1, 3).expect("valid");
    let mut obs = vec![0.0; OBS_DIM];
    v.reset(Some(3), None, &mut obs).expect("reset");
    let (mut r, mut te, mut tr) = ([0.0], [false], [false]);
    let mut steps = 0;
    while !(te[0] || tr[0]) {
        v.step(&[1.0], &mut obs, &mut r, &mut te, &mut tr)
            .expect("step");
        steps += 1;
        assert!(steps < 1000, "episode never ended");
    }
    assert!(v.summary(0).is_some(), "summary at the episode's end");
    // The RNG continues, so the next episode equals the second episode of a single env.
    let mut single = Env::new(s, 3).expect("valid");
    while !single.is_ended() {
        single.step(1.0).expect("step");
    }
    let expected = single.reset(None, None).expect("reset");
    v.step(&[-1.0], &mut obs, &mut r, &mut te, &mut tr)
        .expect("step");
    assert_eq!(obs, expected.to_vec());
    assert_eq!((r[0], te[0], tr[0]), (0.0, false, false));
    assert!(v.summary(0).is_none(), "summary cleared by the reset");
}

#[test]
fn non_finite_action_is_rejected_before_any_sub_env_moves() {
    let mut v = VecEnv::uniform(EpisodeSettings::default(), 3, 1).expect("valid");
    let mut obs = vec![0.0; 3 * OBS_DIM];
    v.reset(Some(1), None, &mut obs).expect("reset");
    let before = obs.clone();
    let (mut r, mut te, mut tr) = ([0.0; 3], [false; 3], [false; 3]);
    let err = v
        .step(&[0.0, f32::NAN, 0.0], &mut obs, &mut r, &mut te, &mut tr)
        .expect_err("NaN action");
    assert!(matches!(err, ridegym_core::CoreError::InvalidAction { .. }));
    assert_eq!(obs, before);
    for i in 0..3 {
        assert_eq!(
            v.env(i).map(|e| e.observation().to_vec()),
            Some(before[i * OBS_DIM..(i + 1) * OBS_DIM].to_vec())
        );
    }
}

#[test]
fn per_env_settings_reach_their_sub_env() {
    let settings: Vec<EpisodeSettings> = (0..3)
        .map(|i| EpisodeSettings {
            n_bumps: 1 + i,
            bump_height_m: 0.03 + 0.01 * i as f64,
            ..EpisodeSettings::default()
        })
        .collect();
    let v = VecEnv::new(settings, 0).expect("valid");
    for i in 0..3 {
        let e = v.env(i).expect("exists");
        assert_eq!(e.simulation().road().bumps().len(), 1 + i);
        // Observation 7 is the next bump's height, straight from the road.
        assert_eq!(e.observation()[7], (0.03 + 0.01 * i as f64) as f32);
    }
}
