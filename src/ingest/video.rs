//! Video files through FFmpeg (ffmpeg-next against the system's libav*).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::{Arc, Once};
use std::thread::JoinHandle;

use ff::format::Pixel;
use ff::media::Type as Media;
use ffmpeg_next as ff;

use super::{default_threads, DamageReport, Frame, FrameSource, IngestError, IngestOptions, Sampler, SourceInfo, SourceKind};

static INIT: Once = Once::new();

/// Initialises FFmpeg once per process and silences its own logging: damage is reported
/// through [`DamageReport`] instead of lines on stderr. `VIP_FFMPEG_LOG=1` turns the log on.
pub fn init_ffmpeg() {
    INIT.call_once(|| {
        let _ = ff::init();
        let level = if std::env::var_os("VIP_FFMPEG_LOG").is_some() { ff::util::log::Level::Warning } else { ff::util::log::Level::Quiet };
        ff::util::log::set_level(level);
    });
}

/// Owns an `SwsContext`. The context is plain heap state with no thread affinity; its owner
/// uses it from one thread at a time, so moving it between threads is sound.
pub(crate) struct Sws(pub(crate) ff::software::scaling::Context);
unsafe impl Send for Sws {}

struct Scaler {
    ctx: Sws,
    key: (Pixel, u32, u32),
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum State {
    Reading,
    Draining,
    Done,
}

/// A video file decoded frame by frame. Demuxing and decoding run on a thread of their own
/// (plus FFmpeg's frame threads); conversion to RGB runs on the caller's thread, so the two
/// overlap. Frames the sampling skips are never converted.
pub struct VideoSource {
    info: SourceInfo,
    rx: Receiver<Msg>,
    converter: Converter,
    damage: DamageReport,
    decoded: Arc<AtomicU64>,
    skipped: Arc<AtomicU64>,
    done: bool,
    thread: Option<JoinHandle<()>>,
}

enum Msg {
    Frame(u64, f64, ff::frame::Video),
    End(Result<(), IngestError>, DamageReport),
}

/// Decoded frames queued between the decoding thread and the converting caller.
const QUEUE: usize = 8;

/// The demuxing and decoding side.
struct Decoder {
    info: SourceInfo,
    input: ff::format::context::Input,
    decoder: ff::decoder::Video,
    stream_index: usize,
    /// The time base as numerator and denominator, for exact tick → second conversion.
    tb_num: i64,
    tb_den: i64,
    start_pts: Option<i64>,
    /// Expected ticks between frames for constant-rate video (gap detection), else `None`.
    frame_ticks: Option<f64>,
    /// Frame count the container lists (not an estimate), for truncation detection.
    frames_listed: Option<u64>,
    /// Without a listed count: the frames the container's stated duration holds (Matroska and
    /// WebM say it in their header, which survives a cut), for the same; `None` when the
    /// duration is only an estimate from the bitrate.
    frames_by_duration: Option<u64>,
    /// Why the file looks cut, known before decoding (a transport stream whose size is not a
    /// whole number of its packets).
    cut: Option<String>,
    decoded: ff::frame::Video,
    sampler: Sampler,
    damage: DamageReport,
    /// Frames read: decoded, or left undecoded (counted in `frames_skipped` too).
    frames_decoded: Arc<AtomicU64>,
    frames_skipped: Arc<AtomicU64>,
    /// Whether non-reference frames the sampler will not take are left undecoded.
    skip_unsampled: bool,
    /// Timestamps of the packets sent with non-reference frames discarded: each is a frame
    /// the decoder leaves out if it is one (a reference frame still comes out).
    discarding: std::collections::BTreeSet<i64>,
    /// Whether the decoder is discarding non-reference frames now.
    discard_on: bool,
    /// Non-reference frames before this time (seconds) are not wanted either: a search for
    /// a frame at a given time decodes on to it.
    discard_before: Option<f64>,
    /// Index the next frame gets: decoded frames plus the slots of frames found missing.
    next_index: u64,
    last_pts: Option<i64>,
    last_time_s: f64,
    state: State,
}

/// How far past the duration the container states a timestamp may be before it is taken for
/// damage (durations are rounded, and some files run a little past theirs).
const PAST_END_S: f64 = 5.0;

fn rational(r: ff::Rational) -> Option<f64> {
    (r.numerator() > 0 && r.denominator() > 0).then(|| r.numerator() as f64 / r.denominator() as f64)
}

impl VideoSource {
    /// Opens the file and starts decoding it. Errors about the file as a whole (missing, not a
    /// video, no video stream, no decoder) come from here.
    pub fn open(path: &Path, opts: &IngestOptions) -> Result<Self, IngestError> {
        let mut dec = Decoder::open(path, opts)?;
        let info = dec.info.clone();
        let decoded = dec.frames_decoded.clone();
        let skipped = dec.frames_skipped.clone();
        let (tx, rx) = sync_channel(QUEUE);
        let thread = std::thread::Builder::new()
            .name("vip-decode".into())
            .spawn(move || loop {
                match dec.next_decoded() {
                    Ok(Some((i, t, f))) => {
                        if tx.send(Msg::Frame(i, t, f)).is_err() {
                            return; // the caller stopped reading
                        }
                    }
                    Ok(None) => {
                        let _ = tx.send(Msg::End(Ok(()), dec.damage.clone()));
                        return;
                    }
                    Err(e) => {
                        let _ = tx.send(Msg::End(Err(e), dec.damage.clone()));
                        return;
                    }
                }
            })
            .map_err(|e| IngestError::Io { path: path.to_owned(), source: e })?;
        Ok(VideoSource {
            converter: Converter::new(&info),
            info,
            rx,
            damage: DamageReport::default(),
            decoded,
            skipped,
            done: false,
            thread: Some(thread),
        })
    }
}

/// Converts decoded pictures to packed RGB at the output size (swscale, rebuilt when the
/// picture's format or size changes mid-stream).
struct Converter {
    scaler: Option<Scaler>,
    converted: ff::frame::Video,
    out: (u32, u32),
    path: PathBuf,
    codec: String,
}

impl Converter {
    fn new(info: &SourceInfo) -> Self {
        Converter {
            scaler: None,
            converted: ff::frame::Video::empty(),
            out: (info.out_width, info.out_height),
            path: info.path.clone(),
            codec: info.codec.clone(),
        }
    }

