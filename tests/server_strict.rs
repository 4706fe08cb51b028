//! The server against PROTOCOL.md, over the in-process transport: reply order when the
//! queue overflows, zeros where info masks are false, the validation order (session before
//! body), ping at any time, close needing an env, the token, set_settings. Each case sends
//! the golden fixture of tests/fixtures/protocol where there is one.

use std::path::PathBuf;
use std::sync::{Arc, Mutex, mpsc};
use std::time::Duration;

use ridegym::server::protocol::{
    self, ErrorCode, HelloRequest, Infos, MakeRequest, NdArray, Reply, Request, ResetRequest,
    SetSettingsRequest, Settings, StepRequest,
};
use ridegym::server::toy::{TOY_ENV_ID, ToyFactory, ToyVecEnv};
use ridegym::server::transport::{MemoryClient, MemoryHub, MemoryTransport};
use ridegym::server::{
    BackendError, BackendFactory, EnvBackend, Limits, Spaces, StepBuffers, Token, run,
};

const TOKEN: &str = "0123456789abcdef0123456789abcdef";

fn fixture(name: &str) -> Vec<u8> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/protocol")
        .join(format!("{name}.bin"));
    std::fs::read(&path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()))
}

/// The toy env, with two test variants: `gated-v0` (each step waits for the gate) and
/// `nanmask-v0` (its step infos hold NaN where their mask is false).
struct TestFactory {
    gate: Arc<Mutex<mpsc::Receiver<()>>>,
}

struct TestEnv {
    toy: ToyVecEnv,
    gate: Option<Arc<Mutex<mpsc::Receiver<()>>>>,
    nan_infos: bool,
}

impl EnvBackend for TestEnv {
    fn num_envs(&self) -> usize {
        self.toy.num_envs()
    }
    fn spaces(&self) -> Spaces {
        self.toy.spaces()
    }
    fn reset(
        &mut self,
        seed: Option<u64>,
        options: Option<&[Settings]>,
        obs_out: &mut [f32],
    ) -> Result<Infos, BackendError> {
        self.toy.reset(seed, options, obs_out)
    }
    fn step(&mut self, actions: &[f32], out: StepBuffers<'_>) -> Result<Infos, BackendError> {
        if let Some(gate) = &self.gate {
            // Err: the sender is gone, the gate stays open.
            let _ = gate.lock().expect("gate").recv();
        }
        let mut infos = self.toy.step(actions, out)?;
        if self.nan_infos {
            let n = self.toy.num_envs() as u64;
            let mut x = vec![f64::NAN; n as usize];
            x[0] = 1.5;
            let mut mask = vec![false; n as usize];
            mask[0] = true;
            infos.insert("x".into(), NdArray::from_f64(vec![n], &x));
            infos.insert("_x".into(), NdArray::from_bool(vec![n], &mask));
        }
        Ok(infos)
    }
    fn reset_ended(&mut self, obs_out: &mut [f32]) -> Result<Infos, BackendError> {
        self.toy.reset_ended(obs_out)
    }
    fn set_settings(&mut self, index: usize, settings: &Settings) -> Result<(), BackendError> {
        self.toy.set_settings(index, settings)
    }
}

impl BackendFactory for TestFactory {
    fn env_ids(&self) -> Vec<String> {
        vec![TOY_ENV_ID.into(), "gated-v0".into(), "nanmask-v0".into()]
    }
    fn make(
        &self,
        env_id: &str,
        num_envs: usize,
        settings: &[Settings],
    ) -> Result<Box<dyn EnvBackend>, BackendError> {
        if env_id == TOY_ENV_ID {
            return ToyFactory.make(env_id, num_envs, settings);
        }
        Ok(Box::new(TestEnv {
            toy: ToyVecEnv::new(settings)?,
            gate: (env_id == "gated-v0").then(|| self.gate.clone()),
            nan_infos: env_id == "nanmask-v0",
        }))
    }
}

struct Harness {
    hub: MemoryHub,
    open_gate: Option<mpsc::Sender<()>>,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    server: Option<tokio::task::JoinHandle<()>>,
}

