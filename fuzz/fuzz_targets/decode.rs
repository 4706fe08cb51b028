//! Fuzz target: the server's message decoders must never panic, and whatever decodes as a
//! request must re-encode to bytes that decode to the same request.
#![no_main]

use libfuzzer_sys::fuzz_target;
use ridegym::server::protocol;

fuzz_target!(|data: &[u8]| {
    if let Ok(env) = protocol::decode_request(data, 16 << 20) {
        let again = protocol::encode_request(env.request_id, &env.request);
        let back = protocol::decode_request(&again, 16 << 20).expect("re-encoded request decodes");
        assert_eq!(back.request, env.request);
    }
    let _ = protocol::decode_reply(data);
});
