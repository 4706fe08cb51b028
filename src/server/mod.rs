//! `ridegym serve`: vector environments over ZeroMQ (ROUTER) and msgpack.
//!
//! One I/O task owns the transport and every client's state; the environment work (make,
//! reset, step, close) of each client runs as a job on the rayon pool and comes back over a
//! channel, so a slow or large client never blocks the others. Each client (peer identity)
//! has at most one vector env and one job in flight; its further requests wait in a short
//! queue, so replies to one client come in request order. See PROTOCOL.md.

pub mod backend;
pub mod bench;
pub mod client;
pub mod protocol;
pub mod ridegym_backend;
pub mod toy;
pub mod transport;

use std::collections::{HashMap, VecDeque};
use std::future::Future;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::{mpsc, oneshot};

pub use backend::{
    BackendError, BackendErrorKind, BackendFactory, EnvBackend, Spaces, StepBuffers,
};
use protocol::{
    BoxSpace, DType, ErrorCode, HelloReply, Infos, NdArray, ProtocolError, Request,
    RequestEnvelope, ResetReply, Settings, SpacesReply, StepReply,
};
use transport::{Incoming, PeerId, Transport, ZmqTransport};

/// Server limits. The defaults suit one machine serving a few learners.
#[derive(Debug, Clone, PartialEq)]
pub struct Limits {
    /// Largest accepted request (sum of its frames), bytes. Default 16 MiB.
    pub max_message_bytes: usize,
    /// Largest `num_envs` of one client. Default 1024.
    pub max_envs_per_client: usize,
    /// Sub-environments over all clients. Default 8192.
    pub max_total_envs: usize,
    /// Clients (peer identities) with state at once. Default 256.
    pub max_clients: usize,
    /// Requests of one client waiting behind its running job. Default 16.
    pub max_queued_per_client: usize,
    /// A client silent this long (and with no job running) is dropped, its envs freed.
    /// Default 300 s.
    pub idle_timeout: Duration,
    /// A reply that cannot be handed to the transport within this time drops its client.
    /// Default 2 s.
    pub send_timeout: Duration,
    /// On shutdown, how long to wait for running jobs to finish. Default 5 s.
    pub shutdown_grace: Duration,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_message_bytes: 16 << 20,
            max_envs_per_client: 1024,
            max_total_envs: 8192,
            max_clients: 256,
            max_queued_per_client: 16,
            idle_timeout: Duration::from_secs(300),
            send_timeout: Duration::from_secs(2),
            shutdown_grace: Duration::from_secs(5),
        }
    }
}

/// Options of [`serve`] (the `ridegym serve` flags).
#[derive(Clone)]
pub struct ServeOptions {
    /// ZeroMQ endpoint, e.g. `tcp://127.0.0.1:5555` (port 0: any free port).
    pub bind: String,
    /// Allow a non-loopback `tcp://` address (`--allow-remote`); refused otherwise.
    pub allow_remote: bool,
    /// Limits.
    pub limits: Limits,
    /// Makes the environments.
    pub backend: Arc<dyn BackendFactory>,
}

impl ServeOptions {
    /// Defaults (`tcp://127.0.0.1:5555`, loopback only, default limits) for `backend`.
    pub fn new(backend: Arc<dyn BackendFactory>) -> Self {
        Self {
            bind: "tcp://127.0.0.1:5555".into(),
            allow_remote: false,
            limits: Limits::default(),
            backend,
        }
    }
}

/// Why the server could not start or stopped.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// A non-loopback TCP address without `allow_remote`.
    #[error(
        "refusing to bind {0}: not a loopback address; pass --allow-remote to serve other \
         machines (the protocol has no authentication or encryption)"
    )]
    RemoteBindRefused(String),
    /// The endpoint is not `tcp://host:port` or `ipc://path`.
    #[error("bad endpoint {endpoint:?}: {reason}")]
    BadEndpoint {
        /// The endpoint given.
        endpoint: String,
        /// What is wrong with it.
        reason: String,
    },
    /// Bind or socket failure.
    #[error(transparent)]
    Transport(#[from] transport::TransportError),
    /// The async runtime or a signal handler could not be set up.
    #[error("runtime: {0}")]
    Runtime(String),
}

