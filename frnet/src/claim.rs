//! Claims on run folders, so that several processes (on one machine, or on several that share
//! a file system) can work through one grid and no run is trained twice at once.
//!
//! A claim is the file `DIR/.claim`, created exclusively (`create_new`) and written in one
//! `write`, holding `host pid unix-nanos boot-id pid-namespace`. While it is held a thread
//! touches its modification time every quarter of `stale_after` (the heartbeat); dropping the
//! [`Claim`] removes it if it is still this claim's text. A holder in this kernel and pid
//! namespace (same host, boot id and namespace) is live exactly while its process exists, so a
//! worker killed with SIGKILL is noticed at once and a live one stopped for a while keeps its
//! claim; any other holder is stale when its heartbeat is older than `stale_after`. A stale claim is
//! taken over under a second, short-lived lock (`DIR/.claim.takeover`, a directory: `mkdir`
//! is atomic on every file system, NFS included), so two processes that find the same stale
//! claim cannot both take it. The clocks of hosts that share a folder are assumed to agree to
//! well within `stale_after`.

use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::{Duration, SystemTime};

/// The claim file's name inside a run folder.
pub const CLAIM_FILE: &str = ".claim";

/// A held claim; dropping it stops the heartbeat and removes the file.
#[derive(Debug)]
pub struct Claim {
    path: PathBuf,
    text: String,
    stop: Option<mpsc::Sender<()>>,
    beat: Option<JoinHandle<()>>,
}

/// What [`claim`] found.
#[derive(Debug)]
pub enum Claimed {
    Mine(Claim),
    /// Held by a live process: `host pid` as its file says.
    Held(String),
}

/// This host's name (`/proc/sys/kernel/hostname`, else `$HOSTNAME`, else `localhost`).
pub fn hostname() -> String {
    fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty() && !h.contains(char::is_whitespace))
        .unwrap_or_else(|| "localhost".into())
}

/// Claims `dir` (created if missing) for this process.
pub fn claim(dir: &Path, stale_after: Duration) -> io::Result<Claimed> {
    fs::create_dir_all(dir)?;
    let path = dir.join(CLAIM_FILE);
    if let Some(c) = create(&path, stale_after)? {
        return Ok(Claimed::Mine(c));
    }
    match holder(&path, stale_after)? {
        Some(who) => Ok(Claimed::Held(who)),
        None => take_over(dir, &path, stale_after),
    }
}

/// Claims `dir`, waiting (polling every `poll`) while another live process holds it: for work
/// that every waiter needs done once (a shared burn-in, a dataset), which the waiter then finds
/// done.
pub fn claim_when_free(dir: &Path, stale_after: Duration, poll: Duration) -> io::Result<Claim> {
    loop {
        match claim(dir, stale_after)? {
            Claimed::Mine(c) => return Ok(c),
            Claimed::Held(_) => std::thread::sleep(poll),
        }
    }
}

/// The claim if `path` did not exist.
fn create(path: &Path, stale_after: Duration) -> io::Result<Option<Claim>> {
    let mut f = match fs::OpenOptions::new().write(true).create_new(true).open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists => return Ok(None),
        Err(e) => return Err(e),
    };
    let nanos = SystemTime::now().duration_since(SystemTime::UNIX_EPOCH).map_or(0, |d| d.as_nanos());
    let (boot, ns) = namespace();
    let text = format!("{} {} {nanos} {boot} {ns}\n", hostname(), std::process::id());
    // One write: a reader never sees half a line.
    f.write_all(text.as_bytes())?;
    f.sync_all()?;
    Ok(Some(Claim::start(path.to_path_buf(), text, stale_after)))
}

/// This kernel's boot id and this process's pid namespace (`-` where /proc lacks them): pids are
/// comparable only between processes that share both.
fn namespace() -> (String, String) {
    let boot = fs::read_to_string("/proc/sys/kernel/random/boot_id").map(|b| b.trim().to_string());
    let ns = fs::read_link("/proc/self/ns/pid").map(|l| l.to_string_lossy().replace(' ', "_"));
    (boot.unwrap_or_else(|_| "-".into()), ns.unwrap_or_else(|_| "-".into()))
}