impl Harness {
    fn start(token: Option<Token>) -> Self {
        let (transport, hub) = MemoryTransport::pair();
        let (open_gate, gate) = mpsc::channel();
        let factory = TestFactory {
            gate: Arc::new(Mutex::new(gate)),
        };
        let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(run(
            transport,
            Limits::default(),
            Arc::new(factory),
            token,
            async {
                let _ = stop_rx.await;
            },
        ));
        Self {
            hub,
            open_gate: Some(open_gate),
            stop: Some(stop),
            server: Some(server),
        }
    }

    async fn stop(mut self) {
        self.open_gate.take();
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(server) = self.server.take() {
            tokio::time::timeout(Duration::from_secs(10), server)
                .await
                .expect("server stops")
                .expect("no panic in the server task");
        }
    }
}

async fn recv(c: &mut MemoryClient) -> (u64, Reply) {
    let frames = tokio::time::timeout(Duration::from_secs(10), c.recv())
        .await
        .expect("reply in time")
        .expect("server alive");
    protocol::decode_reply(&frames[0]).expect("decodes")
}

async fn raw(c: &mut MemoryClient, bytes: Vec<u8>) -> (u64, Reply) {
    c.send(vec![bytes]);
    recv(c).await
}

async fn ask(c: &mut MemoryClient, id: u64, r: &Request) -> Reply {
    let (rid, reply) = raw(c, protocol::encode_request(id, r)).await;
    assert_eq!(rid, id);
    reply
}

fn code(r: Reply) -> ErrorCode {
    match r {
        Reply::Error(e) => e.code,
        other => panic!("expected an error, got {other:?}"),
    }
}

fn hello() -> Request {
    Request::Hello(HelloRequest::default())
}

fn make(env_id: &str, n: u64, settings: Vec<Settings>) -> Request {
    Request::Make(MakeRequest {
        env_id: env_id.into(),
        num_envs: n,
        settings,
    })
}

fn reset() -> Request {
    Request::Reset(ResetRequest {
        seed: Some(1),
        options: None,
    })
}

fn step(n: usize) -> Request {
    Request::Step(StepRequest {
        actions: NdArray::from_f32(vec![n as u64, 1], &vec![0.0; n]),
    })
}

fn max_steps(m: u64) -> Settings {
    Settings([("max_steps".to_string(), m.into())].into_iter().collect())
}

async fn ready(c: &mut MemoryClient, env_id: &str, n: u64, settings: Vec<Settings>) {
    assert!(matches!(ask(c, 1, &hello()).await, Reply::Hello(_)));
    let made = ask(c, 2, &make(env_id, n, settings)).await;
    assert!(matches!(made, Reply::Make(_)), "{made:?}");
    assert!(matches!(ask(c, 3, &reset()).await, Reply::Reset(_)));
}

/// Issue 12: of 40 pipelined steps, 17 got `step` and 23 `limit_exceeded`, but the refusals
/// came before the replies to requests 0-16.
#[tokio::test]
async fn forty_pipelined_steps_get_replies_in_request_order_when_the_queue_overflows() {
    let mut h = Harness::start(None);
    let mut a = h.hub.connect(b"a");
    let mut b = h.hub.connect(b"b");
    ready(&mut a, "gated-v0", 2, vec![]).await;
    for id in 100..140u64 {
        a.send(vec![protocol::encode_request(id, &step(2))]);
    }
    // The server reads one inbox in order: once b's ping is answered, all 40 of a's steps
    // have arrived while the first one still waits at the gate.
    assert!(matches!(ask(&mut b, 1, &Request::Ping).await, Reply::Ping));
    h.open_gate.take();
    let queued = Limits::default().max_queued_per_client as u64;
    for id in 100..140u64 {
        let (rid, reply) = recv(&mut a).await;
        assert_eq!(rid, id, "replies out of request order");
        if id <= 100 + queued {
            assert!(matches!(reply, Reply::Step(_)), "{id}: {reply:?}");
        } else {
            assert_eq!(code(reply), ErrorCode::LimitExceeded, "{id}");
        }
    }
    assert!(matches!(ask(&mut a, 200, &step(2)).await, Reply::Step(_)));
    h.stop().await;
}