/// Checks that `bind` is `ipc://...` or `tcp://HOST:PORT` with a loopback host unless
/// `allow_remote`.
pub fn check_bind(bind: &str, allow_remote: bool) -> Result<(), ServerError> {
    let bad = |reason: &str| ServerError::BadEndpoint {
        endpoint: bind.to_owned(),
        reason: reason.to_owned(),
    };
    if bind.starts_with("ipc://") {
        return Ok(());
    }
    let rest = bind
        .strip_prefix("tcp://")
        .ok_or_else(|| bad("expected tcp://HOST:PORT or ipc://PATH"))?;
    let (host, port) = rest.rsplit_once(':').ok_or_else(|| bad("missing :PORT"))?;
    port.parse::<u16>()
        .map_err(|_| bad("port must be an integer in 0..=65535"))?;
    let host = host.trim_start_matches('[').trim_end_matches(']');
    let loopback = host == "localhost"
        || host
            .parse::<std::net::IpAddr>()
            .map(|ip| ip.is_loopback())
            .unwrap_or(false);
    if !loopback && !allow_remote {
        return Err(ServerError::RemoteBindRefused(bind.to_owned()));
    }
    Ok(())
}

/// Runs the server until SIGINT or SIGTERM: binds `opts.bind` and serves. Blocks.
pub fn serve(opts: ServeOptions) -> Result<(), ServerError> {
    check_bind(&opts.bind, opts.allow_remote)?;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| ServerError::Runtime(e.to_string()))?;
    runtime.block_on(async move {
        let transport =
            ZmqTransport::bind_guarded(&opts.bind, opts.limits.max_message_bytes).await?;
        eprintln!("ridegym serve: listening on {}", transport.endpoint());
        let shutdown = shutdown_signal()?;
        run(transport, opts.limits, opts.backend, shutdown).await;
        eprintln!("ridegym serve: shut down");
        Ok(())
    })
}

#[cfg(unix)]
fn shutdown_signal() -> Result<impl Future<Output = ()>, ServerError> {
    use tokio::signal::unix::{SignalKind, signal};
    let mut term =
        signal(SignalKind::terminate()).map_err(|e| ServerError::Runtime(e.to_string()))?;
    let mut int =
        signal(SignalKind::interrupt()).map_err(|e| ServerError::Runtime(e.to_string()))?;
    Ok(async move {
        tokio::select! {
            _ = term.recv() => {},
            _ = int.recv() => {},
        }
    })
}

#[cfg(not(unix))]
fn shutdown_signal() -> Result<impl Future<Output = ()>, ServerError> {
    Ok(async {
        let _ = tokio::signal::ctrl_c().await;
    })
}

