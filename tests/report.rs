//! The report a biologist opens, made by the real binary from the shipped sample dive (video,
//! truth, navigation): the database, the exports (read strictly), positions and times against
//! the synth truth, an interrupted run, and the pages in a real headless browser.

mod common;

use std::collections::HashMap;
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use vip_review::store::ReportStore;

const SAMPLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/samples/dive-0001");
const MODEL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.safetensors");

fn run(args: &[&str], data: &Path) -> (i32, String, String) {
    let out = Command::new(common::bin()).args(args).env("XDG_DATA_HOME", data).output().expect("binary runs");
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned())
}

/// The sample reviewed once as a user would (the default self-fitted detector, with its
/// navigation) for every test of this file.
fn sample_report() -> &'static Path {
    static REPORT: OnceLock<PathBuf> = OnceLock::new();
    REPORT.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap().keep();
        let report = dir.join("report");
        let video = format!("{SAMPLE}/video.mp4");
        let nav = format!("{SAMPLE}/nav.csv");
        let (code, out, err) = run(&[&video, "--out", report.to_str().unwrap(), "--no-knowledge", "--nav", &nav, "-q"], &dir);
        assert_eq!(code, 0, "{out}{err}");
        report
    })
}

fn truth() -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(format!("{SAMPLE}/truth.json")).unwrap()).unwrap()
}

/// nav.csv's (time_s, lat, lon, depth) rows, read here independently of the crate.
fn nav_rows() -> Vec<[f64; 4]> {
    common::csv_records(&std::fs::read_to_string(format!("{SAMPLE}/nav.csv")).unwrap())
        .iter()
        .map(|r| {
            [r["time_s"].parse().unwrap(), r["latitude"].parse().unwrap(), r["longitude"].parse().unwrap(), r["depth_m"].parse().unwrap()]
        })
        .collect()
}

fn interpolate(rows: &[[f64; 4]], t: f64) -> [f64; 3] {
    let i = rows.iter().position(|r| r[0] >= t).unwrap();
    if rows[i][0] == t || i == 0 {
        return [rows[i][1], rows[i][2], rows[i][3]];
    }
    let (a, b) = (rows[i - 1], rows[i]);
    let w = (t - a[0]) / (b[0] - a[0]);
    [a[1] + (b[1] - a[1]) * w, a[2] + (b[2] - a[2]) * w, a[3] + (b[3] - a[3]) * w]
}

fn metres(lat1: f64, lon1: f64, lat2: f64, lon2: f64) -> f64 {
    let r = 6_371_000.0;
    let dy = (lat2 - lat1).to_radians() * r;
    let dx = (lon2 - lon1).to_radians() * r * ((lat1 + lat2) / 2.0).to_radians().cos();
    dx.hypot(dy)
}

/// The fraction of box `a` inside box `b` (the detector's boxes can be parts of an object).
fn inside(a: [f64; 4], b: [f64; 4]) -> f64 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    iw * ih / ((a[2] - a[0]) * (a[3] - a[1])).max(1e-9)
}

#[test]
fn positions_are_the_navigation_at_the_best_view_and_near_where_synth_put_the_object() {
    let report = sample_report();
    let store = ReportStore::open(&report.join("report.sqlite")).unwrap();
    let objects = store.objects().unwrap();
    assert!(!objects.is_empty());
    let nav = nav_rows();
    let truth = truth();
    let fps = truth["fps"].as_f64().unwrap();
    let start = vip_review::timefmt::parse_iso8601(truth["start_time"].as_str().unwrap()).unwrap();
    let csv = common::csv_records(&std::fs::read_to_string(report.join("objects.csv")).unwrap());
    assert_eq!(csv.len(), objects.len());
    let mut matched = 0;
    let mut worst: f64 = 0.0;
    for (o, row) in objects.iter().zip(&csv) {
        // The position is the navigation interpolated at the best view's time.
        let t = o.best_view_time_s.unwrap();
        let [lat, lon, depth] = interpolate(&nav, t);
        assert!(
            (o.latitude.unwrap() - lat).abs() < 1e-9 && (o.longitude.unwrap() - lon).abs() < 1e-9,
            "object {}: {:?} vs {lat},{lon}",
            o.id,
            (o.latitude, o.longitude)
        );
        assert!((o.depth_m.unwrap() - depth).abs() < 1e-6);
        assert_eq!(o.position_method.as_deref(), Some("interpolated"));
        // Frame index, presentation time and wall-clock time agree in the database and exports.
        assert!((t - o.best_view_frame.unwrap() as f64 / fps).abs() < 1e-6);
        assert!((o.start_s - o.first_frame as f64 / fps).abs() < 1e-6 && (o.end_s - o.last_frame as f64 / fps).abs() < 1e-6);
        assert_eq!(row["object_id"], o.id.to_string());
        assert_eq!(row["start_hms"], vip_review::timefmt::format_hms(o.start_s, 3));
        assert_eq!(row["first_frame"], o.first_frame.to_string());
        let utc = vip_review::timefmt::parse_iso8601(&row["best_view_utc"]).unwrap();
        assert!((utc - (start + t)).abs() < 0.002, "object {}: {} vs start + {t}", o.id, row["best_view_utc"]);
        // The synth object it is: the one whose truth boxes hold most of its detections, within
        // one analysed frame (5 video frames at 5 analysed frames/s) of each detection's frame.
        let dets = store.detections(o.id).unwrap();
        let found = truth["objects"].as_array().unwrap().iter().find(|tobj| {
            let boxes = tobj["boxes"].as_array().unwrap();
            dets.iter()
                .filter(|d| {
                    boxes.iter().any(|b| {
                        let f = b["frame"].as_i64().unwrap();
                        (f - d.frame_index).abs() <= 5
                            && inside(
                                [d.x0, d.y0, d.x1, d.y1],
                                [
                                    b["x0"].as_f64().unwrap(),
                                    b["y0"].as_f64().unwrap(),
                                    b["x1"].as_f64().unwrap(),
                                    b["y1"].as_f64().unwrap(),
                                ],
                            ) > 0.5
                    })
                })
                .count()
                * 2
                >= dets.len()
        });
        if let Some(tobj) = found {
            matched += 1;
            let p = &tobj["position"];
            let d = metres(o.latitude.unwrap(), o.longitude.unwrap(), p["latitude"].as_f64().unwrap(), p["longitude"].as_f64().unwrap());
            assert!(d <= 3.0, "object {} is {d:.2} m from synth object {}", o.id, tobj["id"]);
            worst = worst.max(d);
            let first = tobj["first_frame"].as_f64().unwrap() / fps;
            let last = tobj["last_frame"].as_f64().unwrap() / fps;
            assert!(
                o.start_s >= first - 0.2 && o.end_s <= last + 0.2,
                "object {} seen {}–{} s, truth {first}–{last} s",
                o.id,
                o.start_s,
                o.end_s
            );
        }
    }
    eprintln!("{matched} of {} reported objects are synth objects, at most {worst:.2} m from where synth put them", objects.len());
    assert!(matched >= 1, "no reported object matched a synth object");
    // Darwin Core: every object with a position, eventDate in ISO 8601.
    let occ = common::csv_records(&std::fs::read_to_string(report.join("occurrences.csv")).unwrap());
    assert_eq!(occ.len(), objects.len());
    for r in &occ {
        assert_eq!(r["basisOfRecord"], "MachineObservation");
        assert!(vip_review::timefmt::parse_iso8601(&r["eventDate"]).is_ok(), "{r:?}");
        assert!(
            r["decimalLatitude"].parse::<f64>().is_ok()
                && r["minimumDepthInMeters"].parse::<f64>().unwrap() <= r["maximumDepthInMeters"].parse::<f64>().unwrap()
        );
    }
}

