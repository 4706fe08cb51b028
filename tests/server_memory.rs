//! The server over the in-memory transport: a backend that panics or misbehaves costs only
//! its own client, and disconnection mid-job frees the env (reference: PROTOCOL.md).

use std::sync::Arc;
use std::time::Duration;

use ridegym::server::protocol::{
    self, ErrorCode, HelloRequest, Infos, MakeRequest, Reply, Request, ResetRequest, Settings,
};
use ridegym::server::transport::{MemoryClient, MemoryTransport};
use ridegym::server::{BackendError, BackendFactory, EnvBackend, Limits, Spaces, StepBuffers, run};

/// `panic-v0` panics on reset; `liar-v0` reports inconsistent spaces; `badinfo-v0` returns
/// an info of the wrong length.
struct Faulty;

struct FaultyEnv {
    id: String,
    n: usize,
}

impl EnvBackend for FaultyEnv {
    fn num_envs(&self) -> usize {
        self.n
    }
    fn spaces(&self) -> Spaces {
        let obs = if self.id == "liar-v0" { 3 } else { 2 };
        Spaces {
            obs_low: vec![0.0; 2],
            obs_high: vec![1.0; obs],
            action_low: vec![-1.0],
            action_high: vec![1.0],
        }
    }
    fn reset(
        &mut self,
        _seed: Option<u64>,
        _options: Option<&[Settings]>,
        obs_out: &mut [f32],
    ) -> Result<Infos, BackendError> {
        if self.id == "panic-v0" {
            panic!("deliberate test panic");
        }
        obs_out.fill(0.5);
        let mut infos = Infos::new();
        if self.id == "badinfo-v0" {
            infos.insert("x".into(), protocol::NdArray::from_f32(vec![1], &[0.0]));
        }
        Ok(infos)
    }
    fn step(&mut self, _a: &[f32], _out: StepBuffers<'_>) -> Result<Infos, BackendError> {
        Err(BackendError::env("not implemented"))
    }
    fn reset_ended(&mut self, _obs_out: &mut [f32]) -> Result<Infos, BackendError> {
        Err(BackendError::env("not implemented"))
    }
    fn set_settings(&mut self, _i: usize, _s: &Settings) -> Result<(), BackendError> {
        Err(BackendError::bad_settings("no settings"))
    }
}

impl BackendFactory for Faulty {
    fn env_ids(&self) -> Vec<String> {
        vec!["panic-v0".into(), "liar-v0".into(), "badinfo-v0".into()]
    }
    fn make(
        &self,
        id: &str,
        n: usize,
        _s: &[Settings],
    ) -> Result<Box<dyn EnvBackend>, BackendError> {
        Ok(Box::new(FaultyEnv { id: id.into(), n }))
    }
}

async fn ask(c: &mut MemoryClient, id: u64, r: &Request) -> Reply {
    c.send(vec![protocol::encode_request(id, r)]);
    let frames = tokio::time::timeout(Duration::from_secs(5), c.recv())
        .await
        .expect("reply in time")
        .expect("server alive");
    let (rid, reply) = protocol::decode_reply(&frames[0]).expect("decodes");
    assert_eq!(rid, id);
    reply
}

fn make(id: &str, n: u64) -> Request {
    Request::Make(MakeRequest {
        env_id: id.into(),
        num_envs: n,
        settings: vec![],
    })
}

fn code(r: Reply) -> ErrorCode {
    match r {
        Reply::Error(e) => e.code,
        other => panic!("expected an error, got {other:?}"),
    }
}

#[tokio::test]
async fn panicking_or_inconsistent_backend_costs_only_its_client() {
    // Silence the expected panic's message.
    std::panic::set_hook(Box::new(|_| {}));
    let (transport, hub) = MemoryTransport::pair();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(run(
        transport,
        Limits::default(),
        Arc::new(Faulty),
        None,
        async {
            let _ = stop_rx.await;
        },
    ));
    let mut a = hub.connect(b"a");
    let mut b = hub.connect(b"b");
    let hello = Request::Hello(HelloRequest::default());
    let reset = Request::Reset(ResetRequest::default());
    assert!(matches!(ask(&mut a, 1, &hello).await, Reply::Hello(_)));
    assert!(matches!(ask(&mut b, 1, &hello).await, Reply::Hello(_)));

    assert!(matches!(
        ask(&mut a, 2, &make("panic-v0", 2)).await,
        Reply::Make(_)
    ));
    assert_eq!(code(ask(&mut a, 3, &reset).await), ErrorCode::EnvError);
    // The panicked env was dropped: reset now is out of order.
    assert_eq!(code(ask(&mut a, 4, &reset).await), ErrorCode::OutOfOrder);

    assert_eq!(
        code(ask(&mut b, 2, &make("liar-v0", 2)).await),
        ErrorCode::EnvError
    );
    assert!(matches!(
        ask(&mut b, 3, &make("badinfo-v0", 2)).await,
        Reply::Make(_)
    ));
    assert_eq!(code(ask(&mut b, 4, &reset).await), ErrorCode::EnvError);
    assert!(matches!(ask(&mut a, 5, &Request::Ping).await, Reply::Ping));
    let _ = std::panic::take_hook();

    // A vanishes with a request in flight; B is unaffected.
    a.send(vec![protocol::encode_request(6, &make("badinfo-v0", 3))]);
    drop(a);
    assert!(matches!(ask(&mut b, 5, &Request::Ping).await, Reply::Ping));
    let _ = stop_tx.send(());
    tokio::time::timeout(Duration::from_secs(5), server)
        .await
        .expect("server stops")
        .expect("no panic in the server task");
}
