//! Ingest on real files: synthesized H.264 clips, still images, and damaged or wrong inputs.

mod common;

use std::path::Path;

use vip_review::ingest::{self, FrameSource, IngestError, IngestOptions, Sampling};

fn opts(sampling: Sampling) -> IngestOptions {
    IngestOptions { sampling, ..IngestOptions::default() }
}

fn drain(src: &mut dyn FrameSource) -> Vec<(u64, f64)> {
    let mut out = Vec::new();
    while let Some(f) = src.next_frame().expect("decodes") {
        assert_eq!(f.rgb.len(), (f.width * f.height * 3) as usize);
        out.push((f.index, f.time_s));
    }
    out
}

/// Every frame of a video, decoded in one pass.
fn every_frame(path: &Path) -> Vec<ingest::Frame> {
    let mut src = ingest::open(path, &opts(Sampling::All)).unwrap();
    let mut all = Vec::new();
    while let Some(f) = src.next_frame().unwrap() {
        all.push(f);
    }
    all
}

#[test]
fn synthesized_clip_decodes_to_its_exact_frame_count_and_timestamps() {
    let (dir, cfg) = common::synth_clip(3.0, 7, 2, (320, 240), false);
    let mut src = ingest::open(&dir.path().join("video.mp4"), &opts(Sampling::All)).unwrap();
    let info = src.info().clone();
    assert_eq!((info.width, info.height), (320, 240));
    assert_eq!(info.fps, Some(25.0));
    assert_eq!(info.frames_expected, Some(cfg.frame_count()));
    let frames = drain(src.as_mut());
    assert_eq!(frames.len() as u64, cfg.frame_count(), "every frame, including the last");
    for (k, (index, t)) in frames.iter().enumerate() {
        assert_eq!(*index, k as u64);
        assert!((t - k as f64 / 25.0).abs() < 1e-9, "frame {k} at {t}");
    }
    assert!(src.damage().is_clean(), "{:?}", src.damage());
}

#[test]
fn frames_found_by_seeking_are_the_frames_of_a_full_pass() {
    // The report's full frames are read again by seeking after the pass: they must be the
    // very frames the review saw, in any order of request, near or far apart.
    let (dir, _) = common::synth_clip(6.0, 9, 2, (160, 128), false);
    let path = dir.path().join("video.mp4");
    let all = every_frame(&path);
    let wanted = [(120u64, 4.8), (3, 0.12), (4, 0.16), (149, 5.96), (120, 4.8), (60, 2.4)];
    let got = ingest::frames_at(&path, &wanted, &opts(Sampling::All)).unwrap();
    for ((index, t), f) in wanted.iter().zip(got) {
        let f = f.unwrap_or_else(|| panic!("frame {index} not found"));
        assert!((f.time_s - t).abs() < 1e-9, "frame {index}: {} s", f.time_s);
        assert!(f.rgb == all[*index as usize].rgb, "frame {index}: other pixels");
    }
    // Stills by index.
    let stills = dir.path().join("stills");
    std::fs::create_dir(&stills).unwrap();
    for k in [0usize, 50, 100] {
        image::save_buffer(stills.join(format!("img{k:03}.png")), &all[k].rgb, all[k].width, all[k].height, image::ColorType::Rgb8)
            .unwrap();
    }
    let got = ingest::frames_at(&stills, &[(2, 2.0), (0, 0.0)], &opts(Sampling::All)).unwrap();
    assert!(got[0].as_ref().unwrap().rgb == all[100].rgb && got[1].as_ref().unwrap().rgb == all[0].rgb);
}

