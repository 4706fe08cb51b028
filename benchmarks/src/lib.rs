//! Benchmarks of ridegym: the Criterion benchmarks live in `benches/`; this library holds the
//! server benchmark's measuring code ([`server`]), shared by `benches/server.rs`.

pub mod server;