/// Issue 12: where the info mask is false, entries held NaN instead of the documented zeros.
#[tokio::test]
async fn info_entries_are_zero_where_their_mask_is_false() {
    let h = Harness::start(None);
    let mut c = h.hub.connect(b"c");
    ready(&mut c, "nanmask-v0", 3, vec![]).await;
    let Reply::Step(s) = ask(&mut c, 4, &step(3)).await else {
        panic!("step")
    };
    let x = &s.infos["x"];
    let values: Vec<f64> = x
        .data
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
        .collect();
    assert_eq!(values, vec![1.5, 0.0, 0.0]);
    assert_eq!(
        s.infos["_x"].to_bool().expect("mask"),
        vec![true, false, false]
    );
    h.stop().await;
}

/// Issue 12: `step {}` before hello gave `malformed`, not `out_of_order`. The session is
/// checked before the body (PROTOCOL.md, validation order).
#[tokio::test]
async fn session_is_checked_before_the_body() {
    let h = Harness::start(None);
    let mut c = h.hub.connect(b"c");
    let empty_step = fixture("step_empty_body_request");
    let (rid, r) = raw(&mut c, empty_step.clone()).await;
    assert_eq!((rid, code(r)), (0x17, ErrorCode::OutOfOrder));
    assert!(matches!(ask(&mut c, 1, &hello()).await, Reply::Hello(_)));
    let (_, r) = raw(&mut c, empty_step.clone()).await;
    assert_eq!(code(r), ErrorCode::OutOfOrder, "no env yet");
    let made = ask(&mut c, 2, &make(TOY_ENV_ID, 2, vec![])).await;
    assert!(matches!(made, Reply::Make(_)));
    let (_, r) = raw(&mut c, empty_step.clone()).await;
    assert_eq!(code(r), ErrorCode::OutOfOrder, "not reset yet");
    assert!(matches!(ask(&mut c, 3, &reset()).await, Reply::Reset(_)));
    let (_, r) = raw(&mut c, empty_step).await;
    let Reply::Error(e) = r else { panic!("{r:?}") };
    assert_eq!(e.code, ErrorCode::Malformed);
    assert!(e.message.contains("actions"), "{}", e.message);
    h.stop().await;
}

/// Every strictness fixture is refused by the running server as `malformed`, and the
/// client's env is intact afterwards.
#[tokio::test]
async fn malformed_fixtures_are_refused_by_the_server() {
    let h = Harness::start(None);
    let mut c = h.hub.connect(b"c");
    ready(&mut c, TOY_ENV_ID, 2, vec![]).await;
    for name in [
        "refused_array_envelope_request",
        "refused_bin_key_request",
        "refused_bin_kind_request",
        "refused_array_body_request",
        "refused_bin_settings_key_request",
        "refused_str_data_request",
        "refused_int_list_data_request",
        "refused_dtype_index_request",
        "refused_array_actions_request",
    ] {
        let (_, r) = raw(&mut c, fixture(name)).await;
        assert_eq!(code(r), ErrorCode::Malformed, "{name}");
    }
    let (rid, r) = raw(&mut c, fixture("step_request")).await;
    assert!(matches!(r, Reply::Step(_)), "{r:?}");
    assert_eq!(rid, 4);
    h.stop().await;
}

/// Issue 12: a nil ping body was refused, and ping from another major version got
/// `version_mismatch`, though "ping is allowed at any time".
#[tokio::test]
async fn ping_is_answered_with_a_nil_body_and_from_another_major_version_before_hello() {
    let h = Harness::start(Some(Token::new(TOKEN, "test").expect("token")));
    let mut c = h.hub.connect(b"c");
    assert_eq!(
        raw(&mut c, fixture("ping_nil_body_request")).await,
        (0x14, Reply::Ping)
    );
    assert_eq!(
        raw(&mut c, fixture("ping_v2_request")).await,
        (0x15, Reply::Ping)
    );
    assert_eq!(raw(&mut c, fixture("ping_request")).await, (6, Reply::Ping));
    h.stop().await;
}

/// Issue 12: `close` before `make` succeeded.
#[tokio::test]
async fn close_without_an_env_is_out_of_order() {
    let h = Harness::start(None);
    let mut c = h.hub.connect(b"c");
    let (rid, r) = raw(&mut c, fixture("close_request")).await;
    assert_eq!((rid, code(r)), (7, ErrorCode::OutOfOrder));
    assert!(matches!(ask(&mut c, 1, &hello()).await, Reply::Hello(_)));
    let (_, r) = raw(&mut c, fixture("close_request")).await;
    assert_eq!(code(r), ErrorCode::OutOfOrder);
    let made = ask(&mut c, 2, &make(TOY_ENV_ID, 2, vec![])).await;
    assert!(matches!(made, Reply::Make(_)));
    assert_eq!(
        raw(&mut c, fixture("close_request")).await,
        (7, Reply::Close)
    );
    let (_, r) = raw(&mut c, fixture("close_request")).await;
    assert_eq!(code(r), ErrorCode::OutOfOrder, "closed already");
    h.stop().await;
}

