//! The wire protocol of `ridegym serve`: msgpack (rmp-serde, named fields) envelopes.
//!
//! Every message, request or reply, is one msgpack map
//! `{protocol_version: [major, minor], kind: str, request_id: uint, body: map}`.
//! PROTOCOL.md documents every kind with an example; the golden fixtures in
//! `tests/fixtures/protocol/` pin the bytes.
//!
//! Decoding never panics: every failure is a [`ProtocolError`] with an [`ErrorCode`] and a
//! message naming the problem, which the server sends back as an `error` reply.

use std::collections::BTreeMap;
use std::fmt;
use std::io::Cursor;

use serde::de::{self, DeserializeOwned, IgnoredAny, MapAccess, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Protocol version spoken by this server: `[major, minor]`. A peer with another major
/// version is refused; minor versions only add optional fields and request kinds (unknown
/// fields are ignored). 1.1 added `reset_ended`.
pub const PROTOCOL_VERSION: [u16; 2] = [1, 1];

/// Nesting limit of decoded msgpack values (settings maps are shallow; this bounds stack use).
const MAX_DEPTH: usize = 64;

/// Why a message was refused, sent as `error.code` (snake_case string on the wire).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// Not decodable msgpack, missing or mistyped field, trailing bytes, extra frames.
    Malformed,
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

/// Element type of an [`NdArray`] (little-endian, C order on the wire).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DType {
    /// IEEE 754 binary32, 4 bytes.
    Float32,
    /// IEEE 754 binary64, 8 bytes.
    Float64,
    /// One byte, 0 (false) or 1 (true).
    Bool,
    /// Signed 32-bit integer, 4 bytes.
    Int32,
    /// Signed 64-bit integer, 8 bytes.
    Int64,
    /// Unsigned 8-bit integer, 1 byte.
    Uint8,
}

impl DType {
    /// Bytes per element.
    pub fn item_size(self) -> usize {
        match self {
            Self::Bool | Self::Uint8 => 1,
            Self::Float32 | Self::Int32 => 4,
            Self::Float64 | Self::Int64 => 8,
        }
    }

    /// The wire spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Float32 => "float32",
            Self::Float64 => "float64",
            Self::Bool => "bool",
            Self::Int32 => "int32",
            Self::Int64 => "int64",
            Self::Uint8 => "uint8",
        }
    }
}

/// A dense array as a binary blob: `{dtype, shape, data}` with `data` the little-endian,
/// C-order (row-major) element bytes as msgpack `bin`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NdArray {
    /// Element type.
    pub dtype: DType,
    /// Extent of each axis; the element count is their product (1 for `[]`).
    pub shape: Vec<u64>,
    /// `product(shape) * dtype.item_size()` bytes.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

impl NdArray {
    /// A float32 array of `shape` from `values` (the caller keeps `values.len()` equal to the
    /// product of `shape`).
    pub fn from_f32(shape: Vec<u64>, values: &[f32]) -> Self {
        let mut data = Vec::with_capacity(values.len() * 4);
        for v in values {
            data.extend_from_slice(&v.to_le_bytes());
        }
        Self {
            dtype: DType::Float32,
            shape,
            data,
        }
    }

    /// A float64 array of `shape` from `values`.
    pub fn from_f64(shape: Vec<u64>, values: &[f64]) -> Self {
        let mut data = Vec::with_capacity(values.len() * 8);
        for v in values {
            data.extend_from_slice(&v.to_le_bytes());
        }
        Self {
            dtype: DType::Float64,
            shape,
            data,
        }
    }

    /// A bool array of `shape` from `values`.
    pub fn from_bool(shape: Vec<u64>, values: &[bool]) -> Self {
        Self {
            dtype: DType::Bool,
            shape,
            data: values.iter().map(|&b| u8::from(b)).collect(),
        }
    }

