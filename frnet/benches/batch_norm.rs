//! Placeholder: filled in by the CPU-speed work.

fn main() {}
