//! The allocator this crate's binaries and benchmarks use: mimalloc, tuned for candle's
//! allocation pattern. The library sets no global allocator; a binary does:
//!
//! ```ignore
//! #[global_allocator]
//! static GLOBAL: frnet::alloc::MiMalloc = frnet::alloc::MiMalloc;
//! fn main() {
//!     frnet::alloc::tune();
//! }
//! ```
//!
//! candle allocates a fresh buffer for every op's result (tens of MB for a 64×512 feature map,
//! more for the point features) and frees it moments later. glibc returns such blocks to the
//! kernel at once (cpu-performance.md §2); mimalloc by default purges freed memory after 10 ms,
//! which for a training step is the same: the next op's buffer is fresh pages again, and every
//! first write page-faults and zeroes a page. Turning purging off keeps the freed pages mapped for
//! reuse (the resident size then stays at its high-water mark, which a training process reaches
//! in its first step anyway), and eager arena commit maps each arena in one go. On the paper
//! preset's forward this halved the time (PERFORMANCE.md).

/// `mi_option_arena_eager_commit` and `mi_option_purge_delay` of mimalloc v3's `mi_option_e`
/// (`libmimalloc-sys` names only some options as constants).
const ARENA_EAGER_COMMIT: libmimalloc_sys::mi_option_t = 4;
const PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

pub use mimalloc::MiMalloc;

/// Sets the options; call first thing in `main` of a program whose global allocator is
/// [`MiMalloc`] (with another allocator it only configures an unused mimalloc). An environment variable of the same option
/// (`MIMALLOC_PURGE_DELAY`, `MIMALLOC_ARENA_EAGER_COMMIT`) still wins, for experiments.
pub fn tune() {
    for (option, var, value) in
        [(PURGE_DELAY, "MIMALLOC_PURGE_DELAY", -1), (ARENA_EAGER_COMMIT, "MIMALLOC_ARENA_EAGER_COMMIT", 1)]
    {
        if std::env::var_os(var).is_none() {
            // SAFETY: mi_option_set only stores the value; both options are read when memory is
            // next reserved or purged.
            unsafe { libmimalloc_sys::mi_option_set(option, value) };
        }
    }
}