    /// An int64 array of `shape` from `values`.
    pub fn from_i64(shape: Vec<u64>, values: &[i64]) -> Self {
        let mut data = Vec::with_capacity(values.len() * 8);
        for v in values {
            data.extend_from_slice(&v.to_le_bytes());
        }
        Self {
            dtype: DType::Int64,
            shape,
            data,
        }
    }

    /// Number of elements, or an error if the shape's product overflows.
    pub fn element_count(&self) -> Result<usize, ProtocolError> {
        self.shape.iter().try_fold(1usize, |acc, &d| {
            usize::try_from(d)
                .ok()
                .and_then(|d| acc.checked_mul(d))
                .ok_or_else(|| {
                    ProtocolError::new(
                        ErrorCode::InvalidArgument,
                        format!("array shape {:?} has too many elements", self.shape),
                    )
                })
        })
    }

    /// Checks that `data` has exactly the bytes `dtype` and `shape` call for.
    pub fn check_len(&self, name: &str) -> Result<usize, ProtocolError> {
        let count = self.element_count()?;
        let expected = count.checked_mul(self.dtype.item_size()).ok_or_else(|| {
            ProtocolError::new(
                ErrorCode::InvalidArgument,
                format!("{name}: array too large"),
            )
        })?;
        if self.data.len() != expected {
            return Err(ProtocolError::new(
                ErrorCode::InvalidArgument,
                format!(
                    "{name}: data has {} bytes but dtype {} and shape {:?} need {expected}",
                    self.data.len(),
                    self.dtype.as_str(),
                    self.shape
                ),
            ));
        }
        Ok(count)
    }

    /// Decodes a float32 array of exactly `shape` into `out` (resized), refusing other
    /// dtypes, shapes, byte counts and non-finite values (`name` is used in the messages).
    pub fn read_f32_into(
        &self,
        name: &str,
        shape: &[u64],
        out: &mut Vec<f32>,
    ) -> Result<(), ProtocolError> {
        if self.dtype != DType::Float32 {
            return Err(ProtocolError::new(
                ErrorCode::InvalidArgument,
                format!("{name}: dtype must be float32, got {}", self.dtype.as_str()),
            ));
        }
        if self.shape != shape {
            return Err(ProtocolError::new(
                ErrorCode::InvalidArgument,
                format!("{name}: shape must be {shape:?}, got {:?}", self.shape),
            ));
        }
        let count = self.check_len(name)?;
        out.clear();
        out.reserve(count);
        for (i, chunk) in self.data.chunks_exact(4).enumerate() {
            let v = f32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]);
            if !v.is_finite() {
                return Err(ProtocolError::new(
                    ErrorCode::InvalidArgument,
                    format!("{name}: element {i} is not finite ({v})"),
                ));
            }
            out.push(v);
        }
        Ok(())
    }

    /// The elements as f32 if the dtype is float32 and the byte count matches.
    pub fn to_f32(&self) -> Result<Vec<f32>, ProtocolError> {
        if self.dtype != DType::Float32 {
            return Err(ProtocolError::new(
                ErrorCode::InvalidArgument,
                format!("dtype must be float32, got {}", self.dtype.as_str()),
            ));
        }
        self.check_len("array")?;
        Ok(self
            .data
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    }

    /// The elements as bool if the dtype is bool, the byte count matches and every byte is 0/1.
    pub fn to_bool(&self) -> Result<Vec<bool>, ProtocolError> {
        if self.dtype != DType::Bool {
            return Err(ProtocolError::new(
                ErrorCode::InvalidArgument,
                format!("dtype must be bool, got {}", self.dtype.as_str()),
            ));
        }
        self.check_len("array")?;
        self.data
            .iter()
            .map(|&b| match b {
                0 => Ok(false),
                1 => Ok(true),
                other => Err(ProtocolError::new(
                    ErrorCode::InvalidArgument,
                    format!("bool array byte must be 0 or 1, got {other}"),
                )),
            })
            .collect()
    }
}

/// Infos of a reset or step, as gymnasium vector infos: `name -> array over envs`, with a
/// bool mask `_name` telling which envs carry the entry.
pub type Infos = BTreeMap<String, NdArray>;