/// One VIAME CSV row: track id, video time, frame, box, confidence, class/score pairs, attributes.
type ViameRow = (i64, String, i64, [i64; 4], f64, Vec<(String, f64)>, HashMap<String, String>);

/// A strict reader of VIAME CSV as DIVE imports it.
fn read_viame(text: &str) -> (f64, Vec<ViameRow>) {
    let mut fps = None;
    let mut rows = Vec::new();
    let lines: Vec<&str> = text.lines().collect();
    assert!(
        lines[0].starts_with(
            "# 1: Detection or Track-id,2: Video or Image Identifier,3: Unique Frame Identifier,4-7: Img-bbox(TL_x,TL_y,BR_x,BR_y)"
        ),
        "{}",
        lines[0]
    );
    for line in &lines {
        if let Some(meta) = line.strip_prefix("# metadata,") {
            for kv in meta.split(',') {
                if let Some(v) = kv.trim().strip_prefix("fps: ") {
                    fps = Some(v.parse::<f64>().expect("fps is a number"));
                }
            }
        }
    }
    for fields in common::parse_csv(text).into_iter().filter(|r| !r[0].starts_with('#')) {
        assert!(fields.len() >= 11, "too few columns: {fields:?}");
        let track: i64 = fields[0].parse().expect("track id is an integer");
        let time = fields[1].clone();
        let (h, rest) = time.split_once(':').expect("HH:MM:SS.ffffff");
        let (m, s) = rest.split_once(':').expect("HH:MM:SS.ffffff");
        assert!(h.len() == 2 && m.len() == 2 && s.len() == 9 && s.as_bytes()[2] == b'.', "time {time}");
        let frame: i64 = fields[2].parse().expect("frame is an integer");
        assert!(frame >= 0);
        let b: Vec<i64> = fields[3..7].iter().map(|v| v.parse().expect("box in integer pixels")).collect();
        assert!(b[0] <= b[2] && b[1] <= b[3], "TL before BR: {b:?}");
        let conf: f64 = fields[7].parse().unwrap();
        assert!((0.0..=1.0).contains(&conf));
        assert_eq!(fields[8], "-1");
        let mut pairs = Vec::new();
        let mut attrs = HashMap::new();
        let mut i = 9;
        while i < fields.len() {
            if let Some(a) = fields[i].strip_prefix("(trk-atr) ") {
                let (k, v) = a.split_once(' ').expect("attribute name and value");
                attrs.insert(k.to_string(), v.to_string());
                i += 1;
            } else {
                assert!(attrs.is_empty(), "class/score pairs come before attributes");
                let score: f64 = fields[i + 1].parse().expect("score after class");
                pairs.push((fields[i].clone(), score));
                i += 2;
            }
        }
        assert!(!pairs.is_empty());
        rows.push((track, time, frame, [b[0], b[1], b[2], b[3]], conf, pairs, attrs));
    }
    (fps.expect("# metadata,fps: line"), rows)
}

/// A biologist looks at `best.png`: it is the best view's square cut from the full frame at the
/// frame's own resolution (up to 256 px), not the classifier's 64×64 crop scaled up; and
/// `frame.jpg` is the whole frame (both written while the next frame is sought).
#[test]
fn best_views_are_cut_from_the_full_frame_at_its_own_resolution() {
    use vip_review::report::{view_size, VIEW_MAX};
    use vip_review::track::{crop_sized, TrackBox, CROP_SIZE};
    let report = sample_report();
    let store = ReportStore::open(&report.join("report.sqlite")).unwrap();
    let objects = store.objects().unwrap();
    let video = PathBuf::from(format!("{SAMPLE}/video.mp4"));
    let mut wanted = Vec::new();
    let mut boxes = Vec::new();
    for o in &objects {
        let frame = o.best_view_frame.unwrap() as u64;
        let d = store.detections(o.id).unwrap().into_iter().find(|d| d.frame_index as u64 == frame).expect("a box at the best view");
        wanted.push((frame, o.best_view_time_s.unwrap()));
        boxes.push(TrackBox { frame_index: frame, time_s: d.time_s, x0: d.x0, y0: d.y0, x1: d.x1, y1: d.y1, score: 0.0 });
    }
    let opts = vip_review::ingest::IngestOptions { sampling: vip_review::ingest::Sampling::All, ..Default::default() };
    let mut larger = 0;
    let mut checked = 0;
    vip_review::ingest::frames_at_each(&video, &wanted, &opts, &mut |k, f| {
        let o = &objects[k];
        let img = image::open(report.join(&o.folder).join("best.png")).unwrap().to_rgb8();
        let size = view_size(&boxes[k]);
        assert!((CROP_SIZE..=VIEW_MAX).contains(&size));
        assert_eq!((img.width() as usize, img.height() as usize), (size, size), "object {}", o.id);
        assert_eq!(img.into_raw(), crop_sized(&f, &boxes[k], (1.0, 1.0), size), "object {}: the view's pixels are the frame's", o.id);
        let whole = image::open(report.join(&o.folder).join("frame.jpg")).unwrap();
        assert_eq!((whole.width(), whole.height()), (f.width, f.height), "object {}: frame.jpg is the whole frame", o.id);
        larger += (size > CROP_SIZE) as usize;
        checked += 1;
    })
    .unwrap();
    assert_eq!(checked, objects.len());
    assert!(larger >= 1, "the sample has objects larger than the classifier's crop");
}

