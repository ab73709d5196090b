//! Property tests (issue 26): random and mutated bytes fed to the readers of files a user
//! hands over besides the footage — navigation logs (CSV, NMEA 0183, SRT), image lists with
//! their images, and class libraries. Whatever the bytes: never a panic, and either a result
//! that holds what it promises or an error that names the file.
//!
//! The generator's seed is fixed (`PROPTEST_CASES` raises the count), so a run is the same on
//! every machine; a failure prints the smallest input proptest shrank it to.

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

use vip_review::ingest::{self, IngestOptions};
use vip_review::judge::features::object_features;
use vip_review::judge::knowledge::{Knowledge, KnowledgeSettings, Policy};
use vip_review::judge::stop_rule::StopRule;
use vip_review::nav::NavLog;
use vip_review::store::{KnowledgeStore, StoredCrop};
use vip_review::track::CROP_SIZE;

fn config(cases: u32) -> Config {
    let cases = std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(cases);
    Config { cases, rng_seed: RngSeed::Fixed(0x5649_5052), failure_persistence: None, ..Config::default() }
}

/// One change to a file's bytes; positions are taken modulo the length.
#[derive(Clone, Debug)]
enum Edit {
    Set(usize, u8),
    Insert(usize, Vec<u8>),
    Remove(usize, usize),
    Cut(usize),
}

/// Bytes that mean something to the formats read here, mixed with any byte.
fn telling_byte() -> impl Strategy<Value = u8> {
    prop_oneof![any::<u8>(), prop::sample::select(b",;\t\n\r\"#$*-+.:=0123456789eEnN[]()>".to_vec()),]
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        3 => (any::<usize>(), telling_byte()).prop_map(|(i, b)| Edit::Set(i, b)),
        2 => (any::<usize>(), prop::collection::vec(telling_byte(), 1..12)).prop_map(|(i, v)| Edit::Insert(i, v)),
        2 => (any::<usize>(), 1usize..64).prop_map(|(i, n)| Edit::Remove(i, n)),
        1 => any::<usize>().prop_map(Edit::Cut),
    ]
}

fn apply(mut bytes: Vec<u8>, edits: &[Edit]) -> Vec<u8> {
    for e in edits {
        let at = |i: usize, len: usize| i % (len + 1);
        match e {
            Edit::Set(i, b) if !bytes.is_empty() => {
                let i = i % bytes.len();
                bytes[i] = *b;
            }
            Edit::Set(..) => {}
            Edit::Insert(i, v) => {
                let i = at(*i, bytes.len());
                bytes.splice(i..i, v.iter().copied());
            }
            Edit::Remove(i, n) => {
                let i = at(*i, bytes.len());
                let end = (i + n).min(bytes.len());
                bytes.drain(i..end);
            }
            Edit::Cut(i) => {
                let i = at(*i, bytes.len());
                bytes.truncate(i);
            }
        }
    }
    bytes
}

/// An error's message must start with the file it is about, and say something after it.
fn names(message: &str, paths: &[&Path]) -> Result<(), TestCaseError> {
    let named = paths.iter().any(|p| {
        let p = p.display().to_string();
        message.starts_with(&p) && message.len() > p.len() + 2
    });
    prop_assert!(named, "the error does not start with the file it is about: {message}");
    Ok(())
}

fn nmea_sentence(body: &str) -> String {
    let sum = body.bytes().fold(0u8, |a, b| a ^ b);
    format!("${body}*{sum:02X}\n")
}

/// Logs of each format that read as they are.
fn nav_logs() -> Vec<(&'static str, Vec<u8>)> {
    let csv = "# ROV log\ntime_s,latitude,longitude,depth_m,heading_deg\n0,57.1,2.5,120.5,90\n1.5,57.1001,2.5002,120.7,91\n3,57.1002,2.5004,,92\n";
    let wall = "date;time;lat;lon;depth\n2026-06-01;08:00:00;57.1;-2.5;100\n2026-06-01;08:00:02.5;57.1;-2.5001;101\n";
    let mut nmea = String::new();
    for body in [
        "GPZDA,080000.00,01,06,2026,00,00",
        "GPGGA,080000.00,5706.000,N,00230.000,W,1,08,0.9,0.0,M,,,,",
        "SDDPT,120.5,0.0",
        "HEHDT,91.0,T",
        "GPRMC,080001.00,A,5706.001,N,00230.002,W,0.5,91.0,010626,,,A",
        "GPGGA,080002.00,5706.002,N,00230.004,W,1,08,0.9,0.0,M,,,,",
    ] {
        nmea.push_str(&nmea_sentence(body));
    }
    let srt = "1\n00:00:00,000 --> 00:00:01,000\n[latitude: 57.1] [longitude: 2.5] [depth: 120]\n\n2\n00:00:01,000 --> 00:00:02,000\nGPS(2.5001, 57.1001, 0) heading=90\n\n";
    vec![("log.csv", csv.into()), ("wall.csv", wall.into()), ("log.nmea", nmea.into_bytes()), ("log.srt", srt.into())]
}

