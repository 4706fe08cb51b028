//! Golden byte fixtures of the wire protocol and a randomized decoder robustness test.
//!
//! Fixtures are written by `RIDEGYM_WRITE_FIXTURES=1 cargo test --test server_protocol`
//! (only when the protocol changes on purpose); normally each one is decoded, compared with
//! the value it stands for, and re-encoded byte-identically.

use std::collections::BTreeMap;
use std::path::PathBuf;

use ridegym::server::protocol::{
    self, BoxSpace, DType, ErrorCode, ErrorReply, HelloReply, HelloRequest, MakeRequest, NdArray,
    Reply, Request, ResetReply, ResetRequest, SetSettingsRequest, Settings, SpacesReply, StepReply,
    StepRequest,
};

fn settings(pairs: &[(&str, serde_json::Value)]) -> Settings {
    Settings(
        pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.clone()))
            .collect(),
    )
}

fn spaces() -> SpacesReply {
    let four = vec![4u64];
    SpacesReply {
        num_envs: 2,
        observation: BoxSpace {
            dtype: DType::Float32,
            shape: four.clone(),
            low: NdArray::from_f32(four.clone(), &[f32::NEG_INFINITY; 4]),
            high: NdArray::from_f32(four, &[f32::INFINITY; 4]),
        },
        action: BoxSpace {
            dtype: DType::Float32,
            shape: vec![1],
            low: NdArray::from_f32(vec![1], &[-1.0]),
            high: NdArray::from_f32(vec![1], &[1.0]),
        },
    }
}

fn requests() -> Vec<(&'static str, u64, Request)> {
    vec![
        (
            "hello_request",
            1,
            Request::Hello(HelloRequest {
                client: "ridegym-python 0.1.0".into(),
                ..HelloRequest::default()
            }),
        ),
        (
            "make_request",
            2,
            Request::Make(MakeRequest {
                env_id: "ridegym/Toy-v0".into(),
                num_envs: 2,
                settings: vec![settings(&[
                    ("max_steps", 50.into()),
                    ("target", 2.5.into()),
                ])],
            }),
        ),
        (
            "reset_request",
            3,
            Request::Reset(ResetRequest {
                seed: Some(42),
                options: None,
            }),
        ),
        (
            "step_request",
            4,
            Request::Step(StepRequest {
                actions: NdArray::from_f32(vec![2, 1], &[0.5, -1.0]),
            }),
        ),
        ("spaces_request", 5, Request::Spaces),
        ("ping_request", 6, Request::Ping),
        ("close_request", 7, Request::Close),
        ("reset_ended_request", 9, Request::ResetEnded),
        (
            "hello_token_request",
            10,
            Request::Hello(HelloRequest {
                client: "ridegym.remote".into(),
                token: "0123456789abcdef0123456789abcdef".into(),
            }),
        ),
        (
            "set_settings_request",
            11,
            Request::SetSettings(SetSettingsRequest {
                env_index: 1,
                settings: settings(&[("max_steps", 20.into())]),
            }),
        ),
    ]
}