#[test]
fn viame_csv_parses_strictly_and_its_boxes_are_the_databases_detections() {
    let report = sample_report();
    let (fps, rows) = read_viame(&std::fs::read_to_string(report.join("tracks.viame.csv")).unwrap());
    assert_eq!(fps, 25.0);
    let store = ReportStore::open(&report.join("report.sqlite")).unwrap();
    let objects = store.objects().unwrap();
    let mut n = 0;
    for o in &objects {
        let dets = store.detections(o.id).unwrap();
        let mine: Vec<_> = rows.iter().filter(|r| r.0 == o.id).collect();
        assert_eq!(mine.len(), dets.len(), "object {}", o.id);
        for (r, d) in mine.iter().zip(&dets) {
            assert_eq!(r.2, d.frame_index);
            assert_eq!(r.1, vip_review::timefmt::format_hms(d.frame_index as f64 / fps, 6), "video time agrees with the frame index");
            assert_eq!(r.3, [d.x0.round() as i64, d.y0.round() as i64, d.x1.round() as i64 - 1, d.y1.round() as i64 - 1]);
            assert_eq!(r.5[0].0, *o.class.as_ref().unwrap(), "best class first");
            assert!(r.5.windows(2).all(|w| w[0].1 >= w[1].1) || o.is_new == Some(true), "pairs best first: {:?}", r.5);
            assert_eq!(r.6["is_new"], if o.is_new.unwrap() { "true" } else { "false" });
        }
        n += dets.len();
    }
    assert_eq!(n, rows.len());
}

#[test]
fn an_interrupted_run_leaves_a_readable_database_with_the_objects_committed() {
    let dir = tempfile::tempdir().unwrap();
    // Seven passes of the sample dive, every frame analysed: long enough to kill half-way (with
    // three, the faster cAE+norm detector sometimes finished the run before it was killed). Not
    // eight: the 40 frames the threshold is set from are spread 4 s apart over 160 s, which in a
    // 20 s loop is the same 5 frames eight times, each showing objects at the same places, so
    // the threshold took them for normal and nothing was found; over 140 s they are 40 frames.
    let long = common::sample_repeated(dir.path(), 7);
    let report = dir.path().join("report");
    let db = report.join("report.sqlite");
    let committed = killed_when("two objects committed", &[long.to_str().unwrap()], &report, dir.path(), &|db| {
        peek(db, "SELECT count(*) FROM objects").filter(|&n| n >= 2)
    }) as usize;
    let store = ReportStore::open(&db).unwrap();
    assert_eq!(store.runs().unwrap()[0].status, "running", "the run never finished");
    let objects = store.objects().unwrap();
    assert!(objects.len() >= committed);
    for o in &objects {
        assert!(store.detections(o.id).unwrap().len() >= 2, "object {} whole", o.id);
        assert!(!store.crops(o.id).unwrap().is_empty());
    }
    let video = &store.videos().unwrap()[0];
    assert_eq!(video.status, "reviewing");
    let frames = store.frames(video.id).unwrap();
    assert!(frames.len() as i64 > objects.last().unwrap().last_frame, "frames up to the last object are committed");
    drop(store);
    // The pages and exports can be made from what was kept.
    // ... and say the run was interrupted, not still running (issue 26 item 7).
    let (code, out, err) = run(&["render", report.to_str().unwrap()], dir.path());
    assert_eq!(code, 0, "{out}{err}");
    assert!(err.contains("was interrupted"), "{err}");
    let index = std::fs::read_to_string(report.join("index.html")).unwrap();
    assert_eq!(index.matches("class=\"card\"").count(), objects.len());
    assert!(index.contains("id=\"run-status\">failed<") && index.contains("interrupted: the process ended"), "the page says so");
    assert_eq!(common::csv_records(&std::fs::read_to_string(report.join("objects.csv")).unwrap()).len(), objects.len());
    let store = ReportStore::open(&db).unwrap();
    let (dead, video) = (&store.runs().unwrap()[0], &store.videos().unwrap()[0]);
    assert!(dead.status == "failed" && dead.error.as_deref().unwrap().starts_with("interrupted"), "{:?}", dead.error);
    assert!(video.status == "failed" && video.error.as_deref().unwrap().starts_with("interrupted"), "{:?}", video.error);
    drop(store);
    // A new run into the folder adds its own record; the interrupted one stays as it was.
    let (code, out, err) =
        run(&[&format!("{SAMPLE}/video.mp4"), "--out", report.to_str().unwrap(), "--model", MODEL, "--no-knowledge", "-q"], dir.path());
    assert_eq!(code, 0, "{out}{err}");
    assert!(!err.contains("was interrupted"), "render recorded it already: {err}");
    let runs = ReportStore::open(&db).unwrap().runs().unwrap();
    assert_eq!(runs.iter().map(|r| r.status.as_str()).collect::<Vec<_>>(), ["failed", "finished"]);
}

#[test]
fn names_from_the_outside_world_are_escaped_in_the_pages() {
    let dir = tempfile::tempdir().unwrap();
    let odd = dir.path().join("<script>alert(1)<script> & \"x\".mp4");
    std::fs::copy(format!("{SAMPLE}/video.mp4"), &odd).unwrap();
    let report = dir.path().join("report");
    let (code, out, err) =
        run(&[odd.to_str().unwrap(), "--out", report.to_str().unwrap(), "--model", MODEL, "--no-knowledge", "-q"], dir.path());
    assert_eq!(code, 0, "{out}{err}");
    let index = std::fs::read_to_string(report.join("index.html")).unwrap();
    assert!(!index.contains("<script>alert"), "file name inserted as HTML");
    assert!(index.contains("&lt;script&gt;alert(1)&lt;script&gt; &amp; &quot;x&quot;.mp4"), "escaped name missing");
    // Without navigation, the pages say why there is no position.
    let page = std::fs::read_to_string(report.join("objects/00001/index.html")).unwrap();
    assert!(page.contains("no navigation given (--nav)"), "{page}");
}

// --- A real browser (Debian's chromium, driven by chromedriver over the W3C WebDriver protocol).

struct Driver {
    child: std::process::Child,
    port: u16,
    session: String,
}

