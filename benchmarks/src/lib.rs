//! Benchmarks of ridegym: the Criterion benchmarks live in `benches/`. The server benchmark's
//! measuring code is the product's own (`ridegym::server::bench`, also run by `ridegym bench`).