fn replies() -> Vec<(&'static str, u64, Reply)> {
    let mut infos = BTreeMap::new();
    infos.insert(
        "episode_return".to_string(),
        NdArray::from_f32(vec![2], &[0.0, -3.25]),
    );
    infos.insert(
        "_episode_return".to_string(),
        NdArray::from_bool(vec![2], &[false, true]),
    );
    vec![
        (
            "reset_ended_reply",
            9,
            // Env 1 ended and was reset (its first observation); env 0 kept its row.
            Reply::ResetEnded(ResetReply {
                obs: NdArray::from_f32(vec![2, 4], &[0.26, 0.1, 2.24, 0.02, 0.75, 0.0, 1.75, 0.0]),
                infos: BTreeMap::new(),
            }),
        ),
        (
            "hello_reply",
            1,
            Reply::Hello(HelloReply {
                server: "ridegym 0.1.0".into(),
                max_message_bytes: 16 << 20,
                max_envs_per_client: 1024,
                idle_timeout_s: 300.0,
                env_ids: vec!["ridegym/Toy-v0".into()],
            }),
        ),
        ("make_reply", 2, Reply::Make(spaces())),
        (
            "reset_reply",
            3,
            Reply::Reset(ResetReply {
                obs: NdArray::from_f32(vec![2, 4], &[0.25, 0.0, 2.25, 0.0, 0.5, 0.0, 2.0, 0.0]),
                infos: BTreeMap::new(),
            }),
        ),
        (
            "step_reply",
            4,
            Reply::Step(StepReply {
                obs: NdArray::from_f32(vec![2, 4], &[0.26, 0.1, 2.24, 0.02, 2.5, 0.0, 0.0, 1.0]),
                reward: NdArray::from_f32(vec![2], &[-0.224, -0.04]),
                terminated: NdArray::from_bool(vec![2], &[false, true]),
                truncated: NdArray::from_bool(vec![2], &[false, false]),
                infos,
            }),
        ),
        ("spaces_reply", 5, Reply::Spaces(spaces())),
        ("ping_reply", 6, Reply::Ping),
        ("close_reply", 7, Reply::Close),
        (
            "error_reply",
            8,
            Reply::Error(ErrorReply {
                code: ErrorCode::OutOfOrder,
                message: "step before reset: send reset first".into(),
            }),
        ),
        (
            "unauthorized_reply",
            10,
            Reply::Error(ErrorReply {
                code: ErrorCode::Unauthorized,
                message: "wrong token".into(),
            }),
        ),
        ("set_settings_reply", 11, Reply::SetSettings),
    ]
}

fn fixture_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/protocol")
}

fn check_or_write(name: &str, bytes: &[u8]) -> Vec<u8> {
    let path = fixture_dir().join(format!("{name}.bin"));
    if std::env::var_os("RIDEGYM_WRITE_FIXTURES").is_some() {
        std::fs::write(&path, bytes).expect("write fixture");
    }
    std::fs::read(&path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()))
}

#[test]
fn golden_request_fixtures_decode_and_reencode_byte_identically() {
    for (name, id, request) in requests() {
        let golden = check_or_write(name, &protocol::encode_request(id, &request));
        let decoded =
            protocol::decode_request(&golden, 16 << 20).unwrap_or_else(|e| panic!("{name}: {e:?}"));
        assert_eq!(decoded.request, request, "{name}");
        assert_eq!(decoded.request_id, id, "{name}");
        assert_eq!(
            decoded.protocol_version,
            protocol::PROTOCOL_VERSION,
            "{name}"
        );
        assert_eq!(
            protocol::encode_request(id, &decoded.request),
            golden,
            "{name}"
        );
    }
}

#[test]
fn golden_reply_fixtures_decode_and_reencode_byte_identically() {
    for (name, id, reply) in replies() {
        let golden = check_or_write(name, &protocol::encode_reply(id, &reply));
        let (rid, decoded) =
            protocol::decode_reply(&golden).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(decoded, reply, "{name}");
        assert_eq!(rid, id, "{name}");
        assert_eq!(protocol::encode_reply(id, &decoded), golden, "{name}");
    }
}

/// The ping request written by hand from the msgpack spec, independent of rmp-serde.
#[test]
fn ping_fixture_matches_hand_written_msgpack() {
    let mut expected = vec![0x84, 0xb0];
    expected.extend_from_slice(b"protocol_version");
    expected.extend_from_slice(&[0x92, 0x01, 0x03, 0xa4]); // [1, 3]
    expected.extend_from_slice(b"kind");
    expected.push(0xa4);
    expected.extend_from_slice(b"ping");
    expected.push(0xaa);
    expected.extend_from_slice(b"request_id");
    expected.extend_from_slice(&[0x06, 0xa4]);
    expected.extend_from_slice(b"body");
    expected.push(0x80);
    let golden = std::fs::read(fixture_dir().join("ping_request.bin")).expect("fixture");
    assert_eq!(golden, expected);
}

/// Step actions as float32 little-endian bin: 0.5 = 00 00 00 3f, -1.0 = 00 00 80 bf.
#[test]
fn step_fixture_carries_little_endian_float32_blob() {
    let golden = std::fs::read(fixture_dir().join("step_request.bin")).expect("fixture");
    let blob = [0xc4, 0x08, 0x00, 0x00, 0x00, 0x3f, 0x00, 0x00, 0x80, 0xbf];
    assert!(golden.windows(blob.len()).any(|w| w == blob));
}