/// Reads `bytes` as a navigation log and checks what came of it.
fn check_nav(path: &Path, bytes: &[u8], start: Option<f64>) -> Result<(), TestCaseError> {
    std::fs::write(path, bytes).unwrap();
    match NavLog::read(path, start, 7.5) {
        Ok(log) => {
            prop_assert!(!log.samples.is_empty());
            for s in &log.samples {
                prop_assert!(s.t.is_finite() && s.latitude.is_finite() && s.longitude.is_finite(), "{s:?}");
                prop_assert!((-90.0..=90.0).contains(&s.latitude) && (-180.0..=180.0).contains(&s.longitude), "{s:?}");
                prop_assert!(s.depth_m.is_none_or(f64::is_finite) && s.heading_deg.is_none_or(f64::is_finite), "{s:?}");
            }
            prop_assert!(log.samples.windows(2).all(|w| w[0].t <= w[1].t), "not in time order");
            let times = log.samples.iter().flat_map(|s| [s.t, s.t + 0.25, s.t - 8.0]);
            for t in times.chain([f64::NEG_INFINITY, -1.0, 0.0, 1e12, f64::NAN, f64::INFINITY]) {
                if let Ok(fix) = log.at(t) {
                    prop_assert!(fix.latitude.is_finite() && fix.longitude.is_finite());
                    prop_assert!(fix.heading_deg.is_none_or(|h| h.is_finite()));
                }
            }
        }
        Err(e) => names(&e.to_string(), &[path])?,
    }
    Ok(())
}

#[test]
fn navigation_logs_mutated_or_random_never_panic_and_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let logs = nav_logs();
    // The unmutated logs read (so that the mutations start from real content).
    for (name, bytes) in &logs {
        let start = (name.starts_with("wall") || name.ends_with(".nmea")).then_some(1_780_300_800.0);
        let log = NavLog::read(&write(dir.path(), name, bytes), start, 7.5).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(log.samples.len() >= 2, "{name}: {} samples", log.samples.len());
    }
    let strategy = (0..logs.len(), prop::collection::vec(edit(), 1..12), any::<bool>());
    proptest!(config(384), |((which, edits, with_start) in strategy)| {
        let (name, bytes) = &logs[which];
        let mutated = apply(bytes.clone(), &edits);
        check_nav(&dir.path().join(name), &mutated, with_start.then_some(1_780_300_800.0))?;
    });
    proptest!(config(128), |(bytes in prop::collection::vec(any::<u8>(), 0..600), with_start in any::<bool>())| {
        check_nav(&dir.path().join("random.log"), &bytes, with_start.then_some(0.0))?;
    });
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// A small picture as PNG and JPEG bytes.
fn images() -> (Vec<u8>, Vec<u8>) {
    let img = image::RgbImage::from_fn(48, 32, |x, y| image::Rgb([(x * 5) as u8, (y * 7) as u8, ((x + y) * 3) as u8]));
    let encode = |format| {
        let mut out = std::io::Cursor::new(Vec::new());
        img.write_to(&mut out, format).unwrap();
        out.into_inner()
    };
    (encode(image::ImageFormat::Png), encode(image::ImageFormat::Jpeg))
}