/// The report's full frames (one per object) come one at a time, in time order, as the
/// visitor takes them: the review of a 60-minute clip held the best-view frames of all its 368
/// objects at once at the end (peak 475 MB instead of 190) before 2026-12-16.
#[test]
fn full_frames_for_the_report_come_one_at_a_time_in_time_order() {
    let (dir, _) = common::synth_clip(6.0, 9, 2, (160, 128), false);
    let path = dir.path().join("video.mp4");
    let wanted = [(120u64, 4.8), (3, 0.12), (4, 0.16), (149, 5.96), (120, 4.8), (60, 2.4)];
    let all = ingest::frames_at(&path, &wanted, &opts(Sampling::All)).unwrap();
    let mut visited: Vec<(usize, f64)> = Vec::new();
    ingest::frames_at_each(&path, &wanted, &opts(Sampling::All), &mut |k, f| {
        assert!(f.rgb == all[k].as_ref().unwrap().rgb, "request {k}: other pixels than frames_at's");
        visited.push((k, f.time_s));
        // The frame is the visitor's: dropped here, before the next is decoded.
    })
    .unwrap();
    assert_eq!(visited.len(), wanted.len());
    assert!(visited.windows(2).all(|w| w[0].1 <= w[1].1), "not in time order: {visited:?}");
}

#[test]
fn decoded_pixels_match_the_rendered_frame() {
    let (dir, cfg) = common::synth_clip(1.0, 3, 1, (320, 240), true);
    let scene = vip_review::synth::build_scene(&cfg).unwrap();
    let mut src = ingest::open(&dir.path().join("video.mp4"), &opts(Sampling::All)).unwrap();
    let mut checked = 0;
    while let Some(f) = src.next_frame().unwrap() {
        if f.index % 10 != 0 {
            continue;
        }
        let r = scene.render(f.index, true);
        let mse: f64 = f.rgb.iter().zip(&r.rgb).map(|(&a, &b)| (a as f64 - b as f64).powi(2)).sum::<f64>() / f.rgb.len() as f64;
        let psnr = 10.0 * (255.0f64 * 255.0 / mse).log10();
        assert!(psnr > 30.0, "frame {}: PSNR {psnr:.1} dB against the render", f.index);
        checked += 1;
    }
    assert_eq!(checked, 3);
}

#[test]
fn variable_frame_rate_video_keeps_its_own_timestamps() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("vfr.mp4");
    // Millisecond time base; bursts at 25 fps and 50 fps with a pause between.
    let ms: Vec<i64> = (0..10).map(|i| i * 40).chain((0..20).map(|i| 1000 + i * 20)).chain([1700, 2300, 2310]).collect();
    let mut w =
        vip_review::encode::H264Writer::create(&path, 64, 48, vip_review::encode::fps_rational(1000.0), 20, "veryfast", None).unwrap();
    for (k, &t) in ms.iter().enumerate() {
        w.push_at(&vec![(k * 7 % 255) as u8; 64 * 48 * 3], t).unwrap();
    }
    assert_eq!(w.finish().unwrap(), ms.len() as u64);
    let mut src = ingest::open(&path, &opts(Sampling::All)).unwrap();
    let frames = drain(src.as_mut());
    assert_eq!(frames.len(), ms.len());
    for ((index, t), (k, want)) in frames.iter().zip(ms.iter().enumerate()) {
        assert_eq!(*index, k as u64);
        assert!((t - *want as f64 / 1000.0).abs() < 1e-6, "frame {k}: {t} s, want {want} ms");
    }
    assert!(src.damage().is_clean(), "irregular timing is not damage: {:?}", src.damage());
    // Sampling at 5 frames/s goes by time, not by count.
    let mut sampled = ingest::open(&path, &opts(Sampling::Fps(5.0))).unwrap();
    let times: Vec<f64> = drain(sampled.as_mut()).into_iter().map(|f| f.1).collect();
    assert_eq!(times, vec![0.0, 0.2, 1.0, 1.2, 1.7, 2.3]);
}

#[test]
fn sampling_by_rate_and_by_count_and_resizing() {
    let (dir, _) = common::synth_clip(2.0, 8, 1, (320, 240), false);
    let path = dir.path().join("video.mp4");
    let mut by_rate = ingest::open(&path, &opts(Sampling::Fps(5.0))).unwrap();
    let got = drain(by_rate.as_mut());
    assert_eq!(got.iter().map(|f| f.0).collect::<Vec<_>>(), vec![0, 5, 10, 15, 20, 25, 30, 35, 40, 45]);
    assert_eq!(by_rate.frames_decoded(), 50);

    let mut every = ingest::open(&path, &opts(Sampling::Every(7))).unwrap();
    assert_eq!(drain(every.as_mut()).len(), 8); // 0, 7, ..., 49

    let small = IngestOptions { size: Some((160, 128)), ..opts(Sampling::Every(25)) };
    let mut src = ingest::open(&path, &small).unwrap();
    let f = src.next_frame().unwrap().unwrap();
    assert_eq!((f.width, f.height, f.rgb.len()), (160, 128, 160 * 128 * 3));
}

