//! Archives reviewed by several workers through PostgreSQL (issue 27 items 3 and 4): a real
//! cluster from Debian's package, started by the test (common::PgCluster), real worker
//! processes, one killed with SIGKILL in the middle of a video.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::{bin, synth_video_at, PgCluster};

/// The shared database's report tables are report.sqlite's column for column (names, order,
/// types), which is what lets one routine copy results either way.
#[test]
fn the_shared_database_holds_the_report_s_tables_column_for_column() {
    let pg = PgCluster::start();
    let db = vip_review::store::pg::PgStore::connect(&pg.url()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let sqlite = vip_review::store::ReportStore::open(&dir.path().join("report.sqlite")).unwrap();
    assert_eq!(db.schema_differences(&sqlite).unwrap(), Vec::<String>::new());
    // Connecting again (another worker) finds the schema in place.
    drop(vip_review::store::pg::PgStore::connect(&pg.url()).unwrap());
    // A bad URL is an error naming the database, without its password.
    let e = vip_review::store::pg::PgStore::connect("postgres://vip:secret@localhost:1/none").err().expect("nothing listens there");
    assert!(e.to_string().contains("postgres://vip:***@localhost:1/none") && !e.to_string().contains("secret"), "{e}");
}

fn worker(url: &str, scratch: &Path, lease: &str) -> Child {
    Command::new(bin())
        .args(["worker", "--db", url, "--lease", lease, "--scratch"])
        .arg(scratch)
        .env("XDG_CACHE_HOME", scratch.join("cache"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Rows of `sql` on the SQLite file `db`, tab-separated.
fn sqlite(db: &Path, sql: &str) -> Vec<String> {
    let out = Command::new("sqlite3").args(["-separator", "\t"]).arg(db).arg(sql).output().unwrap();
    assert!(out.status.success(), "{sql}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap().lines().map(str::to_owned).collect()
}

/// Issue 27 item 4: twelve clips, three workers, one killed with SIGKILL while it reviews a
/// video. Every video is done exactly once, its frames and objects those a one-machine review
/// finds, no row or file lost or doubled, each new object the maker of exactly one class, the
/// killed worker's video reclaimed after its lease ran out; the archive report is complete;
/// queueing the archive again adds nothing and a worker then finds nothing to do.
#[test]
fn three_workers_one_killed_mid_video_leave_every_video_done_once() {
    let pg = PgCluster::start();
    let url = pg.url();
    let dir = tempfile::tempdir().unwrap();
    let archive = dir.path().join("archive");
    let clips: Vec<PathBuf> =
        (0..12).map(|i| synth_video_at(&archive.join(format!("dive-{}/clip{i:02}.mp4", i / 3)), 2.0, 700 + i, 2, (320, 240))).collect();
    let enqueue = |force: bool| {
        let mut c = Command::new(bin());
        c.args(["enqueue", "--db", &url]).arg(&archive).env("XDG_CACHE_HOME", dir.path().join("cache"));
        if force {
            c.arg("--force");
        }
        let out = c.output().unwrap();
        assert!(out.status.success(), "enqueue: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout).unwrap()
    };
    let said = enqueue(false);
    assert!(said.contains("12 videos queued"), "{said}");

    let scratch: Vec<PathBuf> = (0..3).map(|i| dir.path().join(format!("scratch{i}"))).collect();
    // A worker is killed once it has held a lease for one to two seconds (a review of these
    // clips takes several) without beginning to hand the video over (its scratch folder has no
    // result folder yet), with a video done already. A video it still holds after the kill
    // was cut off (a committed one is no longer leased). Should the kill have fallen between
    // videos all the same, another worker is started and killed the same way.
    let mut killed = None;
    for attempt in 0..3 {
        let mut victim = worker(&url, &scratch[0], "3");
        let pid = victim.id();
        let t0 = Instant::now();
        loop {
            assert!(t0.elapsed() < Duration::from_secs(300), "the worker never got to a second video");
            let held = pg.psql(&format!(
                "SELECT id FROM queue WHERE state = 'leased' AND lease_owner LIKE '%/{pid}' \
                 AND claimed_at BETWEEN now() - interval '2 seconds' AND now() - interval '1 second' \
                 AND EXISTS (SELECT 1 FROM queue WHERE state = 'done')"
            ));
            let handing = std::fs::read_dir(scratch[0].join("job-0"))
                .map(|d| d.flatten().any(|e| e.file_name().to_string_lossy().starts_with("video-")))
                .unwrap_or(false);
            if !held.trim().is_empty() && !handing {
                break;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        victim.kill().unwrap();
        victim.wait().unwrap();
        let held = pg.psql(&format!("SELECT id FROM queue WHERE state = 'leased' AND lease_owner LIKE '%/{pid}'"));
        if let Ok(id) = held.trim().parse::<i64>() {
            killed = Some((id, pid));
            break;
        }
        eprintln!("kill {attempt} fell between videos; again");
    }
    let (killed_video, pid) = killed.expect("a worker killed holding a video within three tries");
    let others: Vec<Child> = scratch[1..].iter().map(|s| worker(&url, s, "3")).collect();
    for w in others {
        let out = w.wait_with_output().unwrap();
        assert!(out.status.success(), "worker: {}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    }

    // The queue: all done; the killed worker's video taken again after its lease ran out.
    assert_eq!(pg.psql("SELECT state, count(*) FROM queue GROUP BY state"), "done|12\n");
    let row = pg.psql(&format!("SELECT attempts, errors FROM queue WHERE id = {killed_video}"));
    let (attempts, errors) = row.trim().split_once('|').unwrap();
    assert_eq!(attempts, "2", "claimed twice");
    assert!(errors.contains("stopped renewing its lease") && errors.contains(&format!("/{pid}")), "{errors}");
    // One result per video, none left of the killed attempt.
    assert_eq!(pg.psql("SELECT count(*), count(DISTINCT content_sha256) FROM videos WHERE status = 'done'"), "12|12\n");
    assert_eq!(pg.psql("SELECT count(*) FROM videos"), "12\n");
    assert_eq!(pg.psql(&format!("SELECT v.attempts FROM videos v JOIN queue q ON q.video_id = v.id WHERE q.id = {killed_video}")), "2\n");

    // The archive report, from the database.
    let report = dir.path().join("report");
    let out = Command::new(bin()).args(["render", "--db", &url, "--out"]).arg(&report).output().unwrap();
    assert!(out.status.success(), "render: {}", String::from_utf8_lossy(&out.stderr));
    let db = report.join("report.sqlite");
    assert_eq!(sqlite(&db, "SELECT count(*) FROM videos WHERE status = 'done'"), ["12"]);
    // Every frame analysed is there once (the primary key forbids twice), every crop's file too.
    assert_eq!(
        sqlite(&db, "SELECT count(*) FROM videos WHERE frames_analysed <> (SELECT count(*) FROM frames f WHERE f.video_id = videos.id)"),
        ["0"]
    );
    for file in sqlite(&db, "SELECT file FROM crops") {
        assert!(report.join(&file).is_file(), "{file} is missing");
    }
    let index = std::fs::read_to_string(report.join("index.html")).unwrap();
    for id in sqlite(&db, "SELECT id FROM videos") {
        let page = format!("videos/{:05}/index.html", id.parse::<i64>().unwrap());
        assert!(report.join(&page).is_file() && index.contains(&page), "{page}");
    }
    for id in sqlite(&db, "SELECT id FROM objects") {
        assert!(report.join(format!("objects/{:05}/index.html", id.parse::<i64>().unwrap())).is_file());
    }
    // Each object judged new made one class, and no class was made twice: the library after
    // the last result holds as many classes as there are new objects.
    let new = sqlite(&db, "SELECT count(*) FROM objects WHERE is_new = 1");
    let classes = sqlite(&db, "SELECT count(*) FROM classes WHERE run_id = (SELECT max(run_id) FROM videos)");
    assert_eq!(new, classes);
    assert!(new[0] != "0", "some objects are new");

    // The same frames and objects as one machine's review of the same clips.
    let one = dir.path().join("one");
    let st = Command::new(bin())
        .args(clips.iter().map(|c| c.as_os_str()))
        .args(["--out", one.to_str().unwrap(), "--no-knowledge", "-q", "--jobs", "2"])
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    let one_db = one.join("report.sqlite");
    let frames = "SELECT v.path, f.frame_index, f.time_s, f.score, f.anomalous, f.boxes FROM frames f JOIN videos v ON v.id = f.video_id ORDER BY 1, 2";
    let objects = "SELECT v.path, o.track, o.first_frame, o.last_frame, (SELECT count(*) FROM detections d WHERE d.object_id = o.id), \
                   (SELECT count(*) FROM crops c WHERE c.object_id = o.id) FROM objects o JOIN videos v ON v.id = o.video_id ORDER BY 1, 2";
    assert_eq!(sqlite(&db, frames), sqlite(&one_db, frames));
    assert_eq!(sqlite(&db, objects), sqlite(&one_db, objects));

    // Queued again: nothing added; a worker has nothing to do.
    let said = enqueue(false);
    assert!(said.contains("0 videos queued, 12 already there"), "{said}");
    let out = worker(&url, &scratch[1], "3").wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && text.contains("0 videos done"), "{text}");
}

/// A worker asked to stop (SIGTERM: a scheduler's pre-emption or time limit) gives its video
/// back at once, the attempt not counted, and exits 143; the next worker reviews it.
#[test]
fn a_worker_stopped_by_sigterm_gives_its_video_back_uncounted() {
    let pg = PgCluster::start();
    let url = pg.url();
    let dir = tempfile::tempdir().unwrap();
    let clip = synth_video_at(&dir.path().join("archive/clip.mp4"), 2.0, 900, 2, (320, 240));
    let out =
        Command::new(bin()).args(["enqueue", "--db", &url]).arg(&clip).env("XDG_CACHE_HOME", dir.path().join("cache")).output().unwrap();
    assert!(out.status.success());
    let w = worker(&url, &dir.path().join("scratch"), "60");
    let t0 = Instant::now();
    while pg.psql("SELECT count(*) FROM queue WHERE state = 'leased'").trim() != "1" {
        assert!(t0.elapsed() < Duration::from_secs(60), "never claimed");
        std::thread::sleep(Duration::from_millis(50));
    }
    unsafe { libc::kill(w.id() as i32, libc::SIGTERM) };
    let out = w.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(143), "{}", String::from_utf8_lossy(&out.stderr));
    // Back in the queue at once (not after its 60-s lease), with no attempt counted.
    let row = pg.psql("SELECT state, attempts, errors FROM queue");
    assert!(row.starts_with("queued|0|attempt 1 (not counted): its worker ") && row.contains("signal 15"), "{row}");
    let out = worker(&url, &dir.path().join("scratch2"), "60").wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(pg.psql("SELECT state, attempts FROM queue"), "done|1\n");
}

/// `classes --db`: the workers' library listed, renamed and merged under the archive's lock.
/// Regression: listing (which ends its transaction unfinished) panicked in the transaction's
/// destructor ("this functionality requires a Tokio context") and aborted.
#[test]
fn the_shared_class_library_is_listed_renamed_and_merged() {
    let pg = PgCluster::start();
    let url = pg.url();
    let dir = tempfile::tempdir().unwrap();
    let clip = synth_video_at(&dir.path().join("archive/clip.mp4"), 3.0, 901, 3, (320, 240));
    let run = |args: &[&str]| {
        let out = Command::new(bin()).args(args).env("XDG_CACHE_HOME", dir.path().join("cache")).output().unwrap();
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout).unwrap()
    };
    run(&["enqueue", "--db", &url, clip.to_str().unwrap()]);
    run(&["worker", "--db", &url, "--scratch", dir.path().join("s").to_str().unwrap()]);
    let classes: usize = pg.psql("SELECT count(*) FROM library_classes").trim().parse().unwrap();
    assert!(classes >= 2, "the clip's objects made classes");
    let listed = run(&["classes", "--db", &url]);
    assert!(listed.contains(&format!("{classes} classes")) && listed.contains("unknown-0001"), "{listed}");
    let version = pg.psql("SELECT version FROM library");
    run(&["classes", "--db", &url, "rename", "unknown-0001", "crab"]);
    run(&["classes", "--db", &url, "merge", "unknown-0002", "crab"]);
    assert_eq!(pg.psql("SELECT count(*) FROM library_classes WHERE name = 'crab'"), "1\n");
    assert_eq!(pg.psql("SELECT count(*) FROM library_classes").trim(), (classes - 1).to_string());
    let after: i64 = pg.psql("SELECT version FROM library").trim().parse().unwrap();
    assert_eq!(after, version.trim().parse::<i64>().unwrap() + 2, "each change a version");
    let listed = run(&["classes", "--db", &url]);
    assert!(listed.contains("crab") && !listed.contains("unknown-0002"), "{listed}");
}

/// `render --db` writes the archive report into a folder of its own and again over its own
/// earlier render, but never over a one-machine review's report (whose results are in no
/// other database); `enqueue` names an input it cannot read and exits 3, queueing the rest.
#[test]
fn render_from_the_database_never_replaces_a_review_s_report_and_enqueue_names_what_it_cannot_read() {
    let pg = PgCluster::start();
    let url = pg.url();
    let dir = tempfile::tempdir().unwrap();
    let clip = synth_video_at(&dir.path().join("archive/clip.mp4"), 2.0, 902, 1, (320, 240));
    let missing = dir.path().join("archive/gone.mp4");
    let out = Command::new(bin())
        .args(["enqueue", "--db", &url])
        .arg(&clip)
        .arg(&missing)
        .env("XDG_CACHE_HOME", dir.path().join("cache"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{text}");
    assert!(text.contains("gone.mp4"), "{text}");
    assert_eq!(pg.psql("SELECT count(*) FROM queue"), "1\n");
    let w = Command::new(bin()).args(["worker", "--db", &url, "-q", "--no-knowledge"]).output().unwrap();
    assert!(w.status.success(), "{}", String::from_utf8_lossy(&w.stderr));
    let render = |to: &Path| Command::new(bin()).args(["render", "--db", &url, "--out"]).arg(to).output().unwrap();
    let report = dir.path().join("report");
    for _ in 0..2 {
        let r = render(&report);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    }
    assert_eq!(sqlite(&report.join("report.sqlite"), "SELECT count(*) FROM videos"), ["1"]);
    // A review's own report is left alone.
    let own = dir.path().join("own");
    let st = Command::new(bin())
        .arg(&clip)
        .args(["--out", own.to_str().unwrap(), "-q", "--no-knowledge"])
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    let before = std::fs::read(own.join("report.sqlite")).unwrap();
    let r = render(&own);
    let text = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success() && text.contains("a review's report is here"), "{text}");
    assert_eq!(std::fs::read(own.join("report.sqlite")).unwrap(), before);
}
