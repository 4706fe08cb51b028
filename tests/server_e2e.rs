//! End-to-end tests of `ridegym serve` over loopback TCP (ZeroMQ ROUTER/DEALER), against the
//! deterministic toy backend. References: the same toy env stepped in-process (bit-identical
//! trajectories), and the error codes of PROTOCOL.md.

use std::sync::Arc;
use std::time::{Duration, Instant};

use ridegym::server::client::RemoteClient;
use ridegym::server::protocol::{
    self, DType, ErrorCode, HelloRequest, Infos, MakeRequest, NdArray, Reply, Request,
    ResetRequest, Settings, StepRequest,
};
use ridegym::server::toy::{TOY_ENV_ID, ToyFactory, ToyVecEnv};
use ridegym::server::{EnvBackend, Limits, ServeOptions, ServerHandle, StepBuffers, spawn};

const T: Duration = Duration::from_secs(10);

fn start(limits: Limits) -> ServerHandle {
    let mut opts = ServeOptions::new(Arc::new(ToyFactory));
    opts.bind = "tcp://127.0.0.1:0".into();
    opts.limits = limits;
    spawn(opts).expect("server starts")
}

async fn connect(server: &ServerHandle) -> RemoteClient {
    RemoteClient::connect(server.endpoint(), T)
        .await
        .expect("connects")
}

fn settings(pairs: &[(&str, serde_json::Value)]) -> Settings {
    Settings(
        pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.clone()))
            .collect(),
    )
}

fn hello() -> Request {
    Request::Hello(HelloRequest {
        client: "test".into(),
        ..HelloRequest::default()
    })
}

fn make(n: u64, s: Vec<Settings>) -> Request {
    Request::Make(MakeRequest {
        env_id: TOY_ENV_ID.into(),
        num_envs: n,
        settings: s,
    })
}

fn reset(seed: u64) -> Request {
    Request::Reset(ResetRequest {
        seed: Some(seed),
        options: None,
    })
}

fn step(n: usize, actions: &[f32]) -> Request {
    Request::Step(StepRequest {
        actions: NdArray::from_f32(vec![n as u64, 1], actions),
    })
}

fn expect_error(reply: Reply, code: ErrorCode) -> String {
    match reply {
        Reply::Error(e) if e.code == code => e.message,
        other => panic!("expected error {code:?}, got {other:?}"),
    }
}

async fn ready(c: &mut RemoteClient, n: u64, s: Vec<Settings>, seed: u64) {
    assert!(matches!(
        c.request(&hello()).await.expect("hello"),
        Reply::Hello(_)
    ));
    let made = c.request(&make(n, s)).await.expect("make");
    assert!(matches!(made, Reply::Make(_)), "{made:?}");
    assert!(matches!(
        c.request(&reset(seed)).await.expect("reset"),
        Reply::Reset(_)
    ));
}

fn action(t: usize, i: usize) -> f32 {
    // Deterministic, varied, partly out of [-1, 1] to exercise clipping.
    (((t * 7 + i * 13) % 17) as f32 - 6.0) / 5.0
}

type Trajectory = Vec<(Vec<u32>, Vec<u32>, Vec<bool>, Vec<bool>, Infos)>;

fn in_process(n: usize, s: &Settings, seed: u64, steps: usize) -> (Vec<u32>, Trajectory) {
    let mut env = ToyVecEnv::new(&vec![s.clone(); n]).expect("toy");
    let mut obs = vec![0.0f32; n * 4];
    env.reset(Some(seed), None, &mut obs).expect("reset");
    let first = obs.iter().map(|x| x.to_bits()).collect();
    let mut out = Vec::new();
    for t in 0..steps {
        let actions: Vec<f32> = (0..n).map(|i| action(t, i)).collect();
        let (mut r, mut te, mut tr) = (vec![0.0f32; n], vec![false; n], vec![false; n]);
        let infos = env
            .step(
                &actions,
                StepBuffers {
                    obs: &mut obs,
                    reward: &mut r,
                    terminated: &mut te,
                    truncated: &mut tr,
                },
            )
            .expect("step");
        out.push((
            obs.iter().map(|x| x.to_bits()).collect(),
            r.iter().map(|x| x.to_bits()).collect(),
            te,
            tr,
            infos,
        ));
    }
    (first, out)
}

