//! The inputs a user names, expanded to the inputs reviewed: a folder that holds inspection
//! videos (at any depth) stands for its videos, a manifest (a `.txt`/`.lst` file whose lines all
//! name videos) for the videos it lists; a folder of images, an image list, an image or a video
//! stays one input, as before. The same file named twice (or reached twice) is reviewed once.

use std::path::{Path, PathBuf};

use super::stills::natural_cmp;
use super::{has_extension, is_image_file, is_list_file, IngestError};

/// File extensions taken for videos when a folder is walked or a manifest is told from an
/// image list (any file given by name is opened whatever its extension).
pub const VIDEO_EXTENSIONS: &[&str] =
    &["mp4", "m4v", "mov", "mkv", "webm", "avi", "ts", "m2ts", "mts", "mpg", "mpeg", "mxf", "wmv", "flv", "3gp", "ogv", "dv"];

pub fn is_video_file(path: &Path) -> bool {
    has_extension(path, VIDEO_EXTENSIONS)
}

/// What the named inputs expand to.
#[derive(Debug, Default)]
pub struct Expanded {
    /// The inputs to review, in the order named; a folder's videos in natural order of their
    /// paths below it.
    pub inputs: Vec<PathBuf>,
    /// Parts of the named folders that could not be read (each names its path): the rest is
    /// reviewed, and the run ends as a run with failed inputs.
    pub errors: Vec<IngestError>,
    /// What was found and left out, said to the user (images beside an archive's videos, a
    /// file reached twice, hidden folders).
    pub notes: Vec<String>,
}

/// Expands `named` (see the module's comment). Paths that do not exist are kept, for the
/// review to report with the others.
pub fn expand(named: &[PathBuf]) -> Expanded {
    let mut out = Expanded::default();
    // Canonical path → the path it was first named by (an archive can hold thousands).
    let mut seen: std::collections::HashMap<PathBuf, PathBuf> = std::collections::HashMap::new();
    let mut push = |out: &mut Expanded, p: PathBuf| {
        let canonical = std::fs::canonicalize(&p).unwrap_or_else(|_| p.clone());
        if let Some(first) = seen.get(&canonical) {
            out.notes.push(format!("{} is {} again: reviewed once", p.display(), first.display()));
            return;
        }
        seen.insert(canonical, p.clone());
        out.inputs.push(p);
    };
    for p in named {
        if p.is_dir() {
            let found = walk(p, &mut out);
            if found.is_empty() {
                push(&mut out, p.clone()); // a folder of images (or nothing: the review says so)
            }
            for v in found {
                push(&mut out, v);
            }
        } else if is_list_file(p) {
            match manifest(p) {
                Some(videos) => videos.into_iter().for_each(|v| push(&mut out, v)),
                None => push(&mut out, p.clone()),
            }
        } else {
            push(&mut out, p.clone());
        }
    }
    out
}

/// The videos below `dir` (hidden entries skipped, symlinked folders not followed), in natural
/// order of their paths; unreadable parts go to `out.errors`, images found to a note.
fn walk(dir: &Path, out: &mut Expanded) -> Vec<PathBuf> {
    let mut videos = Vec::new();
    let mut image_dirs: Vec<PathBuf> = Vec::new();
    let mut images = 0usize;
    let mut hidden = 0usize;
    let walker = walkdir::WalkDir::new(dir).follow_links(false).into_iter().filter_entry(|e| {
        let keep = e.depth() == 0 || !e.file_name().to_string_lossy().starts_with('.');
        if !keep {
            hidden += 1;
        }
        keep
    });
    for entry in walker {
        let entry = match entry {
            Ok(e) => e,
            Err(e) => {
                let path = e.path().unwrap_or(dir).to_owned();
                let source = e.into_io_error().unwrap_or_else(|| std::io::Error::other("a symbolic link loop"));
                out.errors.push(IngestError::Io { path, source });
                continue;
            }
        };
        // A symbolic link to a file is the file; to a folder, not walked.
        let is_file = entry.file_type().is_file() || (entry.path_is_symlink() && entry.path().is_file());
        if !is_file {
            continue;
        }
        let p = entry.into_path();
        if is_video_file(&p) {
            videos.push(p);
        } else if is_image_file(&p) {
            images += 1;
            let parent = p.parent().unwrap_or(dir).to_owned();
            if !image_dirs.contains(&parent) {
                image_dirs.push(parent);
            }
        }
    }
    videos.sort_by(|a, b| {
        let rel = |p: &Path| p.strip_prefix(dir).unwrap_or(p).to_string_lossy().into_owned();
        natural_cmp(&rel(a), &rel(b))
    });
    if !videos.is_empty() && images > 0 {
        let mut dirs: Vec<String> = image_dirs.iter().take(3).map(|d| d.display().to_string()).collect();
        if image_dirs.len() > 3 {
            dirs.push("…".into());
        }
        out.notes.push(format!(
            "{}: {images} images in {} folders ({}) are not reviewed with its videos; name such a folder as an input of its own to review its images",
            dir.display(),
            image_dirs.len(),
            dirs.join(", ")
        ));
    }
    if !videos.is_empty() && hidden > 0 {
        out.notes.push(format!("{}: {hidden} hidden files or folders (names starting with '.') skipped", dir.display()));
    }
    videos
}