/// The reset_ended request written by hand: kind "reset_ended" (fixstr of 11 = 0xab), body {}.
#[test]
fn reset_ended_fixture_matches_hand_written_msgpack() {
    let mut expected = vec![0x84, 0xb0];
    expected.extend_from_slice(b"protocol_version");
    expected.extend_from_slice(&[0x92, 0x01, 0x03, 0xa4]); // [1, 3]
    expected.extend_from_slice(b"kind");
    expected.push(0xab);
    expected.extend_from_slice(b"reset_ended");
    expected.push(0xaa);
    expected.extend_from_slice(b"request_id");
    expected.extend_from_slice(&[0x09, 0xa4]);
    expected.extend_from_slice(b"body");
    expected.push(0x80);
    let golden = std::fs::read(fixture_dir().join("reset_ended_request.bin")).expect("fixture");
    assert_eq!(golden, expected);
}

/// Every request as a 1.0 client sends it (version bytes 92 01 00) still decodes.
#[test]
fn protocol_1_0_requests_are_still_accepted() {
    for (name, id, request) in requests() {
        let mut bytes = protocol::encode_request(id, &request);
        let at = bytes
            .windows(3)
            .position(|w| w == [0x92, 0x01, 0x03])
            .expect("version");
        bytes[at + 2] = 0x00;
        let decoded =
            protocol::decode_request(&bytes, 16 << 20).unwrap_or_else(|e| panic!("{name}: {e:?}"));
        assert_eq!(decoded.protocol_version, [1, 0], "{name}");
        assert_eq!(decoded.request, request, "{name}");
    }
}

#[test]
fn envelope_fields_in_any_order_are_accepted() {
    // {kind: "ping", body: {}, request_id: 9, protocol_version: [1, 9]} (newer minor).
    let mut m = vec![0x84, 0xa4];
    m.extend_from_slice(b"kind");
    m.push(0xa4);
    m.extend_from_slice(b"ping");
    m.push(0xa4);
    m.extend_from_slice(b"body");
    m.extend_from_slice(&[0x80, 0xaa]);
    m.extend_from_slice(b"request_id");
    m.extend_from_slice(&[0x09, 0xb0]);
    m.extend_from_slice(b"protocol_version");
    m.extend_from_slice(&[0x92, 0x01, 0x09]);
    let decoded = protocol::decode_request(&m, 1024).expect("accepted");
    assert_eq!(decoded.request, Request::Ping);
    assert_eq!(decoded.request_id, 9);
}

// ---------------------------------------------------------------------------------------
// Strictness: requests that serde's derives would accept but PROTOCOL.md does not, written by
// hand from the msgpack spec (so rmp-serde cannot hide a shape), each a fixture.

/// msgpack fixstr.
fn fixstr(s: &str) -> Vec<u8> {
    assert!(s.len() < 32);
    let mut v = vec![0xa0 | s.len() as u8];
    v.extend_from_slice(s.as_bytes());
    v
}

/// An envelope map `{protocol_version: version, kind, request_id, body}` with raw body bytes.
fn envelope(version: [u8; 2], kind: &str, request_id: u8, body: &[u8]) -> Vec<u8> {
    assert!(request_id < 128 && version[0] < 128 && version[1] < 128);
    let mut v = vec![0x84];
    v.extend(fixstr("protocol_version"));
    v.extend([0x92, version[0], version[1]]);
    v.extend(fixstr("kind"));
    v.extend(fixstr(kind));
    v.extend(fixstr("request_id"));
    v.push(request_id);
    v.extend(fixstr("body"));
    v.extend_from_slice(body);
    v
}

/// A step body `{actions: {dtype, shape: [2, 1], data}}` with raw dtype and data bytes.
fn step_body(dtype: &[u8], data: &[u8]) -> Vec<u8> {
    let mut v = vec![0x81];
    v.extend(fixstr("actions"));
    v.push(0x83);
    v.extend(fixstr("dtype"));
    v.extend_from_slice(dtype);
    v.extend(fixstr("shape"));
    v.extend([0x92, 0x02, 0x01]);
    v.extend(fixstr("data"));
    v.extend_from_slice(data);
    v
}

