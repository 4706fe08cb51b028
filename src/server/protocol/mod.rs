//! The wire protocol of `ridegym serve`: msgpack (rmp-serde, named fields) envelopes.
//!
//! Every message, request or reply, is one msgpack map
//! `{protocol_version: [major, minor], kind: str, request_id: uint, body: map}`.
//! PROTOCOL.md documents every kind with an example; the golden fixtures in
//! `tests/fixtures/protocol/` pin the bytes.
//!
//! Decoding is strict (maps with str keys where PROTOCOL.md says map, bin where it says
//! bin, dtypes by name) and never panics: every failure is a [`ProtocolError`] with an [`ErrorCode`] and a
//! message naming the problem, which the server sends back as an `error` reply.

mod array;
mod kinds;
mod messages;
pub mod strict;

use std::fmt;
use std::io::Cursor;

use serde::de::{DeserializeOwned, IgnoredAny};
use serde::{Deserialize, Serialize};

pub use array::{DType, NdArray};
pub use kinds::{KINDS, KindSpec, Needs, kind_spec};
pub use messages::*;
use strict::StrictMap;

/// Protocol version spoken by this server: `[major, minor]`. A peer with another major
/// version is refused (except in `ping`); minor versions only add optional fields, error
/// codes and request kinds (unknown fields are ignored). 1.1 added `reset_ended`; 1.2 the
/// hello `token`, the `unauthorized` error and `set_settings`; 1.3 the per-step infos of
/// `step` replies.
pub const PROTOCOL_VERSION: [u16; 2] = [1, 3];

/// Nesting limit of decoded msgpack values (settings maps are shallow; this bounds stack use).
const MAX_DEPTH: usize = 64;

/// Why a message was refused, sent as `error.code` (snake_case string on the wire).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// Not decodable msgpack, missing or mistyped field, trailing bytes, extra frames.
    Malformed,
    /// A `hello` without the server's token, or with another one (protocol 1.2).
    Unauthorized,
    /// Message larger than the server's `max_message_bytes`.
    TooLarge,
    /// The envelope's major protocol version differs from the server's.
    VersionMismatch,
    /// `kind` is not one of the request kinds.
    UnknownKind,
    /// A request that the client's state does not allow yet (e.g. `step` before `reset`).
    OutOfOrder,
    /// A well-formed request with a wrong value: dtype, shape, num_envs, non-finite action.
    InvalidArgument,
    /// Episode settings the environment refused.
    BadSettings,
    /// A server limit (envs per client, clients, total envs, queued requests) was reached.
    LimitExceeded,
    /// The environment failed while resetting or stepping.
    EnvError,
    /// The server is shutting down and will not run the request.
    ShuttingDown,
}

impl ErrorCode {
    /// The wire spelling of the code.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Malformed => "malformed",
            Self::Unauthorized => "unauthorized",
            Self::TooLarge => "too_large",
            Self::VersionMismatch => "version_mismatch",
            Self::UnknownKind => "unknown_kind",
            Self::OutOfOrder => "out_of_order",
            Self::InvalidArgument => "invalid_argument",
            Self::BadSettings => "bad_settings",
            Self::LimitExceeded => "limit_exceeded",
            Self::EnvError => "env_error",
            Self::ShuttingDown => "shutting_down",
        }
    }
}

/// A refused message: the code and a human-readable message naming the problem.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProtocolError {
    /// Category of the failure.
    pub code: ErrorCode,
    /// What exactly was wrong (field, value, limit).
    pub message: String,
}

impl ProtocolError {
    /// A new error of `code` with `message`.
    pub fn new(code: ErrorCode, message: impl Into<String>) -> Self {
        Self {
            code,
            message: message.into(),
        }
    }
}

impl fmt::Display for ProtocolError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.code.as_str(), self.message)
    }
}

impl std::error::Error for ProtocolError {}

