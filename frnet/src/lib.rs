//! # frnet
//!
//! FRNet (Frustum-Range Networks, Xu et al.) for LiDAR semantic segmentation in Rust.
//!
//! - [`data`]: dataset I/O for SemanticKITTI, ScribbleKITTI, SemanticPOSS and nuScenes-lidarseg,
//!   their label maps, and prediction writers in each benchmark's raw ids.
//! - [`summary`]: the per-scan figures `experiments inspect` prints.
//! - [`synth`]: the embedded synthetic LiDAR benchmark, a ray-cast spinning-LiDAR simulator that
//!   writes SemanticKITTI-layout sequences, so every experiment runs with nothing downloaded.
//! - [`model`], [`loss`], [`optim`], [`train`], [`eval`]: the network, its losses, AdamW and
//!   OneCycle, the trainer and the test pipeline, on candle.
//! - [`ops`] and [`kernels`]: the frustum operators and the shifted-GEMM conv and fused
//!   BatchNorm, candle custom ops with their own backward passes, so a paper-size train step runs
//!   at PyTorch's CPU speed; [`kernels::profile`] counts the time each takes; [`alloc`] is the
//!   allocator setting the binaries use.
//! - [`claim`]: exclusive claims on run folders, so several processes can share one grid.
//!
//! The shared point-cloud types and the frustum projection live in the framework-free
//! [`mixing`] crate and are re-exported here.

pub mod alloc;
pub mod batch;
pub mod bench;
pub mod checkpoint;
pub mod claim;
pub mod config_error;
pub mod data;
pub mod eval;
pub mod kernels;
pub mod knn;
pub mod loss;
pub mod metrics;
pub mod model;
pub mod ops;
pub mod optim;
pub mod params;
pub mod ply;
pub mod summary;
pub mod synth;
pub mod train;

pub use mixing::{FrustumGrid, Scan, SensorProfile};

/// The README's example runs as a doc test, so it cannot go stale.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
