//! `ridegym/SpeedBumps-v0` through the server: the remote trajectory equals the in-process
//! `VecEnv`'s bit for bit (same seed, same settings), episode-end infos arrive with their
//! masks, and bad settings get a `bad_settings` error naming the field.

use std::sync::Arc;
use std::time::Duration;

use ridegym::server::client::RemoteClient;
use ridegym::server::protocol::{
    ErrorCode, HelloRequest, MakeRequest, NdArray, Reply, Request, ResetRequest, Settings,
    StepReply, StepRequest,
};
use ridegym::server::ridegym_backend::{RideGymFactory, SPEED_BUMPS_ENV_ID};
use ridegym::server::{ServeOptions, ServerHandle, spawn};
use ridegym_core::env::{EpisodeSettings, OBS_DIM, VecEnv};

const T: Duration = Duration::from_secs(30);

fn start() -> ServerHandle {
    let mut opts = ServeOptions::new(Arc::new(RideGymFactory));
    opts.bind = "tcp://127.0.0.1:0".into();
    spawn(opts).expect("server starts")
}

fn short_road() -> serde_json::Map<String, serde_json::Value> {
    // Two bumps at 45 km/h: episodes of ~2 s, so some end within the test.
    let v = serde_json::json!({"n_bumps": 2, "initial_speed_kmh": 45.0, "run_out_m": 2.0, "first_bump_x_m": 3.0});
    v.as_object().unwrap().clone()
}

fn action(t: usize, i: usize) -> f32 {
    (((t * 7 + i * 13) % 17) as f32 - 8.0) / 8.0
}

/// One step request of `actions` (one per env), its step reply.
async fn step(c: &mut RemoteClient, actions: &[f32]) -> StepReply {
    let reply = c
        .request(&Request::Step(StepRequest {
            actions: NdArray::from_f32(vec![actions.len() as u64, 1], actions),
        }))
        .await
        .unwrap();
    let Reply::Step(s) = reply else {
        panic!("{reply:?}")
    };
    s
}