    fn convert(&mut self, decoded: &ff::frame::Video, index: u64, time_s: f64) -> Result<Frame, IngestError> {
        let (ow, oh) = (self.out.0, self.out.1);
        let key = (decoded.format(), decoded.width(), decoded.height());
        if self.scaler.as_ref().map(|s| s.key) != Some(key) {
            let ctx =
                ff::software::scaling::Context::get(key.0, key.1, key.2, Pixel::RGB24, ow, oh, ff::software::scaling::Flags::BILINEAR)
                    .map_err(|e| IngestError::Decoder {
                        path: self.path.clone(),
                        codec: self.codec.clone(),
                        reason: format!("cannot convert {:?} {}x{} to RGB: {e}", key.0, key.1, key.2),
                    })?;
            self.scaler = Some(Scaler { ctx: Sws(ctx), key });
            self.converted = ff::frame::Video::empty();
        }
        let scaler = self.scaler.as_mut().expect("scaler set above");
        scaler.ctx.0.run(decoded, &mut self.converted).map_err(|e| IngestError::Decoder {
            path: self.path.clone(),
            codec: self.codec.clone(),
            reason: format!("colour conversion failed: {e}"),
        })?;
        let stride = self.converted.stride(0);
        let row = ow as usize * 3;
        let data = self.converted.data(0);
        let mut rgb = Vec::with_capacity(row * oh as usize);
        for y in 0..oh as usize {
            rgb.extend_from_slice(&data[y * stride..y * stride + row]);
        }
        Ok(Frame { index, time_s, width: ow, height: oh, rgb })
    }
}

impl Drop for VideoSource {
    fn drop(&mut self) {
        // Closing the queue stops the decoding thread at its next frame.
        let (_, rx) = sync_channel(1);
        drop(std::mem::replace(&mut self.rx, rx));
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl FrameSource for VideoSource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn next_frame(&mut self) -> Result<Option<Frame>, IngestError> {
        if self.done {
            return Ok(None);
        }
        match self.rx.recv() {
            Ok(Msg::Frame(index, time_s, decoded)) => self.converter.convert(&decoded, index, time_s).map(Some),
            Ok(Msg::End(result, damage)) => {
                self.done = true;
                self.damage = damage;
                result.map(|()| None)
            }
            Err(_) => {
                self.done = true;
                Err(IngestError::Decoder {
                    path: self.info.path.clone(),
                    codec: self.info.codec.clone(),
                    reason: "the decoding thread stopped unexpectedly".into(),
                })
            }
        }
    }

    fn damage(&self) -> &DamageReport {
        &self.damage
    }

    fn frames_decoded(&self) -> u64 {
        self.decoded.load(Ordering::Relaxed)
    }

    fn frames_skipped(&self) -> u64 {
        self.skipped.load(Ordering::Relaxed)
    }
}

impl Decoder {
    fn open(path: &Path, opts: &IngestOptions) -> Result<Self, IngestError> {
        init_ffmpeg();
        let p = || path.to_path_buf();
        if !path.exists() {
            return Err(IngestError::NotFound { path: p() });
        }
        let input = open_input(path).map_err(|e| IngestError::NotMedia { path: p(), reason: describe_open_error(&e) })?;
        let stream = input
            .streams()
            .filter(|s| s.parameters().medium() == Media::Video)
            .filter(|s| !s.disposition().contains(ff::format::stream::Disposition::ATTACHED_PIC))
            .max_by_key(|s| {
                let par = s.parameters();
                // SAFETY: plain field reads of the stream's codec parameters.
                let (w, h) = unsafe { ((*par.as_ptr()).width as i64, (*par.as_ptr()).height as i64) };
                (s.frames().max(0), w * h)
            })
            .ok_or_else(|| IngestError::NoVideoStream { path: p(), streams: list_streams(&input) })?;
        let stream_index = stream.index();
        let params = stream.parameters();
        let codec_name = ff::codec::decoder::find(params.id())
            .map(|c| c.name().to_string())
            .unwrap_or_else(|| format!("{:?}", params.id()).to_lowercase());
        let stream_tb = if rational(stream.time_base()).is_some() { stream.time_base() } else { ff::Rational::new(1, 90_000) };
        let time_base = rational(stream_tb).expect("positive time base");
        let avg = rational(stream.avg_frame_rate());
        let real = rational(stream.rate());
        let fps = avg.or(real);
        let start_pts = (stream.start_time() != ff::ffi::AV_NOPTS_VALUE).then(|| stream.start_time());
        let duration_s = if stream.duration() > 0 {
            Some(stream.duration() as f64 * time_base)
        } else if input.duration() > 0 {
            Some(input.duration() as f64 / ff::ffi::AV_TIME_BASE as f64)
        } else {
            None
        };
        let frames_listed = (stream.frames() > 0).then(|| stream.frames() as u64);
        // SAFETY: a plain field read of the open format context.
        let from_bitrate =
            unsafe { (*input.as_ptr()).duration_estimation_method } == ff::ffi::AVDurationEstimationMethod::AVFMT_DURATION_FROM_BITRATE;
        // A transport stream is a sequence of 188-byte packets (192 in M2TS): a size that is
        // neither a multiple of 188 nor of 192 ends part-way through one.
        let cut = (input.format().name() == "mpegts")
            .then(|| std::fs::metadata(path).map(|m| m.len()).unwrap_or(0))
            .filter(|&n| n % 188 != 0 && n % 192 != 0)
            .map(|n| format!("the file ends part-way through a transport-stream packet ({n} bytes): it was cut"));
        let frames_expected = frames_listed.or_else(|| Some((duration_s? * fps?).round() as u64).filter(|&n| n > 0));
        // Gaps can only be told from variable timing when the rate is constant.
        let frame_ticks = match (avg, real) {
            (Some(a), Some(r)) if (a - r).abs() / r < 0.01 => Some(1.0 / (a * time_base)),
            _ => None,
        };
        let creation_time = input
            .metadata()
            .get("creation_time")
            .map(str::to_string)
            .or_else(|| stream.metadata().get("creation_time").map(str::to_string));

        let mut ctx = ff::codec::context::Context::from_parameters(params).map_err(|e| IngestError::Decoder {
            path: p(),
            codec: codec_name.clone(),
            reason: e.to_string(),
        })?;
        ctx.set_threading(ff::threading::Config {
            kind: ff::threading::Type::Frame,
            count: default_threads(opts.threads),
            ..Default::default()
        });
        let decoder =
            ctx.decoder().video().map_err(|e| IngestError::Decoder { path: p(), codec: codec_name.clone(), reason: e.to_string() })?;
        let (width, height) = (decoder.width(), decoder.height());
        if width == 0 || height == 0 {
            return Err(IngestError::Decoder { path: p(), codec: codec_name, reason: "the stream does not say its picture size".into() });
        }
        let (out_width, out_height) = opts.size.unwrap_or((width, height));
        if let Some(why) = super::too_large(out_width, out_height) {
            return Err(IngestError::Invalid { path: p(), reason: why });
        }
        let info = SourceInfo {
            path: p(),
            kind: SourceKind::Video,
            width,
            height,
            out_width,
            out_height,
            fps,
            duration_s,
            frames_expected,
            codec: codec_name,
            creation_time,
        };
        Ok(Decoder {
            info,
            input,
            decoder,
            stream_index,
            tb_num: stream_tb.numerator().max(1) as i64,
            tb_den: stream_tb.denominator().max(1) as i64,
            start_pts,
            frame_ticks,
            frames_listed,
            frames_by_duration: if frames_listed.is_none() && !from_bitrate { frames_expected } else { None },
            cut,
            decoded: ff::frame::Video::empty(),
            sampler: Sampler::new(opts.sampling),
            damage: DamageReport::default(),
            frames_decoded: Arc::new(AtomicU64::new(0)),
            frames_skipped: Arc::new(AtomicU64::new(0)),
            skip_unsampled: !opts.decode_all,
            discarding: Default::default(),
            discard_on: false,
            discard_before: None,
            next_index: 0,
            last_pts: None,
            last_time_s: 0.0,
            state: State::Reading,
        })
    }

