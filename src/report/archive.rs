//! Archive use of a report folder: what each input's result is keyed by, and what a run does
//! with each input — review it, skip it (done before with the same content and settings), or
//! review it once where the same content is named twice.
//!
//! A result is keyed by the input's content (SHA-256 of the file; for a set of stills, of its
//! images' names and hashes in order) and by the settings that change results
//! (`ReviewConfig::settings_key`). Content keys are cached in the report database with the file's device,
//! inode, size and modification time, so a re-run over an archive reads no file it has hashed
//! before: it skips in the time it takes to `stat` the files.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::files::sha256_hex;
use crate::store::{FileStat, ReportStore, ResultKey, StoreError};

/// What a run does with one input.
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    /// Reviewed: new, changed, reviewed before with other settings, failed before, or
    /// `--force`. `attempt` counts the reviews of this content under these settings, this one
    /// included.
    Review { attempt: i64 },
    /// Done before with the same content and settings: its result (the report's video `video`,
    /// reviewed as `path`) is kept as it is.
    Skip { video: i64, path: String },
    /// The same content as `of`, named earlier in this run: reviewed once, there.
    Repeat { of: PathBuf },
}

/// One input with its keys and what the run does with it.
#[derive(Clone, Debug, PartialEq)]
pub struct Planned {
    pub path: PathBuf,
    /// The content key (none: the input cannot be read; it is reviewed, and fails, again).
    pub content: Option<String>,
    pub settings: String,
    pub action: Action,
}

impl Planned {
    /// What its result is filed under in the report database.
    pub fn result_key(&self) -> ResultKey {
        match &self.content {
            Some(c) => ResultKey::Content(c.clone()),
            None => ResultKey::Path(path_text(&self.path)),
        }
    }
}

/// How an input without a content key is named in the database: its canonical path when it
/// has one, else as given.
pub fn path_text(path: &Path) -> String {
    std::fs::canonicalize(path).unwrap_or_else(|_| path.to_owned()).display().to_string()
}

/// The content key of `path`: of a video file, its SHA-256; of a folder of stills, a list of
/// images or an image, the SHA-256 of each image's file name and SHA-256 in reading order
/// (an image that cannot be read counts by its name). None if `path` cannot be read at all.
pub fn content_key(store: &ReportStore, path: &Path) -> Result<Option<String>, StoreError> {
    let Ok(meta) = std::fs::metadata(path) else { return Ok(None) };
    if !(meta.is_dir() || crate::ingest::is_list_file(path) || crate::ingest::is_image_file(path)) {
        return file_key(store, path);
    }
    let Ok(images) = crate::ingest::collect_stills(path) else { return Ok(None) };
    let mut text = String::from("stills\n");
    for image in &images {
        let name = image.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let key = file_key(store, image)?.unwrap_or_else(|| "-".into());
        text.push_str(&format!("{name}\0{key}\n"));
    }
    Ok(Some(sha256_hex(text.as_bytes())))
}

/// Content keys outside a report (`enqueue`), cached like a report's in a database of their
/// own: `$XDG_CACHE_HOME/vip-review/file-keys.sqlite` (~/.cache/…), so that queueing an archive
/// again reads no file it hashed before.
pub struct KeyCache {
    store: ReportStore,
}

impl KeyCache {
    pub fn open_default() -> Result<Self, StoreError> {
        let base = std::env::var_os("XDG_CACHE_HOME")
            .filter(|v| !v.is_empty())
            .map(std::path::PathBuf::from)
            .or_else(|| std::env::var_os("HOME").map(|h| std::path::PathBuf::from(h).join(".cache")))
            .unwrap_or_else(std::env::temp_dir);
        Ok(KeyCache { store: ReportStore::open(&base.join("vip-review").join("file-keys.sqlite"))? })
    }

    /// [`content_key`], with this cache.
    pub fn content_key(&self, path: &Path) -> Result<Option<String>, StoreError> {
        content_key(&self.store, path)
    }
}

