//! `ridegym serve`: the environment server (see PROTOCOL.md). Flag defaults come from
//! [`Limits::default`] and [`DEFAULT_BIND`], so they are written once.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use clap::Args;
use ridegym::server::auth::TOKEN_ENV_VAR;
use ridegym::server::ridegym_backend::RideGymFactory;
use ridegym::server::{DEFAULT_BIND, Limits, ServeOptions, Token};

/// Flags of `ridegym serve`.
#[derive(Args)]
pub struct ServeArgs {
    /// ZeroMQ endpoint to bind (loopback by default; port 0 picks a free port).
    #[arg(long, default_value = DEFAULT_BIND)]
    bind: String,
    /// Allow binding a non-loopback address; needs a token (--token-file or RIDEGYM_TOKEN).
    /// The token authenticates clients but nothing is encrypted: use an SSH tunnel or
    /// WireGuard across untrusted networks.
    #[arg(long)]
    allow_remote: bool,
    /// File holding the token every client must send in its hello (at least 16 bytes,
    /// surrounding whitespace ignored); default: the RIDEGYM_TOKEN variable, if set.
    #[arg(long)]
    token_file: Option<PathBuf>,
    /// Largest accepted message, bytes.
    #[arg(long, default_value_t = Limits::default().max_message_bytes)]
    max_message_bytes: usize,
    /// Most environments one client may hold.
    #[arg(long, default_value_t = Limits::default().max_envs_per_client)]
    max_envs_per_client: usize,
    /// Most environments over all clients.
    #[arg(long, default_value_t = Limits::default().max_total_envs)]
    max_total_envs: usize,
    /// Most clients at once.
    #[arg(long, default_value_t = Limits::default().max_clients)]
    max_clients: usize,
    /// A client silent this long loses its environments, s.
    #[arg(long, default_value_t = Limits::default().idle_timeout.as_secs_f64())]
    idle_timeout_s: f64,
}

fn token(a: &ServeArgs) -> Result<Option<Token>, String> {
    match &a.token_file {
        Some(path) => Token::from_file(path)
            .map(Some)
            .map_err(|e| format!("--token-file: {e}")),
        None => Token::from_env().transpose().map_err(|e| e.to_string()),
    }
}

/// Runs `ridegym serve` until SIGINT/SIGTERM.
pub fn run(a: &ServeArgs) -> Result<(), String> {
    if !(a.idle_timeout_s.is_finite() && a.idle_timeout_s > 0.0) {
        return Err(format!(
            "--idle-timeout-s: {} (allowed: finite, > 0)",
            a.idle_timeout_s
        ));
    }
    let mut opts = ServeOptions::new(Arc::new(RideGymFactory));
    opts.bind = a.bind.clone();
    opts.allow_remote = a.allow_remote;
    opts.token = token(a)?;
    if opts.token.is_some() {
        eprintln!("ridegym serve: clients must send the token (--token-file or {TOKEN_ENV_VAR})");
    }
    opts.limits = Limits {
        max_message_bytes: a.max_message_bytes,
        max_envs_per_client: a.max_envs_per_client,
        max_total_envs: a.max_total_envs,
        max_clients: a.max_clients,
        idle_timeout: Duration::from_secs_f64(a.idle_timeout_s),
        ..Limits::default()
    };
    ridegym::server::serve(opts).map_err(|e| e.to_string())
}