    fn path(&self) -> PathBuf {
        self.info.path.clone()
    }

    fn ticks_to_s(&self, pts: i64) -> f64 {
        // ticks × num / den in integers first: 2300 ticks of 1/1000 s are 2.3 s, not 2.3000000000000003.
        let ticks = (pts - self.start_pts.unwrap_or(0)) as i128 * self.tb_num as i128;
        let den = self.tb_den as i128;
        (ticks / den) as f64 + (ticks % den) as f64 / den as f64
    }

    /// Feeds the decoder one packet of our stream (or the end of stream).
    fn feed(&mut self) {
        let mut packet = ff::Packet::empty();
        loop {
            match packet.read(&mut self.input) {
                Ok(()) => {
                    if packet.stream() != self.stream_index {
                        continue;
                    }
                    self.discard_unless_sampled(&packet);
                    if let Err(e) = self.decoder.send_packet(&packet) {
                        let t = packet.pts().or(packet.dts()).map(|p| self.ticks_to_s(p));
                        self.damage.bad_packets += 1;
                        self.damage.record(t, Some(packet.position() as i64), format!("decoder rejected a packet: {e}"));
                    }
                    return;
                }
                Err(ff::Error::Eof) => break,
                Err(ff::Error::InvalidData) => {
                    // The demuxer skips what it cannot parse and resyncs.
                    self.damage.bad_packets += 1;
                    self.damage.record(Some(self.last_time_s), None, "demuxer found invalid data".into());
                    continue;
                }
                Err(e) => {
                    self.damage.record(Some(self.last_time_s), None, format!("reading stopped: {e}"));
                    self.damage.truncated.get_or_insert_with(|| format!("read error after {:.3} s: {e}", self.last_time_s));
                    break;
                }
            }
        }
        let _ = self.decoder.send_eof();
        self.state = State::Draining;
    }

