//! Criterion benchmarks of ridegym live in `benches/`; this library is empty on purpose.