/// `Some("host pid")` while the claim at `path` is live, `None` when it is stale or gone.
fn holder(path: &Path, stale_after: Duration) -> io::Result<Option<String>> {
    let (text, modified) = match (fs::read_to_string(path), fs::metadata(path).and_then(|m| m.modified())) {
        (Ok(t), Ok(m)) => (t, m),
        _ => return Ok(None),
    };
    let f: Vec<&str> = text.split_whitespace().collect();
    let field = |i: usize| f.get(i).copied().unwrap_or("");
    let who = format!("{} {}", field(0), field(1));
    // A holder in this kernel and pid namespace: live exactly while its process is (a zombie
    // its parent has not reaped yet is gone). Linux: /proc/PID/stat, the state after the
    // command's closing parenthesis.
    let (boot, ns) = namespace();
    let pid = field(1).parse::<u32>().ok();
    if let Some(pid) =
        pid.filter(|_| field(0) == hostname() && field(3) == boot && field(4) == ns && boot != "-")
    {
        let stat = fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
        let state = stat.rsplit_once(')').and_then(|(_, rest)| rest.split_whitespace().next());
        return Ok(if matches!(state, None | Some("Z") | Some("X")) { None } else { Some(who) });
    }
    let age = SystemTime::now().duration_since(modified).unwrap_or_default();
    Ok(if age > stale_after { None } else { Some(who) })
}

fn take_over(dir: &Path, path: &Path, stale_after: Duration) -> io::Result<Claimed> {
    let lock = dir.join(".claim.takeover");
    if let Err(e) = fs::create_dir(&lock) {
        if e.kind() != io::ErrorKind::AlreadyExists {
            return Err(e);
        }
        // Another process is taking it over, or died doing so long ago.
        let old = fs::metadata(&lock).and_then(|m| m.modified()).ok();
        if old.is_some_and(|t| SystemTime::now().duration_since(t).unwrap_or_default() > stale_after) {
            let _ = fs::remove_dir(&lock);
        }
        return Ok(Claimed::Held("(being taken over)".into()));
    }
    let result = (|| {
        // Checked again under the lock: the holder may have come back, or another taker won.
        if let Some(who) = holder(path, stale_after)? {
            return Ok(Claimed::Held(who));
        }
        match fs::remove_file(path) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(e) => return Err(e),
        }
        Ok(match create(path, stale_after)? {
            Some(c) => Claimed::Mine(c),
            None => Claimed::Held("(claimed meanwhile)".into()),
        })
    })();
    let _ = fs::remove_dir(&lock);
    result
}

impl Claim {
    fn start(path: PathBuf, text: String, stale_after: Duration) -> Self {
        let (tx, rx) = mpsc::channel::<()>();
        let every = (stale_after / 4).max(Duration::from_millis(10));
        let (file, mine) = (path.clone(), text.clone());
        let beat = std::thread::spawn(move || {
            while let Err(mpsc::RecvTimeoutError::Timeout) = rx.recv_timeout(every) {
                // A claim taken over (this process was silent past `stale_after`) is not
                // touched again.
                if fs::read_to_string(&file).ok().as_deref() != Some(mine.as_str()) {
                    break;
                }
                if let Ok(f) = fs::OpenOptions::new().append(true).open(&file) {
                    let _ = f.set_modified(SystemTime::now());
                }
            }
        });
        Self { path, text, stop: Some(tx), beat: Some(beat) }
    }