/// One WebDriver call: JSON in, JSON out. WebDriver answers errors with a status and a JSON
/// body too, so statuses are not errors here.
fn http(port: u16, method: &str, path: &str, body: Option<&serde_json::Value>) -> serde_json::Value {
    let agent: ureq::Agent = ureq::Agent::config_builder().http_status_as_error(false).build().into();
    let url = format!("http://127.0.0.1:{port}{path}");
    let sent = match method {
        "POST" => agent.post(&url).header("Content-Type", "application/json").send(body.map(|b| b.to_string()).unwrap_or_default()),
        "DELETE" => agent.delete(&url).call(),
        _ => agent.get(&url).call(),
    };
    let mut resp = sent.unwrap_or_else(|e| panic!("{method} {path}: {e}"));
    let text = resp.body_mut().with_config().limit(64 << 20).read_to_string().unwrap_or_else(|e| panic!("{method} {path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{method} {path}: {e}: {text}"))
}

impl Driver {
    fn start() -> Option<Driver> {
        let chromedriver = ["/usr/bin/chromedriver", "/usr/lib/chromium/chromedriver"].into_iter().find(|p| Path::new(p).exists());
        let Some(chromedriver) = chromedriver else {
            assert!(std::env::var_os("VIP_SKIP_BROWSER").is_some(), "chromium and chromedriver are needed for the browser test (scripts/setup.sh --test installs them; VIP_SKIP_BROWSER=1 skips it)");
            return None;
        };
        let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let child = Command::new(chromedriver).arg(format!("--port={port}")).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
        let t0 = Instant::now();
        while TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(t0.elapsed() < Duration::from_secs(20), "chromedriver did not start");
            std::thread::sleep(Duration::from_millis(50));
        }
        let profile = tempfile::tempdir().unwrap().keep();
        let caps = serde_json::json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:loggingPrefs": {"browser": "ALL"},
            "goog:chromeOptions": {
                "binary": "/usr/bin/chromium",
                "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run", "--window-size=1280,1000", format!("--user-data-dir={}", profile.display())]
            }
        }}});
        let r = http(port, "POST", "/session", Some(&caps));
        let session = r["value"]["sessionId"].as_str().unwrap_or_else(|| panic!("no session: {r}")).to_string();
        Some(Driver { child, port, session })
    }

    fn cmd(&self, method: &str, path: &str, body: Option<serde_json::Value>) -> serde_json::Value {
        let r = http(self.port, method, &format!("/session/{}{path}", self.session), body.as_ref());
        assert!(r["value"].get("error").is_none(), "{method} {path}: {r}");
        r["value"].clone()
    }

    fn go(&self, url: &str) {
        self.cmd("POST", "/url", Some(serde_json::json!({ "url": url })));
    }

    fn js(&self, script: &str) -> serde_json::Value {
        self.cmd("POST", "/execute/sync", Some(serde_json::json!({ "script": script, "args": [] })))
    }

    fn severe_logs(&self) -> Vec<String> {
        let logs = self.cmd("POST", "/se/log", Some(serde_json::json!({ "type": "browser" })));
        logs.as_array().unwrap().iter().filter(|l| l["level"] == "SEVERE").map(|l| l["message"].to_string()).collect()
    }

    fn screenshot(&self, path: &Path) {
        let b64 = self.cmd("GET", "/screenshot", None);
        use base64::Engine as _;
        std::fs::write(path, base64::engine::general_purpose::STANDARD.decode(b64.as_str().unwrap()).unwrap()).unwrap();
    }
}

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = http(self.port, "DELETE", &format!("/session/{}", self.session), None);
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[test]
fn the_pages_work_in_a_real_browser_from_file_urls_without_network() {
    let report = sample_report();
    let Some(d) = Driver::start() else { return };
    let store = ReportStore::open(&report.join("report.sqlite")).unwrap();
    let objects = store.objects().unwrap();
    let index = format!("file://{}", report.join("index.html").display());
    d.go(&index);
    assert_eq!(d.severe_logs(), Vec::<String>::new(), "console errors on index.html");
    let visible = "return Array.from(document.querySelectorAll('#gallery .card')).filter(c => c.offsetParent !== null).length";
    assert_eq!(d.js(visible), objects.len());
    assert_eq!(d.js("return document.querySelectorAll('svg.timeline a.marker').length"), objects.len());
    // The map: the ROV's track and a dot per object with a position, inside the picture.
    assert_eq!(d.js("return document.querySelectorAll('svg.map a.dot').length"), objects.iter().filter(|o| o.latitude.is_some()).count());
    assert_eq!(
        d.js("const s = document.querySelector('svg.map'); const v = s.viewBox.baseVal; return Array.from(s.querySelectorAll('circle')).filter(c => c.cx.baseVal.value < 0 || c.cx.baseVal.value > v.width || c.cy.baseVal.value < 0 || c.cy.baseVal.value > v.height).length"),
        0
    );
    assert!(d.js("return document.querySelector('svg.map polyline.track').points.length").as_u64().unwrap() >= 2);
    // Every image the gallery shows is there and decodes (lazy ones loaded now).
    d.js("document.querySelectorAll('img[loading=lazy]').forEach(i => i.loading = 'eager')");
    let t0 = Instant::now();
    let broken = "return Array.from(document.images).filter(i => !(i.complete && i.naturalWidth > 0)).length";
    while d.js(broken) != 0 && t0.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_eq!(d.js(broken), 0, "broken images on index.html");
    let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    d.screenshot(&out.join("report-index.png"));
    // Filters: by status, then by class, as a user picks them.
    let new = objects.iter().filter(|o| o.is_new == Some(true)).count();
    d.js("const s = document.getElementById('filter-status'); s.value = 'new'; s.dispatchEvent(new Event('change'));");
    assert_eq!(d.js(visible), new);
    assert_eq!(d.js("return document.getElementById('shown').textContent"), new.to_string());
    d.js("const s = document.getElementById('filter-status'); s.value = ''; s.dispatchEvent(new Event('change'));");
    let class = objects[0].class.clone().unwrap();
    let of_class = objects.iter().filter(|o| o.class.as_deref() == Some(&class)).count();
    let el = d.cmd(
        "POST",
        "/element",
        Some(serde_json::json!({"using": "css selector", "value": format!("#filter-class option[value='{class}']")})),
    );
    let id = el.as_object().unwrap().values().next().unwrap().as_str().unwrap().to_string();
    d.cmd("POST", &format!("/element/{id}/click"), Some(serde_json::json!({})));
    assert_eq!(d.js(visible), of_class, "class filter {class}");
    // A filter in the address, and the class list's links to it.
    d.go(&format!("{index}#status=known"));
    assert_eq!(d.js(visible), objects.iter().filter(|o| o.is_new == Some(false)).count());
    let link = d.cmd("POST", "/element", Some(serde_json::json!({"using": "css selector", "value": "#classes li a"})));
    let id = link.as_object().unwrap().values().next().unwrap().as_str().unwrap().to_string();
    d.cmd("POST", &format!("/element/{id}/click"), Some(serde_json::json!({})));
    // The link changes the address's fragment; the page applies it on `hashchange`, which under
    // load (the whole suite at once) came after this read: wait for it.
    let mut first_class = serde_json::Value::from("");
    for _ in 0..100 {
        first_class = d.js("return document.getElementById('filter-class').value");
        if first_class != "" {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let n = objects.iter().filter(|o| o.class.as_deref() == first_class.as_str()).count();
    assert!(n > 0, "{first_class}");
    assert_eq!(d.js(visible), n, "class link {first_class}");
    // Click through to an object's page from the gallery: its first card, by video and start
    // (not necessarily object 1: tracks are numbered as they close, and one that began earlier
    // can close later, as on the sample since the tracker's near rule).
    let first = objects.iter().min_by(|a, b| a.video_id.cmp(&b.video_id).then(a.start_s.total_cmp(&b.start_s))).unwrap();
    d.go(&index);
    let card = d.cmd("POST", "/element", Some(serde_json::json!({"using": "css selector", "value": "#gallery .card a"})));
    let id = card.as_object().unwrap().values().next().unwrap().as_str().unwrap().to_string();
    d.cmd("POST", &format!("/element/{id}/click"), Some(serde_json::json!({})));
    // The click starts a navigation; the address reads "" until it has begun (seen once in
    // four runs on 2026-12-16), so wait for it.
    let t0 = Instant::now();
    let mut url = d.cmd("GET", "/url", None);
    while url.as_str() == Some("") && t0.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(100));
        url = d.cmd("GET", "/url", None);
    }
    assert!(url.as_str().unwrap().ends_with(&format!("{}/index.html", first.folder)), "{url} is not object {}'s page", first.id);
    assert_eq!(d.severe_logs(), Vec::<String>::new(), "console errors on the object page");
    assert_eq!(d.js(broken), 0, "broken images on the object page");
    let crops = store.crops(first.id).unwrap().len();
    assert_eq!(d.js("return document.querySelectorAll('.crops img').length"), crops);
    let steps = store.steps(first.id).unwrap().len();
    assert_eq!(d.js("return document.querySelectorAll('#trace tr').length"), steps + if steps == 0 { 0 } else { 1 });
    assert!(d.js("return document.getElementById('position').textContent").as_str().unwrap().contains("° N"));
    d.screenshot(&out.join("report-object.png"));
}

