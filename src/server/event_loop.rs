//! The event loop: one task owns the transport and every client's state, checks each
//! request against the client's session (the `needs` column of [`protocol::KINDS`]),
//! answers the cheap ones at once and hands environment work to [`super::jobs`] on the
//! rayon pool. Per client, replies leave in request order: while a job runs, every later
//! request or refusal waits in the client's queue.

use std::collections::{HashMap, VecDeque};
use std::future::Future;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::mpsc;

use super::Limits;
use super::auth::Token;
use super::backend::BackendFactory;
use super::jobs::{self, Job, Outcome, Session};
use super::protocol::{
    self, DecodeFailure, ErrorCode, HelloReply, Needs, ProtocolError, RawRequest, Request,
};
use super::transport::{self, Incoming, PeerId, Transport};

/// Refusals that may wait behind a client's running job and full queue; a client that
/// pipelines more than this (beyond `max_queued_per_client` requests) is forgotten, as an
/// idle one would be, rather than buffer without bound.
pub const MAX_WAITING_REFUSALS: usize = 1024;

/// Something waiting for its turn in a client's queue.
enum Pending {
    /// A request to check and run.
    Request { raw: RawRequest, delimiter: bool },
    /// A refusal decided on arrival, sent in its turn.
    Reply { bytes: Vec<u8>, delimiter: bool },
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
    queue: VecDeque<Pending>,
    queued_requests: usize,
    last_seen: Instant,
}

struct JobDone {
    peer: PeerId,
    serial: u64,
    delimiter: bool,
    outcome: Outcome,
}