    /// Whether the claim file is still this claim's (not taken over).
    pub fn is_held(&self) -> bool {
        fs::read_to_string(&self.path).ok().as_deref() == Some(self.text.as_str())
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for Claim {
    fn drop(&mut self) {
        drop(self.stop.take());
        if let Some(b) = self.beat.take() {
            let _ = b.join();
        }
        // Only our own: a claim taken over belongs to its new holder.
        if self.is_held() {
            let _ = fs::remove_file(&self.path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STALE: Duration = Duration::from_millis(400);

    /// A claim line of process `pid` of this host, kernel and pid namespace.
    fn same_kernel(pid: u32) -> String {
        let (boot, ns) = namespace();
        format!("{} {pid} 0 {boot} {ns}\n", hostname())
    }

    #[test]
    fn a_live_holder_of_this_kernel_keeps_its_claim_however_old_and_a_stolen_one_is_left_alone() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(CLAIM_FILE);
        // This process, with a heartbeat long stopped: live, since the process exists.
        fs::write(&path, same_kernel(std::process::id())).unwrap();
        let old = SystemTime::now() - Duration::from_secs(3600);
        fs::OpenOptions::new().append(true).open(&path).unwrap().set_modified(old).unwrap();
        assert!(matches!(claim(dir.path(), STALE).unwrap(), Claimed::Held(_)));
        fs::remove_file(&path).unwrap();
        // A claim taken over while its holder was silent: the old holder's drop leaves it.
        let Claimed::Mine(c) = claim(dir.path(), STALE).unwrap() else { panic!("claim") };
        fs::write(&path, "elsewhere 1 0 - -\n").unwrap();
        assert!(!c.is_held());
        drop(c);
        assert_eq!(fs::read_to_string(&path).unwrap(), "elsewhere 1 0 - -\n");
    }

    #[test]
    fn one_holder_at_a_time_and_released_on_drop() {
        let dir = tempfile::tempdir().unwrap();
        let run = dir.path().join("cell/seed-0");
        let Claimed::Mine(c) = claim(&run, STALE).unwrap() else { panic!("first claim") };
        let text = fs::read_to_string(c.path()).unwrap();
        assert!(text.starts_with(&format!("{} {} ", hostname(), std::process::id())), "{text}");
        // The heartbeat keeps it live past `stale_after`.
        std::thread::sleep(STALE * 2);
        match claim(&run, STALE).unwrap() {
            Claimed::Held(who) => assert_eq!(who, format!("{} {}", hostname(), std::process::id())),
            Claimed::Mine(_) => panic!("claimed twice"),
        }
        drop(c);
        assert!(!run.join(CLAIM_FILE).exists());
        assert!(matches!(claim(&run, STALE).unwrap(), Claimed::Mine(_)));
    }

    #[test]
    fn a_dead_or_silent_holder_is_taken_over() {
        let dir = tempfile::tempdir().unwrap();
        // A process of this host that does not exist: taken over at once.
        let path = dir.path().join(CLAIM_FILE);
        fs::write(&path, same_kernel(4194999999)).unwrap();
        let Claimed::Mine(c) = claim(dir.path(), Duration::from_secs(3600)).unwrap() else {
            panic!("dead pid")
        };
        drop(c);
        // Another host's claim whose heartbeat stopped: taken over once it is stale.
        fs::write(&path, "elsewhere 1 0\n").unwrap();
        assert!(matches!(claim(dir.path(), STALE).unwrap(), Claimed::Held(w) if w == "elsewhere 1"));
        std::thread::sleep(STALE + Duration::from_millis(100));
        assert!(matches!(claim(dir.path(), STALE).unwrap(), Claimed::Mine(_)));
    }

    #[test]
    fn racing_takers_of_one_stale_claim_get_it_once() {
        let dir = tempfile::tempdir().unwrap();
        fs::write(dir.path().join(CLAIM_FILE), same_kernel(4194999999)).unwrap();
        let wins: Vec<bool> = std::thread::scope(|s| {
            let hs: Vec<_> = (0..8)
                .map(|_| {
                    s.spawn(|| match claim(dir.path(), Duration::from_secs(3600)).unwrap() {
                        // Held long enough for every other taker to look.
                        Claimed::Mine(c) => {
                            std::thread::sleep(Duration::from_millis(300));
                            drop(c);
                            true
                        }
                        Claimed::Held(_) => false,
                    })
                })
                .collect();
            hs.into_iter().map(|h| h.join().unwrap()).collect()
        });
        assert_eq!(wins.iter().filter(|&&w| w).count(), 1, "{wins:?}");
    }
}