/// Issue 26 item 4: names a user or a file controls (a class renamed to a formula, a video
/// called `=1+1.mp4`) reach objects.csv, tracks.viame.csv and occurrences.csv with a leading
/// `'`, so a spreadsheet shows them as text instead of running them; numbers (VIAME's `-1`,
/// coordinates west or south) stay numbers, and the VIAME file still parses row by row.
#[test]
fn formulas_in_class_and_file_names_are_neutralised_in_every_export() {
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("=1+1.mp4");
    std::fs::copy(format!("{SAMPLE}/video.mp4"), &video).unwrap();
    let (nav, kb) = (format!("{SAMPLE}/nav.csv"), dir.path().join("kb.sqlite"));
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.safetensors");
    let review = |name: &str| {
        let report = dir.path().join(name);
        // The video named as a user in its folder would: `=1+1.mp4`.
        let args =
            ["=1+1.mp4", "--out", report.to_str().unwrap(), "--knowledge", kb.to_str().unwrap(), "--nav", &nav, "--model", model, "-q"];
        let out = Command::new(common::bin()).args(args).current_dir(dir.path()).env("XDG_DATA_HOME", dir.path()).output().unwrap();
        assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
        report
    };
    review("r1");
    let hostile = "=HYPERLINK(\"http://evil.example\",\"x\")";
    let (code, _, err) = run(&["classes", "--knowledge", kb.to_str().unwrap(), "rename", "unknown-0001", hostile], dir.path());
    assert_eq!(code, 0, "{err}");
    let report = review("r2");
    let mut seen_hostile = 0;
    for name in ["objects.csv", "tracks.viame.csv", "occurrences.csv"] {
        let text = std::fs::read_to_string(report.join(name)).unwrap();
        let rows = csv::ReaderBuilder::new().has_headers(false).flexible(true).comment(Some(b'#')).from_reader(text.as_bytes());
        for r in rows.into_records() {
            let r = r.unwrap_or_else(|e| panic!("{name} parses: {e}"));
            for cell in r.iter() {
                let first = cell.bytes().next();
                let numeric = cell.parse::<f64>().is_ok();
                assert!(!matches!(first, Some(b'=' | b'+' | b'@' | b'\t' | b'\r')) && (first != Some(b'-') || numeric), "{name}: {cell:?}");
                seen_hostile += cell.starts_with("'=HYPERLINK") as usize;
            }
            if name == "tracks.viame.csv" {
                assert_eq!(&r[8], "-1", "the length column stays the number -1");
            }
        }
        assert!(text.contains("'=1+1.mp4") || name == "tracks.viame.csv", "{name} names the video as text");
    }
    assert!(seen_hostile >= 3, "the renamed class is in all three files, neutralised: {seen_hostile}");
}

/// Issue 26 item 6: after a run, report.sqlite holds the whole report on its own — a copy of
/// the main file alone (no `-wal` beside it) has every object — and no write-ahead log is left.
/// (Before, dropping the pool without closing it left small databases wholly in `-wal`.)
#[test]
fn the_database_file_is_complete_on_its_own_after_a_run() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("report");
    let video = format!("{SAMPLE}/video.mp4");
    let (code, out, err) = run(&[&video, "--out", report.to_str().unwrap(), "--model", MODEL, "--no-knowledge", "-q"], dir.path());
    assert_eq!(code, 0, "{out}{err}");
    let wal = report.join("report.sqlite-wal");
    assert!(!wal.exists() || std::fs::metadata(&wal).unwrap().len() == 0, "a write-ahead log left behind");
    let alone = dir.path().join("copy");
    std::fs::create_dir_all(&alone).unwrap();
    std::fs::copy(report.join("report.sqlite"), alone.join("report.sqlite")).unwrap();
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(report.join("review.json")).unwrap()).unwrap();
    let objects = ReportStore::open(&alone.join("report.sqlite")).unwrap().objects().unwrap().len() as u64;
    assert!(objects > 0);
    assert_eq!(objects, summary["inputs"][0]["objects"].as_u64().unwrap(), "every object in the main file");
}