/// A server running on its own thread (for tests and embedding); stops on
/// [`ServerHandle::shutdown`] or drop.
pub struct ServerHandle {
    endpoint: String,
    stop: Option<oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl ServerHandle {
    /// The bound endpoint, port resolved (connect clients here).
    pub fn endpoint(&self) -> &str {
        &self.endpoint
    }

    /// Stops the server (as SIGTERM would) and waits for it.
    pub fn shutdown(mut self) {
        self.stop_and_join();
    }

    fn stop_and_join(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

impl Drop for ServerHandle {
    fn drop(&mut self) {
        self.stop_and_join();
    }
}

/// Binds `opts.bind` and serves on a new thread until the handle is shut down.
pub fn spawn(opts: ServeOptions) -> Result<ServerHandle, ServerError> {
    check_bind(&opts.bind, opts.allow_remote)?;
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let (stop, stop_rx) = oneshot::channel::<()>();
    let thread = std::thread::Builder::new()
        .name("ridegym-serve".into())
        .spawn(move || {
            let runtime = match tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
            {
                Ok(r) => r,
                Err(e) => {
                    let _ = ready_tx.send(Err(ServerError::Runtime(e.to_string())));
                    return;
                }
            };
            runtime.block_on(async move {
                let transport =
                    match ZmqTransport::bind_guarded(&opts.bind, opts.limits.max_message_bytes)
                        .await
                    {
                        Ok(t) => t,
                        Err(e) => {
                            let _ = ready_tx.send(Err(e.into()));
                            return;
                        }
                    };
                let _ = ready_tx.send(Ok(transport.endpoint().to_owned()));
                run(transport, opts.limits, opts.backend, async {
                    let _ = stop_rx.await;
                })
                .await;
            });
        })
        .map_err(|e| ServerError::Runtime(e.to_string()))?;
    let endpoint = ready_rx
        .recv()
        .map_err(|_| ServerError::Runtime("server thread died".into()))??;
    Ok(ServerHandle {
        endpoint,
        stop: Some(stop),
        thread: Some(thread),
    })
}

// ---------------------------------------------------------------------------------------
// The event loop.

struct Session {
    env: Box<dyn EnvBackend>,
    spaces: Spaces,
    num_envs: usize,
    actions: Vec<f32>,
    obs: Vec<f32>,
    reward: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
}

struct Client {
    // Unique over the server's life, so a late job result never lands on a newer client
    // that reuses the identity.
    serial: u64,
    hello: bool,
    session: Option<Session>,
    reset_done: bool,
    busy: bool,
    envs_reserved: usize,
    delimiter: bool,
    queue: VecDeque<RequestEnvelope>,
    last_seen: Instant,
}

enum JobKind {
    Make {
        env_id: String,
        num_envs: usize,
        settings: Vec<Settings>,
    },
    Reset {
        seed: Option<u64>,
        options: Option<Vec<Settings>>,
    },
    Step {
        actions: NdArray,
    },
    ResetEnded,
}

struct JobDone {
    peer: PeerId,
    serial: u64,
    session: Option<Session>,
    reset_done: bool,
    reply: Vec<u8>,
}

struct Server<T: Transport> {
    transport: T,
    limits: Limits,
    backend: Arc<dyn BackendFactory>,
    clients: HashMap<PeerId, Client>,
    total_envs: usize,
    next_serial: u64,
    jobs_running: usize,
    done_tx: mpsc::UnboundedSender<JobDone>,
    outbox: Vec<(PeerId, bool, Vec<u8>)>,
}

enum Event {
    Incoming(Result<Incoming, transport::TransportError>),
    Done(Box<JobDone>),
    Tick,
    Shutdown,
}

/// Serves on `transport` until `shutdown` completes; then refuses queued requests with
/// `shutting_down`, waits up to `limits.shutdown_grace` for running jobs and returns.
pub async fn run<T: Transport>(
    transport: T,
    limits: Limits,
    backend: Arc<dyn BackendFactory>,
    shutdown: impl Future<Output = ()>,
) {
    let (done_tx, mut done_rx) = mpsc::unbounded_channel();
    let sweep = (limits.idle_timeout / 4).clamp(Duration::from_millis(10), Duration::from_secs(1));
    let mut server = Server {
        transport,
        limits,
        backend,
        clients: HashMap::new(),
        total_envs: 0,
        next_serial: 0,
        jobs_running: 0,
        done_tx,
        outbox: Vec::new(),
    };
    let mut tick = tokio::time::interval(sweep);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut shutdown = std::pin::pin!(shutdown);
    loop {
        let event = tokio::select! {
            biased;
            _ = &mut shutdown => Event::Shutdown,
            Some(done) = done_rx.recv() => Event::Done(Box::new(done)),
            incoming = server.transport.recv() => Event::Incoming(incoming),
            _ = tick.tick() => Event::Tick,
        };
        match event {
            Event::Shutdown => break,
            Event::Done(done) => server.on_done(*done),
            Event::Incoming(Ok(Incoming::Message { peer, frames })) => {
                server.on_message(peer, frames)
            }
            Event::Incoming(Ok(Incoming::Disconnected { peer })) => server.remove_client(&peer),
            Event::Incoming(Err(_)) => {
                // A closed transport cannot recover; stop like a shutdown would.
                break;
            }
            Event::Tick => server.sweep_idle(),
        }
        server.flush().await;
    }
    server.shutdown(&mut done_rx).await;
}

impl<T: Transport> Server<T> {
    fn reply(&mut self, peer: &[u8], delimiter: bool, bytes: Vec<u8>) {
        self.outbox.push((peer.to_vec(), delimiter, bytes));
    }

    fn reply_error(&mut self, peer: &[u8], delimiter: bool, request_id: u64, e: &ProtocolError) {
        self.reply(peer, delimiter, protocol::encode_error(request_id, e));
    }

    async fn flush(&mut self) {
        for (peer, delimiter, bytes) in std::mem::take(&mut self.outbox) {
            let frames = if delimiter {
                vec![Vec::new(), bytes]
            } else {
                vec![bytes]
            };
            let sent =
                tokio::time::timeout(self.limits.send_timeout, self.transport.send(&peer, frames))
                    .await;
            if !matches!(sent, Ok(Ok(()))) {
                // Gone or not reading: free its envs rather than stall everyone.
                self.remove_client(&peer);
            }
        }
    }

    fn remove_client(&mut self, peer: &[u8]) {
        if let Some(client) = self.clients.remove(peer) {
            self.total_envs = self.total_envs.saturating_sub(client.envs_reserved);
        }
    }

    fn sweep_idle(&mut self) {
        let now = Instant::now();
        let idle = self.limits.idle_timeout;
        let stale: Vec<PeerId> = self
            .clients
            .iter()
            .filter(|(_, c)| !c.busy && now.duration_since(c.last_seen) > idle)
            .map(|(p, _)| p.clone())
            .collect();
        for peer in stale {
            self.remove_client(&peer);
        }
    }

    fn on_message(&mut self, peer: PeerId, mut frames: Vec<Vec<u8>>) {
        // DEALER sends [payload]; REQ sends [empty, payload]: answer in the same framing.
        let delimiter = frames.len() == 2 && frames[0].is_empty();
        let total: usize = frames.iter().map(Vec::len).sum();
        let decoded = if total > self.limits.max_message_bytes {
            Err(protocol::DecodeFailure {
                request_id: 0,
                error: ProtocolError::new(
                    ErrorCode::TooLarge,
                    format!(
                        "message of {total} bytes exceeds the limit of {} bytes",
                        self.limits.max_message_bytes
                    ),
                ),
            })
        } else if frames.len() == 1 || delimiter {
            let payload = frames.pop().unwrap_or_default();
            protocol::decode_request(&payload, self.limits.max_message_bytes)
        } else {
            Err(protocol::DecodeFailure {
                request_id: 0,
                error: ProtocolError::new(
                    ErrorCode::Malformed,
                    format!(
                        "expected one message frame (after an optional empty delimiter), got {} \
                         frames",
                        frames.len()
                    ),
                ),
            })
        };
        if !self.clients.contains_key(&peer) {
            if self.clients.len() >= self.limits.max_clients {
                let rid = decoded
                    .as_ref()
                    .map_or_else(|f| f.request_id, |r| r.request_id);
                let e = ProtocolError::new(
                    ErrorCode::LimitExceeded,
                    format!(
                        "server has its maximum of {} clients",
                        self.limits.max_clients
                    ),
                );
                self.reply_error(&peer, delimiter, rid, &e);
                return;
            }
            self.next_serial += 1;
            self.clients.insert(
                peer.clone(),
                Client {
                    serial: self.next_serial,
                    hello: false,
                    session: None,
                    reset_done: false,
                    busy: false,
                    envs_reserved: 0,
                    delimiter,
                    queue: VecDeque::new(),
                    last_seen: Instant::now(),
                },
            );
        }
        let Some(client) = self.clients.get_mut(&peer) else {
            return;
        };
        client.last_seen = Instant::now();
        client.delimiter = delimiter;
        match decoded {
            Err(failure) => self.reply_error(&peer, delimiter, failure.request_id, &failure.error),
            Ok(envelope) => {
                if client.busy {
                    if client.queue.len() >= self.limits.max_queued_per_client {
                        let e = ProtocolError::new(
                            ErrorCode::LimitExceeded,
                            format!(
                                "more than {} requests queued behind a running one; wait for \
                                 replies",
                                self.limits.max_queued_per_client
                            ),
                        );
                        self.reply_error(&peer, delimiter, envelope.request_id, &e);
                    } else {
                        client.queue.push_back(envelope);
                    }
                } else {
                    self.handle(&peer, envelope);
                }
            }
        }
    }

    fn on_done(&mut self, done: JobDone) {
        self.jobs_running = self.jobs_running.saturating_sub(1);
        let Some(client) = self.clients.get_mut(&done.peer) else {
            return; // The client left: its results (and envs) are dropped here.
        };
        if client.serial != done.serial {
            return;
        }
        client.busy = false;
        client.last_seen = Instant::now();
        client.reset_done = done.reset_done;
        let reserved = done.session.as_ref().map_or(0, |s| s.num_envs);
        self.total_envs = self.total_envs.saturating_sub(client.envs_reserved) + reserved;
        client.envs_reserved = reserved;
        client.session = done.session;
        let delimiter = client.delimiter;
        self.reply(&done.peer, delimiter, done.reply);
        // Run what queued up behind the job, until the next job starts.
        loop {
            let Some(client) = self.clients.get_mut(&done.peer) else {
                return;
            };
            if client.busy {
                return;
            }
            let Some(next) = client.queue.pop_front() else {
                return;
            };
            self.handle(&done.peer, next);
        }
    }

    fn handle(&mut self, peer: &[u8], envelope: RequestEnvelope) {
        let rid = envelope.request_id;
        let Some(client) = self.clients.get_mut(peer) else {
            return;
        };
        let delimiter = client.delimiter;
        let out_of_order = |m: &str| ProtocolError::new(ErrorCode::OutOfOrder, m);
        let result: Result<Option<Vec<u8>>, ProtocolError> = match envelope.request {
            Request::Ping => Ok(Some(protocol::encode("ping", rid, &protocol::Empty {}))),
            Request::Hello(_) => {
                client.hello = true;
                let reply = HelloReply {
                    server: format!("ridegym {}", env!("CARGO_PKG_VERSION")),
                    max_message_bytes: self.limits.max_message_bytes as u64,
                    max_envs_per_client: self.limits.max_envs_per_client as u64,
                    idle_timeout_s: self.limits.idle_timeout.as_secs_f64(),
                    env_ids: self.backend.env_ids(),
                };
                Ok(Some(protocol::encode("hello", rid, &reply)))
            }
            _ if !client.hello => Err(out_of_order(
                "send hello first (it checks the protocol version)",
            )),
            Request::Make(make) => {
                let n = usize::try_from(make.num_envs).unwrap_or(usize::MAX);
                if n == 0 {
                    Err(ProtocolError::new(
                        ErrorCode::InvalidArgument,
                        "num_envs must be at least 1",
                    ))
                } else if n > self.limits.max_envs_per_client {
                    Err(ProtocolError::new(
                        ErrorCode::LimitExceeded,
                        format!(
                            "num_envs {} exceeds the limit of {} per client",
                            make.num_envs, self.limits.max_envs_per_client
                        ),
                    ))
                } else if self.total_envs - client.envs_reserved + n > self.limits.max_total_envs {
                    Err(ProtocolError::new(
                        ErrorCode::LimitExceeded,
                        format!(
                            "server has {} of at most {} envs in use; {n} more do not fit",
                            self.total_envs - client.envs_reserved,
                            self.limits.max_total_envs
                        ),
                    ))
                } else {
                    match expand_settings("settings", make.settings, n) {
                        Err(e) => Err(e),
                        Ok(settings) => {
                            // The old env (if any) goes; reserve the new one's count now so
                            // concurrent makes cannot overshoot the total.
                            self.total_envs = self.total_envs - client.envs_reserved + n;
                            client.envs_reserved = n;
                            let old = client.session.take();
                            drop(old);
                            self.start_job(
                                peer,
                                None,
                                JobKind::Make {
                                    env_id: make.env_id,
                                    num_envs: n,
                                    settings,
                                },
                                rid,
                            );
                            Ok(None)
                        }
                    }
                }
            }
            Request::Reset(reset) => match &client.session {
                None => Err(out_of_order("no environment: send make first")),
                Some(session) => {
                    let n = session.num_envs;
                    let options = match reset.options {
                        None => Ok(None),
                        Some(o) => expand_settings("options", o, n).map(Some),
                    };
                    match options {
                        Err(e) => Err(e),
                        Ok(options) => {
                            let session = client.session.take();
                            self.start_job(
                                peer,
                                session,
                                JobKind::Reset {
                                    seed: reset.seed,
                                    options,
                                },
                                rid,
                            );
                            Ok(None)
                        }
                    }
                }
            },
            Request::Step(step) => {
                if client.session.is_none() {
                    Err(out_of_order("no environment: send make and reset first"))
                } else if !client.reset_done {
                    Err(out_of_order("step before reset: send reset first"))
                } else {
                    let session = client.session.take();
                    self.start_job(
                        peer,
                        session,
                        JobKind::Step {
                            actions: step.actions,
                        },
                        rid,
                    );
                    Ok(None)
                }
            }
            Request::ResetEnded => {
                if client.session.is_none() {
                    Err(out_of_order("no environment: send make and reset first"))
                } else if !client.reset_done {
                    Err(out_of_order("reset_ended before reset: send reset first"))
                } else {
                    let session = client.session.take();
                    self.start_job(peer, session, JobKind::ResetEnded, rid);
                    Ok(None)
                }
            }
            Request::Spaces => match &client.session {
                None => Err(out_of_order("no environment: send make first")),
                Some(s) => Ok(Some(protocol::encode(
                    "spaces",
                    rid,
                    &spaces_reply(&s.spaces, s.num_envs),
                ))),
            },
            Request::Close => {
                client.session = None;
                client.reset_done = false;
                self.total_envs = self.total_envs.saturating_sub(client.envs_reserved);
                client.envs_reserved = 0;
                Ok(Some(protocol::encode("close", rid, &protocol::Empty {})))
            }
        };
        match result {
            Ok(Some(bytes)) => self.reply(peer, delimiter, bytes),
            Ok(None) => {}
            Err(e) => self.reply_error(peer, delimiter, rid, &e),
        }
    }

    fn start_job(&mut self, peer: &[u8], session: Option<Session>, kind: JobKind, rid: u64) {
        let Some(client) = self.clients.get_mut(peer) else {
            return;
        };
        client.busy = true;
        let serial = client.serial;
        let reset_done = client.reset_done;
        let backend = self.backend.clone();
        let done_tx = self.done_tx.clone();
        let peer = peer.to_vec();
        self.jobs_running += 1;
        rayon::spawn(move || {
            let outcome = catch_unwind(AssertUnwindSafe(|| {
                run_job(backend.as_ref(), session, kind, reset_done, rid)
            }));
            let (session, reset_done, reply) = outcome.unwrap_or_else(|_| {
                let e = ProtocolError::new(
                    ErrorCode::EnvError,
                    "the environment panicked; it was dropped, send make again",
                );
                (None, false, protocol::encode_error(rid, &e))
            });
            let _ = done_tx.send(JobDone {
                peer,
                serial,
                session,
                reset_done,
                reply,
            });
        });
    }

    async fn shutdown(&mut self, done_rx: &mut mpsc::UnboundedReceiver<JobDone>) {
        // Running jobs first, so each client's replies stay in request order.
        let deadline = tokio::time::Instant::now() + self.limits.shutdown_grace;
        while self.jobs_running > 0 {
            match tokio::time::timeout_at(deadline, done_rx.recv()).await {
                Ok(Some(done)) => {
                    self.jobs_running -= 1;
                    if let Some(c) = self.clients.get(&done.peer)
                        && c.serial == done.serial
                    {
                        let d = c.delimiter;
                        self.reply(&done.peer, d, done.reply);
                    }
                }
                _ => break,
            }
        }
        let refusal = ProtocolError::new(ErrorCode::ShuttingDown, "the server is shutting down");
        let queued: Vec<(PeerId, bool, Vec<u64>)> = self
            .clients
            .iter_mut()
            .map(|(p, c)| {
                (
                    p.clone(),
                    c.delimiter,
                    c.queue.drain(..).map(|r| r.request_id).collect(),
                )
            })
            .collect();
        for (peer, delimiter, rids) in queued {
            for rid in rids {
                self.reply_error(&peer, delimiter, rid, &refusal);
            }
        }
        self.flush().await;
        // Give the socket's writer tasks a moment to put the last replies on the wire.
        tokio::time::sleep(Duration::from_millis(50)).await;
        self.clients.clear();
    }
}

fn expand_settings(
    name: &str,
    settings: Vec<Settings>,
    n: usize,
) -> Result<Vec<Settings>, ProtocolError> {
    match settings.len() {
        0 => Ok(vec![Settings::default(); n]),
        1 => Ok(vec![settings.into_iter().next().unwrap_or_default(); n]),
        len if len == n => Ok(settings),
        len => Err(ProtocolError::new(
            ErrorCode::InvalidArgument,
            format!("{name} has {len} maps; give 0, 1 or num_envs = {n}"),
        )),
    }
}

fn box_space(low: &[f32], high: &[f32]) -> BoxSpace {
    let shape = vec![low.len() as u64];
    BoxSpace {
        dtype: DType::Float32,
        shape: shape.clone(),
        low: NdArray::from_f32(shape.clone(), low),
        high: NdArray::from_f32(shape, high),
    }
}

fn spaces_reply(spaces: &Spaces, num_envs: usize) -> SpacesReply {
    SpacesReply {
        num_envs: num_envs as u64,
        observation: box_space(&spaces.obs_low, &spaces.obs_high),
        action: box_space(&spaces.action_low, &spaces.action_high),
    }
}

fn backend_error(e: BackendError) -> ProtocolError {
    let code = match e.kind {
        BackendErrorKind::InvalidArgument => ErrorCode::InvalidArgument,
        BackendErrorKind::BadSettings => ErrorCode::BadSettings,
        BackendErrorKind::Env => ErrorCode::EnvError,
    };
    ProtocolError::new(code, e.message)
}

fn check_infos(infos: &Infos, n: usize) -> Result<(), ProtocolError> {
    for (name, array) in infos {
        let ok = array.check_len(name).is_ok() && array.shape.first() == Some(&(n as u64));
        if !ok {
            return Err(ProtocolError::new(
                ErrorCode::EnvError,
                format!("environment returned info {name:?} not shaped [num_envs, ...]"),
            ));
        }
    }
    Ok(())
}

// Runs on a rayon worker. Returns the session to keep, whether it is reset, and the reply.
/// The reply of a `reset` or `reset_ended` job: the session's observations and the infos,
/// or the backend's error.
fn obs_reply(
    s: Session,
    kind: &str,
    rid: u64,
    result: Result<Infos, BackendError>,
) -> (Option<Session>, bool, Vec<u8>) {
    match result
        .map_err(backend_error)
        .and_then(|infos| check_infos(&infos, s.num_envs).map(|()| infos))
    {
        Ok(infos) => {
            let reply = ResetReply {
                obs: NdArray::from_f32(vec![s.num_envs as u64, s.spaces.obs_dim() as u64], &s.obs),
                infos,
            };
            let bytes = protocol::encode(kind, rid, &reply);
            (Some(s), true, bytes)
        }
        Err(e) => (Some(s), false, protocol::encode_error(rid, &e)),
    }
}

fn run_job(
    backend: &dyn BackendFactory,
    session: Option<Session>,
    kind: JobKind,
    reset_done: bool,
    rid: u64,
) -> (Option<Session>, bool, Vec<u8>) {
    match kind {
        JobKind::Make {
            env_id,
            num_envs,
            settings,
        } => {
            drop(session);
            let made = backend
                .make(&env_id, num_envs, &settings)
                .map_err(backend_error)
                .and_then(|env| {
                    let spaces = env.spaces();
                    if env.num_envs() != num_envs
                        || spaces.obs_low.len() != spaces.obs_high.len()
                        || spaces.action_low.len() != spaces.action_high.len()
                        || spaces.action_dim() == 0
                    {
                        return Err(ProtocolError::new(
                            ErrorCode::EnvError,
                            "environment reported inconsistent spaces or num_envs",
                        ));
                    }
                    Ok(Session {
                        num_envs,
                        actions: Vec::with_capacity(num_envs * spaces.action_dim()),
                        obs: vec![0.0; num_envs * spaces.obs_dim()],
                        reward: vec![0.0; num_envs],
                        terminated: vec![false; num_envs],
                        truncated: vec![false; num_envs],
                        spaces,
                        env,
                    })
                });
            match made {
                Ok(s) => {
                    let reply = protocol::encode("make", rid, &spaces_reply(&s.spaces, num_envs));
                    (Some(s), false, reply)
                }
                Err(e) => (None, false, protocol::encode_error(rid, &e)),
            }
        }
        JobKind::Reset { seed, options } => {
            let Some(mut s) = session else {
                let e = ProtocolError::new(ErrorCode::OutOfOrder, "no environment");
                return (None, false, protocol::encode_error(rid, &e));
            };
            let result = s.env.reset(seed, options.as_deref(), &mut s.obs);
            obs_reply(s, "reset", rid, result)
        }
        JobKind::ResetEnded => {
            let Some(mut s) = session else {
                let e = ProtocolError::new(ErrorCode::OutOfOrder, "no environment");
                return (None, false, protocol::encode_error(rid, &e));
            };
            // `s.obs` holds the last step's (or reset's) observations: the rows of the envs
            // still running stay as they were.
            let result = s.env.reset_ended(&mut s.obs);
            obs_reply(s, "reset_ended", rid, result)
        }
        JobKind::Step { actions } => {
            let Some(mut s) = session else {
                let e = ProtocolError::new(ErrorCode::OutOfOrder, "no environment");
                return (None, false, protocol::encode_error(rid, &e));
            };
            let shape = [s.num_envs as u64, s.spaces.action_dim() as u64];
            if let Err(e) = actions.read_f32_into("actions", &shape, &mut s.actions) {
                return (Some(s), reset_done, protocol::encode_error(rid, &e));
            }
            let Session {
                env,
                actions,
                obs,
                reward,
                terminated,
                truncated,
                ..
            } = &mut s;
            let result = env
                .step(
                    actions,
                    StepBuffers {
                        obs,
                        reward,
                        terminated,
                        truncated,
                    },
                )
                .map_err(backend_error)
                .and_then(|infos| check_infos(&infos, s.num_envs).map(|()| infos));
            match result {
                Ok(infos) => {
                    let n = s.num_envs as u64;
                    let reply = StepReply {
                        obs: NdArray::from_f32(vec![n, s.spaces.obs_dim() as u64], &s.obs),
                        reward: NdArray::from_f32(vec![n], &s.reward),
                        terminated: NdArray::from_bool(vec![n], &s.terminated),
                        truncated: NdArray::from_bool(vec![n], &s.truncated),
                        infos,
                    };
                    (Some(s), true, protocol::encode("step", rid, &reply))
                }
                // The env's state is unknown after a failed step: ask for a reset.
                Err(e) => (Some(s), false, protocol::encode_error(rid, &e)),
            }
        }
    }
}
