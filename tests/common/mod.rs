//! Fixtures shared by the integration tests: real files made by the crate itself.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use vip_review::progress::Progress;
use vip_review::synth::{self, SynthConfig};

/// A small synthesized dive (video, truth, masks, nav) in a fresh temporary folder.
pub fn synth_clip(seconds: f64, seed: u64, objects: usize, size: (u32, u32), overlay: bool) -> (tempfile::TempDir, SynthConfig) {
    let dir = tempfile::tempdir().expect("temp dir");
    let cfg = SynthConfig { seconds, seed, width: size.0, height: size.1, objects, overlay, ..SynthConfig::default() };
    synth::run(&cfg, dir.path(), &Progress::hidden()).expect("synth runs");
    (dir, cfg)
}

/// A synthetic clip (no overlay) made and copied to `dst` (its folders created), which it
/// returns: archives of videos of different content for the archive tests.
pub fn synth_video_at(dst: &Path, seconds: f64, seed: u64, objects: usize, size: (u32, u32)) -> PathBuf {
    let (clip, _) = synth_clip(seconds, seed, objects, size, false);
    std::fs::create_dir_all(dst.parent().expect("a file in a folder")).unwrap();
    std::fs::copy(clip.path().join("video.mp4"), dst).unwrap();
    dst.to_owned()
}

/// Path of the built `vip-review` binary.
pub fn bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_vip-review"))
}

/// The shipped sample dive played `times` over in one file (`long.mp4` in `dir`), by FFmpeg's
/// concat demuxer without re-encoding: a long review to interrupt.
pub fn sample_repeated(dir: &Path, times: usize) -> PathBuf {
    let sample = concat!(env!("CARGO_MANIFEST_DIR"), "/samples/dive-0001/video.mp4");
    let list = dir.join("list.txt");
    std::fs::write(&list, format!("file '{sample}'\n").repeat(times)).unwrap();
    let long = dir.join("long.mp4");
    let st = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-f", "concat", "-safe", "0", "-i", list.to_str().unwrap(), "-c", "copy", long.to_str().unwrap()])
        .status()
        .unwrap();
    assert!(st.success(), "ffmpeg concat");
    long
}

/// ffprobe's own count of the video frames it reads from `path` (None: it reads none), to
/// check ours against. (A transport stream may list its program's stream twice: the first.)
pub fn ffprobe_frames(path: &Path) -> Option<u64> {
    let o = std::process::Command::new("ffprobe")
        .args(["-v", "quiet", "-count_frames", "-select_streams", "v:0", "-show_entries", "stream=nb_read_frames", "-of", "csv=p=0"])
        .arg(path)
        .output()
        .ok()?;
    String::from_utf8_lossy(&o.stdout).lines().find_map(|l| l.trim().parse().ok()).filter(|&n| n > 0)
}

/// Copies `src` to `dst` keeping only the first `fraction` of its bytes.
pub fn truncate_copy(src: &Path, dst: &Path, fraction: f64) {
    let bytes = std::fs::read(src).unwrap();
    let keep = (bytes.len() as f64 * fraction) as usize;
    std::fs::write(dst, &bytes[..keep]).unwrap();
}

/// Copies `src` to `dst` with `len` bytes at `at` (a fraction of the file) overwritten by
/// pseudo-random garbage.
pub fn corrupt_copy(src: &Path, dst: &Path, at: f64, len: usize) {
    let mut bytes = std::fs::read(src).unwrap();
    let start = (bytes.len() as f64 * at) as usize;
    let mut x: u32 = 0x1234_5678;
    for b in bytes.iter_mut().skip(start).take(len) {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        *b = x as u8;
    }
    std::fs::write(dst, bytes).unwrap();
}

/// A real WAV file (one second of a 440 Hz tone): a media file without video.
pub fn write_wav(path: &Path) {
    let rate = 8000u32;
    let samples: Vec<i16> = (0..rate).map(|i| ((i as f32 * 440.0 * std::f32::consts::TAU / rate as f32).sin() * 8000.0) as i16).collect();
    let data_len = samples.len() as u32 * 2;
    let mut out = Vec::new();
    out.extend_from_slice(b"RIFF");
    out.extend_from_slice(&(36 + data_len).to_le_bytes());
    out.extend_from_slice(b"WAVEfmt ");
    out.extend_from_slice(&16u32.to_le_bytes());
    out.extend_from_slice(&1u16.to_le_bytes()); // PCM
    out.extend_from_slice(&1u16.to_le_bytes()); // mono
    out.extend_from_slice(&rate.to_le_bytes());
    out.extend_from_slice(&(rate * 2).to_le_bytes());
    out.extend_from_slice(&2u16.to_le_bytes());
    out.extend_from_slice(&16u16.to_le_bytes());
    out.extend_from_slice(b"data");
    out.extend_from_slice(&data_len.to_le_bytes());
    for s in samples {
        out.extend_from_slice(&s.to_le_bytes());
    }
    std::fs::write(path, out).unwrap();
}