    /// Checks the decoded frame for damage and timing; returns its (index, time), or `None` for
    /// a frame that cannot be placed in time (a timestamp that does not move forward, which
    /// decoders emit around damage).
    fn account(&mut self) -> Option<(u64, f64)> {
        let mut pts = self.decoded.timestamp().or(self.decoded.pts());
        if self.start_pts.is_none() {
            self.start_pts = pts;
        }
        // A timestamp far past the stream's stated end is itself damage (a flipped byte in a
        // packet header), not hours of lost frames: the frame is placed after the one before,
        // and the frames after it are judged against that one, not against it.
        if let (Some(p), Some(d)) = (pts, self.info.duration_s) {
            let t = self.ticks_to_s(p);
            if t > d + PAST_END_S {
                self.damage.corrupt_frames += 1;
                self.damage.record(
                    Some(self.last_time_s),
                    None,
                    format!("a frame stamped {t:.3} s, past the stream's {d:.3} s: placed after the one before"),
                );
                pts = None;
            }
        }
        if let (Some(p), Some(last)) = (pts, self.last_pts) {
            if p <= last {
                self.damage.corrupt_frames += 1;
                let t = self.ticks_to_s(p);
                self.damage.record(
                    Some(t),
                    None,
                    format!("dropped a frame whose timestamp {t:.3} s does not follow {:.3} s", self.last_time_s),
                );
                return None;
            }
        }
        let mut index = self.next_index;
        let time_s = match pts {
            Some(p) => self.ticks_to_s(p),
            None => index as f64 / self.info.fps.unwrap_or(25.0),
        };
        // Frames left undecoded since the last one (discarded packets up to this frame's; this
        // one came out, so it was a reference frame).
        let skipped = match pts {
            Some(p) if !self.discarding.is_empty() => {
                let later = self.discarding.split_off(&(p + 1));
                let passed = std::mem::replace(&mut self.discarding, later);
                passed.range(self.last_pts.map_or(i64::MIN, |l| l + 1)..p).count() as u64
            }
            _ => 0,
        };
        if let (Some(p), Some(last), Some(ticks)) = (pts, self.last_pts, self.frame_ticks) {
            let step = (p - last) as f64 / ticks;
            let slots = if step > 1.5 { step.round() as u64 - 1 } else { 0 }.max(skipped);
            let lost = slots - skipped;
            if lost > 0 {
                self.damage.missing_frames += lost;
                self.damage.record(Some(self.last_time_s), None, format!("{lost} frames missing before {time_s:.3} s"));
            }
            // Keep indices tied to time: a lost or skipped frame still had its slot.
            self.next_index += slots;
            index = self.next_index;
        }
        self.count_skipped(skipped);
        if self.decoded.is_corrupt() || self.decoded.has_decode_errors() {
            self.damage.corrupt_frames += 1;
            self.damage.record(Some(time_s), None, "frame decoded with concealed errors".into());
        }
        self.last_pts = pts.or(self.last_pts);
        self.last_time_s = time_s;
        self.frames_decoded.fetch_add(1, Ordering::Relaxed);
        self.next_index += 1;
        Some((index, time_s))
    }

