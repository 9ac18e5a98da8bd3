//! The one progress-bar factory: bars go to stderr and hide when it is not a terminal.

use std::io::IsTerminal;

use indicatif::{ProgressBar, ProgressStyle};

/// A bar of `len` steps labelled `what`, hidden with `--quiet` or when stderr is redirected.
pub fn bar(len: u64, what: &str, quiet: bool) -> ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let style = ProgressStyle::with_template("{prefix:>10} [{bar:40}] {pos}/{len} {per_sec} eta {eta} {msg}")
        .expect("static template")
        .progress_chars("=> ");
    ProgressBar::new(len).with_style(style).with_prefix(what.to_string())
}