#[test]
fn missing_file_is_named_in_the_error() {
    let err = ingest::open(Path::new("/no/such/dive.mp4"), &opts(Sampling::All)).err().unwrap();
    assert!(matches!(err, IngestError::NotFound { .. }));
    assert!(err.to_string().contains("/no/such/dive.mp4"), "{err}");
}

#[test]
fn a_text_file_is_not_a_video() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notes.mp4");
    std::fs::write(&path, "these are field notes, not a video\n".repeat(50)).unwrap();
    let err = ingest::open(&path, &opts(Sampling::All)).err().unwrap();
    assert!(matches!(err, IngestError::NotMedia { .. }), "{err:?}");
    assert!(err.to_string().contains("notes.mp4"));
    let empty = dir.path().join("empty.mov");
    std::fs::write(&empty, b"").unwrap();
    assert!(matches!(ingest::open(&empty, &opts(Sampling::All)).err().unwrap(), IngestError::NotMedia { .. }));
}

#[test]
fn audio_only_file_has_no_video_stream() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("hydrophone.wav");
    common::write_wav(&path);
    let err = ingest::open(&path, &opts(Sampling::All)).err().unwrap();
    match &err {
        IngestError::NoVideoStream { streams, .. } => assert!(streams.contains("audio"), "{streams}"),
        other => panic!("expected NoVideoStream, got {other:?}"),
    }
    assert!(err.to_string().contains("hydrophone.wav"));
}

#[test]
fn video_with_zero_frames_is_an_error_not_an_empty_success() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("empty.mp4");
    let w = vip_review::encode::H264Writer::create(&path, 64, 64, vip_review::encode::fps_rational(25.0), 23, "veryfast", None).unwrap();
    assert_eq!(w.finish().unwrap(), 0);
    let result = ingest::open(&path, &opts(Sampling::All)).and_then(|mut s| {
        while s.next_frame()?.is_some() {}
        Ok(())
    });
    let err = result.expect_err("no frames must be an error");
    assert!(matches!(err, IngestError::NoFrames { .. } | IngestError::NoVideoStream { .. }), "{err:?}");
    assert!(err.to_string().contains("empty.mp4"), "{err}");
}

#[test]
fn truncated_file_keeps_the_frames_before_the_cut_and_reports_the_loss() {
    let (dir, cfg) = common::synth_clip(4.0, 9, 2, (320, 240), false);
    let cut = dir.path().join("cut.mp4");
    common::truncate_copy(&dir.path().join("video.mp4"), &cut, 0.6);
    let mut src = ingest::open(&cut, &opts(Sampling::All)).unwrap();
    let frames = drain(src.as_mut());
    let total = cfg.frame_count();
    assert!(frames.len() as u64 > total / 3 && (frames.len() as u64) < total, "{} of {total}", frames.len());
    let d = src.damage();
    assert!(d.truncated.is_some(), "{d:?}");
    assert_eq!(frames.len() as u64 + d.missing_frames, total, "{d:?}");
    assert!(d.summary().contains("frames missing"));
}

#[test]
fn file_cut_inside_its_header_is_a_clear_error() {
    let (dir, _) = common::synth_clip(1.0, 10, 1, (320, 240), false);
    let cut = dir.path().join("stub.mp4");
    common::truncate_copy(&dir.path().join("video.mp4"), &cut, 0.002);
    let err = ingest::open(&cut, &opts(Sampling::All)).and_then(|mut s| {
        while s.next_frame()?.is_some() {}
        Ok(())
    });
    let err = err.expect_err("a file without its index cannot be read");
    assert!(err.to_string().contains("stub.mp4"), "{err}");
}

