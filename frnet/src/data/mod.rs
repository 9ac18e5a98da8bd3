//! Dataset I/O: the four benchmarks of the FRNet paper and their label maps.

mod error;
pub mod io;
pub mod kitti;

pub use error::{DataError, DataResult};