/// The videos a list file names, when every line that names something names a video
/// (relative paths from the list's folder); `None` for an image list or an unreadable file
/// (left to the stills reader, which says what is wrong with it).
fn manifest(list: &Path) -> Option<Vec<PathBuf>> {
    let text = std::fs::read_to_string(list).ok()?;
    let base = list.parent().unwrap_or(Path::new("."));
    let entries: Vec<PathBuf> =
        text.lines().map(str::trim).filter(|l| !l.is_empty() && !l.starts_with('#')).map(|l| base.join(l)).collect();
    (!entries.is_empty() && entries.iter().all(|p| is_video_file(p))).then_some(entries)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn touch(p: &Path) {
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, b"x").unwrap();
    }

    #[test]
    fn a_folder_of_videos_is_walked_in_natural_order_and_images_are_noted() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("archive");
        for f in [
            "2019/dive10/video.mp4",
            "2019/dive2/video.MOV",
            "2019/dive2/notes.txt",
            "2020/d1.mkv",
            ".trash/old.mp4",
            "2020/stills/f1.jpg",
            "2020/stills/f2.jpg",
        ] {
            touch(&a.join(f));
        }
        let e = expand(std::slice::from_ref(&a));
        let rel: Vec<String> = e.inputs.iter().map(|p| p.strip_prefix(&a).unwrap().display().to_string()).collect();
        assert_eq!(rel, ["2019/dive2/video.MOV", "2019/dive10/video.mp4", "2020/d1.mkv"]);
        assert!(e.errors.is_empty(), "{:?}", e.errors);
        assert!(e.notes.iter().any(|n| n.contains("2 images in 1 folders") && n.contains("stills")), "{:?}", e.notes);
        assert!(e.notes.iter().any(|n| n.contains("1 hidden")), "{:?}", e.notes);
    }

    #[test]
    fn folders_of_images_lists_and_missing_paths_stay_one_input() {
        let dir = tempfile::tempdir().unwrap();
        let stills = dir.path().join("stills");
        touch(&stills.join("a.png"));
        let list = dir.path().join("images.txt");
        std::fs::write(&list, "stills/a.png\n").unwrap();
        let missing = dir.path().join("nowhere.mp4");
        let e = expand(&[stills.clone(), list.clone(), missing.clone()]);
        assert_eq!(e.inputs, [stills, list, missing]);
        assert!(e.notes.is_empty() && e.errors.is_empty());
    }

    #[test]
    fn a_manifest_lists_videos_and_a_file_named_twice_is_reviewed_once() {
        let dir = tempfile::tempdir().unwrap();
        let v1 = dir.path().join("x/one.mp4");
        let v2 = dir.path().join("two.ts");
        touch(&v1);
        touch(&v2);
        let m = dir.path().join("manifest.txt");
        std::fs::write(&m, "# survey 2019\nx/one.mp4\n\n two.ts \n").unwrap();
        let e = expand(&[m, v1.clone(), dir.path().join("x")]);
        assert_eq!(e.inputs, [dir.path().join("x/one.mp4"), dir.path().join("two.ts")]);
        assert_eq!(e.notes.len(), 2, "{:?}", e.notes);
        assert!(e.notes[0].contains("reviewed once"));
    }

    #[test]
    fn an_unreadable_subfolder_is_an_error_naming_it_and_the_rest_is_found() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        touch(&dir.path().join("ok/a.mp4"));
        let locked = dir.path().join("locked");
        touch(&locked.join("b.mp4"));
        std::fs::set_permissions(&locked, std::fs::Permissions::from_mode(0o000)).unwrap();
        // A symbolic link loop is not followed.
        std::os::unix::fs::symlink(dir.path(), dir.path().join("ok/loop")).unwrap();
        let e = expand(&[dir.path().to_owned()]);
        std::fs::set_permissions(&locked, std::fs::Permissions::from_mode(0o755)).unwrap();
        assert!(e.inputs.contains(&dir.path().join("ok/a.mp4")));
        assert!(e.inputs.iter().all(|p| !p.to_string_lossy().contains("loop")), "{:?}", e.inputs);
        // (root reads any folder: then the locked one is found too)
        if e.inputs.len() == 1 {
            assert!(e.errors.iter().any(|x| x.to_string().starts_with(&locked.display().to_string())), "{:?}", e.errors);
        }
    }
}