/// One environment's episode settings: a msgpack map (string keys) of JSON-like values.
///
/// Decoding refuses binary values, non-string keys and non-finite floats, so that the map
/// converts losslessly to `serde_json` (whose numbers cannot hold NaN).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Settings(pub serde_json::Map<String, serde_json::Value>);

impl Serialize for Settings {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        self.0.serialize(serializer)
    }
}

impl<'de> Deserialize<'de> for Settings {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        match deserializer.deserialize_any(JsonVisitor)? {
            serde_json::Value::Object(m) => Ok(Self(m)),
            other => Err(de::Error::custom(format!(
                "settings must be a map, got {}",
                json_kind(&other)
            ))),
        }
    }
}

fn json_kind(v: &serde_json::Value) -> &'static str {
    match v {
        serde_json::Value::Null => "nil",
        serde_json::Value::Bool(_) => "bool",
        serde_json::Value::Number(_) => "number",
        serde_json::Value::String(_) => "string",
        serde_json::Value::Array(_) => "array",
        serde_json::Value::Object(_) => "map",
    }
}

// serde_json's own Value visitor maps NaN to null silently; this one refuses it.
struct JsonVisitor;

impl<'de> Visitor<'de> for JsonVisitor {
    type Value = serde_json::Value;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a JSON-like value (nil, bool, number, string, array, map with string keys)")
    }
    fn visit_bool<E: de::Error>(self, v: bool) -> Result<Self::Value, E> {
        Ok(v.into())
    }
    fn visit_i64<E: de::Error>(self, v: i64) -> Result<Self::Value, E> {
        Ok(v.into())
    }
    fn visit_u64<E: de::Error>(self, v: u64) -> Result<Self::Value, E> {
        Ok(v.into())
    }
    fn visit_f32<E: de::Error>(self, v: f32) -> Result<Self::Value, E> {
        self.visit_f64(f64::from(v))
    }
    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Self::Value, E> {
        serde_json::Number::from_f64(v)
            .map(serde_json::Value::Number)
            .ok_or_else(|| E::custom(format!("non-finite float {v} in settings")))
    }
    fn visit_str<E: de::Error>(self, v: &str) -> Result<Self::Value, E> {
        Ok(v.into())
    }
    fn visit_string<E: de::Error>(self, v: String) -> Result<Self::Value, E> {
        Ok(v.into())
    }
    fn visit_bytes<E: de::Error>(self, _v: &[u8]) -> Result<Self::Value, E> {
        Err(E::custom("binary values are not allowed in settings"))
    }
    fn visit_unit<E: de::Error>(self) -> Result<Self::Value, E> {
        Ok(serde_json::Value::Null)
    }
    fn visit_none<E: de::Error>(self) -> Result<Self::Value, E> {
        Ok(serde_json::Value::Null)
    }
    fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        d.deserialize_any(JsonVisitor)
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
        let mut out = Vec::new();
        while let Some(v) = seq.next_element_seed(JsonSeed)? {
            out.push(v);
        }
        Ok(serde_json::Value::Array(out))
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
        let mut out = serde_json::Map::new();
        while let Some(key) = map.next_key::<String>()? {
            let value = map.next_value_seed(JsonSeed)?;
            if out.insert(key.clone(), value).is_some() {
                return Err(de::Error::custom(format!("duplicate settings key {key:?}")));
            }
        }
        Ok(serde_json::Value::Object(out))
    }
}

struct JsonSeed;

impl<'de> de::DeserializeSeed<'de> for JsonSeed {
    type Value = serde_json::Value;
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        d.deserialize_any(JsonVisitor)
    }
}

/// The envelope of every message. `B` is the body type of the kind.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Envelope<B> {
    /// `[major, minor]` of the sender.
    pub protocol_version: [u16; 2],
    /// Message kind (`hello`, `make`, `reset`, `reset_ended`, `step`, `spaces`, `close`,
    /// `ping`, `error`).
    pub kind: String,
    /// Chosen by the client, echoed by the reply (0 in replies to undecodable messages).
    pub request_id: u64,
    /// Kind-specific body.
    pub body: B,
}

