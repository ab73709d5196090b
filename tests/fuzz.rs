//! Issue 26's fuzz corpus: one synthetic clip in six containers, each mutated many ways
//! (truncated, bytes flipped, a block zeroed, header only, wrong extension) plus odd inputs
//! (empty, a folder, a symlink loop, non-UTF-8 and markup names), all reviewed in one run of
//! the real binary: no panic, no hang, every readable file reviewed with its frames within a few
//! of ffprobe's, every unreadable one named, and the report database whole.

mod common;

use std::ffi::OsString;
use std::os::unix::ffi::OsStringExt;
use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

use vip_review::store::ReportStore;

/// A deterministic byte position generator (no wall clock, no OS randomness).
fn positions(seed: u64, n: usize, len: usize) -> Vec<usize> {
    let mut x = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x as usize) % len
        })
        .collect()
}

#[test]
fn a_corpus_of_damaged_and_odd_inputs_is_reviewed_without_a_panic_or_a_hang() {
    let (dir, _) = common::synth_clip(2.0, 21, 1, (160, 128), false);
    let src = dir.path().join("video.mp4");
    let corpus = dir.path().join("corpus");
    std::fs::create_dir_all(&corpus).unwrap();
    let mut inputs: Vec<PathBuf> = Vec::new();
    let formats: [(&str, &[&str]); 6] = [
        ("mp4", &["-c", "copy"]),
        ("mkv", &["-c", "copy"]),
        ("webm", &["-c:v", "libvpx", "-b:v", "300k", "-deadline", "realtime", "-cpu-used", "8"]),
        ("avi", &["-c:v", "mpeg4", "-q:v", "5"]),
        ("ts", &["-c", "copy"]),
        ("mov", &["-c", "copy"]),
    ];
    for (k, (ext, codec)) in formats.iter().enumerate() {
        let whole = corpus.join(format!("whole.{ext}"));
        let st = Command::new("ffmpeg").args(["-v", "error", "-y", "-i"]).arg(&src).args(*codec).arg(&whole).status().unwrap();
        assert!(st.success(), "{ext}");
        let bytes = std::fs::read(&whole).unwrap();
        let n = bytes.len();
        let mut add = |name: String, data: Vec<u8>| {
            let p = corpus.join(name);
            std::fs::write(&p, data).unwrap();
            inputs.push(p);
        };
        for f in [10, 30, 50, 70, 90] {
            add(format!("cut{f}.{ext}"), bytes[..n * f / 100].to_vec());
        }
        for (i, flips) in [1usize, 100, 1000].into_iter().enumerate() {
            let mut b = bytes.clone();
            for p in positions((k * 10 + i) as u64 + 1, flips, n) {
                b[p] ^= 0xa5;
            }
            add(format!("flip{flips}.{ext}"), b);
        }
        let mut z = bytes.clone();
        let at = n * 4 / 10;
        z[at..(at + 4096).min(n)].fill(0);
        add(format!("zeroed.{ext}"), z);
        add(format!("header-only.{ext}"), bytes[..1024.min(n)].to_vec());
        add(format!("wrong-extension-{ext}.jpg"), bytes.clone());
    }
    // Odd inputs.
    let empty = corpus.join("empty.mp4");
    std::fs::write(&empty, b"").unwrap();
    let folder = corpus.join("a-folder.mp4");
    std::fs::create_dir_all(&folder).unwrap();
    let lp = corpus.join("loop.mp4");
    std::os::unix::fs::symlink(&lp, &lp).unwrap();
    let mut odd = corpus.clone().into_os_string().into_vec();
    odd.extend_from_slice(b"/bad-\xff\xfe.mp4");
    let odd = PathBuf::from(OsString::from_vec(odd));
    std::fs::copy(&src, &odd).unwrap();
    // (Another clip: the same content under a second name would be reviewed once.)
    let (other, _) = common::synth_clip(2.0, 22, 1, (160, 128), false);
    let markup = corpus.join("<b>\"x\" & y<i>.mp4");
    std::fs::copy(other.path().join("video.mp4"), &markup).unwrap();
    inputs.extend([empty, folder, lp, odd, markup]);
    assert!(inputs.len() >= 60, "{} inputs", inputs.len());

    let report = dir.path().join("report");
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.safetensors");
    let data = tempfile::tempdir().unwrap();
    let mut child = Command::new(common::bin())
        .args(&inputs)
        .args(["--out".as_ref(), report.as_os_str()])
        .args(["--model", model, "--no-knowledge", "--every", "2", "-q"])
        .env("XDG_DATA_HOME", data.path())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(600) {
            let _ = child.kill();
            panic!("the review hung: still running after 10 minutes");
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert!(!err.contains("panicked"), "a panic: {err}");
    assert_eq!(status.code(), Some(3), "some inputs are unreadable: exit 3\n{err}");
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(report.join("review.json")).unwrap()).unwrap();
    let reviewed = summary["inputs"].as_array().unwrap();
    // One content is reviewed once (issue 27): a copy under another name is said on stderr.
    let mut seen = std::collections::HashSet::new();
    let inputs: Vec<PathBuf> =
        inputs.into_iter().filter(|p| vip_review::files::sha256_file(p).is_none_or(|(_, h)| seen.insert(h))).collect();
    assert_eq!(reviewed.len(), inputs.len(), "every input has its entry");
    let (mut readable, mut unreadable) = (0, 0);
    for (input, r) in inputs.iter().zip(reviewed) {
        let name = input.file_name().unwrap().to_string_lossy().into_owned();
        let decoded = r["frames_decoded"].as_u64().unwrap();
        match (&r["error"], common::ffprobe_frames(input)) {
            (serde_json::Value::String(e), _) if decoded == 0 => {
                unreadable += 1;
                assert!(err.contains(&name) || err.contains(e.as_str()), "{name}: its error is printed: {e}");
            }
            (_, Some(probe)) => {
                readable += 1;
                assert!(decoded.abs_diff(probe) <= 3.max(probe / 20), "{name}: {decoded} frames read, ffprobe {probe}: {r}");
            }
            (_, None) => {
                readable += 1;
                assert!(decoded > 0, "{name}: {r}");
            }
        }
    }
    // (Which damaged files still yield a frame varies by one or two between machines.)
    assert!(readable >= 27 && unreadable >= 6, "{readable} readable, {unreadable} unreadable");
    let store = ReportStore::open(&report.join("report.sqlite")).unwrap();
    assert_eq!(store.integrity_check().unwrap(), "ok");
    assert_eq!(store.videos().unwrap().len(), inputs.len());
    assert_eq!(store.runs().unwrap()[0].status, "finished");
}