/// With a token, a hello without it or with another one is `unauthorized` and the client
/// stays un-greeted; the fixture's hello with the right token is served.
#[tokio::test]
async fn hello_needs_the_servers_token() {
    let h = Harness::start(Some(Token::new(TOKEN, "test").expect("token")));
    let mut c = h.hub.connect(b"c");
    let (rid, r) = raw(&mut c, fixture("hello_request")).await;
    let Reply::Error(e) = r else { panic!("{r:?}") };
    assert_eq!((rid, e.code), (1, ErrorCode::Unauthorized));
    assert!(e.message.contains("token"), "{}", e.message);
    let wrong = Request::Hello(HelloRequest {
        client: "x".into(),
        token: format!("{TOKEN}0"),
    });
    assert_eq!(code(ask(&mut c, 2, &wrong).await), ErrorCode::Unauthorized);
    let r = ask(&mut c, 3, &make(TOY_ENV_ID, 1, vec![])).await;
    assert_eq!(code(r), ErrorCode::OutOfOrder);
    let (rid, r) = raw(&mut c, fixture("hello_token_request")).await;
    assert!(matches!(r, Reply::Hello(_)), "{r:?}");
    assert_eq!(rid, 10);
    let made = ask(&mut c, 4, &make(TOY_ENV_ID, 1, vec![])).await;
    assert!(matches!(made, Reply::Make(_)), "{made:?}");
    h.stop().await;
}

/// `set_settings` changes one env's settings from its next episode, refuses bad values
/// and indices without changing anything, and needs an env.
#[tokio::test]
async fn set_settings_applies_to_one_env_from_its_next_episode() {
    let h = Harness::start(None);
    let mut c = h.hub.connect(b"c");
    let set = |i: u64, s: Settings| {
        Request::SetSettings(SetSettingsRequest {
            env_index: i,
            settings: s,
        })
    };
    assert!(matches!(ask(&mut c, 1, &hello()).await, Reply::Hello(_)));
    assert_eq!(
        code(ask(&mut c, 2, &set(0, max_steps(3))).await),
        ErrorCode::OutOfOrder
    );
    ready(&mut c, TOY_ENV_ID, 2, vec![max_steps(50)]).await;
    // The fixture sets env 1's max_steps to 20; then to 3 (the later one wins).
    assert_eq!(
        raw(&mut c, fixture("set_settings_request")).await,
        (11, Reply::SetSettings)
    );
    assert_eq!(
        ask(&mut c, 4, &set(1, max_steps(3))).await,
        Reply::SetSettings
    );
    let r = ask(&mut c, 5, &set(2, max_steps(3))).await;
    assert_eq!(code(r), ErrorCode::InvalidArgument, "index 2 of 2 envs");
    let r = ask(&mut c, 6, &set(0, max_steps(0))).await;
    assert_eq!(code(r), ErrorCode::BadSettings);
    // The running episode keeps max_steps 50: nothing ends within 3 steps.
    for id in 10..13 {
        let Reply::Step(s) = ask(&mut c, id, &step(2)).await else {
            panic!("step")
        };
        assert_eq!(s.truncated.to_bool().expect("bool"), vec![false, false]);
    }
    // From the next episode env 1 has max_steps 3, env 0 still 50 (its refused 0 changed
    // nothing).
    assert!(matches!(ask(&mut c, 20, &reset()).await, Reply::Reset(_)));
    let mut flags = Vec::new();
    for id in 21..24 {
        let Reply::Step(s) = ask(&mut c, id, &step(2)).await else {
            panic!("step")
        };
        flags.push(s.truncated.to_bool().expect("bool"));
    }
    assert_eq!(
        flags,
        vec![vec![false, false], vec![false, false], vec![false, true]]
    );
    h.stop().await;
}