/// Issue 26 item 11, as archive use keeps it (issue 27): a report folder is added to, and a
/// video reviewed again (`--force`) leaves none of its earlier result's files but the user's —
/// a user's file in an old object folder stays, with its folder — while another video's result
/// stays whole.
#[test]
fn a_video_reviewed_again_leaves_none_of_its_earlier_files_but_the_user_s() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("report");
    let review = |video: &str, more: &[&str]| {
        let mut args = vec![video, "--out", report.to_str().unwrap(), "--model", MODEL, "--no-knowledge", "-q"];
        args.extend_from_slice(more);
        let (code, out, err) = run(&args, dir.path());
        assert_eq!(code, 0, "{out}{err}");
        out
    };
    let sample = format!("{SAMPLE}/video.mp4");
    review(&sample, &[]);
    let before = ReportStore::open(&report.join("report.sqlite")).unwrap().objects().unwrap();
    assert!(before.len() >= 4, "{}", before.len());
    let note = report.join(&before.last().unwrap().folder).join("notes.txt");
    std::fs::write(&note, "a biologist's note").unwrap();
    // Another video: added beside the first.
    let clip = dir.path().join("clip");
    let st = Command::new(common::lab())
        .args(["synth", "--out", clip.to_str().unwrap(), "--seconds", "4", "--objects", "1", "--seed", "3", "-q"])
        .status()
        .unwrap();
    assert!(st.success());
    review(clip.join("video.mp4").to_str().unwrap(), &[]);
    let store = ReportStore::open(&report.join("report.sqlite")).unwrap();
    assert_eq!(store.videos().unwrap().len(), 2, "the report holds both videos");
    let clip_objects: Vec<i64> = store.objects().unwrap().iter().filter(|o| !before.iter().any(|b| b.id == o.id)).map(|o| o.id).collect();
    drop(store);
    // The first again: its new result replaces its old one; the clip's stays.
    let out = review(&sample, &["--force"]);
    assert!(!out.contains("skipped"), "{out}");
    let store = ReportStore::open(&report.join("report.sqlite")).unwrap();
    let videos = store.videos().unwrap();
    assert_eq!(videos.len(), 2, "one result a video: {videos:?}");
    let objects = store.objects().unwrap();
    assert_eq!(objects.len(), before.len() + clip_objects.len(), "the same objects, once each");
    assert!(objects.iter().all(|o| !before.iter().any(|b| b.id == o.id)), "the sample's objects are new ones");
    assert!(clip_objects.iter().all(|id| objects.iter().any(|o| o.id == *id)), "the clip's objects are kept");
    for entry in std::fs::read_dir(report.join("objects")).unwrap().flatten() {
        let id: i64 = entry.file_name().to_str().unwrap().parse().unwrap();
        let files: Vec<String> = std::fs::read_dir(entry.path()).unwrap().flatten().map(|f| f.file_name().into_string().unwrap()).collect();
        match objects.iter().find(|o| o.id == id) {
            Some(o) => {
                let crops = files.iter().filter(|f| f.starts_with("crop-")).count();
                assert_eq!(crops, store.crops(o.id).unwrap().len(), "object {id}: {files:?}");
            }
            None => assert_eq!(files, ["notes.txt"], "only the user's file is left in old folder {id}"),
        }
    }
    assert_eq!(std::fs::read_to_string(&note).unwrap(), "a biologist's note");
    // Each video's tables, once, in the report's.
    let mut ids: Vec<i64> =
        std::fs::read_dir(report.join("videos")).unwrap().flatten().map(|e| e.file_name().to_str().unwrap().parse().unwrap()).collect();
    ids.sort();
    assert_eq!(ids, videos.iter().map(|v| v.id).collect::<Vec<_>>(), "video folders");
    let frames = common::csv_records(&std::fs::read_to_string(report.join("frames.csv")).unwrap());
    let in_db: usize = videos.iter().map(|v| store.frames(v.id).unwrap().len()).sum();
    assert_eq!(frames.len(), in_db, "frames.csv holds every video's frames once");
}

/// A count the database at `db` gives now, read as a reader does: a read-only connection,
/// which in WAL mode neither waits for the review's write transactions nor writes (opening it
/// as a `ReportStore` runs the migrations, a write that waits behind the review's: a poll that
/// waited so missed the moment it looked for, and the run ended first). `None` while there is no
/// such database yet.
fn peek(db: &Path, sql: &str) -> Option<i64> {
    use sqlx::ConnectOptions;
    if !db.is_file() {
        return None;
    }
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let mut c = sqlx::sqlite::SqliteConnectOptions::new().filename(db).read_only(true).connect().await.ok()?;
        let n = sqlx::query_scalar::<_, i64>(sqlx::AssertSqlSafe(sql.to_string())).fetch_one(&mut c).await.ok();
        let _ = sqlx::Connection::close(c).await;
        n
    })
}

