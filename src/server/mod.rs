//! `ridegym serve`: vector environments over ZeroMQ (ROUTER) and msgpack.
//!
//! One I/O task ([`event_loop`]) owns the transport and every client's state; the
//! environment work of each client ([`jobs`]: make, reset, step, ...) runs on the rayon pool
//! and comes back over a channel, so a slow or large client never blocks the others. Each
//! client (peer identity) has at most one vector env and one job in flight; its further
//! requests wait in a short queue, so replies to one client come in request order. The
//! messages are in [`protocol`]. See PROTOCOL.md.

pub mod auth;
pub mod backend;
pub mod bench;
pub mod client;
pub mod event_loop;
mod jobs;
pub mod protocol;
pub mod ridegym_backend;
#[cfg(feature = "testing")]
pub mod toy;
pub mod transport;

use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::oneshot;

pub use auth::{Token, TokenError};
pub use backend::{
    BackendError, BackendErrorKind, BackendFactory, EnvBackend, Spaces, StepBuffers,
};
pub use event_loop::run;
use transport::ZmqTransport;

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

/// The default endpoint: loopback only.
pub const DEFAULT_BIND: &str = "tcp://127.0.0.1:5555";

/// Options of [`serve`] (the `ridegym serve` flags).
#[derive(Clone)]
pub struct ServeOptions {
    /// ZeroMQ endpoint, e.g. `tcp://127.0.0.1:5555` (port 0: any free port).
    pub bind: String,
    /// Allow a non-loopback `tcp://` address (`--allow-remote`); refused otherwise, and
    /// refused without a `token`.
    pub allow_remote: bool,
    /// The token every `hello` must carry (`--token-file`, `RIDEGYM_TOKEN`); None: no
    /// authentication (loopback and `ipc://` only).
    pub token: Option<Token>,
    /// Limits.
    pub limits: Limits,
    /// Makes the environments.
    pub backend: Arc<dyn BackendFactory>,
}

impl ServeOptions {
    /// Defaults (`tcp://127.0.0.1:5555`, loopback only, default limits) for `backend`.
    pub fn new(backend: Arc<dyn BackendFactory>) -> Self {
        Self {
            bind: DEFAULT_BIND.into(),
            allow_remote: false,
            token: None,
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
        "refusing to bind {0}: not a loopback address; pass --allow-remote (with a token) to \
         serve other machines"
    )]
    RemoteBindRefused(String),
    /// `allow_remote` without a token: anyone who can reach the port could use the server.
    #[error(
        "--allow-remote needs a token (--token-file PATH or the RIDEGYM_TOKEN variable): \
         without one anyone who reaches the port can use the server"
    )]
    RemoteWithoutToken,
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

/// Checks the options before binding: the endpoint ([`check_bind`]) and that a remote
/// bind has a token.
pub fn check_options(opts: &ServeOptions) -> Result<(), ServerError> {
    check_bind(&opts.bind, opts.allow_remote)?;
    if opts.allow_remote && opts.token.is_none() {
        return Err(ServerError::RemoteWithoutToken);
    }
    Ok(())
}

/// Runs the server until SIGINT or SIGTERM: binds `opts.bind` and serves. Blocks.
pub fn serve(opts: ServeOptions) -> Result<(), ServerError> {
    check_options(&opts)?;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| ServerError::Runtime(e.to_string()))?;
    runtime.block_on(async move {
        let transport =
            ZmqTransport::bind_guarded(&opts.bind, opts.limits.max_message_bytes).await?;
        eprintln!("ridegym serve: listening on {}", transport.endpoint());
        let shutdown = shutdown_signal()?;
        run(transport, opts.limits, opts.backend, opts.token, shutdown).await;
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
    check_options(&opts)?;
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
                run(transport, opts.limits, opts.backend, opts.token, async {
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