/// A decoded request.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    /// Handshake.
    Hello(HelloRequest),
    /// Create the client's vector env.
    Make(MakeRequest),
    /// Reset every sub-environment.
    Reset(ResetRequest),
    /// Reset now only the sub-environments whose episode ended in the last step (protocol
    /// 1.1; stable-baselines3's immediate reset), so the next step does not autoreset them.
    ResetEnded,
    /// Step every sub-environment.
    Step(StepRequest),
    /// Ask for the spaces.
    Spaces,
    /// Change one sub-environment's settings from its next episode (protocol 1.2).
    SetSettings(SetSettingsRequest),
    /// Free the client's vector env.
    Close,
    /// Liveness check.
    Ping,
}

impl Request {
    /// The wire kind of the request.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Hello(_) => "hello",
            Self::Make(_) => "make",
            Self::Reset(_) => "reset",
            Self::ResetEnded => "reset_ended",
            Self::Step(_) => "step",
            Self::Spaces => "spaces",
            Self::SetSettings(_) => "set_settings",
            Self::Close => "close",
            Self::Ping => "ping",
        }
    }
}

/// A request with its envelope fields.
#[derive(Debug, Clone, PartialEq)]
pub struct RequestEnvelope {
    /// Sender's protocol version.
    pub protocol_version: [u16; 2],
    /// Echoed in the reply.
    pub request_id: u64,
    /// The request.
    pub request: Request,
}

/// A refused request: the error and the request id to echo (0 if none could be read).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DecodeFailure {
    /// Request id found in the message, else 0.
    pub request_id: u64,
    /// What was wrong.
    pub error: ProtocolError,
}

/// A request whose envelope is valid, its body not decoded yet: the server checks the
/// session against [`KindSpec::needs`] first, then decodes the body with
/// [`RawRequest::decode`].
#[derive(Debug, Clone)]
pub struct RawRequest {
    /// The request's kind.
    pub kind: &'static KindSpec,
    /// Sender's protocol version.
    pub protocol_version: [u16; 2],
    /// Echoed in the reply.
    pub request_id: u64,
    /// The whole message.
    pub bytes: Vec<u8>,
}

impl RawRequest {
    /// Decodes the body by the kind's rules (`malformed` naming the problem).
    pub fn decode(&self) -> Result<Request, ProtocolError> {
        (self.kind.decode)(&self.bytes).map_err(|e| {
            ProtocolError::new(
                ErrorCode::Malformed,
                format!("bad body of `{}`: {e}", self.kind.name),
            )
        })
    }
}

#[derive(Deserialize)]
struct Head {
    protocol_version: [u16; 2],
    #[serde(deserialize_with = "strict::string")]
    kind: String,
    request_id: u64,
    // Present (any value, nil included); its shape is the kind's business.
    #[allow(dead_code)]
    body: IgnoredAny,
}

#[derive(Deserialize)]
struct RequestIdOnly {
    request_id: u64,
}

/// Decodes one complete msgpack value of type `T` from `bytes`, refusing trailing bytes.
pub fn decode_exact<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, String> {
    let mut de = rmp_serde::Deserializer::new(Cursor::new(bytes));
    de.set_max_depth(MAX_DEPTH);
    let value = T::deserialize(&mut de).map_err(|e| e.to_string())?;
    let used = de.position();
    if used != bytes.len() as u64 {
        return Err(format!(
            "{} trailing bytes after the message",
            (bytes.len() as u64).saturating_sub(used)
        ));
    }
    Ok(value)
}

fn refusal(request_id: u64, code: ErrorCode, message: String) -> DecodeFailure {
    DecodeFailure {
        request_id,
        error: ProtocolError::new(code, message),
    }
}