/// Opens `list` as the review does and reads every frame it gives.
fn check_stills(list: &Path, images: &[&Path]) -> Result<(), TestCaseError> {
    let mut named: Vec<&Path> = vec![list];
    named.extend_from_slice(images);
    let opts = IngestOptions::default();
    match ingest::open(list, &opts) {
        Ok(mut src) => {
            let (w, h) = (src.info().out_width, src.info().out_height);
            let mut frames = 0u64;
            loop {
                match src.next_frame() {
                    Ok(Some(f)) => {
                        prop_assert_eq!(f.rgb.len(), (w * h * 3) as usize);
                        frames += 1;
                    }
                    Ok(None) => break,
                    // Nothing readable in the list: named by the list.
                    Err(e) => {
                        names(&e.to_string(), &[list])?;
                        break;
                    }
                }
                prop_assert!(frames <= 64, "more frames than the list has lines");
            }
            // Every image not read is counted and named in the damage.
            let damage = src.damage();
            prop_assert_eq!(frames + damage.missing_frames, src.info().frames_expected.unwrap());
        }
        Err(e) => {
            // An image list may name any path, so the error may be about any of them: it
            // must start with a path.
            let m = e.to_string();
            let starts_with_path = named.iter().any(|p| m.starts_with(&p.display().to_string())) || m.starts_with('/');
            prop_assert!(starts_with_path, "the error does not name a file: {m}");
        }
    }
    Ok(())
}

#[test]
fn image_lists_and_their_images_mutated_never_panic_and_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let (png, jpeg) = images();
    let a = write(dir.path(), "a.png", &png);
    let b = write(dir.path(), "b.jpg", &jpeg);
    let list_text = b"# transect 7\na.png\n\nb.jpg\n  a.png  \n".to_vec();
    let list = write(dir.path(), "list.txt", &list_text);
    let mut src = ingest::open(&list, &IngestOptions::default()).unwrap();
    let mut n = 0;
    while src.next_frame().unwrap().is_some() {
        n += 1;
    }
    assert_eq!(n, 3, "the unmutated list reads whole");

    // The list mutated (lines gone, joined, paths changed, bytes that are not UTF-8).
    proptest!(config(192), |(edits in prop::collection::vec(edit(), 1..10))| {
        std::fs::write(&list, apply(list_text.clone(), &edits)).unwrap();
        check_stills(&list, &[&a, &b])?;
    });
    // The images mutated (headers, sizes, compressed data), the list whole.
    std::fs::write(&list, &list_text).unwrap();
    proptest!(config(192), |(png_edits in prop::collection::vec(edit(), 0..6), jpeg_edits in prop::collection::vec(edit(), 0..6))| {
        std::fs::write(&a, apply(png.clone(), &png_edits)).unwrap();
        std::fs::write(&b, apply(jpeg.clone(), &jpeg_edits)).unwrap();
        check_stills(&list, &[&a, &b])?;
    });
}

fn policy() -> Policy {
    Policy::Drqn(StopRule::shipped().unwrap())
}

/// A library of three classes, two crops each, as a review leaves it.
fn library(path: &Path) -> Vec<u8> {
    drop(Knowledge::open(Some(path), policy(), KnowledgeSettings::default()).unwrap());
    let store = KnowledgeStore::open(path).unwrap();
    for k in 0..3u8 {
        let crops: Vec<StoredCrop> = (0..2u8)
            .map(|j| {
                let rgb: Vec<u8> = (0..CROP_SIZE * CROP_SIZE * 3).map(|i| (i as u8).wrapping_mul(k + 1).wrapping_add(j * 40)).collect();
                let box_size = [0.05 + 0.02 * k as f64, 0.08];
                StoredCrop {
                    object_key: format!("dive.mp4#{k}"),
                    width: CROP_SIZE as u32,
                    height: CROP_SIZE as u32,
                    features: object_features(&rgb, box_size),
                    rgb,
                    video: Some("dive.mp4".into()),
                    frame_index: Some(10 * k as u64 + j as u64),
                    time_s: Some(k as f64),
                    box_size: Some(box_size),
                }
            })
            .collect();
        store.add_numbered_class("kind", "2026-06-01T08:00:00Z", Some("dive.mp4"), Some(1.0), &crops).unwrap();
    }
    drop(store);
    assert!(!path.with_extension("sqlite-wal").exists() || std::fs::metadata(path.with_extension("sqlite-wal")).unwrap().len() == 0);
    std::fs::read(path).unwrap()
}

/// Opens the library at `path` as a review does.
fn check_library(path: &Path) -> Result<(), TestCaseError> {
    match Knowledge::open(Some(path), policy(), KnowledgeSettings::default()) {
        Ok(k) => prop_assert!(k.class_names().len() <= 3),
        Err(e) => names(&e.to_string(), &[path])?,
    }
    Ok(())
}

