//! The one table of request kinds: each kind's wire name, what the client's session must
//! have before it runs, whether another major version may send it, and its body decoder.
//! The decoder, the server's session checks, the error messages and PROTOCOL.md's list all
//! follow this table.

use serde::de::{DeserializeOwned, IgnoredAny};

use super::strict::StrictMap;
use super::{Empty, Envelope, Request, decode_exact};

/// What a request needs of its client's session. Checked before the body is decoded, so a
/// request out of order is `out_of_order` whatever its body.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Needs {
    /// Nothing: allowed at any time.
    Nothing,
    /// A successful `hello`.
    Hello,
    /// An environment (a successful `make`, not closed since).
    Env,
    /// A successful `reset` of the environment (and no failed `step` since).
    Reset,
}

/// One request kind.
#[derive(Debug)]
pub struct KindSpec {
    /// The wire name (`kind` of the envelope).
    pub name: &'static str,
    /// The protocol version that added it.
    pub since: [u16; 2],
    /// Accepted from a peer with another major version (only `ping`).
    pub any_version: bool,
    /// What the session must have.
    pub needs: Needs,
    /// Decodes the whole message into the typed request (the body by this kind's rules).
    pub decode: fn(&[u8]) -> Result<Request, String>,
}

/// The body of `bytes` as `B`, which must be a map with str keys.
fn body<B: DeserializeOwned>(bytes: &[u8]) -> Result<B, String> {
    decode_exact::<StrictMap<Envelope<StrictMap<B>>>>(bytes).map(|e| e.0.body.0)
}

/// The request kinds, in PROTOCOL.md's order.
pub const KINDS: &[KindSpec] = &[
    KindSpec {
        name: "hello",
        since: [1, 0],
        any_version: false,
        needs: Needs::Nothing,
        decode: |b| body(b).map(Request::Hello),
    },
    KindSpec {
        name: "make",
        since: [1, 0],
        any_version: false,
        needs: Needs::Hello,
        decode: |b| body(b).map(Request::Make),
    },
    KindSpec {
        name: "reset",
        since: [1, 0],
        any_version: false,
        needs: Needs::Env,
        decode: |b| body(b).map(Request::Reset),
    },
    KindSpec {
        name: "reset_ended",
        since: [1, 1],
        any_version: false,
        needs: Needs::Reset,
        decode: |b| body::<Empty>(b).map(|_| Request::ResetEnded),
    },
    KindSpec {
        name: "step",
        since: [1, 0],
        any_version: false,
        needs: Needs::Reset,
        decode: |b| body(b).map(Request::Step),
    },
    KindSpec {
        name: "spaces",
        since: [1, 0],
        any_version: false,
        needs: Needs::Env,
        decode: |b| body::<Empty>(b).map(|_| Request::Spaces),
    },
    KindSpec {
        name: "set_settings",
        since: [1, 2],
        any_version: false,
        needs: Needs::Env,
        decode: |b| body(b).map(Request::SetSettings),
    },
    KindSpec {
        name: "close",
        since: [1, 0],
        any_version: false,
        needs: Needs::Env,
        decode: |b| body::<Empty>(b).map(|_| Request::Close),
    },
    KindSpec {
        name: "ping",
        since: [1, 0],
        any_version: true,
        needs: Needs::Nothing,
        // Any body, nil included.
        decode: |b| decode_exact::<StrictMap<Envelope<IgnoredAny>>>(b).map(|_| Request::Ping),
    },
];

/// The kind named `name`, if it is a request kind.
pub fn kind_spec(name: &str) -> Option<&'static KindSpec> {
    KINDS.iter().find(|k| k.name == name)
}

/// The request kinds' names, comma-separated (for error messages).
pub fn kind_names() -> String {
    KINDS.iter().map(|k| k.name).collect::<Vec<_>>().join(", ")
}