/// The 8 data bytes of `[[0.5], [-1.0]]` as float32 little-endian.
const ACTION_BYTES: [u8; 8] = [0, 0, 0, 0x3f, 0, 0, 0x80, 0xbf];

/// Requests the decoder must refuse as `malformed`, and a word the message must contain.
fn refused_requests() -> Vec<(&'static str, Vec<u8>, &'static str)> {
    let good_data: Vec<u8> = [vec![0xc4, 8], ACTION_BYTES.to_vec()].concat();
    let mut bin_key = vec![0x84];
    bin_key.extend(fixstr("protocol_version"));
    bin_key.extend([0x92, 0x01, 0x02]);
    bin_key.extend([0xc4, 0x04]); // the key "kind" as bin 4
    bin_key.extend_from_slice(b"kind");
    bin_key.extend(fixstr("ping"));
    bin_key.extend(fixstr("request_id"));
    bin_key.push(0x0c);
    bin_key.extend(fixstr("body"));
    bin_key.push(0x80);
    let mut kind_bin = envelope([1, 2], "ping", 0x0d, &[0x80]);
    let at = kind_bin
        .windows(5)
        .position(|w| w == [0xa4, b'p', b'i', b'n', b'g'])
        .expect("kind");
    kind_bin.splice(at..at + 1, [0xc4, 0x04]);
    let mut str_data = vec![0xa8];
    str_data.extend_from_slice(b"abcdefgh");
    let mut int_list = vec![0x98];
    int_list.extend_from_slice(&[0, 0, 0, 0x3f, 0, 0, 0x7f, 0x7f]);
    let mut settings_bin_key = vec![0x83];
    settings_bin_key.extend(fixstr("env_id"));
    settings_bin_key.extend(fixstr("ridegym/Toy-v0"));
    settings_bin_key.extend(fixstr("num_envs"));
    settings_bin_key.push(0x02);
    settings_bin_key.extend(fixstr("settings"));
    settings_bin_key.extend([0x91, 0x81, 0xc4, 0x06]);
    settings_bin_key.extend_from_slice(b"target");
    settings_bin_key.push(0x03);
    vec![
        // [[1, 2], "ping", 11, {}]: an array, not a map.
        (
            "refused_array_envelope_request",
            [
                vec![0x94, 0x92, 0x01, 0x02],
                fixstr("ping"),
                vec![0x0b, 0x80],
            ]
            .concat(),
            "map",
        ),
        ("refused_bin_key_request", bin_key, "str"),
        ("refused_bin_kind_request", kind_bin, "str"),
        (
            "refused_array_body_request",
            envelope([1, 2], "make", 0x0e, &[0x93, 0xa0, 0x02, 0x90]),
            "map",
        ),
        (
            "refused_bin_settings_key_request",
            envelope([1, 2], "make", 0x0f, &settings_bin_key),
            "str",
        ),
        (
            "refused_str_data_request",
            envelope(
                [1, 2],
                "step",
                0x10,
                &step_body(&fixstr("float32"), &str_data),
            ),
            "bin",
        ),
        (
            "refused_int_list_data_request",
            envelope(
                [1, 2],
                "step",
                0x11,
                &step_body(&fixstr("float32"), &int_list),
            ),
            "bin",
        ),
        (
            "refused_dtype_index_request",
            envelope([1, 2], "step", 0x12, &step_body(&[0x05], &good_data)),
            "str",
        ),
        (
            "refused_array_actions_request",
            envelope(
                [1, 2],
                "step",
                0x13,
                &[
                    vec![0x81],
                    fixstr("actions"),
                    vec![0x93],
                    fixstr("float32"),
                    vec![0x92, 0x02, 0x01],
                    good_data.clone(),
                ]
                .concat(),
            ),
            "map",
        ),
    ]
}