fn remove_sidecars(path: &Path) {
    for ext in ["sqlite-wal", "sqlite-shm"] {
        let _ = std::fs::remove_file(path.with_extension(ext));
    }
}

#[test]
fn class_libraries_mutated_byte_by_byte_never_panic_and_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let good = library(&dir.path().join("good.sqlite"));
    let path = dir.path().join("library.sqlite");
    std::fs::write(&path, &good).unwrap();
    assert_eq!(Knowledge::open(Some(&path), policy(), KnowledgeSettings::default()).unwrap().class_names().len(), 3);
    // Byte edits anywhere (header, schema, b-tree pages, the records' type codes), then the
    // same edits kept to the pages after the schema's, where the rows are.
    let page = 4096;
    proptest!(config(160), |(edits in prop::collection::vec(edit(), 1..8), rows_only in any::<bool>())| {
        let bytes = if rows_only {
            let (head, rows) = good.split_at(page.min(good.len()));
            [head, &apply(rows.to_vec(), &edits)].concat()
        } else {
            apply(good.clone(), &edits)
        };
        remove_sidecars(&path);
        std::fs::write(&path, bytes).unwrap();
        check_library(&path)?;
    });
}

/// A value of any of SQLite's storage classes.
#[derive(Clone, Debug)]
enum Value {
    Null,
    Integer(i64),
    Real(f64),
    Text(String),
    Blob(Vec<u8>),
}

fn value() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just(Value::Null),
        prop_oneof![any::<i64>(), -2i64..100, Just(CROP_SIZE as i64)].prop_map(Value::Integer),
        prop_oneof![any::<f64>(), Just(f64::NAN), Just(f64::INFINITY), Just(0.1)].prop_map(Value::Real),
        prop::collection::vec(any::<char>(), 0..12).prop_map(|v| Value::Text(v.into_iter().collect())),
        prop::collection::vec(any::<u8>(), 0..64).prop_map(Value::Blob),
    ]
}

const COLUMNS: &[(&str, &str)] = &[
    ("classes", "id"),
    ("classes", "name"),
    ("classes", "created_at"),
    ("classes", "first_video"),
    ("classes", "first_time_s"),
    ("classes", "objects"),
    ("crops", "class_id"),
    ("crops", "object_key"),
    ("crops", "width"),
    ("crops", "height"),
    ("crops", "rgb"),
    ("crops", "features"),
    ("crops", "video"),
    ("crops", "frame_index"),
    ("crops", "time_s"),
    ("crops", "box_size"),
    ("crops", "box_long"),
    ("meta", "value"),
];

/// Sets `column` of one row of `table` (by rowid) to `v`, with constraints off (as another
/// program, or a damaged page, could leave it).
fn set(path: &Path, table: &str, column: &str, row: i64, v: &Value) {
    use sqlx::ConnectOptions;
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let mut c = sqlx::sqlite::SqliteConnectOptions::new().filename(path).connect().await.unwrap();
        sqlx::query("PRAGMA ignore_check_constraints = ON").execute(&mut c).await.unwrap();
        let sql = format!("UPDATE {table} SET {column} = ? WHERE rowid = (SELECT rowid FROM {table} ORDER BY rowid LIMIT 1 OFFSET ?)");
        let q = sqlx::query(sqlx::AssertSqlSafe(sql));
        let q = match v {
            Value::Null => q.bind(None::<i64>),
            Value::Integer(i) => q.bind(*i),
            Value::Real(r) => q.bind(*r),
            Value::Text(t) => q.bind(t.clone()),
            Value::Blob(b) => q.bind(b.clone()),
        };
        // NOT NULL and UNIQUE still hold in SQLite with checks off: such an update is refused,
        // and the file is left as it was.
        let _ = q.bind(row).execute(&mut c).await;
        let _ = sqlx::Connection::close(c).await;
    });
}

#[test]
fn class_libraries_holding_any_type_in_any_column_never_panic_and_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let good = library(&dir.path().join("good.sqlite"));
    let path = dir.path().join("library.sqlite");
    let change = (0..COLUMNS.len(), 0i64..4, value());
    proptest!(config(160), |(changes in prop::collection::vec(change, 1..4))| {
        remove_sidecars(&path);
        std::fs::write(&path, &good).unwrap();
        for (c, row, v) in &changes {
            let (table, column) = COLUMNS[*c];
            set(&path, table, column, *row, v);
        }
        check_library(&path)?;
    });
}