/// An empty body `{}` (ping, spaces, close, reset_ended requests and the close/ping replies).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Empty {}

/// Body of `hello` requests.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct HelloRequest {
    /// Free-form client name and version, for logs.
    #[serde(default)]
    pub client: String,
}

/// Body of `hello` replies: the server's identity and limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HelloReply {
    /// Server name and version.
    pub server: String,
    /// Largest accepted message, bytes.
    pub max_message_bytes: u64,
    /// Largest `num_envs` of one client.
    pub max_envs_per_client: u64,
    /// A client silent for this long is dropped and its envs freed, seconds.
    pub idle_timeout_s: f64,
    /// Environment ids that `make` accepts.
    pub env_ids: Vec<String>,
}

/// Body of `make` requests.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MakeRequest {
    /// Registered environment id, e.g. `ridegym/SpeedBumps-v0`.
    pub env_id: String,
    /// Number of sub-environments, 1 ..= `max_envs_per_client`.
    pub num_envs: u64,
    /// Episode settings: empty (defaults), one map (for every env) or `num_envs` maps.
    #[serde(default)]
    pub settings: Vec<Settings>,
}

/// Body of `reset` requests.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ResetRequest {
    /// Seed of the whole vector env (env i uses a stream derived from it), or nil.
    #[serde(default)]
    pub seed: Option<u64>,
    /// New settings (one map for all or one per env), or nil to keep the current ones.
    #[serde(default)]
    pub options: Option<Vec<Settings>>,
}

/// Body of `reset` and `reset_ended` replies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResetReply {
    /// float32 `[num_envs, obs_dim]`.
    pub obs: NdArray,
    /// Vector infos.
    pub infos: Infos,
}

/// Body of `step` requests.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRequest {
    /// float32 `[num_envs, action_dim]`, finite.
    pub actions: NdArray,
}

/// Body of `step` replies (NEXT_STEP autoreset: the step after a done one resets that env).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepReply {
    /// float32 `[num_envs, obs_dim]`.
    pub obs: NdArray,
    /// float32 `[num_envs]`.
    pub reward: NdArray,
    /// bool `[num_envs]`.
    pub terminated: NdArray,
    /// bool `[num_envs]`.
    pub truncated: NdArray,
    /// Vector infos (episode-end metrics of the envs that just finished, with masks).
    pub infos: Infos,
}

/// A gymnasium `Box` space of one sub-environment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BoxSpace {
    /// Element type (float32).
    pub dtype: DType,
    /// Shape of one sub-environment's value.
    pub shape: Vec<u64>,
    /// Lower bounds, float32 of `shape` (may be -inf).
    pub low: NdArray,
    /// Upper bounds, float32 of `shape` (may be +inf).
    pub high: NdArray,
}

/// Body of `spaces` and `make` replies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpacesReply {
    /// Number of sub-environments.
    pub num_envs: u64,
    /// Single observation space.
    pub observation: BoxSpace,
    /// Single action space.
    pub action: BoxSpace,
}

/// Body of `error` replies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorReply {
    /// Category.
    pub code: ErrorCode,
    /// What was wrong.
    pub message: String,
}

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

// Envelope fields read leniently first, so that errors can echo the request id and say
// which field is wrong before the body is decoded by kind.
#[derive(Deserialize)]
struct LooseHead {
    #[serde(default)]
    protocol_version: Option<IgnoredAny>,
    #[serde(default)]
    kind: Option<IgnoredAny>,
    #[serde(default)]
    request_id: Option<IgnoredAny>,
    #[serde(default)]
    body: Option<IgnoredAny>,
}