fn f32s(a: &NdArray) -> Vec<u32> {
    a.data
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn remote_speed_bumps_equal_the_in_process_vec_env_bit_for_bit() {
    let server = start();
    let mut c = RemoteClient::connect(server.endpoint(), T)
        .await
        .expect("connect");
    let n = 3usize;
    assert!(matches!(
        c.request(&Request::Hello(HelloRequest {
            client: "test".into(),
            ..HelloRequest::default()
        }))
        .await
        .unwrap(),
        Reply::Hello(_)
    ));
    let made = c
        .request(&Request::Make(MakeRequest {
            env_id: SPEED_BUMPS_ENV_ID.into(),
            num_envs: n as u64,
            settings: vec![Settings(short_road()); n],
        }))
        .await
        .unwrap();
    assert!(matches!(made, Reply::Make(_)), "{made:?}");
    let seed = 11;
    let reset = c
        .request(&Request::Reset(ResetRequest {
            seed: Some(seed),
            options: None,
        }))
        .await
        .unwrap();
    let Reply::Reset(r) = reset else {
        panic!("{reset:?}")
    };

    let settings: EpisodeSettings =
        serde_json::from_value(serde_json::Value::Object(short_road())).unwrap();
    let mut local = VecEnv::new(vec![settings; n], 0).unwrap();
    let mut obs = vec![0.0f32; n * OBS_DIM];
    local.reset(Some(seed), None, &mut obs).unwrap();
    assert_eq!(f32s(&r.obs), bits(&obs));

    let (mut rew, mut te, mut tr) = (vec![0.0f32; n], vec![false; n], vec![false; n]);
    let mut ended = 0;
    for t in 0..40 {
        let actions: Vec<f32> = (0..n).map(|i| action(t, i)).collect();
        let s = step(&mut c, &actions).await;
        local
            .step(&actions, &mut obs, &mut rew, &mut te, &mut tr)
            .unwrap();
        assert_eq!(f32s(&s.obs), bits(&obs), "obs at step {t}");
        assert_eq!(f32s(&s.reward), bits(&rew), "reward at step {t}");
        if te.iter().chain(&tr).any(|&d| d) {
            ended += 1;
            assert!(
                s.infos.contains_key("mean_bump_accel_peak_m_per_s2")
                    && s.infos.contains_key("_mean_bump_accel_peak_m_per_s2")
            );
        }
    }
    assert!(ended > 0, "some episode ended within 40 control steps");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_settings_get_an_error_naming_the_field_and_the_server_keeps_serving() {
    let server = start();
    let mut c = RemoteClient::connect(server.endpoint(), T)
        .await
        .expect("connect");
    c.request(&Request::Hello(HelloRequest {
        client: "test".into(),
        ..HelloRequest::default()
    }))
    .await
    .unwrap();
    // A value out of range, and the integrator setting (its allowed values named).
    for (key, value, named) in [
        ("c_r", serde_json::json!(-5.0), "c_r"),
        (
            "integrator",
            serde_json::json!("euler"),
            "one of \"rk4\", \"heun\"",
        ),
    ] {
        let mut bad = serde_json::Map::new();
        bad.insert(key.into(), value);
        let reply = c
            .request(&Request::Make(MakeRequest {
                env_id: SPEED_BUMPS_ENV_ID.into(),
                num_envs: 1,
                settings: vec![Settings(bad)],
            }))
            .await
            .unwrap();
        match reply {
            Reply::Error(e) => {
                assert_eq!(e.code, ErrorCode::BadSettings);
                assert!(e.message.contains(key), "{}", e.message);
                assert!(e.message.contains(named), "{}", e.message);
            }
            other => panic!("{other:?}"),
        }
    }
    let ok = c
        .request(&Request::Make(MakeRequest {
            env_id: SPEED_BUMPS_ENV_ID.into(),
            num_envs: 1,
            settings: vec![Settings::default()],
        }))
        .await
        .unwrap();
    assert!(matches!(ok, Reply::Make(_)), "{ok:?}");
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

async fn ask(c: &mut RemoteClient, r: &Request) -> Reply {
    c.request(r).await.expect("reply")
}

/// `reset_ended` on SpeedBumps: the ended envs get the first observation that the in-process
/// NEXT_STEP autoreset gives one step later, the others keep their rows, and the next step
/// steps the reset envs exactly as the in-process env's step after its autoreset.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reset_ended_matches_the_in_process_autoreset_one_step_early() {
    let server = start();
    let mut c = RemoteClient::connect(server.endpoint(), T)
        .await
        .expect("connect");
    let n = 2usize;
    // Env 0 ends by its time limit first, env 1 at the end of the road later.
    let mut first = short_road();
    first.insert("time_limit_s".into(), serde_json::json!(1.0));
    let maps = [first, short_road()];
    ask(
        &mut c,
        &Request::Hello(HelloRequest {
            client: "test".into(),
            ..HelloRequest::default()
        }),
    )
    .await;
    let made = ask(
        &mut c,
        &Request::Make(MakeRequest {
            env_id: SPEED_BUMPS_ENV_ID.into(),
            num_envs: n as u64,
            settings: maps.iter().cloned().map(Settings).collect(),
        }),
    )
    .await;
    assert!(matches!(made, Reply::Make(_)), "{made:?}");
    match ask(&mut c, &Request::ResetEnded).await {
        Reply::Error(e) => assert_eq!(e.code, ErrorCode::OutOfOrder),
        other => panic!("{other:?}"),
    }
    let seed = 3;
    let reset = ask(
        &mut c,
        &Request::Reset(ResetRequest {
            seed: Some(seed),
            options: None,
        }),
    )
    .await;
    assert!(matches!(reset, Reply::Reset(_)), "{reset:?}");
    let settings: Vec<EpisodeSettings> = maps
        .iter()
        .map(|m| serde_json::from_value(serde_json::Value::Object(m.clone())).unwrap())
        .collect();
    // A mirror follows the remote (with its own reset_ended); at each end a second env,
    // replayed from the start with the same actions, plays the NEXT_STEP reference.
    let mut mirror = VecEnv::new(settings.clone(), 0).unwrap();
    let mut mobs = vec![0.0f32; n * OBS_DIM];
    mirror.reset(Some(seed), None, &mut mobs).unwrap();
    let (mut rew, mut te, mut tr) = (vec![0.0f32; n], vec![false; n], vec![false; n]);
    let mut history: Vec<Vec<f32>> = Vec::new(); // actions, and None for reset_ended
    let mut resets: Vec<usize> = Vec::new(); // history lengths at which reset_ended ran
    let mut ends = 0;
    for t in 0..400 {
        let actions: Vec<f32> = (0..n).map(|i| action(t, i)).collect();
        let Reply::Step(s) = ask(
            &mut c,
            &Request::Step(StepRequest {
                actions: NdArray::from_f32(vec![n as u64, 1], &actions),
            }),
        )
        .await
        else {
            panic!("step failed")
        };
        mirror
            .step(&actions, &mut mobs, &mut rew, &mut te, &mut tr)
            .unwrap();
        history.push(actions.clone());
        assert_eq!(f32s(&s.obs), bits(&mobs), "obs at step {t}");
        assert_eq!(f32s(&s.reward), bits(&rew), "reward at step {t}");
        let done: Vec<bool> = te.iter().zip(&tr).map(|(a, b)| *a || *b).collect();
        if !done.iter().any(|&d| d) {
            continue;
        }
        ends += 1;
        let before = mobs.clone();
        // Reference: replay the history, then let NEXT_STEP autoreset the ended envs.
        let mut reference = VecEnv::new(settings.clone(), 0).unwrap();
        let mut robs = vec![0.0f32; n * OBS_DIM];
        let (mut rr, mut rte, mut rtr) = (vec![0.0f32; n], vec![false; n], vec![false; n]);
        reference.reset(Some(seed), None, &mut robs).unwrap();
        for (k, a) in history.iter().enumerate() {
            reference
                .step(a, &mut robs, &mut rr, &mut rte, &mut rtr)
                .unwrap();
            if resets.contains(&(k + 1)) {
                reference.reset_ended(&mut robs).unwrap();
            }
        }
        assert_eq!(bits(&robs), bits(&before), "replayed reference");
        reference
            .step(&actions, &mut robs, &mut rr, &mut rte, &mut rtr)
            .unwrap();
        let Reply::ResetEnded(re) = ask(&mut c, &Request::ResetEnded).await else {
            panic!("reset_ended failed")
        };
        let got = re.obs.to_f32().unwrap();
        for i in 0..n {
            let row = i * OBS_DIM..(i + 1) * OBS_DIM;
            let want = if done[i] {
                &robs[row.clone()]
            } else {
                &before[row.clone()]
            };
            assert_eq!(bits(&got[row]), bits(want), "env {i} after reset_ended");
        }
        mirror.reset_ended(&mut mobs).unwrap();
        resets.push(history.len());
        // The next step steps the reset envs like the reference's step after its autoreset.
        let next: Vec<f32> = (0..n).map(|i| action(t + 5, i)).collect();
        let Reply::Step(s) = ask(
            &mut c,
            &Request::Step(StepRequest {
                actions: NdArray::from_f32(vec![n as u64, 1], &next),
            }),
        )
        .await
        else {
            panic!("step failed")
        };
        reference
            .step(&next, &mut robs, &mut rr, &mut rte, &mut rtr)
            .unwrap();
        mirror
            .step(&next, &mut mobs, &mut rew, &mut te, &mut tr)
            .unwrap();
        history.push(next);
        let obs = s.obs.to_f32().unwrap();
        let reward = s.reward.to_f32().unwrap();
        assert_eq!(bits(&obs), bits(&mobs));
        for i in (0..n).filter(|&i| done[i]) {
            let row = i * OBS_DIM..(i + 1) * OBS_DIM;
            assert_eq!(bits(&obs[row.clone()]), bits(&robs[row.clone()]), "env {i}");
            assert_eq!(reward[i].to_bits(), rr[i].to_bits(), "env {i} reward");
            assert_ne!(bits(&obs[row.clone()]), bits(&got[row]), "env {i} stepped");
        }
        if ends >= 3 {
            break;
        }
    }
    assert!(ends >= 2, "only {ends} steps with episode ends");
}

/// Issue 12: where an episode-end info's mask is false, the SpeedBumps entries held NaN
/// instead of PROTOCOL.md's zeros. Env 0 ends at its 1 s limit while env 1 runs on.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn speed_bumps_infos_are_zero_where_the_mask_is_false() {
    let server = start();
    let mut c = RemoteClient::connect(server.endpoint(), T)
        .await
        .expect("connect");
    let mut first = short_road();
    first.insert("time_limit_s".into(), serde_json::json!(1.0));
    let hello = Request::Hello(HelloRequest {
        client: "test".into(),
        ..HelloRequest::default()
    });
    assert!(matches!(ask(&mut c, &hello).await, Reply::Hello(_)));
    let make = Request::Make(MakeRequest {
        env_id: SPEED_BUMPS_ENV_ID.into(),
        num_envs: 2,
        settings: vec![Settings(first), Settings(short_road())],
    });
    assert!(matches!(ask(&mut c, &make).await, Reply::Make(_)));
    let reset = Request::Reset(ResetRequest {
        seed: Some(3),
        options: None,
    });
    assert!(matches!(ask(&mut c, &reset).await, Reply::Reset(_)));
    let step = Request::Step(StepRequest {
        actions: NdArray::from_f32(vec![2, 1], &[0.0, 0.0]),
    });
    for t in 0..30 {
        let Reply::Step(s) = ask(&mut c, &step).await else {
            panic!("step {t}")
        };
        let Some(mask) = s.infos.get("_mean_bump_accel_peak_m_per_s2") else {
            continue;
        };
        assert_eq!(mask.to_bool().expect("mask"), vec![true, false], "step {t}");
        let mut checked = 0;
        for (name, array) in &s.infos {
            if name.starts_with('_') {
                continue;
            }
            // The per-step infos (protocol 1.3) are set for every env: all-true masks.
            let env_mask = s.infos[&format!("_{name}")].to_bool().expect("mask");
            if env_mask[1] {
                continue;
            }
            let row = array.data.len() / 2;
            assert!(
                array.data[row..].iter().all(|b| *b == 0),
                "{name}: env 1 (mask false) is not all zeros"
            );
            checked += 1;
        }
        assert!(checked >= 10, "{checked} infos");
        return;
    }
    panic!("env 0 did not end within 30 steps of its 1 s limit");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn speed_bumps_v1_is_served_with_its_own_observation_size_bit_for_bit() {
    use ridegym::server::ridegym_backend::SPEED_BUMPS_V1_ENV_ID;
    use ridegym_core::env::{EnvVersion, observation_bounds};
    let server = start();
    let mut c = RemoteClient::connect(server.endpoint(), T)
        .await
        .expect("connect");
    c.request(&Request::Hello(HelloRequest {
        client: "test".into(),
        ..HelloRequest::default()
    }))
    .await
    .unwrap();
    let n = 2usize;
    let made = c
        .request(&Request::Make(MakeRequest {
            env_id: SPEED_BUMPS_V1_ENV_ID.into(),
            num_envs: n as u64,
            settings: vec![Settings(short_road()); n],
        }))
        .await
        .unwrap();
    assert!(matches!(made, Reply::Make(_)), "{made:?}");
    let reply = c
        .request(&Request::Reset(ResetRequest {
            seed: Some(5),
            options: None,
        }))
        .await
        .unwrap();
    let Reply::Reset(r) = reply else {
        panic!("{reply:?}")
    };
    let settings = EpisodeSettings::defaults_for(EnvVersion::V1)
        .with_overrides(&short_road())
        .unwrap();
    let dim = observation_bounds(&settings).0.len();
    assert_eq!(dim, 12, "v1 observes 12 fields");
    assert_eq!(r.obs.shape, vec![n as u64, dim as u64]);
    let mut local = VecEnv::new(vec![settings; n], 0).unwrap();
    let mut obs = vec![0.0f32; n * dim];
    local.reset(Some(5), None, &mut obs).unwrap();
    assert_eq!(f32s(&r.obs), bits(&obs));
    let actions = vec![-1.0f32; n];
    let (mut rew, mut te, mut tr) = (vec![0.0f32; n], vec![false; n], vec![false; n]);
    for t in 0..10 {
        let s = step(&mut c, &actions).await;
        local
            .step(&actions, &mut obs, &mut rew, &mut te, &mut tr)
            .unwrap();
        assert_eq!(f32s(&s.obs), bits(&obs), "obs at step {t}");
    }
}