/// A file's SHA-256, from the cache when the file is the one it was computed from.
fn file_key(store: &ReportStore, path: &Path) -> Result<Option<String>, StoreError> {
    use std::os::unix::ffi::OsStrExt;
    let Ok(canonical) = std::fs::canonicalize(path) else { return Ok(None) };
    let Some(stat) = file_stat(&canonical) else { return Ok(None) };
    let name = canonical.as_os_str().as_bytes();
    if let Some(k) = store.file_key(name, &stat)? {
        return Ok(Some(k));
    }
    let Some((_, hash)) = crate::files::sha256_file(&canonical) else { return Ok(None) };
    // A file that changed while it was read is not cached (the next run reads it again).
    if file_stat(&canonical) == Some(stat) {
        store.put_file_key(name, &stat, &hash)?;
    }
    Ok(Some(hash))
}

fn file_stat(path: &Path) -> Option<FileStat> {
    use std::os::unix::fs::MetadataExt;
    let m = std::fs::metadata(path).ok().filter(|m| m.is_file())?;
    Some(FileStat {
        device: m.dev() as i64,
        inode: m.ino() as i64,
        bytes: m.len() as i64,
        mtime_ns: m.mtime().saturating_mul(1_000_000_000).saturating_add(m.mtime_nsec()),
    })
}

