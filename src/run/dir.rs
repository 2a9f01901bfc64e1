//! The files of a run directory as they reach the disk: every file appears under its final
//! name only complete (written to a hidden temporary name, synced, renamed), parts carry
//! their SHA-256, and one writer at a time holds a directory's lock.

use std::fs::File;
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use super::RunError;

/// What a file operation was, for error messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Op {
    Read,
    Write,
    Create,
    Rename,
    Lock,
}

impl Op {
    fn verb(self) -> &'static str {
        match self {
            Op::Read => "read",
            Op::Write => "write",
            Op::Create => "create",
            Op::Rename => "rename",
            Op::Lock => "lock",
        }
    }
}

/// An I/O error naming the operation and the file.
pub fn io_error(op: Op, path: &Path, e: &io::Error) -> RunError {
    RunError::Io {
        op: op.verb(),
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// The hidden temporary name `path` is written under before it is renamed to `path`: this
/// process's own, as shards of one run may write the same file at once.
pub fn temporary(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map_or_else(Default::default, |n| n.to_string_lossy());
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

/// Removes the temporary files ([`temporary`]) of `names` in `dir` that a killed writer left:
/// called by the holder of the lock under which those files are written, so none is live.
pub fn remove_temporaries(dir: &Path, names: &[&str]) -> Result<(), RunError> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(inner) = name.strip_prefix('.').and_then(|n| n.strip_suffix(".tmp")) else {
            continue;
        };
        let of = inner.rsplit_once('.').map_or(inner, |(n, _pid)| n);
        if names.contains(&of) {
            let path = entry.path();
            std::fs::remove_file(&path).map_err(|e| io_error(Op::Write, &path, &e))?;
        }
    }
    Ok(())
}

/// Writes `bytes` to `path` atomically: readers see the old file or the whole new one, and a
/// failed write (a full disk) leaves nothing under `path` or the temporary name.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), RunError> {
    let tmp = temporary(path);
    let written = (|| {
        let mut file = File::create(&tmp).map_err(|e| io_error(Op::Create, &tmp, &e))?;
        file.write_all(bytes)
            .and_then(|()| file.sync_all())
            .map_err(|e| io_error(Op::Write, &tmp, &e))
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    publish(&tmp, path)
}

/// Renames the complete temporary file `tmp` to `path` and syncs the directory, so that the
/// rename outlives a crash.
pub fn publish(tmp: &Path, path: &Path) -> Result<(), RunError> {
    if let Err(e) = std::fs::rename(tmp, path) {
        let _ = std::fs::remove_file(tmp);
        return Err(io_error(Op::Rename, path, &e));
    }
    if let Some(dir) = path.parent() {
        // Directories cannot be opened for syncing on every platform; the rename stands.
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}

/// A file being written that counts and hashes what goes through it.
pub struct HashingFile {
    file: io::BufWriter<File>,
    hasher: Sha256,
    bytes: u64,
}

impl HashingFile {
    pub fn create(path: &Path) -> Result<Self, RunError> {
        let file = File::create(path).map_err(|e| io_error(Op::Create, path, &e))?;
        Ok(HashingFile {
            file: io::BufWriter::with_capacity(1 << 20, file),
            hasher: Sha256::new(),
            bytes: 0,
        })
    }

    /// Flushes and syncs the file; gives its size and SHA-256 (hex).
    pub fn finish(self) -> io::Result<(u64, String)> {
        let file = self
            .file
            .into_inner()
            .map_err(io::IntoInnerError::into_error)?;
        file.sync_all()?;
        Ok((self.bytes, hex(&self.hasher.finalize())))
    }
}

impl Write for HashingFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.file.write(buf)?;
        self.hasher.update(&buf[..n]);
        self.bytes += n as u64;
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.file.flush()
    }
}

/// Opens the regular file at `path` for reading: a link (as the last component), a FIFO or a
/// device is refused without a read, so that a crafted run directory cannot make a reader
/// follow it out of the run or wait forever.
pub fn open_regular(path: &Path) -> io::Result<File> {
    let mut options = std::fs::OpenOptions::new();
    options.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        // Opening a FIFO without O_NONBLOCK waits for a writer; on a regular file it is moot.
        options.custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK);
    }
    let file = options.open(path).map_err(|e| {
        #[cfg(unix)]
        if e.raw_os_error() == Some(libc::ELOOP) {
            return io::Error::new(
                io::ErrorKind::InvalidInput,
                "a symbolic link, not a regular file",
            );
        }
        e
    })?;
    if !file.metadata()?.is_file() {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            "not a regular file (a FIFO, a device or a directory)",
        ));
    }
    Ok(file)
}

/// The text of the regular file at `path` ([`open_regular`]).
pub fn read_text(path: &Path) -> io::Result<String> {
    let mut text = String::new();
    open_regular(path)?.read_to_string(&mut text)?;
    Ok(text)
}

/// Size and SHA-256 (hex) of the regular file at `path` ([`open_regular`]).
pub fn digest(path: &Path) -> io::Result<(u64, String)> {
    let mut file = open_regular(path)?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut bytes = 0u64;
    loop {
        let n = file.read(&mut buf)?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
        bytes += n as u64;
    }
    Ok((bytes, hex(&hasher.finalize())))
}

pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// An exclusive lock on a run directory (or on one shard of it), held until dropped. The lock
/// file names its holder, so that a second writer is told who it is.
pub struct Lock {
    _file: File,
}

impl Lock {
    /// Takes the lock of `path`, created if missing; refused, naming the holder, when another
    /// process holds it. `what` says what the lock guards, for the message.
    pub fn take(path: &Path, what: &str) -> Result<Lock, RunError> {
        Lock::acquire(path, what, false)
    }