    fn finish(&mut self) -> Result<(), IngestError> {
        self.state = State::Done;
        // Frames left undecoded after the last one that came out.
        let after = self.last_pts.map_or(i64::MIN, |l| l + 1);
        let tail = self.discarding.range(after..).count() as u64;
        self.discarding.clear();
        self.next_index += tail;
        self.count_skipped(tail);
        if self.frames_decoded.load(Ordering::Relaxed) == 0 {
            let detail = if self.damage.is_clean() { String::new() } else { format!(" ({})", self.damage.summary()) };
            return Err(IngestError::NoFrames { path: self.path(), detail });
        }
        if let Some(listed) = self.frames_listed {
            if listed > self.next_index {
                let lost = listed - self.next_index;
                self.damage.missing_frames += lost;
                self.damage.record(
                    Some(self.last_time_s),
                    None,
                    format!("stream ended after {:.3} s: {lost} of {listed} frames never arrived", self.last_time_s),
                );
                self.damage.truncated.get_or_insert_with(|| {
                    format!("the container lists {listed} frames, {} decoded", self.frames_decoded.load(Ordering::Relaxed))
                });
            }
        } else if let Some(expected) = self.frames_by_duration {
            // A stated duration is only as exact as its frame rate: a few frames short is not a cut.
            if expected > self.next_index + 2 {
                let lost = expected - self.next_index;
                let duration = self.info.duration_s.unwrap_or(0.0);
                self.damage.missing_frames += lost;
                self.damage.record(
                    Some(self.last_time_s),
                    None,
                    format!(
                        "stream ended after {:.3} s of the {duration:.3} s the container states: about {lost} frames never arrived",
                        self.last_time_s
                    ),
                );
                self.damage.truncated.get_or_insert_with(|| {
                    format!("the container states {duration:.3} s; the stream ended after {:.3} s", self.last_time_s)
                });
            }
        }
        if let Some(cut) = self.cut.take() {
            self.damage.record(Some(self.last_time_s), None, cut.clone());
            self.damage.truncated.get_or_insert(cut);
        }
        Ok(())
    }
}

impl Decoder {
    /// The next sampled frame as decoded (not yet converted), with its index and time.
    /// Seeks to the keyframe at or before `target` seconds and readies the decoder to decode
    /// every frame from there; false when the container cannot seek.
    fn seek_before(&mut self, target: f64) -> bool {
        let ts = (target.max(0.0) * ff::ffi::AV_TIME_BASE as f64) as i64;
        if self.input.seek(ts, ..ts).is_err() {
            return false;
        }
        self.decoder.flush();
        self.state = State::Reading;
        self.last_pts = None;
        self.sampler = Sampler::new(super::Sampling::All);
        self.discarding.clear();
        true
    }

