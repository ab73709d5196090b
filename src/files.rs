//! Files the tool writes and checks: whole-file writes that a reader never sees half done, and
//! SHA-256 content hashes (of inputs and model files, recorded in the report).

use std::io::{Read, Write};
use std::path::Path;

use sha2::Digest;

/// Writes `bytes` to `path` so that a reader sees the old file or the new one, never half of
/// one: a temporary file in the same folder, flushed to disk, then renamed over `path`. The
/// folder is created if missing.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    std::fs::create_dir_all(folder_of(path))?;
    rename_over(path, bytes, true)
}

/// Writes `bytes` to `path` by a new file renamed over it, without waiting for the disk: never
/// through a symlink at `path` (the rename replaces the link), and never half a file under the
/// name. For the many small files of a report (crops, views) where [`write_atomic`]'s flush to
/// disk of each would cost more than the file.
pub fn write_replacing(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    rename_over(path, bytes, false)
}

/// The folder a file at `path` is in (`.` for a bare name).
fn folder_of(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// A temporary file beside `path` with `bytes`, flushed to disk if `sync`, renamed over `path`.
fn rename_over(path: &Path, bytes: &[u8], sync: bool) -> std::io::Result<()> {
    let mut tmp = tempfile::NamedTempFile::new_in(folder_of(path))?;
    tmp.write_all(bytes)?;
    if sync {
        tmp.as_file().sync_all()?;
    }
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

/// Creates (or truncates) the file at `path` for writing without ever writing through a
/// symlink: a symlink planted there is removed (the link, not what it points to) and the file
/// is opened with `O_NOFOLLOW`, so a link put back in between is an error, not a write into
/// someone else's file. For files appended as a run goes; whole files use [`write_atomic`]
/// (a rename replaces a link too).
pub fn create_file_nofollow(path: &Path) -> std::io::Result<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt;
    unlink_if_symlink(path)?;
    std::fs::OpenOptions::new().write(true).create(true).truncate(true).custom_flags(libc::O_NOFOLLOW).open(path)
}

/// Makes `dir` a real folder: a symlink in its place is removed first (so nothing the tool
/// writes under it lands where the link pointed), then the folder is created if missing. Its
/// parent must already be one the tool trusts (the report folder, or one made by this).
pub fn create_dir_nofollow(dir: &Path) -> std::io::Result<()> {
    unlink_if_symlink(dir)?;
    match std::fs::create_dir(dir) {
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && std::fs::symlink_metadata(dir)?.is_dir() => Ok(()),
        other => other,
    }
}

fn unlink_if_symlink(path: &Path) -> std::io::Result<()> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => std::fs::remove_file(path),
        _ => Ok(()),
    }
}

/// Size and SHA-256 (hex) of a file, read in 1 MiB pieces; None if it cannot be read.
pub fn sha256_file(path: &Path) -> Option<(u64, String)> {
    let mut f = std::fs::File::open(path).ok()?;
    let mut h = sha2::Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut n = 0u64;
    loop {
        let k = f.read(&mut buf).ok()?;
        if k == 0 {
            break;
        }
        n += k as u64;
        h.update(&buf[..k]);
    }
    Some((n, hex::encode(h.finalize())))
}

/// SHA-256 of bytes, hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex::encode(sha2::Sha256::digest(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sha256_is_the_standard_digest() {
        // FIPS 180-2's "abc" example.
        assert_eq!(sha256_hex(b"abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("abc");
        std::fs::write(&p, b"abc").unwrap();
        assert_eq!(sha256_file(&p), Some((3, sha256_hex(b"abc"))));
        assert_eq!(sha256_file(&dir.path().join("missing")), None);
    }

    #[test]
    fn an_atomic_write_replaces_the_whole_file_and_leaves_no_temporary_behind() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub").join("out.json");
        write_atomic(&p, b"first, longer text").unwrap();
        write_atomic(&p, b"second").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        let names: Vec<_> = std::fs::read_dir(p.parent().unwrap()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, vec![std::ffi::OsString::from("out.json")], "no temporary file left");
    }
}

/// Serialises a path as text, bytes that are not UTF-8 replaced by U+FFFD: a file name need not
/// be UTF-8, and serde's own `Path` serialisation refuses one that is not.
pub fn lossy_path<S: serde::Serializer>(path: &std::path::Path, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(&path.to_string_lossy())
}

/// The lock file in a report folder (its content: the holder's process id).
pub const LOCK_FILE: &str = ".vip-review.lock";

/// An exclusive advisory lock on a report folder, held while a run writes it (released when
/// dropped, and by the system when the process ends, however it ends): a second run into the
/// same folder fails at once instead of mixing its files with the first's.
#[derive(Debug)]
pub struct FolderLock {
    _file: std::fs::File,
}

/// Why a report folder could not be locked.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    #[error("{}: another vip-review run{} is writing this report folder; wait for it to finish or give another --out", .dir.display(), .holder.map(|p| format!(" (pid {p})")).unwrap_or_default())]
    Held { dir: std::path::PathBuf, holder: Option<u32> },
    #[error("{}: cannot lock the report folder: {source}", .path.display())]
    Io { path: std::path::PathBuf, source: std::io::Error },
}

impl FolderLock {
    /// Locks `dir` (which must exist) for this process, or says which process holds it. The lock
    /// file is opened without following a symlink planted in its place.
    pub fn acquire(dir: &Path) -> Result<Self, LockError> {
        use std::os::unix::fs::OpenOptionsExt;
        let path = dir.join(LOCK_FILE);
        let io = |source| LockError::Io { path: path.clone(), source };
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .custom_flags(libc::O_NOFOLLOW)
            .open(&path)
            .map_err(io)?;
        match file.try_lock() {
            Ok(()) => {
                file.set_len(0).map_err(io)?;
                write!(file, "{}", std::process::id()).map_err(io)?;
                file.flush().map_err(io)?;
                Ok(FolderLock { _file: file })
            }
            Err(std::fs::TryLockError::WouldBlock) => {
                let mut text = String::new();
                let _ = file.read_to_string(&mut text);
                Err(LockError::Held { dir: dir.to_owned(), holder: text.trim().parse().ok() })
            }
            Err(std::fs::TryLockError::Error(e)) => Err(io(e)),
        }
    }
}