/// A strict RFC 4180 reader: rows of fields (quoted fields may hold commas, quotes and line
/// breaks); panics on a stray quote.
pub fn parse_csv(text: &str) -> Vec<Vec<String>> {
    let mut rows = Vec::new();
    let mut row = Vec::new();
    let mut field = String::new();
    let mut chars = text.chars().peekable();
    let mut quoted = false;
    let mut was_quoted = false;
    while let Some(c) = chars.next() {
        if quoted {
            match c {
                '"' if chars.peek() == Some(&'"') => {
                    field.push('"');
                    chars.next();
                }
                '"' => quoted = false,
                c => field.push(c),
            }
            continue;
        }
        match c {
            '"' => {
                assert!(field.is_empty() && !was_quoted, "stray quote in {field:?}");
                quoted = true;
                was_quoted = true;
            }
            ',' => {
                row.push(std::mem::take(&mut field));
                was_quoted = false;
            }
            '\n' => {
                row.push(std::mem::take(&mut field));
                rows.push(std::mem::take(&mut row));
                was_quoted = false;
            }
            '\r' => {}
            c => {
                assert!(!was_quoted, "text after a closing quote");
                field.push(c);
            }
        }
    }
    assert!(!quoted, "unterminated quote");
    if !field.is_empty() || !row.is_empty() {
        row.push(field);
        rows.push(row);
    }
    rows
}

/// The rows of a CSV with a header, as maps from column name to value.
pub fn csv_records(text: &str) -> Vec<std::collections::HashMap<String, String>> {
    let rows = parse_csv(text);
    let header = rows[0].clone();
    rows[1..]
        .iter()
        .map(|r| {
            assert_eq!(r.len(), header.len(), "row {r:?} has {} fields, the header {}", r.len(), header.len());
            header.iter().cloned().zip(r.iter().cloned()).collect()
        })
        .collect()
}

/// Path of the built `vip-lab` binary (synth, training, evaluations).
pub fn lab() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_vip-lab"))
}

/// A throwaway PostgreSQL cluster from Debian's `postgresql` package (initdb, pg_ctl), on a
/// Unix socket in its own temporary folder, stopped and removed when dropped. As root (CI) the
/// server runs as the `postgres` user the package creates: PostgreSQL refuses to run as root.
pub struct PgCluster {
    dir: tempfile::TempDir,
    bin: PathBuf,
    as_postgres: bool,
}

impl PgCluster {
    /// Starts one; panics with the package to install when PostgreSQL's server is missing.
    pub fn start() -> Self {
        let bin = postgres_bin().expect(
            "PostgreSQL's server binaries (initdb, pg_ctl) not found: install Debian's postgresql package (scripts/setup.sh --test does)",
        );
        let dir = tempfile::Builder::new().prefix("vip-pg-").tempdir_in("/tmp").unwrap();
        let as_postgres = unsafe { libc::geteuid() } == 0;
        if as_postgres {
            let st = std::process::Command::new("chown").args(["-R", "postgres"]).arg(dir.path()).status().unwrap();
            assert!(st.success(), "chown the cluster's folder to postgres");
        }
        let c = PgCluster { dir, bin, as_postgres };
        let data = c.dir.path().join("data");
        c.run("initdb", &["-D", data.to_str().unwrap(), "-A", "trust", "-U", "vip", "-E", "UTF8", "--no-sync"]);
        let opts = format!("-k {} -c listen_addresses='' -c fsync=off -c max_connections=50", c.dir.path().display());
        let log = c.dir.path().join("log");
        c.run("pg_ctl", &["-D", data.to_str().unwrap(), "-o", &opts, "-l", log.to_str().unwrap(), "-w", "start"]);
        c
    }

    fn run(&self, tool: &str, args: &[&str]) {
        let exe = self.bin.join(tool);
        let mut cmd = if self.as_postgres {
            let mut c = std::process::Command::new("runuser");
            c.args(["-u", "postgres", "--"]).arg(&exe);
            c
        } else {
            std::process::Command::new(&exe)
        };
        let out = cmd.args(args).output().unwrap_or_else(|e| panic!("{}: {e}", exe.display()));
        assert!(out.status.success(), "{tool} {args:?}: {}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    }

    /// The URL of its `postgres` database.
    pub fn url(&self) -> String {
        format!("postgres://vip@localhost/postgres?host={}", self.dir.path().display())
    }

    /// Runs `sql` with psql and returns its unaligned output, one row a line.
    pub fn psql(&self, sql: &str) -> String {
        let out =
            std::process::Command::new("psql").args(["-X", "-At", "-v", "ON_ERROR_STOP=1", "-d", &self.url(), "-c", sql]).output().unwrap();
        assert!(out.status.success(), "psql {sql}: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout).unwrap()
    }
}

impl Drop for PgCluster {
    fn drop(&mut self) {
        let data = self.dir.path().join("data");
        let exe = self.bin.join("pg_ctl");
        let args = ["-D", data.to_str().unwrap(), "-m", "immediate", "-w", "stop"];
        let _ = if self.as_postgres {
            std::process::Command::new("runuser").args(["-u", "postgres", "--"]).arg(&exe).args(args).output()
        } else {
            std::process::Command::new(&exe).args(args).output()
        };
    }
}

/// The folder of PostgreSQL's server binaries: Debian's newest /usr/lib/postgresql/N/bin, or
/// where `initdb` is on the PATH.
fn postgres_bin() -> Option<PathBuf> {
    let mut versions: Vec<(u32, PathBuf)> = std::fs::read_dir("/usr/lib/postgresql")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| Some((e.file_name().to_str()?.parse().ok()?, e.path().join("bin"))))
        .filter(|(_, b): &(u32, PathBuf)| b.join("initdb").is_file())
        .collect();
    versions.sort();
    if let Some((_, b)) = versions.pop() {
        return Some(b);
    }
    std::env::var_os("PATH")?.to_str()?.split(':').map(PathBuf::from).find(|d| d.join("initdb").is_file() && d.join("pg_ctl").is_file())
}