    /// Right after [`Decoder::seek_before`]: decodes only the first packet there, when it is a
    /// keyframe, and returns its frame (time, picture). The decoder is drained by it; the next
    /// seek readies it again. `None` when that packet is not a keyframe (it has gone to the
    /// decoder as usual, so decoding on from there works) or gives no frame.
    fn first_frame_after_seek(&mut self) -> Option<(f64, ff::frame::Video)> {
        let mut packet = ff::Packet::empty();
        loop {
            match packet.read(&mut self.input) {
                Ok(()) if packet.stream() == self.stream_index => break,
                Ok(()) | Err(ff::Error::InvalidData) => continue,
                Err(_) => return None,
            }
        }
        if self.decoder.send_packet(&packet).is_err() || !packet.is_key() {
            return None;
        }
        let _ = self.decoder.send_eof();
        self.state = State::Draining;
        while self.decoder.receive_frame(&mut self.decoded).is_ok() {
            if let Some((_, t)) = self.account() {
                return Some((t, std::mem::replace(&mut self.decoded, ff::frame::Video::empty())));
            }
        }
        None
    }

    fn count_skipped(&mut self, n: u64) {
        if n > 0 {
            self.frames_skipped.fetch_add(n, Ordering::Relaxed);
            self.frames_decoded.fetch_add(n, Ordering::Relaxed);
        }
    }

    /// Before `packet` goes to the decoder: discards its frame if it is a non-reference frame
    /// (the decoder knows) that the sampler will not take (known from its timestamp on a
    /// constant-rate stream: frames are taken by time, or by an index tied to time), unless the
    /// demuxer marks the packet corrupt. Everything else is decoded. On a stream damaged where
    /// the decoder has not yet reported it, a frame lost just before a time on the grid can make
    /// the sampler take a frame after it that was discarded, and the next decoded one is taken
    /// instead: a frame or two later than decoding everything (by time; by index, a lost frame
    /// keeps its slot and nothing moves).
    fn discard_unless_sampled(&mut self, packet: &ff::Packet) {
        let discard = match (packet.pts(), self.start_pts) {
            (Some(p), Some(_)) if self.skip_unsampled && !packet.is_corrupt() => {
                let t = self.ticks_to_s(p);
                let unwanted = self.discard_before.is_some_and(|b| t < b - 1e-6);
                unwanted
                    || match self.frame_ticks {
                        // A damaged stream can lose the frame that would have been taken before
                        // this one, and then this one is taken: once damage is seen, everything
                        // is decoded.
                        Some(ticks) if self.damage.is_clean() && self.last_pts.is_some_and(|l| p > l) => {
                            if self.sampler.by_index() {
                                // Indices are tied to time (`account`): the frame's index is the
                                // last one's plus its distance in frame durations, when that
                                // distance is a whole number of them.
                                let steps = (p - self.last_pts.expect("checked")) as f64 / ticks;
                                let whole = steps.round();
                                (steps - whole).abs() < 0.1
                                    && !self.sampler.may_take_index(self.next_index.saturating_sub(1) + whole as u64)
                            } else {
                                // The frame before it in presentation order, half a tick early so
                                // that a frame exactly on the grid is its own, not the next one's.
                                let prev = t - (ticks - 0.5) * self.tb_num as f64 / self.tb_den as f64;
                                !self.sampler.may_take(t, prev)
                            }
                        }
                        _ => false,
                    }
            }
            _ => false,
        };
        if discard {
            self.discarding.insert(packet.pts().expect("checked"));
        }
        if discard != self.discard_on {
            self.decoder.skip_frame(if discard { ff::codec::discard::Discard::NonReference } else { ff::codec::discard::Discard::Default });
            self.discard_on = discard;
        }
    }