struct Server<T: Transport> {
    transport: T,
    limits: Limits,
    backend: Arc<dyn BackendFactory>,
    token: Option<Token>,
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
/// `shutting_down`, waits up to `limits.shutdown_grace` for running jobs and returns. With a
/// `token`, a `hello` must carry it.
pub async fn run<T: Transport>(
    transport: T,
    limits: Limits,
    backend: Arc<dyn BackendFactory>,
    token: Option<Token>,
    shutdown: impl Future<Output = ()>,
) {
    let (done_tx, mut done_rx) = mpsc::unbounded_channel();
    let sweep = (limits.idle_timeout / 4).clamp(Duration::from_millis(10), Duration::from_secs(1));
    let mut server = Server {
        transport,
        limits,
        backend,
        token,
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

fn out_of_order(message: impl Into<String>) -> ProtocolError {
    ProtocolError::new(ErrorCode::OutOfOrder, message)
}

impl<T: Transport> Server<T> {
    fn reply(&mut self, peer: &[u8], delimiter: bool, bytes: Vec<u8>) {
        self.outbox.push((peer.to_vec(), delimiter, bytes));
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

    /// The envelope checks of PROTOCOL.md's validation order (size, frames, envelope, kind,
    /// version); the session checks and the body follow when the request's turn comes.
    fn decode(
        &self,
        mut frames: Vec<Vec<u8>>,
        delimiter: bool,
    ) -> Result<RawRequest, DecodeFailure> {
        let total: usize = frames.iter().map(Vec::len).sum();
        let max = self.limits.max_message_bytes;
        if total > max {
            return Err(DecodeFailure {
                request_id: 0,
                error: ProtocolError::new(
                    ErrorCode::TooLarge,
                    format!("message of {total} bytes exceeds the limit of {max} bytes"),
                ),
            });
        }
        if frames.len() == 1 || delimiter {
            let payload = frames.pop().unwrap_or_default();
            return protocol::decode_head(payload, max);
        }
        Err(DecodeFailure {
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
    }

    fn on_message(&mut self, peer: PeerId, frames: Vec<Vec<u8>>) {
        // DEALER sends [payload]; REQ sends [empty, payload]: answer in the same framing.
        let delimiter = frames.len() == 2 && frames[0].is_empty();
        let decoded = self.decode(frames, delimiter);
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
                self.reply(&peer, delimiter, protocol::encode_error(rid, &e));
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
                    queue: VecDeque::new(),
                    queued_requests: 0,
                    last_seen: Instant::now(),
                },
            );
        }
        let max_queued = self.limits.max_queued_per_client;
        let Some(client) = self.clients.get_mut(&peer) else {
            return;
        };
        client.last_seen = Instant::now();
        if !client.busy {
            // Not busy means nothing waits: the queue drains until a job starts.
            match decoded {
                Err(f) => self.reply(
                    &peer,
                    delimiter,
                    protocol::encode_error(f.request_id, &f.error),
                ),
                Ok(raw) => self.handle(&peer, raw, delimiter),
            }
            return;
        }
        if client.queue.len() - client.queued_requests >= MAX_WAITING_REFUSALS {
            self.remove_client(&peer);
            return;
        }
        let pending = match decoded {
            Ok(raw) if client.queued_requests < max_queued => {
                client.queued_requests += 1;
                Pending::Request { raw, delimiter }
            }
            Ok(raw) => {
                let e = ProtocolError::new(
                    ErrorCode::LimitExceeded,
                    format!(
                        "more than {max_queued} requests queued behind a running one; wait \
                         for replies"
                    ),
                );
                Pending::Reply {
                    bytes: protocol::encode_error(raw.request_id, &e),
                    delimiter,
                }
            }
            Err(f) => Pending::Reply {
                bytes: protocol::encode_error(f.request_id, &f.error),
                delimiter,
            },
        };
        client.queue.push_back(pending);
    }

    fn on_done(&mut self, done: JobDone) {
        self.jobs_running = self.jobs_running.saturating_sub(1);
        let Some(client) = self.clients.get_mut(&done.peer) else {
            return; // The client left: its results (and envs) are dropped here.
        };
        if client.serial != done.serial {
            return;
        }
        let Outcome {
            session,
            reset_done,
            reply,
        } = done.outcome;
        client.busy = false;
        client.last_seen = Instant::now();
        client.reset_done = reset_done;
        let reserved = session.as_ref().map_or(0, |s| s.num_envs);
        self.total_envs = self.total_envs.saturating_sub(client.envs_reserved) + reserved;
        client.envs_reserved = reserved;
        client.session = session;
        self.reply(&done.peer, done.delimiter, reply);
        // Answer what waited behind the job, in order, until the next job starts.
        loop {
            let Some(client) = self.clients.get_mut(&done.peer) else {
                return;
            };
            if client.busy {
                return;
            }
            match client.queue.pop_front() {
                None => return,
                Some(Pending::Reply { bytes, delimiter }) => {
                    self.reply(&done.peer, delimiter, bytes)
                }
                Some(Pending::Request { raw, delimiter }) => {
                    client.queued_requests -= 1;
                    self.handle(&done.peer, raw, delimiter);
                }
            }
        }
    }

    /// The session checks of `needs` (after the envelope checks, before the body).
    fn check_session(
        &self,
        client: &Client,
        kind: &str,
        needs: Needs,
    ) -> Result<(), ProtocolError> {
        if needs == Needs::Nothing {
            return Ok(());
        }
        if !client.hello {
            let what = if self.token.is_some() {
                "the protocol version and the token"
            } else {
                "the protocol version"
            };
            return Err(out_of_order(format!("send hello first (it checks {what})")));
        }
        match needs {
            Needs::Env if client.session.is_none() => {
                Err(out_of_order("no environment: send make first"))
            }
            Needs::Reset if client.session.is_none() => {
                Err(out_of_order("no environment: send make and reset first"))
            }
            Needs::Reset if !client.reset_done => Err(out_of_order(format!(
                "{kind} before reset: send reset first"
            ))),
            _ => Ok(()),
        }
    }

    fn handle(&mut self, peer: &[u8], raw: RawRequest, delimiter: bool) {
        let rid = raw.request_id;
        let Some(client) = self.clients.get(peer) else {
            return;
        };
        let result = self
            .check_session(client, raw.kind.name, raw.kind.needs)
            .and_then(|()| raw.decode())
            .and_then(|request| self.dispatch(peer, request, rid, delimiter));
        match result {
            Ok(Some(bytes)) => self.reply(peer, delimiter, bytes),
            Ok(None) => {}
            Err(e) => self.reply(peer, delimiter, protocol::encode_error(rid, &e)),
        }
    }

    /// Runs a request that passed its checks: `Some(reply)` when answered at once, `None`
    /// when a job started (its reply comes from [`Self::on_done`]).
    fn dispatch(
        &mut self,
        peer: &[u8],
        request: Request,
        rid: u64,
        delimiter: bool,
    ) -> Result<Option<Vec<u8>>, ProtocolError> {
        let Some(client) = self.clients.get_mut(peer) else {
            return Ok(None);
        };
        let job = match request {
            Request::Ping => return Ok(Some(protocol::encode("ping", rid, &protocol::Empty {}))),
            Request::Hello(hello) => {
                if let Some(token) = &self.token
                    && !token.matches(&hello.token)
                {
                    let why = if hello.token.is_empty() {
                        "this server requires a token: send it as `token` in hello"
                    } else {
                        "wrong token"
                    };
                    return Err(ProtocolError::new(ErrorCode::Unauthorized, why));
                }
                client.hello = true;
                let reply = HelloReply {
                    server: format!("ridegym {}", env!("CARGO_PKG_VERSION")),
                    max_message_bytes: self.limits.max_message_bytes as u64,
                    max_envs_per_client: self.limits.max_envs_per_client as u64,
                    idle_timeout_s: self.limits.idle_timeout.as_secs_f64(),
                    env_ids: self.backend.env_ids(),
                };
                return Ok(Some(protocol::encode("hello", rid, &reply)));
            }
            Request::Spaces => {
                let s = client
                    .session
                    .as_ref()
                    .ok_or_else(|| out_of_order("no environment: send make first"))?;
                let reply = jobs::spaces_reply(&s.spaces, s.num_envs);
                return Ok(Some(protocol::encode("spaces", rid, &reply)));
            }
            Request::Close => {
                client.session = None;
                client.reset_done = false;
                self.total_envs = self.total_envs.saturating_sub(client.envs_reserved);
                client.envs_reserved = 0;
                return Ok(Some(protocol::encode("close", rid, &protocol::Empty {})));
            }
            Request::Make(make) => {
                let n = usize::try_from(make.num_envs).unwrap_or(usize::MAX);
                let others = self.total_envs - client.envs_reserved;
                if n == 0 {
                    return Err(ProtocolError::new(
                        ErrorCode::InvalidArgument,
                        "num_envs must be at least 1",
                    ));
                }
                if n > self.limits.max_envs_per_client {
                    return Err(ProtocolError::new(
                        ErrorCode::LimitExceeded,
                        format!(
                            "num_envs {} exceeds the limit of {} per client",
                            make.num_envs, self.limits.max_envs_per_client
                        ),
                    ));
                }
                if others + n > self.limits.max_total_envs {
                    return Err(ProtocolError::new(
                        ErrorCode::LimitExceeded,
                        format!(
                            "server has {others} of at most {} envs in use; {n} more do not fit",
                            self.limits.max_total_envs
                        ),
                    ));
                }
                let settings = jobs::expand_settings("settings", make.settings, n)?;
                // The old env (if any) goes; reserve the new one's count now so concurrent
                // makes cannot overshoot the total.
                self.total_envs = others + n;
                client.envs_reserved = n;
                client.session = None;
                Job::Make {
                    env_id: make.env_id,
                    num_envs: n,
                    settings,
                }
            }
            Request::Reset(reset) => {
                let n = client.session.as_ref().map_or(0, |s| s.num_envs);
                let options = match reset.options {
                    None => None,
                    Some(o) => Some(jobs::expand_settings("options", o, n)?),
                };
                Job::Reset {
                    seed: reset.seed,
                    options,
                }
            }
            Request::Step(step) => Job::Step {
                actions: step.actions,
            },
            Request::ResetEnded => Job::ResetEnded,
            Request::SetSettings(set) => {
                let n = client.session.as_ref().map_or(0, |s| s.num_envs);
                let index = usize::try_from(set.env_index)
                    .ok()
                    .filter(|i| *i < n)
                    .ok_or_else(|| {
                        ProtocolError::new(
                            ErrorCode::InvalidArgument,
                            format!(
                                "env_index {} is out of range 0..={} (num_envs = {n})",
                                set.env_index,
                                n.saturating_sub(1)
                            ),
                        )
                    })?;
                Job::SetSettings {
                    env_index: index,
                    settings: set.settings,
                }
            }
        };
        self.start_job(peer, job, rid, delimiter);
        Ok(None)
    }

    fn start_job(&mut self, peer: &[u8], job: Job, rid: u64, delimiter: bool) {
        let Some(client) = self.clients.get_mut(peer) else {
            return;
        };
        client.busy = true;
        let session = client.session.take();
        let serial = client.serial;
        let reset_done = client.reset_done;
        let backend = self.backend.clone();
        let done_tx = self.done_tx.clone();
        let peer = peer.to_vec();
        self.jobs_running += 1;
        rayon::spawn(move || {
            let outcome = catch_unwind(AssertUnwindSafe(|| {
                jobs::run(backend.as_ref(), session, job, reset_done, rid)
            }))
            .unwrap_or_else(|_| {
                let e = ProtocolError::new(
                    ErrorCode::EnvError,
                    "the environment panicked; it was dropped, send make again",
                );
                Outcome {
                    session: None,
                    reset_done: false,
                    reply: protocol::encode_error(rid, &e),
                }
            });
            let _ = done_tx.send(JobDone {
                peer,
                serial,
                delimiter,
                outcome,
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
                    if self
                        .clients
                        .get(&done.peer)
                        .is_some_and(|c| c.serial == done.serial)
                    {
                        self.reply(&done.peer, done.delimiter, done.outcome.reply);
                    }
                }
                _ => break,
            }
        }
        let refusal = ProtocolError::new(ErrorCode::ShuttingDown, "the server is shutting down");
        let mut waiting = Vec::new();
        for (peer, client) in &mut self.clients {
            for pending in client.queue.drain(..) {
                let (delimiter, bytes) = match pending {
                    Pending::Reply { bytes, delimiter } => (delimiter, bytes),
                    Pending::Request { raw, delimiter } => {
                        (delimiter, protocol::encode_error(raw.request_id, &refusal))
                    }
                };
                waiting.push((peer.clone(), delimiter, bytes));
            }
        }
        self.outbox.extend(waiting);
        self.flush().await;
        // Give the socket's writer tasks a moment to put the last replies on the wire.
        tokio::time::sleep(Duration::from_millis(50)).await;
        self.clients.clear();
    }
}