#[derive(Deserialize)]
struct Head {
    protocol_version: [u16; 2],
    kind: String,
    request_id: u64,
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

fn malformed(request_id: u64, message: String) -> DecodeFailure {
    DecodeFailure {
        request_id,
        error: ProtocolError::new(ErrorCode::Malformed, message),
    }
}

/// Decodes a request message of at most `max_bytes` bytes.
pub fn decode_request(bytes: &[u8], max_bytes: usize) -> Result<RequestEnvelope, DecodeFailure> {
    if bytes.len() > max_bytes {
        return Err(DecodeFailure {
            request_id: 0,
            error: ProtocolError::new(
                ErrorCode::TooLarge,
                format!(
                    "message of {} bytes exceeds the limit of {max_bytes} bytes",
                    bytes.len()
                ),
            ),
        });
    }
    // Read leniently (trailing bytes allowed) so that refusals can echo the id.
    let request_id = rmp_serde::from_slice::<RequestIdOnly>(bytes)
        .map(|r| r.request_id)
        .unwrap_or(0);
    let loose: LooseHead = decode_exact(bytes)
        .map_err(|e| malformed(request_id, format!("not a msgpack envelope map: {e}")))?;
    for (present, name) in [
        (loose.protocol_version.is_some(), "protocol_version"),
        (loose.kind.is_some(), "kind"),
        (loose.request_id.is_some(), "request_id"),
        (loose.body.is_some(), "body"),
    ] {
        if !present {
            return Err(malformed(
                request_id,
                format!("envelope is missing field `{name}`"),
            ));
        }
    }
    let head: Head = decode_exact(bytes).map_err(|e| {
        malformed(
            request_id,
            format!(
                "envelope fields must be protocol_version: [uint16, uint16], kind: str, \
                 request_id: uint64 ({e})"
            ),
        )
    })?;
    if head.protocol_version[0] != PROTOCOL_VERSION[0] {
        return Err(DecodeFailure {
            request_id,
            error: ProtocolError::new(
                ErrorCode::VersionMismatch,
                format!(
                    "client speaks protocol {}.{}, server speaks {}.{}: major versions differ",
                    head.protocol_version[0],
                    head.protocol_version[1],
                    PROTOCOL_VERSION[0],
                    PROTOCOL_VERSION[1]
                ),
            ),
        });
    }
    fn body<B: DeserializeOwned>(bytes: &[u8], rid: u64, kind: &str) -> Result<B, DecodeFailure> {
        decode_exact::<Envelope<B>>(bytes)
            .map(|e| e.body)
            .map_err(|e| malformed(rid, format!("bad body of `{kind}`: {e}")))
    }
    let request = match head.kind.as_str() {
        "hello" => Request::Hello(body(bytes, request_id, "hello")?),
        "make" => Request::Make(body(bytes, request_id, "make")?),
        "reset" => Request::Reset(body(bytes, request_id, "reset")?),
        "step" => Request::Step(body(bytes, request_id, "step")?),
        "reset_ended" => {
            body::<IgnoredAny>(bytes, request_id, "reset_ended")?;
            Request::ResetEnded
        }
        "spaces" => {
            body::<IgnoredAny>(bytes, request_id, "spaces")?;
            Request::Spaces
        }
        "close" => {
            body::<IgnoredAny>(bytes, request_id, "close")?;
            Request::Close
        }
        "ping" => {
            body::<IgnoredAny>(bytes, request_id, "ping")?;
            Request::Ping
        }
        other => {
            let shown: String = other.chars().take(64).collect();
            return Err(DecodeFailure {
                request_id,
                error: ProtocolError::new(
                    ErrorCode::UnknownKind,
                    format!(
                        "unknown request kind {shown:?}; expected one of hello, make, reset, \
                         reset_ended, step, spaces, close, ping"
                    ),
                ),
            });
        }
    };
    Ok(RequestEnvelope {
        protocol_version: head.protocol_version,
        request_id,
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
        Reply::Close => encode("close", request_id, &Empty {}),
        Reply::Ping => encode("ping", request_id, &Empty {}),
        Reply::Error(b) => encode("error", request_id, b),
    }
}

#[cfg(test)]
mod tests {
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
