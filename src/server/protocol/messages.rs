//! The bodies of the requests and replies, and the episode settings maps they carry.

use std::collections::BTreeMap;
use std::fmt;

use serde::de::{self, Deserializer, MapAccess, SeqAccess, Visitor};
use serde::{Deserialize, Serialize, Serializer};

use super::strict::{self, StrSeed};
use super::{DType, ErrorCode, NdArray};

/// Infos of a reset or step, as gymnasium vector infos: `name -> array over envs`, with a
/// bool mask `_name` telling which envs carry the entry.
pub type Infos = BTreeMap<String, NdArray>;

/// One environment's episode settings: a msgpack map (string keys) of JSON-like values.
///
/// Decoding refuses binary values, non-str keys (bin keys too) and non-finite floats, so that the map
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
        while let Some(key) = map.next_key_seed(StrSeed)? {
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
    /// Message kind (a request kind of [`super::KINDS`], or `error` in replies).
    #[serde(deserialize_with = "strict::string")]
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
    #[serde(default, deserialize_with = "strict::string")]
    pub client: String,
    /// The server's access token (protocol 1.2), required when the server has one
    /// (`ridegym serve --token-file`); empty (and not sent) otherwise.
    #[serde(
        default,
        deserialize_with = "strict::string",
        skip_serializing_if = "String::is_empty"
    )]
    pub token: String,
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
    #[serde(deserialize_with = "strict::string")]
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
    #[serde(deserialize_with = "strict::map")]
    pub actions: NdArray,
}

/// Body of `set_settings` requests (protocol 1.2): settings of one sub-environment from its
/// next episode (its next `reset`, `reset_ended` or autoreset).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SetSettingsRequest {
    /// The sub-environment, 0 ..= num_envs - 1.
    pub env_index: u64,
    /// Keys to change (as in `make`); the others keep their values.
    pub settings: Settings,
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