    /// Takes the lock of `path`, created if missing, waiting for another process to release
    /// it: for the short critical sections (a merge) that every finishing shard must enter.
    pub fn wait(path: &Path, what: &str) -> Result<Lock, RunError> {
        Lock::acquire(path, what, true)
    }

    fn acquire(path: &Path, what: &str, wait: bool) -> Result<Lock, RunError> {
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .map_err(|e| io_error(Op::Create, path, &e))?;
        if wait {
            file.lock().map_err(|e| io_error(Op::Lock, path, &e))?;
        } else {
            match file.try_lock() {
                Ok(()) => {}
                Err(std::fs::TryLockError::WouldBlock) => {
                    let holder = holder_of(path);
                    return Err(RunError::Busy(format!(
                        "{what} is being written by {holder}; wait for it to finish, or choose another --out"
                    )));
                }
                Err(std::fs::TryLockError::Error(e)) => {
                    return Err(io_error(Op::Lock, path, &e));
                }
            }
        }
        let holder = format!(
            "adaptmc PID {} on host {} (since {})",
            std::process::id(),
            host(),
            super::utc_now()
        );
        file.set_len(0)
            .and_then(|()| file.write_all(holder.as_bytes()))
            .and_then(|()| file.sync_all())
            .map_err(|e| io_error(Op::Write, path, &e))?;
        Ok(Lock { _file: file })
    }
}

/// Who holds the lock at `path`, as its holder wrote it. The holder writes right after it takes
/// the lock, so an empty file is read again for a moment before giving up.
fn holder_of(path: &Path) -> String {
    for _ in 0..50 {
        let text = std::fs::read_to_string(path).unwrap_or_default();
        if !text.trim().is_empty() {
            return text.trim().to_string();
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    "another process".to_string()
}

/// Name of the file naming the latest complete run of a campaign, beside its runs.
pub const LATEST: &str = "latest";

/// Writes `<results>/<campaign>/latest`, naming the complete run `dir`, when `dir` is one of
/// the campaign's run directories (its parent is named after the campaign, as `run` and
/// `nightly` make them). It is a one-line file, replaced atomically, not a symbolic link: Polars
/// and Python globs follow directory links, so `results/**/runs/*.parquet` would read the
/// latest run twice. Every command that takes a run directory reads it ([`resolve_latest`]).
pub fn point_latest(dir: &Path, campaign: &str) -> Result<(), RunError> {
    let (Some(parent), Some(name)) = (dir.parent(), dir.file_name()) else {
        return Ok(());
    };
    if parent.file_name().is_none_or(|p| p != campaign) || name == LATEST {
        return Ok(());
    }
    let text = format!("{}\n", name.to_string_lossy());
    write_atomic(&parent.join(LATEST), text.as_bytes())
}

/// The run directory `path` names: itself, or for a `latest` file, the run it names (a
/// directory beside it).
pub fn resolve_latest(path: &Path) -> Result<PathBuf, String> {
    if path.file_name().is_none_or(|n| n != LATEST) || !path.is_file() {
        return Ok(path.to_path_buf());
    }
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let name = text.trim();
    if name.is_empty() || name.contains(['/', '\\']) || name == ".." {
        return Err(format!(
            "{} should name a run directory beside it, but holds {text:?}",
            path.display()
        ));
    }
    Ok(path.with_file_name(name))
}

/// This machine's host name.
pub fn host() -> String {
    gethostname::gethostname().to_string_lossy().into_owned()
}

/// Creates a fresh directory at `base`, or at `base-2`, `base-3`, ... when that exists: the
/// creation itself decides, so two runs started in the same millisecond never share one.
pub fn claim_fresh(base: &Path) -> Result<PathBuf, RunError> {
    if let Some(parent) = base.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| io_error(Op::Create, parent, &e))?;
    }
    for k in 1u32.. {
        let candidate = if k == 1 {
            base.to_path_buf()
        } else {
            PathBuf::from(format!("{}-{k}", base.display()))
        };
        match std::fs::create_dir(&candidate) {
            Ok(()) => return Ok(candidate),
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(io_error(Op::Create, &candidate, &e)),
        }
    }
    unreachable!("some suffix is free")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_is_refused_with_the_holders_pid_and_host() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(".lock");
        let held = Lock::take(&path, "the run").unwrap();
        let refused = Lock::take(&path, "the run").err().expect("refused");
        let text = refused.to_string();
        assert!(
            text.contains(&format!("PID {}", std::process::id())),
            "{text}"
        );
        assert!(text.contains(&host()), "{text}");
        drop(held);
        Lock::take(&path, "the run").expect("free once dropped");
    }

    #[test]
    fn atomic_writes_leave_no_temporary_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.json");
        write_atomic(&path, b"one").unwrap();
        write_atomic(&path, b"two").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"two");
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1);
    }

    #[test]
    fn the_hash_of_a_written_file_is_the_hash_of_its_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f");
        let mut f = HashingFile::create(&path).unwrap();
        f.write_all(b"abc").unwrap();
        let (bytes, sha) = f.finish().unwrap();
        assert_eq!(bytes, 3);
        // SHA-256("abc"), FIPS 180-2's example.
        assert_eq!(
            sha,
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        assert_eq!(digest(&path).unwrap(), (3, sha));
    }

    #[test]
    fn fresh_directories_never_collide() {
        let dir = tempfile::tempdir().unwrap();
        let base = dir.path().join("run");
        let claimed: Vec<PathBuf> = (0..5).map(|_| claim_fresh(&base).unwrap()).collect();
        let unique: std::collections::BTreeSet<_> = claimed.iter().collect();
        assert_eq!(unique.len(), 5);
        assert_eq!(claimed[1], dir.path().join("run-2"));
    }
}
