//! `ridegym/SpeedBumps-v0` through the server: the remote trajectory equals the in-process
//! `VecEnv`'s bit for bit (same seed, same settings), episode-end infos arrive with their
//! masks, and bad settings get a `bad_settings` error naming the field.

use std::sync::Arc;
use std::time::Duration;

use ridegym::server::client::RemoteClient;
use ridegym::server::protocol::{
    ErrorCode, HelloRequest, MakeRequest, NdArray, Reply, Request, ResetRequest, Settings,
    StepRequest,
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
            client: "test".into()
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
    assert_eq!(
        f32s(&r.obs),
        obs.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
    );

    let (mut rew, mut te, mut tr) = (vec![0.0f32; n], vec![false; n], vec![false; n]);
    let mut ended = 0;
    for t in 0..40 {
        let actions: Vec<f32> = (0..n).map(|i| action(t, i)).collect();
        let reply = c
            .request(&Request::Step(StepRequest {
                actions: NdArray::from_f32(vec![n as u64, 1], &actions),
            }))
            .await
            .unwrap();
        let Reply::Step(s) = reply else {
            panic!("{reply:?}")
        };
        local
            .step(&actions, &mut obs, &mut rew, &mut te, &mut tr)
            .unwrap();
        assert_eq!(
            f32s(&s.obs),
            obs.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            "obs at step {t}"
        );
        assert_eq!(
            f32s(&s.reward),
            rew.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            "reward at step {t}"
        );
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
    }))
    .await
    .unwrap();
    let mut bad = serde_json::Map::new();
    bad.insert("c_r".into(), serde_json::json!(-5.0));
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
            assert!(e.message.contains("c_r"), "{}", e.message);
        }
        other => panic!("{other:?}"),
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