/// Decodes a request's envelope (at most `max_bytes` bytes), checking in this order: size
/// (`too_large`), envelope (`malformed`), kind (`unknown_kind`), major version
/// (`version_mismatch`, except for kinds allowed with any version). The body is decoded
/// later, after the session checks.
pub fn decode_head(bytes: Vec<u8>, max_bytes: usize) -> Result<RawRequest, DecodeFailure> {
    if bytes.len() > max_bytes {
        return Err(refusal(
            0,
            ErrorCode::TooLarge,
            format!(
                "message of {} bytes exceeds the limit of {max_bytes} bytes",
                bytes.len()
            ),
        ));
    }
    // Read leniently (trailing bytes allowed) so that refusals can echo the id.
    let request_id = rmp_serde::from_slice::<StrictMap<RequestIdOnly>>(&bytes)
        .map(|r| r.0.request_id)
        .unwrap_or(0);
    let head = decode_exact::<StrictMap<Head>>(&bytes)
        .map_err(|e| {
            refusal(
                request_id,
                ErrorCode::Malformed,
                format!(
                    "not an envelope {{protocol_version: [uint16, uint16], kind: str, \
                     request_id: uint64, body}}: {e}"
                ),
            )
        })?
        .0;
    let Some(kind) = kind_spec(&head.kind) else {
        let shown: String = head.kind.chars().take(64).collect();
        return Err(refusal(
            request_id,
            ErrorCode::UnknownKind,
            format!(
                "unknown request kind {shown:?}; expected one of {}",
                kinds::kind_names()
            ),
        ));
    };
    if head.protocol_version[0] != PROTOCOL_VERSION[0] && !kind.any_version {
        return Err(refusal(
            request_id,
            ErrorCode::VersionMismatch,
            format!(
                "client speaks protocol {}.{}, server speaks {}.{}: major versions differ",
                head.protocol_version[0],
                head.protocol_version[1],
                PROTOCOL_VERSION[0],
                PROTOCOL_VERSION[1]
            ),
        ));
    }
    Ok(RawRequest {
        kind,
        protocol_version: head.protocol_version,
        request_id,
        bytes,
    })
}

/// Decodes a whole request (envelope and body) of at most `max_bytes` bytes, without the
/// session checks of the server.
pub fn decode_request(bytes: &[u8], max_bytes: usize) -> Result<RequestEnvelope, DecodeFailure> {
    let raw = decode_head(bytes.to_vec(), max_bytes)?;
    let request = raw.decode().map_err(|error| DecodeFailure {
        request_id: raw.request_id,
        error,
    })?;
    Ok(RequestEnvelope {
        protocol_version: raw.protocol_version,
        request_id: raw.request_id,
        request,
    })
}

/// Encodes a request (used by clients and to write fixtures).
pub fn encode_request(request_id: u64, request: &Request) -> Vec<u8> {
    let kind = request.kind();
    match request {
        Request::Hello(b) => encode(kind, request_id, b),
        Request::Make(b) => encode(kind, request_id, b),
        Request::Reset(b) => encode(kind, request_id, b),
        Request::Step(b) => encode(kind, request_id, b),
        Request::SetSettings(b) => encode(kind, request_id, b),
        Request::ResetEnded | Request::Spaces | Request::Close | Request::Ping => {
            encode(kind, request_id, &Empty {})
        }
    }
}

/// Encodes an envelope of `kind` with `body`, named fields, this server's protocol version.
pub fn encode<B: Serialize>(kind: &str, request_id: u64, body: &B) -> Vec<u8> {
    let envelope = Envelope {
        protocol_version: PROTOCOL_VERSION,
        kind: kind.to_owned(),
        request_id,
        body,
    };
    // Serializing these plain structs into a Vec cannot fail (no I/O, string map keys);
    // an empty message would still be answered by the client as malformed, never a panic.
    rmp_serde::to_vec_named(&envelope).unwrap_or_default()
}

/// Encodes an `error` reply.
pub fn encode_error(request_id: u64, error: &ProtocolError) -> Vec<u8> {
    encode(
        "error",
        request_id,
        &ErrorReply {
            code: error.code,
            message: error.message.clone(),
        },
    )
}