/// Reviews `inputs` into `report` (every frame, `--model`, no library; `home` as the data
/// folder) and kills it with SIGKILL (no chance to tidy up) as soon as `ready` gives a value for
/// its database, which it returns. Fails if the run ends first or the moment (`what`) does not
/// come in 5 minutes.
fn killed_when(what: &str, inputs: &[&str], report: &Path, home: &Path, ready: &dyn Fn(&Path) -> Option<i64>) -> i64 {
    let mut child = Command::new(common::bin())
        .args(inputs)
        .args(["--out", report.to_str().unwrap(), "--model", MODEL, "--no-knowledge", "--every", "1", "-q"])
        .env("XDG_DATA_HOME", home)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let db = report.join("report.sqlite");
    let t0 = Instant::now();
    let value = loop {
        assert!(t0.elapsed() < Duration::from_secs(300), "{what}: the moment never came in 5 minutes");
        assert!(child.try_wait().unwrap().is_none(), "{what}: the run ended before it could be killed");
        if let Some(v) = ready(&db) {
            break v;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    child.kill().unwrap();
    child.wait().unwrap();
    value
}

/// Issue 26: kill -9 at two more moments — as soon as the run's record exists (before any frame
/// is committed), and after the first of two inputs is done while the second is being reviewed
/// — leaves a whole database (`integrity_check` ok) with what was committed, and `render` then
/// records the run as interrupted. (Mid-run with objects committed: the test above.)
#[test]
fn kill_9_at_the_start_and_between_inputs_keeps_a_whole_database() {
    let dir = tempfile::tempdir().unwrap();
    let sample = format!("{SAMPLE}/video.mp4");
    // The moment: the database says so.
    let kill_when = |name: &str, inputs: &[&str], ready: &dyn Fn(&Path) -> bool| {
        let report = dir.path().join(name);
        killed_when(name, inputs, &report, dir.path(), &|db| ready(db).then_some(0));
        let db = report.join("report.sqlite");
        let store = ReportStore::open(&db).unwrap();
        assert_eq!(store.integrity_check().unwrap(), "ok", "{name}");
        let videos = store.videos().unwrap();
        drop(store);
        let (code, out, err) = run(&["render", report.to_str().unwrap()], dir.path());
        assert_eq!(code, 0, "{name}: {out}{err}");
        let store = ReportStore::open(&db).unwrap();
        let r = &store.runs().unwrap()[0];
        assert!(r.status == "failed" && r.error.as_deref().unwrap_or("").starts_with("interrupted"), "{name}: {r:?}");
        assert!(report.join("index.html").is_file());
        videos
    };
    // At the start: the run's record, nothing analysed yet.
    kill_when("start", &[&sample], &|db| peek(db, "SELECT count(*) FROM runs").is_some_and(|n| n > 0));
    // Between inputs: the first done, the second (a long one) under way.
    let long = common::sample_repeated(dir.path(), 20);
    let videos = kill_when("between", &[&sample, long.to_str().unwrap()], &|db| {
        peek(db, "SELECT count(*) FROM videos").is_some_and(|n| n == 2)
            && peek(db, "SELECT count(*) FROM videos WHERE status = 'done'").is_some_and(|n| n >= 1)
    });
    assert_eq!(videos[0].status, "done", "the first input's review is whole: {:?}", videos[0]);
    assert!(videos[0].frames_analysed.unwrap_or(0) == 500, "{:?}", videos[0].frames_analysed);
}

/// Reviews `inputs` into `report` to its end with the kill tests' settings; returns stdout.
fn finished_run(inputs: &[&str], report: &Path, home: &Path) -> String {
    let out = Command::new(common::bin())
        .args(inputs)
        .args(["--out", report.to_str().unwrap(), "--model", MODEL, "--no-knowledge", "--every", "1", "-q"])
        .env("XDG_DATA_HOME", home)
        .output()
        .unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{stdout}{stderr}");
    stdout.into_owned()
}

/// A video's status, frames, and its objects' (track, first frame, last frame, detections).
type Holding = (String, usize, Vec<(i64, i64, i64, usize)>);

/// What a report holds, per video (by content): its status, frames, and each object's track,
/// first and last frame and detections; with the checks that nothing is held twice.
fn holdings(report: &Path) -> std::collections::BTreeMap<String, Holding> {
    let store = ReportStore::open(&report.join("report.sqlite")).unwrap();
    assert_eq!(store.integrity_check().unwrap(), "ok");
    let mut held = std::collections::BTreeMap::new();
    let objects = store.objects().unwrap();
    for v in store.videos().unwrap() {
        let key = v.content_sha256.clone().expect("a content key");
        let mut mine: Vec<(i64, i64, i64, usize)> = objects
            .iter()
            .filter(|o| o.video_id == v.id)
            .map(|o| (o.track, o.first_frame, o.last_frame, store.detections(o.id).unwrap().len()))
            .collect();
        mine.sort();
        let frames = store.frames(v.id).unwrap().len();
        assert!(held.insert(key, (v.status.clone(), frames, mine)).is_none(), "a second result for {}", v.path);
    }
    // The files are the database's: an object folder per object, each video's tables once.
    let mut folders: Vec<String> = std::fs::read_dir(report.join("objects"))
        .map(|d| d.flatten().map(|e| format!("objects/{}", e.file_name().to_str().unwrap())).collect())
        .unwrap_or_default();
    folders.sort();
    assert_eq!(folders, objects.iter().map(|o| o.folder.clone()).collect::<Vec<_>>(), "object folders");
    let frames = common::csv_records(&std::fs::read_to_string(report.join("frames.csv")).unwrap()).len();
    assert_eq!(frames, held.values().map(|h| h.1).sum::<usize>(), "frames.csv");
    held
}

/// Issue 27: an archive reviewed with kill -9 at three moments — as the run starts, in the
/// middle of a video with objects committed, and between two videos — then run to its end,
/// holds exactly what an uninterrupted review of it holds: every video once, done, with the
/// same frames and objects, nothing duplicated, no file left of a lost attempt. A run over the
/// finished archive again skips every video.
#[test]
fn an_archive_killed_three_times_then_finished_holds_each_video_once_as_an_uninterrupted_run() {
    let dir = tempfile::tempdir().unwrap();
    let archive = dir.path().join("archive");
    std::fs::create_dir_all(archive.join("2019")).unwrap();
    // The long video first (objects are committed while it is reviewed), then a shorter one.
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    std::fs::create_dir_all(&a).unwrap();
    std::fs::create_dir_all(&b).unwrap();
    std::fs::rename(common::sample_repeated(&a, 7), archive.join("2019/dive1.mp4")).unwrap();
    std::fs::rename(common::sample_repeated(&b, 2), archive.join("2019/dive2.mp4")).unwrap();
    let inputs = [archive.to_str().unwrap()];
    let reference = holdings(&{
        let r = dir.path().join("reference");
        finished_run(&inputs, &r, dir.path());
        r
    });
    assert_eq!(reference.len(), 2);
    assert!(reference.values().all(|h| h.0 == "done" && !h.2.is_empty()), "{reference:?}");
    let report = dir.path().join("report");
    // 1. As the run starts.
    killed_when("start", &inputs, &report, dir.path(), &|db| peek(db, "SELECT count(*) FROM runs").filter(|&n| n > 0));
    // 2. In the first video, objects committed.
    killed_when("mid-video", &inputs, &report, dir.path(), &|db| {
        peek(db, "SELECT count(*) FROM objects o JOIN videos v ON v.id = o.video_id WHERE v.status = 'reviewing'").filter(|&n| n >= 2)
    });
    // 3. Between the videos: the first done, the second under way.
    killed_when("between", &inputs, &report, dir.path(), &|db| {
        peek(db, "SELECT count(*) FROM videos WHERE status = 'done'")
            .filter(|&n| n >= 1)
            .and(peek(db, "SELECT count(*) FROM videos WHERE status = 'reviewing'").filter(|&n| n >= 1))
    });
    let out = finished_run(&inputs, &report, dir.path());
    assert!(out.contains("1 of 2 inputs already reviewed"), "the first video is not reviewed a third time: {out}");
    assert_eq!(holdings(&report), reference, "the killed and finished archive against the uninterrupted one");
    let store = ReportStore::open(&report.join("report.sqlite")).unwrap();
    let videos = store.videos().unwrap();
    assert!(
        videos.iter().all(|v| v.earlier_errors.as_deref().is_some_and(|e| e.contains("interrupted"))),
        "each kept the error of its lost attempt: {videos:?}"
    );
    drop(store);
    // Once more: nothing to do.
    let t0 = Instant::now();
    let out = finished_run(&inputs, &report, dir.path());
    assert!(out.contains("2 of 2 inputs already reviewed with these settings, skipped"), "{out}");
    eprintln!("re-run of the finished archive: {:.2} s", t0.elapsed().as_secs_f64());
    assert_eq!(holdings(&report), reference);
}

/// Issue 27 item 2: the report over an archive — an index with every video (status, objects
/// new and known, time taken, a link to its page), the failures named, classes counted across
/// videos; a page per video with its health, timeline and objects; object pages linking back to
/// their video's.
#[test]
fn an_archive_report_has_an_index_over_all_videos_and_a_page_for_each() {
    let dir = tempfile::tempdir().unwrap();
    let archive = dir.path().join("archive");
    for (k, seed) in [(1, 41u64), (2, 42), (3, 43)] {
        common::synth_video_at(&archive.join(format!("dive{k}/video.mp4")), 3.0, seed, 2, (160, 128));
    }
    let broken = archive.join("dive4/video.mp4");
    std::fs::create_dir_all(broken.parent().unwrap()).unwrap();
    std::fs::write(&broken, b"not a video").unwrap();
    let report = dir.path().join("report");
    let (code, out, err) =
        run(&[archive.to_str().unwrap(), "--out", report.to_str().unwrap(), "--model", MODEL, "--no-knowledge", "-q"], dir.path());
    assert_eq!(code, 3, "{out}{err}");
    let store = ReportStore::open(&report.join("report.sqlite")).unwrap();
    let videos = store.videos().unwrap();
    let objects = store.objects().unwrap();
    assert_eq!(videos.len(), 4);
    let index = std::fs::read_to_string(report.join("index.html")).unwrap();
    assert_eq!(index.matches("class=\"video-row\"").count(), 4, "a row a video");
    assert!(index.contains("id=\"count-videos\">4<") && index.contains("id=\"count-failed\" class=\"warn\">1<"), "totals");
    assert!(index.contains("id=\"failures\"") && index.contains("dive4&#x2F;video.mp4"), "the failure named");
    assert!(!index.contains("<h2>Timeline"), "the index of an archive leaves timelines to the video pages");
    assert_eq!(index.matches("class=\"card\"").count(), objects.len(), "a small archive's index keeps the gallery");
    for v in &videos {
        let page = report.join(format!("videos/{:05}/index.html", v.id));
        assert!(index.contains(&format!("href=\"videos/{:05}/index.html\"", v.id)), "a link to {}", v.path);
        let html = std::fs::read_to_string(&page).unwrap_or_else(|e| panic!("{}: {e}", page.display()));
        let mine: Vec<_> = objects.iter().filter(|o| o.video_id == v.id).collect();
        assert_eq!(html.matches("class=\"card\"").count(), mine.len(), "{}", v.path);
        assert!(html.contains("href=\"../../index.html\""), "back to the whole report");
        if v.status == "done" {
            assert!(html.contains("<h2>Timeline") && html.contains("Detector health"), "{}", v.path);
        }
        for o in mine {
            let p = std::fs::read_to_string(report.join(&o.folder).join("index.html")).unwrap();
            assert!(p.contains(&format!("href=\"../../videos/{:05}/index.html\"", v.id)), "object {} links its video", o.id);
        }
    }
    // Re-rendered from the database, the same pages.
    let before = std::fs::read_to_string(report.join(format!("videos/{:05}/index.html", videos[0].id))).unwrap();
    drop(store);
    let (code, out, err) = run(&["render", report.to_str().unwrap()], dir.path());
    assert_eq!(code, 0, "{out}{err}");
    let after = std::fs::read_to_string(report.join(format!("videos/{:05}/index.html", videos[0].id))).unwrap();
    let strip = |s: &str| s.lines().filter(|l| !l.contains("Generated")).collect::<Vec<_>>().join("\n");
    assert_eq!(strip(&after), strip(&before));
}

/// Issue 27 (regression): a report written before each video had its own tables kept their rows
/// in the top-level tables only; a run adding a video to such a report keeps the earlier
/// video's rows in every table, instead of joining only the folders that exist.
#[test]
fn a_report_from_before_per_video_tables_keeps_its_rows_when_a_video_is_added() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("report");
    let review = |video: &str| {
        let (code, out, err) = run(&[video, "--out", report.to_str().unwrap(), "--model", MODEL, "--no-knowledge", "-q"], dir.path());
        assert_eq!(code, 0, "{out}{err}");
    };
    review(&format!("{SAMPLE}/video.mp4"));
    let count = |name: &str| common::csv_records(&std::fs::read_to_string(report.join(name)).unwrap()).len();
    let before: Vec<usize> = ["frames.csv", "detections.csv", "tracks.csv"].iter().map(|n| count(n)).collect();
    assert!(before.iter().all(|&n| n > 0), "{before:?}");
    // As such a report was: the tables at the top only.
    std::fs::remove_dir_all(report.join("videos")).unwrap();
    let (clip, _) = common::synth_clip(2.0, 61, 1, (160, 128), false);
    review(clip.path().join("video.mp4").to_str().unwrap());
    let store = ReportStore::open(&report.join("report.sqlite")).unwrap();
    let videos = store.videos().unwrap();
    assert_eq!(videos.len(), 2);
    let frames: usize = videos.iter().map(|v| store.frames(v.id).unwrap().len()).sum();
    assert_eq!(count("frames.csv"), frames, "every video's frames");
    for (name, n) in ["frames.csv", "detections.csv", "tracks.csv"].iter().zip(before) {
        let rows = common::csv_records(&std::fs::read_to_string(report.join(name)).unwrap());
        let sample = rows.iter().filter(|r| r["video"].ends_with("dive-0001/video.mp4")).count();
        assert_eq!(sample, n, "{name}: the first video's rows kept");
    }
}