#[test]
fn corruption_in_the_middle_is_counted_and_decoding_goes_on() {
    let (dir, cfg) = common::synth_clip(4.0, 11, 2, (320, 240), false);
    let bad = dir.path().join("corrupt.mp4");
    common::corrupt_copy(&dir.path().join("video.mp4"), &bad, 0.5, 6000);
    let mut src = ingest::open(&bad, &opts(Sampling::All)).unwrap();
    let frames = drain(src.as_mut());
    let d = src.damage().clone();
    assert!(!d.is_clean(), "garbage in the middle must show as damage");
    assert!(d.events.iter().any(|e| e.time_s.is_some()), "{d:?}");
    // Frames after the damage still come out, with the right times.
    let last = frames.last().unwrap();
    assert!(last.1 > 3.5, "decoding stopped at {}", last.1);
    let times: Vec<String> = frames.iter().map(|f| format!("{}:{:.2}", f.0, f.1)).collect();
    assert_eq!(frames.len() as u64 + d.missing_frames, cfg.frame_count(), "{} frames {}", frames.len(), times.join(" "));
}

fn write_png(path: &Path, w: u32, h: u32, shade: u8) {
    image::RgbImage::from_pixel(w, h, image::Rgb([shade, shade / 2, 255 - shade])).save(path).unwrap();
}

#[test]
fn folder_of_stills_is_read_in_natural_order_with_interval_times() {
    let dir = tempfile::tempdir().unwrap();
    for (i, name) in ["img10.png", "img2.png", "img1.png"].iter().enumerate() {
        write_png(&dir.path().join(name), 40, 30, 60 * i as u8);
    }
    std::fs::write(dir.path().join("readme.txt"), "not an image").unwrap();
    let o = IngestOptions { stills_interval_s: 2.0, ..opts(Sampling::All) };
    let mut src = ingest::open(dir.path(), &o).unwrap();
    assert_eq!(src.info().frames_expected, Some(3));
    let mut shades = Vec::new();
    let mut times = Vec::new();
    while let Some(f) = src.next_frame().unwrap() {
        shades.push(f.rgb[0]);
        times.push(f.time_s);
    }
    assert_eq!(shades, vec![120, 60, 0], "img1, img2, img10");
    assert_eq!(times, vec![0.0, 2.0, 4.0]);
}

#[test]
fn a_broken_still_is_counted_and_the_rest_are_delivered() {
    let dir = tempfile::tempdir().unwrap();
    write_png(&dir.path().join("a1.png"), 32, 32, 10);
    std::fs::write(dir.path().join("a2.png"), b"\x89PNG broken").unwrap();
    write_png(&dir.path().join("a3.png"), 64, 48, 20);
    let o = IngestOptions { size: Some((32, 32)), ..opts(Sampling::All) };
    let mut src = ingest::open(dir.path(), &o).unwrap();
    let got = drain(src.as_mut());
    assert_eq!(got.iter().map(|f| f.0).collect::<Vec<_>>(), vec![0, 2]);
    let d = src.damage();
    assert_eq!(d.missing_frames, 1);
    assert!(d.events[0].what.contains("a2.png"), "{d:?}");
}

#[test]
fn list_file_and_empty_folder() {
    let dir = tempfile::tempdir().unwrap();
    write_png(&dir.path().join("x.png"), 16, 16, 1);
    write_png(&dir.path().join("y.png"), 16, 16, 2);
    let list = dir.path().join("transect.txt");
    std::fs::write(&list, "# transect 4\ny.png\n\nx.png\n").unwrap();
    let mut src = ingest::open(&list, &opts(Sampling::All)).unwrap();
    assert_eq!(src.next_frame().unwrap().unwrap().rgb[0], 2, "list order is kept");
    let empty = tempfile::tempdir().unwrap();
    let err = ingest::open(empty.path(), &opts(Sampling::All)).err().unwrap();
    assert!(matches!(err, IngestError::NoImages { .. }));
}