#[test]
fn malformed_shapes_serde_would_accept_are_refused() {
    for (name, bytes, word) in refused_requests() {
        let golden = check_or_write(name, &bytes);
        assert_eq!(golden, bytes, "{name}");
        let f = protocol::decode_request(&golden, 1 << 20)
            .map(|r| r.request)
            .expect_err(name);
        assert_eq!(f.error.code, ErrorCode::Malformed, "{name}: {f:?}");
        assert!(
            f.error.message.contains(word),
            "{name}: {}",
            f.error.message
        );
    }
    // The same step with a proper str dtype and bin data decodes: the refusals are about
    // the shapes alone.
    let good_data: Vec<u8> = [vec![0xc4, 8], ACTION_BYTES.to_vec()].concat();
    let good = envelope(
        [1, 3],
        "step",
        4,
        &step_body(&fixstr("float32"), &good_data),
    );
    assert_eq!(good, check_or_write("step_request", &good));
}

/// `ping` takes any body, nil included, and any protocol version.
#[test]
fn ping_with_nil_body_or_another_major_version_decodes() {
    for (name, bytes, version) in [
        (
            "ping_nil_body_request",
            envelope([1, 2], "ping", 0x14, &[0xc0]),
            [1, 2],
        ),
        (
            "ping_v2_request",
            envelope([2, 0], "ping", 0x15, &[0x80]),
            [2, 0],
        ),
    ] {
        let golden = check_or_write(name, &bytes);
        assert_eq!(golden, bytes, "{name}");
        let r =
            protocol::decode_request(&golden, 1 << 10).unwrap_or_else(|e| panic!("{name}: {e:?}"));
        assert_eq!(
            (r.request, r.protocol_version),
            (Request::Ping, version),
            "{name}"
        );
    }
    // Any other kind from major 2 is refused.
    let hello2 = envelope([2, 0], "hello", 0x16, &[0x80]);
    let f = protocol::decode_request(&hello2, 1 << 10).expect_err("major 2 hello");
    assert_eq!(f.error.code, ErrorCode::VersionMismatch);
}

/// `step {}` is malformed for the decoder alone; the server checks the session first
/// (tests/server_strict.rs), so before hello it is `out_of_order`.
#[test]
fn step_with_empty_body_is_malformed_naming_actions() {
    let bytes = check_or_write(
        "step_empty_body_request",
        &envelope([1, 2], "step", 0x17, &[0x80]),
    );
    let f = protocol::decode_request(&bytes, 1 << 10).expect_err("no actions");
    assert_eq!(f.error.code, ErrorCode::Malformed);
    assert!(f.error.message.contains("actions"), "{}", f.error.message);
}

// ---------------------------------------------------------------------------------------

struct SplitMix(u64);
impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// 100k random and mutated messages (cargo-fuzz needs nightly; this runs everywhere):
/// the decoders must return, never panic, and every refusal must name a problem.
#[test]
fn decoder_survives_100k_random_and_mutated_inputs() {
    let mut seeds: Vec<Vec<u8>> = requests()
        .into_iter()
        .map(|(_, id, r)| protocol::encode_request(id, &r))
        .collect();
    seeds.extend(
        replies()
            .into_iter()
            .map(|(_, id, r)| protocol::encode_reply(id, &r)),
    );
    let mut rng = SplitMix(0x5eed);
    let mut accepted = 0usize;
    for i in 0..100_000 {
        let mut m = if i % 10 == 0 {
            (0..rng.below(64)).map(|_| rng.next() as u8).collect()
        } else {
            seeds[rng.below(seeds.len())].clone()
        };
        for _ in 0..1 + rng.below(4) {
            if m.is_empty() {
                break;
            }
            let at = rng.below(m.len());
            match rng.below(6) {
                0 => m[at] ^= 1 << rng.below(8),
                1 => m.truncate(at),
                2 => m.insert(at, rng.next() as u8),
                3 => {
                    m.remove(at);
                }
                // Interesting msgpack markers: huge lengths, nil, extension, map32.
                4 => m[at] = [0xdb, 0xdf, 0xc6, 0xc0, 0xd9, 0xdd, 0xc7, 0xff][rng.below(8)],
                _ => m[at] = 0xff,
            }
        }
        match protocol::decode_request(&m, 1 << 20) {
            Ok(_) => accepted += 1,
            Err(f) => assert!(!f.error.message.is_empty()),
        }
        let _ = protocol::decode_reply(&m);
    }
    // Mostly refusals; some single-bit flips in values still decode. Both must occur.
    assert!(accepted > 0 && accepted < 100_000, "accepted {accepted}");
}
