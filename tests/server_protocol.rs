//! Golden byte fixtures of the wire protocol and a randomized decoder robustness test.
//!
//! Fixtures are written by `RIDEGYM_WRITE_FIXTURES=1 cargo test --test server_protocol`
//! (only when the protocol changes on purpose); normally each one is decoded, compared with
//! the value it stands for, and re-encoded byte-identically.

use std::collections::BTreeMap;
use std::path::PathBuf;

use ridegym::server::protocol::{
    self, BoxSpace, DType, ErrorCode, ErrorReply, HelloReply, HelloRequest, MakeRequest, NdArray,
    Reply, Request, ResetReply, ResetRequest, Settings, SpacesReply, StepReply, StepRequest,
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
        assert_eq!(decoded.protocol_version, [1, 1], "{name}");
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
    expected.extend_from_slice(&[0x92, 0x01, 0x01, 0xa4]);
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
    expected.extend_from_slice(&[0x92, 0x01, 0x01, 0xa4]);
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
            .position(|w| w == [0x92, 0x01, 0x01])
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
    // {kind: "ping", body: {}, request_id: 9, protocol_version: [1, 3]} (newer minor).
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
    m.extend_from_slice(&[0x92, 0x01, 0x03]);
    let decoded = protocol::decode_request(&m, 1024).expect("accepted");
    assert_eq!(decoded.request, Request::Ping);
    assert_eq!(decoded.request_id, 9);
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