async fn remote(
    c: &mut RemoteClient,
    n: usize,
    s: &Settings,
    seed: u64,
    steps: usize,
) -> (Vec<u32>, Trajectory) {
    assert!(matches!(
        c.request(&hello()).await.expect("hello"),
        Reply::Hello(_)
    ));
    let made = c
        .request(&make(n as u64, vec![s.clone()]))
        .await
        .expect("make");
    assert!(matches!(made, Reply::Make(_)), "{made:?}");
    let Reply::Reset(r) = c.request(&reset(seed)).await.expect("reset") else {
        panic!("reset failed")
    };
    assert_eq!(r.obs.shape, vec![n as u64, 4]);
    let first = r
        .obs
        .to_f32()
        .expect("f32")
        .iter()
        .map(|x| x.to_bits())
        .collect();
    let mut out = Vec::new();
    for t in 0..steps {
        let actions: Vec<f32> = (0..n).map(|i| action(t, i)).collect();
        let Reply::Step(s) = c.request(&step(n, &actions)).await.expect("step") else {
            panic!("step failed")
        };
        out.push((
            s.obs
                .to_f32()
                .expect("obs")
                .iter()
                .map(|x| x.to_bits())
                .collect(),
            s.reward
                .to_f32()
                .expect("rew")
                .iter()
                .map(|x| x.to_bits())
                .collect(),
            s.terminated.to_bool().expect("term"),
            s.truncated.to_bool().expect("trunc"),
            s.infos,
        ));
    }
    (first, out)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn remote_trajectory_is_bit_identical_to_in_process() {
    let server = start(Limits::default());
    let mut c = connect(&server).await;
    // Short episodes so that terminations, truncations, autoresets and infos all occur.
    let s = settings(&[("target", 1.5.into()), ("max_steps", 12.into())]);
    let (first, traj) = remote(&mut c, 5, &s, 7, 60).await;
    let (first_ref, traj_ref) = in_process(5, &s, 7, 60);
    assert_eq!(first, first_ref);
    assert_eq!(traj, traj_ref);
    assert!(
        traj.iter().any(|t| t.2.iter().any(|&d| d)),
        "some episode terminated"
    );
    assert!(
        traj.iter().any(|t| t.3.iter().any(|&d| d)),
        "some episode truncated"
    );
    assert!(traj.iter().any(|t| t.4.contains_key("_episode_return")));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn several_clients_at_once_each_get_their_own_envs() {
    let server = start(Limits::default());
    let endpoint = server.endpoint().to_owned();
    let mut tasks = Vec::new();
    for k in 0..6u64 {
        let endpoint = endpoint.clone();
        tasks.push(tokio::spawn(async move {
            let mut c = RemoteClient::connect(&endpoint, T).await.expect("connect");
            let s = settings(&[("max_steps", (5 + k).into())]);
            let n = 1 + k as usize * 3;
            let got = remote(&mut c, n, &s, 100 + k, 40).await;
            assert_eq!(got, in_process(n, &s, 100 + k, 40), "client {k}");
        }));
    }
    for t in tasks {
        t.await.expect("client task");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn version_mismatch_is_refused_naming_both_versions() {
    let server = start(Limits::default());
    let mut c = connect(&server).await;
    let mut bytes = protocol::encode_request(3, &hello());
    // protocol_version [1, minor] is encoded 0x92 0x01 minor right after its key.
    let minor = protocol::PROTOCOL_VERSION[1] as u8;
    let at = bytes
        .windows(3)
        .position(|w| w == [0x92, 0x01, minor])
        .expect("version");
    bytes[at + 1] = 0x02;
    let (rid, reply) = c.raw(bytes).await.expect("reply");
    assert_eq!(rid, 3);
    let msg = expect_error(reply, ErrorCode::VersionMismatch);
    let ours = format!("1.{minor}");
    assert!(
        msg.contains(&format!("2.{minor}")) && msg.contains(&ours),
        "{msg}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_bad_input_gets_an_error_reply_and_serving_goes_on() {
    let limits = Limits {
        max_message_bytes: 64 << 10,
        max_envs_per_client: 16,
        ..Limits::default()
    };
    let server = start(limits);
    let mut c = connect(&server).await;

    // Before hello.
    let r = c.request(&make(2, vec![])).await.expect("reply");
    assert!(expect_error(r, ErrorCode::OutOfOrder).contains("hello"));
    // Not msgpack / truncated / trailing garbage / not a map.
    let (_, r) = c.raw(vec![0xc1, 0x00, 0x17]).await.expect("reply");
    expect_error(r, ErrorCode::Malformed);
    let hello_bytes = protocol::encode_request(9, &hello());
    let (rid, r) = c
        .raw(hello_bytes[..hello_bytes.len() - 3].to_vec())
        .await
        .expect("reply");
    expect_error(r, ErrorCode::Malformed);
    assert_eq!(rid, 0, "no request id can be read from a truncated map");
    let (_, r) = c.raw(vec![0x2a]).await.expect("reply");
    expect_error(r, ErrorCode::Malformed);
    // Oversized.
    let (_, r) = c.raw(vec![0u8; 100 << 10]).await.expect("reply");
    assert!(expect_error(r, ErrorCode::TooLarge).contains("65536"));
    // Unknown kind, with its request id echoed.
    let bytes = protocol::encode("teleport", 77, &protocol::Empty {});
    let (rid, r) = c.raw(bytes).await.expect("reply");
    assert_eq!(rid, 77);
    assert!(expect_error(r, ErrorCode::UnknownKind).contains("teleport"));
    // A bad body before hello is out of order: the session is checked before the body.
    let bytes = protocol::encode("make", 5, &serde_json::json!({"num_envs": 2}));
    let (rid, r) = c.raw(bytes.clone()).await.expect("reply");
    assert_eq!(rid, 5);
    expect_error(r, ErrorCode::OutOfOrder);
    // Two payload frames.
    c.send_frames(vec![protocol::encode_request(1, &Request::Ping), vec![1]])
        .await
        .expect("send");
    let f = c.recv_frames().await.expect("reply");
    expect_error(
        protocol::decode_reply(&f[0]).expect("decodes").1,
        ErrorCode::Malformed,
    );

    assert!(matches!(
        c.request(&hello()).await.expect("hello"),
        Reply::Hello(_)
    ));
    // Missing body field, after hello.
    let (rid, r) = c.raw(bytes).await.expect("reply");
    assert_eq!(rid, 5);
    assert!(expect_error(r, ErrorCode::Malformed).contains("env_id"));
    // Out of order after hello.
    let r = c.request(&step(2, &[0.0, 0.0])).await.expect("reply");
    assert!(expect_error(r, ErrorCode::OutOfOrder).contains("make"));
    let r = c.request(&reset(1)).await.expect("reply");
    expect_error(r, ErrorCode::OutOfOrder);
    let r = c.request(&Request::Spaces).await.expect("reply");
    expect_error(r, ErrorCode::OutOfOrder);
    // Bad make arguments.
    let r = c.request(&make(0, vec![])).await.expect("reply");
    expect_error(r, ErrorCode::InvalidArgument);
    let r = c.request(&make(17, vec![])).await.expect("reply");
    assert!(expect_error(r, ErrorCode::LimitExceeded).contains("16"));
    let r = c
        .request(&Request::Make(MakeRequest {
            env_id: "ridegym/Nope-v9".into(),
            num_envs: 2,
            settings: vec![],
        }))
        .await
        .expect("reply");
    assert!(expect_error(r, ErrorCode::InvalidArgument).contains("Nope"));
    let r = c
        .request(&make(2, vec![Settings::default(); 3]))
        .await
        .expect("reply");
    expect_error(r, ErrorCode::InvalidArgument);
    let r = c
        .request(&make(2, vec![settings(&[("wheels", 3.into())])]))
        .await
        .expect("reply");
    assert!(expect_error(r, ErrorCode::BadSettings).contains("wheels"));
    let r = c
        .request(&make(2, vec![settings(&[("target", (-1.0).into())])]))
        .await
        .expect("reply");
    assert!(expect_error(r, ErrorCode::BadSettings).contains("target"));
    // NaN in settings (written by hand: serde_json cannot hold NaN).
    let nan_make = protocol::encode(
        "make",
        6,
        &NanMake {
            env_id: TOY_ENV_ID,
            num_envs: 2,
            settings: vec![[("target", f64::NAN)].into_iter().collect()],
        },
    );
    let (_, r) = c.raw(nan_make).await.expect("reply");
    assert!(expect_error(r, ErrorCode::Malformed).contains("non-finite"));

    // A good env; then step before reset.
    assert!(matches!(
        c.request(&make(2, vec![])).await.expect("make"),
        Reply::Make(_)
    ));
    let r = c.request(&step(2, &[0.0, 0.0])).await.expect("reply");
    assert!(expect_error(r, ErrorCode::OutOfOrder).contains("reset"));
    assert!(matches!(
        c.request(&reset(3)).await.expect("reset"),
        Reply::Reset(_)
    ));
    // Bad reset options.
    let r = c
        .request(&Request::Reset(ResetRequest {
            seed: None,
            options: Some(vec![settings(&[("max_steps", 0.into())])]),
        }))
        .await
        .expect("reply");
    assert!(expect_error(r, ErrorCode::BadSettings).contains("max_steps"));
    assert!(matches!(
        c.request(&reset(3)).await.expect("reset"),
        Reply::Reset(_)
    ));
    // Wrong dtype, shape, byte count, bool bytes, non-finite action.
    let f64_actions = Request::Step(StepRequest {
        actions: NdArray::from_f64(vec![2, 1], &[0.0, 0.0]),
    });
    let r = c.request(&f64_actions).await.expect("reply");
    assert!(expect_error(r, ErrorCode::InvalidArgument).contains("float64"));
    let r = c
        .request(&Request::Step(StepRequest {
            actions: NdArray::from_f32(vec![1, 2], &[0.0, 0.0]),
        }))
        .await
        .expect("reply");
    assert!(expect_error(r, ErrorCode::InvalidArgument).contains("shape"));
    let mut short = NdArray::from_f32(vec![2, 1], &[0.0, 0.0]);
    short.data.pop();
    let r = c
        .request(&Request::Step(StepRequest { actions: short }))
        .await
        .expect("reply");
    assert!(expect_error(r, ErrorCode::InvalidArgument).contains("bytes"));
    let r = c.request(&step(2, &[f32::NAN, 0.0])).await.expect("reply");
    assert!(expect_error(r, ErrorCode::InvalidArgument).contains("finite"));
    // A good step with its dtype renamed to float16 (same length).
    let mut unknown_dtype = protocol::encode_request(8, &step(2, &[0.0, 0.0]));
    let at = unknown_dtype
        .windows(7)
        .position(|w| w == b"float32")
        .expect("dtype");
    unknown_dtype[at..at + 7].copy_from_slice(b"float16");
    let (_, r) = c.raw(unknown_dtype).await.expect("reply");
    assert!(expect_error(r, ErrorCode::Malformed).contains("float16"));

    // Still serving this client, with its env intact after all of that.
    assert!(matches!(
        c.request(&Request::Ping).await.expect("ping"),
        Reply::Ping
    ));
    let Reply::Step(s) = c.request(&step(2, &[1.0, -1.0])).await.expect("step") else {
        panic!("step after errors failed")
    };
    assert_eq!(s.obs.dtype, DType::Float32);
    let Reply::Spaces(sp) = c.request(&Request::Spaces).await.expect("spaces") else {
        panic!("spaces failed")
    };
    assert_eq!((sp.num_envs, sp.action.shape.clone()), (2, vec![1]));
    assert!(matches!(
        c.request(&Request::Close).await.expect("close"),
        Reply::Close
    ));
    let r = c.request(&step(2, &[0.0, 0.0])).await.expect("reply");
    expect_error(r, ErrorCode::OutOfOrder);
}

#[derive(serde::Serialize)]
struct NanMake {
    env_id: &'static str,
    num_envs: u64,
    settings: Vec<std::collections::BTreeMap<&'static str, f64>>,
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn client_killed_mid_step_frees_its_envs_and_others_carry_on() {
    let server = start(Limits {
        max_total_envs: 8,
        ..Limits::default()
    });
    let mut b = connect(&server).await;
    ready(&mut b, 2, vec![], 1).await;
    {
        let mut a = connect(&server).await;
        // 6 envs of 20 ms each: a step takes >= 20 ms, so it is in flight when A dies.
        ready(
            &mut a,
            6,
            vec![settings(&[("spin_ns", 20_000_000.into())])],
            2,
        )
        .await;
        let bytes = protocol::encode_request(99, &step(6, &[0.5; 6]));
        a.send_frames(vec![bytes]).await.expect("send");
        a.send_frames(vec![protocol::encode_request(100, &Request::Ping)])
            .await
            .expect("send");
    } // A's socket dropped with two requests in flight.
    // B keeps stepping, and A's 6 envs come free (B can grow to 8 = the server total).
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut grown = false;
    while Instant::now() < deadline {
        let Reply::Step(_) = b.request(&step(2, &[0.1, 0.2])).await.expect("step") else {
            panic!("B's step failed")
        };
        if !grown {
            match b.request(&make(8, vec![])).await.expect("make") {
                Reply::Make(_) => grown = true,
                Reply::Error(e) if e.code == ErrorCode::LimitExceeded => {
                    tokio::time::sleep(Duration::from_millis(20)).await;
                    continue;
                }
                other => panic!("{other:?}"),
            }
            assert!(matches!(
                b.request(&reset(5)).await.expect("reset"),
                Reply::Reset(_)
            ));
            let actions = [0.0; 8];
            let Reply::Step(s) = b.request(&step(8, &actions)).await.expect("step8") else {
                panic!("B's 8-env step failed")
            };
            assert_eq!(s.obs.shape, vec![8, 4]);
            break;
        }
    }
    assert!(grown, "the killed client's envs were not freed within 5 s");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_client_is_dropped_and_its_envs_freed() {
    let server = start(Limits {
        max_total_envs: 4,
        idle_timeout: Duration::from_millis(200),
        ..Limits::default()
    });
    let mut a = connect(&server).await;
    ready(&mut a, 4, vec![], 1).await;
    let mut b = connect(&server).await;
    assert!(matches!(
        b.request(&hello()).await.expect("hello"),
        Reply::Hello(_)
    ));
    let r = b.request(&make(1, vec![])).await.expect("reply");
    expect_error(r, ErrorCode::LimitExceeded);
    // B stays active (pings) while A is silent past the timeout.
    for _ in 0..10 {
        tokio::time::sleep(Duration::from_millis(60)).await;
        assert!(matches!(
            b.request(&Request::Ping).await.expect("ping"),
            Reply::Ping
        ));
    }
    assert!(matches!(
        b.request(&make(4, vec![])).await.expect("make"),
        Reply::Make(_)
    ));
    // A's state is gone: it must start over with hello.
    let r = a.request(&step(4, &[0.0; 4])).await.expect("reply");
    assert!(expect_error(r, ErrorCode::OutOfOrder).contains("hello"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn client_limit_refuses_extra_clients_only() {
    let server = start(Limits {
        max_clients: 2,
        ..Limits::default()
    });
    let mut a = connect(&server).await;
    let mut b = connect(&server).await;
    let mut c = connect(&server).await;
    assert!(matches!(
        a.request(&hello()).await.expect("a"),
        Reply::Hello(_)
    ));
    assert!(matches!(
        b.request(&hello()).await.expect("b"),
        Reply::Hello(_)
    ));
    expect_error(
        c.request(&hello()).await.expect("c"),
        ErrorCode::LimitExceeded,
    );
    assert!(matches!(
        a.request(&Request::Ping).await.expect("a"),
        Reply::Ping
    ));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pipelined_requests_are_answered_in_order() {
    let server = start(Limits::default());
    let mut c = connect(&server).await;
    ready(&mut c, 3, vec![], 4).await;
    for id in 10..20u64 {
        let r = if id % 3 == 0 {
            Request::Ping
        } else {
            step(3, &[0.2; 3])
        };
        c.send_frames(vec![protocol::encode_request(id, &r)])
            .await
            .expect("send");
    }
    for id in 10..20u64 {
        let f = c.recv_frames().await.expect("reply");
        let (rid, reply) = protocol::decode_reply(&f[0]).expect("decodes");
        assert_eq!(rid, id);
        if id % 3 == 0 {
            assert_eq!(reply, Reply::Ping);
        } else {
            assert!(matches!(reply, Reply::Step(_)), "{reply:?}");
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn req_style_empty_delimiter_is_echoed() {
    let server = start(Limits::default());
    let mut c = connect(&server).await;
    c.send_frames(vec![
        Vec::new(),
        protocol::encode_request(4, &Request::Ping),
    ])
    .await
    .expect("send");
    let f = c.recv_frames().await.expect("reply");
    assert_eq!(f.len(), 2);
    assert!(f[0].is_empty());
    assert_eq!(
        protocol::decode_reply(&f[1]).expect("decodes"),
        (4, Reply::Ping)
    );
}

#[test]
fn shutdown_with_a_step_in_flight_finishes_promptly() {
    let server = start(Limits::default());
    let endpoint = server.endpoint().to_owned();
    let rt = tokio::runtime::Runtime::new().expect("runtime");
    let mut c = rt.block_on(async {
        let mut c = RemoteClient::connect(&endpoint, T).await.expect("connect");
        ready(
            &mut c,
            2,
            vec![settings(&[("spin_ns", 200_000_000.into())])],
            1,
        )
        .await;
        c.send_frames(vec![protocol::encode_request(50, &step(2, &[0.0; 2]))])
            .await
            .expect("send");
        c.send_frames(vec![protocol::encode_request(51, &Request::Ping)])
            .await
            .expect("send");
        c
    });
    std::thread::sleep(Duration::from_millis(50));
    let t0 = Instant::now();
    server.shutdown();
    // The running 200 ms step is waited for (grace 5 s), nothing longer.
    assert!(t0.elapsed() < Duration::from_secs(3), "{:?}", t0.elapsed());
    rt.block_on(async {
        let f = c.recv_frames().await.expect("step reply before shutdown");
        let (rid, reply) = protocol::decode_reply(&f[0]).expect("decodes");
        assert_eq!(rid, 50);
        assert!(matches!(reply, Reply::Step(_)), "{reply:?}");
        let f = c.recv_frames().await.expect("refusal of the queued ping");
        let (rid, reply) = protocol::decode_reply(&f[0]).expect("decodes");
        assert_eq!(rid, 51);
        expect_error(reply, ErrorCode::ShuttingDown);
    });
}

#[test]
fn bind_is_loopback_only_unless_allowed() {
    use ridegym::server::{ServerError, check_bind};
    for ok in [
        "tcp://127.0.0.1:5555",
        "tcp://localhost:1",
        "tcp://[::1]:0",
        "ipc:///tmp/x",
    ] {
        assert!(check_bind(ok, false).is_ok(), "{ok}");
    }
    for remote in ["tcp://0.0.0.0:5555", "tcp://*:5555", "tcp://10.1.2.3:80"] {
        assert!(
            matches!(
                check_bind(remote, false),
                Err(ServerError::RemoteBindRefused(_))
            ),
            "{remote}"
        );
        assert!(check_bind(remote, true).is_ok(), "{remote}");
    }
    for bad in [
        "udp://127.0.0.1:1",
        "tcp://127.0.0.1",
        "tcp://127.0.0.1:99999",
    ] {
        assert!(
            matches!(check_bind(bad, true), Err(ServerError::BadEndpoint { .. })),
            "{bad}"
        );
    }
}

/// A raw ZMTP peer that announces a 1 TiB frame (and never sends it) must not take the
/// server down: other clients are still served.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn peer_announcing_a_huge_frame_does_not_crash_the_server() {
    use std::io::Write;
    let server = start(Limits::default());
    let addr = server.endpoint().trim_start_matches("tcp://").to_owned();
    let mut raw = std::net::TcpStream::connect(&addr).expect("tcp connect");
    let mut greeting = vec![0xff, 0, 0, 0, 0, 0, 0, 0, 0, 0x7f, 3, 0];
    greeting.extend_from_slice(b"NULL");
    greeting.resize(64, 0);
    raw.write_all(&greeting).expect("greeting");
    let mut ready = vec![0x04, 0];
    ready.push(5);
    ready.extend_from_slice(b"READY");
    ready.push(11);
    ready.extend_from_slice(b"Socket-Type");
    ready.extend_from_slice(&6u32.to_be_bytes());
    ready.extend_from_slice(b"DEALER");
    ready[1] = (ready.len() - 2) as u8;
    raw.write_all(&ready).expect("ready");
    let mut huge = vec![0x02];
    huge.extend_from_slice(&(1u64 << 40).to_be_bytes());
    huge.extend_from_slice(&[0u8; 1024]);
    raw.write_all(&huge).expect("frame header");
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut c = connect(&server).await;
    assert!(matches!(
        c.request(&Request::Ping).await.expect("ping"),
        Reply::Ping
    ));
    drop(raw);
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn toy_step(env: &mut ToyVecEnv, actions: &[f32], obs: &mut [f32]) -> (Vec<f32>, Vec<bool>) {
    let n = actions.len();
    let (mut r, mut te, mut tr) = (vec![0.0f32; n], vec![false; n], vec![false; n]);
    env.step(
        actions,
        StepBuffers {
            obs,
            reward: &mut r,
            terminated: &mut te,
            truncated: &mut tr,
        },
    )
    .expect("step");
    (r, te.iter().zip(&tr).map(|(a, b)| *a || *b).collect())
}

/// `reset_ended` over the wire: the ended envs get the first observation that the NEXT_STEP
/// autoreset of an in-process reference would give them one step later, the others keep their
/// rows, and the next `step` steps the reset envs (as the reference's step after its
/// autoreset) instead of resetting them again. Repeated over several episode ends.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reset_ended_resets_only_the_ended_envs_and_the_next_step_steps_them() {
    let server = start(Limits::default());
    let mut c = connect(&server).await;
    assert!(matches!(
        c.request(&hello()).await.expect("hello"),
        Reply::Hello(_)
    ));
    let (n, seed) = (3usize, 7u64);
    // Different limits per env so that episodes end at different steps.
    let s: Vec<Settings> = (0..n)
        .map(|i| settings(&[("target", 1.5.into()), ("max_steps", (6 + 3 * i).into())]))
        .collect();
    let made = c.request(&make(n as u64, s.clone())).await.expect("make");
    assert!(matches!(made, Reply::Make(_)), "{made:?}");
    let early = c.request(&Request::ResetEnded).await.expect("reply");
    expect_error(early, ErrorCode::OutOfOrder);
    assert!(matches!(
        c.request(&reset(seed)).await.expect("reset"),
        Reply::Reset(_)
    ));
    // A mirror follows the remote; at each end a clone of it, left to the NEXT_STEP
    // autoreset, is the reference.
    let mut mirror = ToyVecEnv::new(&s).expect("toy");
    let mut mobs = vec![0.0f32; n * 4];
    mirror.reset(Some(seed), None, &mut mobs).expect("reset");
    let mut ends = 0;
    for t in 0..80 {
        let actions: Vec<f32> = (0..n).map(|i| action(t, i)).collect();
        let Reply::Step(st) = c.request(&step(n, &actions)).await.expect("step") else {
            panic!("step failed")
        };
        let (_, done) = toy_step(&mut mirror, &actions, &mut mobs);
        assert_eq!(f32s_bits(&st.obs), bits(&mobs), "obs at step {t}");
        if !done.iter().any(|&d| d) {
            continue;
        }
        ends += 1;
        let before = mobs.clone();
        // Reference: the same envs left to the NEXT_STEP autoreset.
        let mut reference = mirror.clone();
        let mut robs = mobs.clone();
        toy_step(&mut reference, &actions, &mut robs);
        let Reply::ResetEnded(re) = c.request(&Request::ResetEnded).await.expect("reply") else {
            panic!("reset_ended failed")
        };
        assert_eq!(re.obs.shape, vec![n as u64, 4]);
        let got = re.obs.to_f32().expect("f32");
        for i in 0..n {
            let row = i * 4..i * 4 + 4;
            if done[i] {
                assert_eq!(
                    bits(&got[row.clone()]),
                    bits(&robs[row]),
                    "env {i} reset obs"
                );
            } else {
                assert_eq!(
                    bits(&got[row.clone()]),
                    bits(&before[row]),
                    "env {i} unchanged"
                );
            }
        }
        mirror.reset_ended(&mut mobs).expect("mirror reset_ended");
        assert_eq!(bits(&got), bits(&mobs));
        // The next step steps the reset envs: equal to the reference's step after autoreset.
        let next: Vec<f32> = (0..n).map(|i| action(t + 1000, i)).collect();
        let Reply::Step(st) = c.request(&step(n, &next)).await.expect("step") else {
            panic!("step failed")
        };
        let (rr, _) = toy_step(&mut reference, &next, &mut robs);
        let (mr, _) = toy_step(&mut mirror, &next, &mut mobs);
        let obs = st.obs.to_f32().expect("obs");
        let reward = st.reward.to_f32().expect("reward");
        assert_eq!(bits(&obs), bits(&mobs));
        assert_eq!(bits(&reward), bits(&mr));
        for i in (0..n).filter(|&i| done[i]) {
            let row = i * 4..i * 4 + 4;
            assert_eq!(bits(&obs[row.clone()]), bits(&robs[row.clone()]), "env {i}");
            assert_eq!(reward[i].to_bits(), rr[i].to_bits(), "env {i} reward");
            // Stepped, not reset again: one step into the episode, a nonzero reward.
            assert_ne!(bits(&obs[row.clone()]), bits(&got[row]), "env {i} stepped");
            assert!(reward[i] != 0.0, "env {i} reward");
        }
    }
    assert!(ends >= 2, "only {ends} steps with episode ends");
}

/// A 1.0 client (before `reset_ended` existed) is still served by this 1.x server.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn protocol_1_0_client_is_still_served() {
    let server = start(Limits::default());
    let mut c = connect(&server).await;
    let minor = protocol::PROTOCOL_VERSION[1] as u8;
    let as_1_0 = |mut bytes: Vec<u8>| {
        let at = bytes
            .windows(3)
            .position(|w| w == [0x92, 0x01, minor])
            .expect("version");
        bytes[at + 2] = 0x00;
        bytes
    };
    let (_, reply) = c
        .raw(as_1_0(protocol::encode_request(1, &hello())))
        .await
        .expect("reply");
    assert!(matches!(reply, Reply::Hello(_)), "{reply:?}");
    let (_, reply) = c
        .raw(as_1_0(protocol::encode_request(2, &make(2, vec![]))))
        .await
        .expect("reply");
    assert!(matches!(reply, Reply::Make(_)), "{reply:?}");
    let (_, reply) = c
        .raw(as_1_0(protocol::encode_request(3, &reset(1))))
        .await
        .expect("reply");
    assert!(matches!(reply, Reply::Reset(_)), "{reply:?}");
}

fn f32s_bits(a: &NdArray) -> Vec<u32> {
    bits(&a.to_f32().expect("f32"))
}

const TOKEN: &str = "e2e-token-0123456789abcdef";

/// Issue 12: `--allow-remote` served anyone. A remote bind now needs a token, and over
/// real TCP a client without it (or with another) is refused while one with it is served.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn remote_bind_needs_a_token_and_only_clients_sending_it_are_served() {
    use ridegym::server::{ServerError, Token};
    let mut opts = ServeOptions::new(Arc::new(ToyFactory));
    opts.bind = "tcp://0.0.0.0:0".into();
    opts.allow_remote = true;
    assert!(matches!(spawn(opts), Err(ServerError::RemoteWithoutToken)));

    let mut opts = ServeOptions::new(Arc::new(ToyFactory));
    opts.bind = "tcp://0.0.0.0:0".into();
    opts.allow_remote = true;
    opts.token = Some(Token::new(TOKEN, "test").expect("token"));
    let server = spawn(opts).expect("server starts");
    let port = server
        .endpoint()
        .rsplit(':')
        .next()
        .expect("port")
        .to_owned();
    let endpoint = format!("tcp://127.0.0.1:{port}");
    let mut refused = RemoteClient::connect(&endpoint, T).await.expect("connects");
    let r = refused.request(&hello()).await.expect("reply");
    assert!(expect_error(r, ErrorCode::Unauthorized).contains("token"));
    let r = refused.request(&make(2, vec![])).await.expect("reply");
    expect_error(r, ErrorCode::OutOfOrder);

    let mut accepted = RemoteClient::connect(&endpoint, T).await.expect("connects");
    let with_token = Request::Hello(HelloRequest {
        client: "test".into(),
        token: TOKEN.into(),
    });
    assert!(matches!(
        accepted.request(&with_token).await.expect("hello"),
        Reply::Hello(_)
    ));
    let made = accepted.request(&make(2, vec![])).await.expect("make");
    assert!(matches!(made, Reply::Make(_)), "{made:?}");
    let r = accepted.request(&reset(1)).await.expect("reset");
    assert!(matches!(r, Reply::Reset(_)), "{r:?}");
    let r = accepted
        .request(&step(2, &[0.5, -0.5]))
        .await
        .expect("step");
    assert!(matches!(r, Reply::Step(_)), "{r:?}");
}

/// Issue 12: a peer announcing the PLAIN mechanism got READY, as if it had authenticated.
/// Now its connection closes before the server's READY (authentication is the token).
#[test]
fn peer_announcing_plain_or_curve_gets_no_ready() {
    use std::io::{Read, Write};
    let server = start(Limits::default());
    let addr = server.endpoint().trim_start_matches("tcp://").to_owned();
    for mechanism in [&b"PLAIN"[..], b"CURVE"] {
        let mut raw = std::net::TcpStream::connect(&addr).expect("tcp connect");
        raw.set_read_timeout(Some(T)).expect("timeout");
        let mut greeting = vec![0xff, 0, 0, 0, 0, 0, 0, 0, 0, 0x7f, 3, 0];
        greeting.extend_from_slice(mechanism);
        greeting.resize(64, 0);
        // A write may fail once the server has closed: that is the expected outcome too.
        let _ = raw.write_all(&greeting);
        let mut seen = Vec::new();
        let _ = raw.read_to_end(&mut seen); // returns at close
        assert!(
            !seen.windows(5).any(|w| w == b"READY"),
            "{mechanism:?}: got READY"
        );
    }
    // A NULL peer (the crate's own client) is served as before.
    let rt = tokio::runtime::Runtime::new().expect("runtime");
    rt.block_on(async {
        let mut c = connect(&server).await;
        assert!(matches!(
            c.request(&Request::Ping).await.expect("ping"),
            Reply::Ping
        ));
    });
}
