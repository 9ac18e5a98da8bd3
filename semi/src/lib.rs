//! Mean-teacher semi-supervised training (LaserMix protocol, FRNet paper Tab. 2).
//!
//! Not built yet: the loop lands with the issue "Mean-teacher semi-supervision and TOML
//! experiment grids". The crate exists now so the workspace has its final shape and the
//! dependency direction `mixing ← frnet ← semi ← experiments` is fixed from the start.

pub use frnet;
pub use mixing;