/// A decoded reply (client side).
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    /// Reply to hello.
    Hello(HelloReply),
    /// Reply to make.
    Make(SpacesReply),
    /// Reply to reset.
    Reset(ResetReply),
    /// Reply to reset_ended.
    ResetEnded(ResetReply),
    /// Reply to step.
    Step(StepReply),
    /// Reply to spaces.
    Spaces(SpacesReply),
    /// Reply to set_settings.
    SetSettings,
    /// Reply to close.
    Close,
    /// Reply to ping.
    Ping,
    /// Refusal.
    Error(ErrorReply),
}

/// Decodes a reply into `(request_id, reply)` (client side, used by tests and fixtures).
pub fn decode_reply(bytes: &[u8]) -> Result<(u64, Reply), String> {
    let head: Head = decode_exact(bytes)?;
    fn body<B: DeserializeOwned>(bytes: &[u8]) -> Result<B, String> {
        decode_exact::<Envelope<B>>(bytes).map(|e| e.body)
    }
    let reply = match head.kind.as_str() {
        "hello" => Reply::Hello(body(bytes)?),
        "make" => Reply::Make(body(bytes)?),
        "reset" => Reply::Reset(body(bytes)?),
        "reset_ended" => Reply::ResetEnded(body(bytes)?),
        "step" => Reply::Step(body(bytes)?),
        "spaces" => Reply::Spaces(body(bytes)?),
        "set_settings" => {
            body::<Empty>(bytes)?;
            Reply::SetSettings
        }
        "close" => {
            body::<Empty>(bytes)?;
            Reply::Close
        }
        "ping" => {
            body::<Empty>(bytes)?;
            Reply::Ping
        }
        "error" => Reply::Error(body(bytes)?),
        other => return Err(format!("unknown reply kind {other:?}")),
    };
    Ok((head.request_id, reply))
}

/// Encodes a reply.
pub fn encode_reply(request_id: u64, reply: &Reply) -> Vec<u8> {
    match reply {
        Reply::Hello(b) => encode("hello", request_id, b),
        Reply::Make(b) => encode("make", request_id, b),
        Reply::Reset(b) => encode("reset", request_id, b),
        Reply::ResetEnded(b) => encode("reset_ended", request_id, b),
        Reply::Step(b) => encode("step", request_id, b),
        Reply::Spaces(b) => encode("spaces", request_id, b),
        Reply::SetSettings => encode("set_settings", request_id, &Empty {}),
        Reply::Close => encode("close", request_id, &Empty {}),
        Reply::Ping => encode("ping", request_id, &Empty {}),
        Reply::Error(b) => encode("error", request_id, b),
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;

    #[test]
    fn ping_roundtrips_and_has_documented_bytes() {
        let bytes = encode_request(7, &Request::Ping);
        let decoded = decode_request(&bytes, 1 << 20).expect("ping decodes");
        assert_eq!(decoded.request, Request::Ping);
        assert_eq!(decoded.request_id, 7);
        // 0x84 = map of 4; first key "protocol_version" (fixstr of 16 = 0xb0).
        assert_eq!(&bytes[..2], &[0x84, 0xb0]);
    }

    #[test]
    fn nan_setting_is_refused_not_nulled() {
        let mut m = BTreeMap::new();
        m.insert("k_f", f64::NAN);
        let body = rmp_serde::to_vec_named(&m).expect("encodes");
        let err = decode_exact::<Settings>(&body).expect_err("NaN refused");
        assert!(err.contains("non-finite"), "{err}");
    }

    #[test]
    fn trailing_bytes_are_malformed() {
        let mut bytes = encode_request(1, &Request::Ping);
        bytes.push(0xc0);
        let err = decode_request(&bytes, 1 << 20).expect_err("trailing refused");
        assert_eq!(err.error.code, ErrorCode::Malformed);
        assert_eq!(err.request_id, 1);
    }
}