    fn next_decoded(&mut self) -> Result<Option<(u64, f64, ff::frame::Video)>, IngestError> {
        loop {
            if self.state == State::Done {
                return Ok(None);
            }
            match self.decoder.receive_frame(&mut self.decoded) {
                Ok(()) => {
                    let Some((index, time_s)) = self.account() else { continue };
                    if self.sampler.take(index, time_s) {
                        let frame = std::mem::replace(&mut self.decoded, ff::frame::Video::empty());
                        return Ok(Some((index, time_s, frame)));
                    }
                }
                Err(ff::Error::Eof) => {
                    self.finish()?;
                    return Ok(None);
                }
                Err(ff::Error::Other { errno }) if errno == ff::util::error::EAGAIN => {
                    if self.state == State::Draining {
                        // The decoder wants input after EOF: nothing more will come.
                        self.finish()?;
                        return Ok(None);
                    }
                    self.feed();
                }
                Err(e) => {
                    self.damage.bad_packets += 1;
                    self.damage.record(Some(self.last_time_s), None, format!("decoding error: {e}"));
                    if self.state == State::Reading {
                        self.feed();
                    }
                }
            }
        }
    }
}

/// `count` frames spread evenly over a video (at 0.5/count, 1.5/count, … of its duration),
/// found by seeking rather than by a pass over the file. With `exact`, each is the first frame
/// at or after its target time (decoding forward from the keyframe before it); otherwise it is
/// that keyframe itself, which costs one frame's decoding (for samples whose exact time does
/// not matter: training frames, overlay detection). Indices are estimated from the times and
/// the nominal frame rate. Fewer frames come back when seeking fails; duplicates (two targets
/// in one GOP) are dropped.
pub fn spread_frames(path: &Path, count: usize, opts: &IngestOptions, exact: bool) -> Result<Vec<Frame>, IngestError> {
    spread_frames_within(path, None, count, opts, exact)
}

/// [`spread_frames`] over the stretch `from_s..to_s` of the video (`None`: the whole video):
/// the targets are spread over the stretch, and no frame before it comes back (a keyframe
/// before the stretch's start is decoded on from).
pub fn spread_frames_within(
    path: &Path,
    within: Option<(f64, f64)>,
    count: usize,
    opts: &IngestOptions,
    exact: bool,
) -> Result<Vec<Frame>, IngestError> {
    spread_frames_within_map(path, within, count, opts, exact, |_, f| f)
}

/// [`spread_frames_within`] keeping of each frame only `keep(k, frame)` (`k` its place among
/// the frames kept, from 0), made as soon as the frame is decoded (in time order): for callers
/// that need less than whole frames (a long video's stretch learns from 40 of them while the
/// review's own decoding goes on; a fit reads up to 400, which at 1920×1080 would be 2.5 GB).
pub fn spread_frames_within_map<T>(
    path: &Path,
    within: Option<(f64, f64)>,
    count: usize,
    opts: &IngestOptions,
    exact: bool,
    mut keep: impl FnMut(usize, Frame) -> T,
) -> Result<Vec<T>, IngestError> {
    let mut out = Vec::new();
    visit_spread(path, within, count, opts, exact, &mut |f| out.push(keep(out.len(), f)))?;
    if !exact && out.len() < count.min(16) {
        // Few keyframes (long GOPs): seek exactly instead.
        out.clear();
        visit_spread(path, within, count, opts, true, &mut |f| out.push(keep(out.len(), f)))?;
    }
    Ok(out)
}

/// Hands each frame [`spread_frames_within`] finds to `visit` (no fallback to exact seeking).
fn visit_spread(
    path: &Path,
    within: Option<(f64, f64)>,
    count: usize,
    opts: &IngestOptions,
    exact: bool,
    visit: &mut dyn FnMut(Frame),
) -> Result<(), IngestError> {
    let mut dec = Decoder::open(path, opts)?;
    let mut conv = Converter::new(&dec.info);
    let duration = dec.info.duration_s.unwrap_or(0.0);
    let fps = dec.info.fps.unwrap_or(25.0);
    let (from, to) = within.unwrap_or((0.0, duration));
    let mut last: Option<f64> = None;
    if to <= from || count == 0 {
        return Ok(());
    }
    for k in 0..count {
        let target = from + (to - from) * (k as f64 + 0.5) / count as f64;
        if !dec.seek_before(target) {
            continue;
        }
        if !exact {
            // The keyframe alone: its packet, then the end of the stream, so that the decoder
            // gives it at once instead of after the frames its reordering and threads hold
            // back (three to five frames decoded a seek otherwise).
            if let Some((t, f)) = dec.first_frame_after_seek() {
                if t + 0.5 / fps >= from && last.is_none_or(|l| l < t) {
                    visit(conv.convert(&f, (t * fps).round() as u64, t)?);
                    last = Some(t);
                }
                continue;
            }
        }
        // Decode forward from the keyframe to the first frame at or after the target.
        loop {
            match dec.next_decoded()? {
                Some((_, t, f)) if (!exact || t + 0.5 / fps >= target) && t + 0.5 / fps >= from => {
                    if last.is_none_or(|l| l < t) {
                        visit(conv.convert(&f, (t * fps).round() as u64, t)?);
                        last = Some(t);
                    }
                    break;
                }
                Some(_) => continue,
                None => break,
            }
        }
    }
    Ok(())
}

/// The frames at the given presentation times (in any order), found by seeking, one at a
/// time: `visit(k, frame)` gets the first frame at or after `times[k]`, at the size the
/// review's frames have, in time order, as soon as it is decoded. Times close after the
/// previous one are reached by decoding on, without a seek; times the video cannot deliver are
/// not visited.
pub fn frames_at_times_each(
    path: &Path,
    times: &[f64],
    opts: &IngestOptions,
    visit: &mut dyn FnMut(usize, Frame),
) -> Result<(), IngestError> {
    let mut dec = Decoder::open(path, opts)?;
    let mut conv = Converter::new(&dec.info);
    let fps = dec.info.fps.unwrap_or(25.0);
    let mut order: Vec<usize> = (0..times.len()).collect();
    order.sort_by(|&a, &b| times[a].total_cmp(&times[b]));
    // The last frame decoded (time, frame): reused when two requests want the same frame.
    let mut last: Option<Frame> = None;
    for k in order {
        let target = times[k];
        let close_ahead = last.as_ref().is_some_and(|f| f.time_s + 0.5 / fps <= target && target - f.time_s < 3.0);
        if let Some(f) = last.as_ref().filter(|f| f.time_s + 0.5 / fps >= target && f.time_s - target < 0.5 / fps) {
            visit(k, f.clone());
            continue;
        }
        if !close_ahead && !dec.seek_before(target) {
            continue;
        }
        // The frames before the one wanted are decoded only as far as others need them.
        dec.discard_before = Some(target - 0.5 / fps);
        loop {
            match dec.next_decoded()? {
                Some((_, t, f)) if t + 0.5 / fps >= target => {
                    let frame = conv.convert(&f, (t * fps).round() as u64, t)?;
                    visit(k, frame.clone());
                    last = Some(frame);
                    break;
                }
                Some(_) => continue,
                None => {
                    last = None;
                    break;
                }
            }
        }
    }
    Ok(())
}

/// Opens `path` with FFmpeg as the file it names: its bytes as they are (a name need not be
/// UTF-8 — ffmpeg-next's own `format::input` panics on one that is not), behind `file:` so that
/// a name FFmpeg would read as a protocol or a URL (`concat:a|b`, `http:x`, `pipe:`) is still
/// only a file.
fn open_input(path: &Path) -> Result<ff::format::context::Input, ff::Error> {
    use std::os::unix::ffi::OsStrExt;
    let mut name = b"file:".to_vec();
    name.extend_from_slice(path.as_os_str().as_bytes());
    // (A Unix path holds no NUL byte; should one ever, it is an invalid argument, not a panic.)
    let name = std::ffi::CString::new(name).map_err(|_| ff::Error::Other { errno: libc::EINVAL })?;
    let mut ps = std::ptr::null_mut();
    // SAFETY: as ffmpeg-next's `format::input`: `ps` is null or the context FFmpeg allocated,
    // freed by `avformat_close_input` on failure and owned by the `Input` on success.
    unsafe {
        match ff::ffi::avformat_open_input(&mut ps, name.as_ptr(), std::ptr::null_mut(), std::ptr::null_mut()) {
            0 => match ff::ffi::avformat_find_stream_info(ps, std::ptr::null_mut()) {
                r if r >= 0 => Ok(ff::format::context::Input::wrap(ps)),
                e => {
                    ff::ffi::avformat_close_input(&mut ps);
                    Err(ff::Error::from(e))
                }
            },
            e => Err(ff::Error::from(e)),
        }
    }
}

fn describe_open_error(e: &ff::Error) -> String {
    match e {
        ff::Error::InvalidData => "unrecognised or damaged container".into(),
        other => other.to_string(),
    }
}

fn list_streams(input: &ff::format::context::Input) -> String {
    let names: Vec<String> = input
        .streams()
        .map(|s| {
            let par = s.parameters();
            format!("{:?} ({:?})", par.medium(), par.id()).to_lowercase()
        })
        .collect();
    if names.is_empty() {
        "none".into()
    } else {
        names.join(", ")
    }
}