#[test]
fn other_containers_and_codecs_decode_frame_exactly() {
    let (dir, cfg) = common::synth_clip(2.0, 12, 1, (160, 128), false);
    let src_path = dir.path().join("video.mp4");
    for (name, codec) in [("clip.avi", "mpeg4"), ("clip.mkv", "ffv1"), ("clip.mov", "mjpeg")] {
        let out = dir.path().join(name);
        let status = std::process::Command::new("ffmpeg")
            .args(["-v", "error", "-nostdin", "-y", "-i"])
            .arg(&src_path)
            .args(["-c:v", codec])
            .arg(&out)
            .status()
            .expect("ffmpeg is installed by the setup script");
        assert!(status.success());
        let mut src = ingest::open(&out, &opts(Sampling::All)).unwrap();
        let frames = drain(src.as_mut());
        assert_eq!(frames.len() as u64, cfg.frame_count(), "{name}");
        assert!((frames[30].1 - 30.0 / 25.0).abs() < 1e-3, "{name}: {:?}", frames[30]);
        assert!(src.damage().is_clean(), "{name}: {:?}", src.damage());
    }
}

#[test]
fn spread_frames_seek_to_evenly_spaced_times_with_the_same_pixels() {
    let (dir, _) = common::synth_clip(4.0, 13, 2, (160, 128), false);
    let path = dir.path().join("video.mp4");
    let spread = ingest::spread_frames(&path, 5, &opts(Sampling::All), true).unwrap();
    let times: Vec<f64> = spread.iter().map(|f| f.time_s).collect();
    assert_eq!(times, vec![0.4, 1.2, 2.0, 2.8, 3.6]);
    let mut all = ingest::open(&path, &opts(Sampling::All)).unwrap();
    let mut k = 0;
    while let Some(f) = all.next_frame().unwrap() {
        if k < spread.len() && f.index == spread[k].index {
            assert!(f.rgb == spread[k].rgb, "frame {} decoded after a seek differs", f.index);
            k += 1;
        }
    }
    assert_eq!(k, 5);
}

/// The stretch learning keeps only what it learns from each frame: the mapping form must see
/// the frames the collecting one keeps, in the same order, with the same pixels, and fall back
/// to exact seeking as it does.
#[test]
fn spread_frames_within_map_sees_the_frames_spread_frames_within_keeps() {
    let (dir, _) = common::synth_clip(6.0, 14, 2, (160, 128), false);
    let path = dir.path().join("video.mp4");
    for exact in [false, true] {
        let kept = ingest::spread_frames_within(&path, Some((1.0, 5.0)), 6, &opts(Sampling::All), exact).unwrap();
        let mut places = Vec::new();
        let seen = ingest::spread_frames_within_map(&path, Some((1.0, 5.0)), 6, &opts(Sampling::All), exact, |k, f| {
            places.push(k);
            (f.index, f.time_s, f.rgb.iter().map(|&v| v as u64).sum::<u64>())
        })
        .unwrap();
        // Each frame's place among those kept, from 0 (again from 0 when a keyframe seek found
        // too few and exact seeking took over).
        assert_eq!(places[places.len() - seen.len()..], (0..seen.len()).collect::<Vec<_>>()[..], "exact {exact}");
        assert_eq!(seen.len(), 6, "exact {exact}: a frame for each target (the short clip has few keyframes: exact seeking)");
        assert!(seen.iter().all(|s| s.1 >= 1.0 - 0.02 && s.1 < 5.0), "{seen:?}");
        let want: Vec<(u64, f64, u64)> = kept.iter().map(|f| (f.index, f.time_s, f.rgb.iter().map(|&v| v as u64).sum::<u64>())).collect();
        assert_eq!(seen, want, "exact {exact}");
    }
}