/// What to do with each input, in order: `settings(i)` is the settings key of input `i`;
/// `force` reviews even what is done.
pub fn plan(store: &ReportStore, inputs: &[PathBuf], settings: &dyn Fn(usize) -> String, force: bool) -> Result<Vec<Planned>, StoreError> {
    let mut first: HashMap<String, PathBuf> = HashMap::new();
    let mut planned = Vec::with_capacity(inputs.len());
    for (i, path) in inputs.iter().enumerate() {
        let content = content_key(store, path)?;
        let settings = settings(i);
        if let Some(c) = &content {
            if let Some(of) = first.get(c) {
                planned.push(Planned { path: path.clone(), content, settings, action: Action::Repeat { of: of.clone() } });
                continue;
            }
            first.insert(c.clone(), path.clone());
        }
        let mut p = Planned { path: path.clone(), content, settings, action: Action::Review { attempt: 1 } };
        let rows = store.videos_keyed(&p.result_key())?;
        let same = |v: &&crate::store::VideoRow| v.settings_key.as_deref() == Some(p.settings.as_str());
        p.action = match rows.iter().rev().find(|v| v.status == "done" && same(v)) {
            Some(v) if !force => Action::Skip { video: v.id, path: v.path.clone() },
            _ => Action::Review { attempt: rows.iter().rev().find(|v| v.status != "done" && same(v)).map_or(1, |v| v.attempts + 1) },
        };
        planned.push(p);
    }
    Ok(planned)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::VideoRow;

    #[test]
    fn keys_are_cached_by_file_identity_and_a_changed_file_is_hashed_again() {
        let dir = tempfile::tempdir().unwrap();
        let store = ReportStore::open(&dir.path().join("r.sqlite")).unwrap();
        let v = dir.path().join("a.mp4");
        std::fs::write(&v, b"first").unwrap();
        let k1 = content_key(&store, &v).unwrap().unwrap();
        assert_eq!(k1, sha256_hex(b"first"));
        // The cache answers for the same file (shown by a planted key).
        use std::os::unix::ffi::OsStrExt;
        let canon = std::fs::canonicalize(&v).unwrap();
        let stat = file_stat(&canon).unwrap();
        store.put_file_key(canon.as_os_str().as_bytes(), &stat, "planted").unwrap();
        assert_eq!(content_key(&store, &v).unwrap().as_deref(), Some("planted"));
        // A rewrite (other size) is read again.
        std::fs::write(&v, b"second, longer").unwrap();
        assert_eq!(content_key(&store, &v).unwrap(), Some(sha256_hex(b"second, longer")));
        assert_eq!(content_key(&store, &dir.path().join("missing.mp4")).unwrap(), None);
        // A folder of stills: its images' names and contents.
        let stills = dir.path().join("stills");
        std::fs::create_dir(&stills).unwrap();
        std::fs::write(stills.join("img1.png"), b"x").unwrap();
        let s1 = content_key(&store, &stills).unwrap().unwrap();
        std::fs::write(stills.join("img2.png"), b"y").unwrap();
        let s2 = content_key(&store, &stills).unwrap().unwrap();
        assert_ne!(s1, s2);
    }

    #[test]
    fn done_with_the_same_settings_is_skipped_failed_is_retried_and_repeats_are_reviewed_once() {
        let dir = tempfile::tempdir().unwrap();
        let store = ReportStore::open(&dir.path().join("r.sqlite")).unwrap();
        let run = store.begin_run("t", "2026-12-19T00:00:00Z", "{}", "[]").unwrap();
        let files: Vec<PathBuf> = (0..4).map(|i| dir.path().join(format!("v{i}.mp4"))).collect();
        for (i, f) in files.iter().enumerate() {
            std::fs::write(f, format!("video {}", i.min(2))).unwrap(); // v3 has v2's content
        }
        let key = |i: usize| sha256_hex(format!("video {i}").as_bytes());
        let row = |i: usize, status: &str, settings: &str, attempts: i64| VideoRow {
            run_id: run,
            path: files[i].display().to_string(),
            content_sha256: Some(key(i)),
            status: status.into(),
            settings_key: Some(settings.into()),
            attempts,
            ..Default::default()
        };
        let done = store.add_video(&row(0, "done", "S", 1)).unwrap();
        store.add_video(&row(1, "failed", "S", 2)).unwrap();
        store.add_video(&row(2, "done", "other", 1)).unwrap();
        let p = plan(&store, &files, &|_| "S".into(), false).unwrap();
        assert_eq!(p[0].action, Action::Skip { video: done, path: files[0].display().to_string() });
        assert_eq!(p[1].action, Action::Review { attempt: 3 });
        assert_eq!(p[2].action, Action::Review { attempt: 1 }, "other settings");
        assert_eq!(p[3].action, Action::Repeat { of: files[2].clone() });
        let forced = plan(&store, &files, &|_| "S".into(), true).unwrap();
        assert_eq!(forced[0].action, Action::Review { attempt: 1 });
    }

    #[test]
    fn settling_keeps_the_latest_done_result_and_the_errors_of_the_others() {
        let dir = tempfile::tempdir().unwrap();
        let store = ReportStore::open(&dir.path().join("r.sqlite")).unwrap();
        let run = store.begin_run("t", "2026-12-19T00:00:00Z", "{}", "[]").unwrap();
        let row = |status: &str, error: Option<&str>| VideoRow {
            run_id: run,
            path: "a.mp4".into(),
            content_sha256: Some("K".into()),
            status: status.into(),
            error: error.map(str::to_string),
            attempts: 1,
            ..Default::default()
        };
        let failed = store.add_video(&row("failed", Some("interrupted: killed"))).unwrap();
        let obj = crate::store::ObjectRow { id: 1, video_id: failed, folder: crate::store::object_folder(1), ..Default::default() };
        store.add_object(&obj, &[crate::store::DetectionRow::default()], &[], &[]).unwrap();
        let done = store.add_video(&row("done", None)).unwrap();
        let key = ResultKey::Content("K".into());
        let s = store.settle(&key).unwrap();
        assert_eq!(s.videos, vec![failed]);
        assert_eq!(s.object_folders, vec!["objects/00001".to_string()]);
        let left = store.videos_keyed(&key).unwrap();
        assert_eq!(left.len(), 1);
        assert_eq!(left[0].id, done);
        assert_eq!(left[0].earlier_errors.as_deref(), Some("interrupted: killed"));
        assert!(store.objects().unwrap().is_empty() && store.detections(1).unwrap().is_empty());
        assert_eq!(store.settle(&key).unwrap(), crate::store::Settled::default(), "nothing more to settle");
    }
}