#[test]
fn frames_left_undecoded_are_frames_the_sampling_does_not_take() {
    // At an analysis rate or every Nth frame, non-reference frames the sampler will not take are
    // not decoded: the frames delivered must be the very frames of decoding everything, with the
    // same indices, times, pixels and damage report, on whole, cut and corrupted files alike.
    let (dir, cfg) = common::synth_clip(6.0, 12, 2, (320, 240), false);
    let path = dir.path().join("video.mp4");
    let cut = dir.path().join("cut.mp4");
    common::truncate_copy(&path, &cut, 0.7);
    let bad = dir.path().join("bad.mp4");
    common::corrupt_copy(&path, &bad, 0.5, 3000);
    let read = |p: &Path, sampling: Sampling, decode_all: bool| {
        let mut src = ingest::open(p, &IngestOptions { sampling, decode_all, ..IngestOptions::default() }).unwrap();
        let mut frames = Vec::new();
        while let Some(f) = src.next_frame().unwrap() {
            frames.push(f);
        }
        (frames, src.frames_decoded(), src.frames_skipped(), src.damage().clone())
    };
    for (file, whole) in [(&path, true), (&cut, false)] {
        let samplings = [
            Sampling::Fps(5.0),
            Sampling::Fps(3.0),
            Sampling::Fps(7.0),
            Sampling::Fps(1.0),
            Sampling::Every(5),
            Sampling::Every(2),
            Sampling::Every(7),
        ];
        for sampling in samplings {
            let (skipping, read_s, skipped, damage_s) = read(file, sampling, false);
            let (all, read_a, none, damage_a) = read(file, sampling, true);
            let what = format!("{} at {sampling:?}", file.display());
            assert_eq!(none, 0, "{what}");
            assert!(skipped > 0, "{what}: nothing left undecoded");
            assert_eq!(skipping.len(), all.len(), "{what}");
            for (a, b) in skipping.iter().zip(&all) {
                assert_eq!((a.index, a.time_s), (b.index, b.time_s), "{what}");
                assert!(a.rgb == b.rgb, "{what}: frame {} has other pixels", a.index);
            }
            assert_eq!(read_s, read_a, "{what}: frames read");
            assert_eq!(
                (damage_s.missing_frames, damage_s.truncated.is_some()),
                (damage_a.missing_frames, damage_a.truncated.is_some()),
                "{what}"
            );
            if whole {
                assert_eq!(read_s, cfg.frame_count(), "{what}");
                assert!(damage_s.is_clean(), "{what}: {damage_s:?}");
            }
        }
    }
    // Damage the decoder reports only once it has the later packets: a frame lost just before
    // a time on the grid can move the frame taken there by a frame or two, but every frame
    // delivered is the frame of that index decoding everything, and about as many come.
    let (every, ..) = read(&bad, Sampling::All, true);
    let (skipping, _, skipped, damage) = read(&bad, Sampling::Fps(5.0), false);
    let (all, ..) = read(&bad, Sampling::Fps(5.0), true);
    assert!(skipped > 0 && !damage.is_clean());
    assert!(skipping.len().abs_diff(all.len()) <= 2, "{} frames against {}", skipping.len(), all.len());
    for f in &skipping {
        let same = every.iter().find(|g| g.index == f.index).unwrap_or_else(|| panic!("frame {} not in the full decode", f.index));
        assert!(same.time_s == f.time_s && same.rgb == f.rgb, "frame {}", f.index);
    }
    // By index, indices tied to time: a lost frame takes its slot, so the frames are the same.
    let (skipping, _, skipped, _) = read(&bad, Sampling::Every(5), false);
    let (all, ..) = read(&bad, Sampling::Every(5), true);
    assert!(skipped > 0);
    assert_eq!(skipping.len(), all.len());
    for (a, b) in skipping.iter().zip(&all) {
        assert!(
            (a.index, a.time_s) == (b.index, b.time_s) && a.rgb == b.rgb,
            "every 5 of the damaged clip: frame {} against {}",
            a.index,
            b.index
        );
    }
    // Other codecs with B-frames, in other containers (their timestamps as those carry them).
    for (name, args) in [("b.avi", ["-c:v", "mpeg4", "-bf", "2"]), ("b.ts", ["-c:v", "mpeg2video", "-bf", "2"])] {
        let out = dir.path().join(name);
        let status = std::process::Command::new("ffmpeg")
            .args(["-v", "error", "-nostdin", "-y", "-i"])
            .arg(&path)
            .args(args)
            .arg(&out)
            .status()
            .expect("ffmpeg is installed by the setup script");
        assert!(status.success());
        for sampling in [Sampling::Fps(5.0), Sampling::Every(5)] {
            let (skipping, read_s, skipped, damage) = read(&out, sampling, false);
            let (all, read_a, ..) = read(&out, sampling, true);
            assert!(skipped > 0 && damage.is_clean() && read_s == read_a, "{name} at {sampling:?}: {skipped} skipped, {damage:?}");
            assert_eq!(skipping.len(), all.len(), "{name} at {sampling:?}");
            for (a, b) in skipping.iter().zip(&all) {
                assert!(
                    (a.index, a.time_s) == (b.index, b.time_s) && a.rgb == b.rgb,
                    "{name} at {sampling:?}: frame {} against {}",
                    a.index,
                    b.index
                );
            }
        }
    }
    // Every frame: all decoded.
    assert_eq!(read(&path, Sampling::All, false).2, 0);
    assert_eq!(read(&path, Sampling::Every(1), false).2, 0);
}

#[test]
fn keyframes_found_by_seeking_are_the_frames_of_a_full_pass() {
    // Frames spread over a video (overlay, baseline, threshold, fitting) are its keyframes,
    // each decoded alone right after its seek: the very frames of decoding everything.
    let (dir, _) = common::synth_clip(8.0, 13, 2, (320, 240), false);
    let path = dir.path().join("video.mp4");
    let all = every_frame(&path);
    for threads in [0, 1] {
        let o = IngestOptions { threads, ..opts(Sampling::All) };
        let spread = ingest::spread_frames(&path, 12, &o, false).unwrap();
        assert!(spread.len() >= 3, "{} keyframes", spread.len());
        for w in spread.windows(2) {
            assert!(w[0].time_s < w[1].time_s);
        }
        for f in &spread {
            let same = all.iter().find(|g| (g.time_s - f.time_s).abs() < 1e-9).unwrap_or_else(|| panic!("no frame at {} s", f.time_s));
            assert!(same.rgb == f.rgb, "the keyframe at {} s has other pixels", f.time_s);
        }
    }
}

/// Issue 26 item 2: a Matroska or WebM file cut short says so — its header states the duration,
/// which survives the cut — with the frames lost within a few of what ffprobe finds; a
/// transport stream cut part-way through a packet is reported cut (its duration is measured
/// from what is left, so the frames lost after the cut cannot be told). Before, all three said
/// "no damage".
#[test]
fn matroska_webm_and_transport_streams_cut_short_report_the_loss() {
    let (dir, cfg) = common::synth_clip(6.0, 12, 2, (320, 240), false);
    let total = cfg.frame_count();
    let src = dir.path().join("video.mp4");
    for (ext, codec) in [
        ("mkv", &["-c", "copy"][..]),
        ("webm", &["-c:v", "libvpx", "-b:v", "400k", "-deadline", "realtime", "-cpu-used", "8"]),
        ("ts", &["-c", "copy"]),
    ] {
        let whole = dir.path().join(format!("whole.{ext}"));
        let st = std::process::Command::new("ffmpeg").args(["-v", "error", "-y", "-i"]).arg(&src).args(codec).arg(&whole).status().unwrap();
        assert!(st.success(), "{ext}");
        // The whole file is clean.
        let mut s = ingest::open(&whole, &opts(Sampling::All)).unwrap();
        drain(s.as_mut());
        assert!(s.damage().is_clean(), "{ext}: {:?}", s.damage());
        // Cut at half its size (and, for TS, not on a packet's boundary).
        let cut = dir.path().join(format!("cut.{ext}"));
        let bytes = std::fs::read(&whole).unwrap();
        std::fs::write(&cut, &bytes[..bytes.len() / 2 + 7]).unwrap();
        let mut s = ingest::open(&cut, &opts(Sampling::All)).unwrap();
        let frames = drain(s.as_mut()).len() as u64;
        let d = s.damage();
        assert!(d.truncated.is_some(), "{ext}: {d:?}");
        let probe = common::ffprobe_frames(&cut).expect("ffprobe reads the cut file");
        assert!(frames.abs_diff(probe) <= 2, "{ext}: {frames} decoded, ffprobe {probe}");
        if ext != "ts" {
            assert!((frames + d.missing_frames).abs_diff(total) <= 3, "{ext}: {frames} + {} missing of {total}", d.missing_frames);
        } else {
            assert!(d.truncated.as_deref().unwrap().contains("cut"), "{d:?}");
        }
    }
}
