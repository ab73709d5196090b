//! H.264 MP4 writing through FFmpeg (libx264): synthesized footage and report clips.

use std::path::{Path, PathBuf};

use ff::format::Pixel;
use ffmpeg_next as ff;

use crate::ingest::{init_ffmpeg, Sws};

/// Errors while writing a video, naming the file.
#[derive(Debug, thiserror::Error)]
#[error("{path}: cannot write video: {what}")]
pub struct EncodeError {
    pub path: PathBuf,
    pub what: String,
}

/// Writes packed RGB frames of one size to an H.264 (yuv420p, BT.601 limited range) MP4 with
/// the moov atom first (playable while it downloads, and readable after a cut at the tail).
pub struct H264Writer {
    path: PathBuf,
    octx: ff::format::context::Output,
    encoder: ff::encoder::Video,
    sws: Sws,
    rgb: ff::frame::Video,
    yuv: ff::frame::Video,
    enc_tb: ff::Rational,
    stream_tb: ff::Rational,
    next_pts: i64,
    frames: u64,
    width: u32,
    height: u32,
}

impl H264Writer {
    /// `fps` as a rational (e.g. 25/1, 30000/1001); `crf` is x264's constant rate factor;
    /// `creation_time` (ISO 8601) is written to the container, as cameras do.
    pub fn create(
        path: &Path,
        width: u32,
        height: u32,
        fps: ff::Rational,
        crf: u32,
        preset: &str,
        creation_time: Option<&str>,
    ) -> Result<Self, EncodeError> {
        init_ffmpeg();
        let err = |what: String| EncodeError { path: path.to_owned(), what };
        if !width.is_multiple_of(2) || !height.is_multiple_of(2) {
            return Err(err(format!("{width}x{height}: H.264 4:2:0 needs an even width and height")));
        }
        let codec = ff::encoder::find_by_name("libx264")
            .or_else(|| ff::encoder::find(ff::codec::Id::H264))
            .ok_or_else(|| err("this FFmpeg has no H.264 encoder (install libavcodec with libx264)".into()))?;
        // (ffmpeg-next's `format::output` panics on a name that is not UTF-8.)
        if path.to_str().is_none() {
            return Err(err("cannot create: the name is not UTF-8, which this writer needs".into()));
        }
        let mut octx = ff::format::output(&path).map_err(|e| err(format!("cannot create: {e}")))?;
        let global_header = octx.format().flags().contains(ff::format::Flags::GLOBAL_HEADER);
        let enc_tb = ff::Rational::new(fps.denominator(), fps.numerator());
        let mut ost = octx.add_stream(codec).map_err(|e| err(e.to_string()))?;
        let mut enc = ff::codec::context::Context::new_with_codec(codec).encoder().video().map_err(|e| err(e.to_string()))?;
        enc.set_width(width);
        enc.set_height(height);
        enc.set_format(Pixel::YUV420P);
        enc.set_time_base(enc_tb);
        enc.set_frame_rate(Some(fps));
        // A keyframe every two seconds: cheap seeking, as in most survey recordings.
        enc.set_gop((2.0 * fps.numerator() as f64 / fps.denominator() as f64).round().max(1.0) as u32);
        enc.set_colorspace(ff::color::Space::SMPTE170M);
        enc.set_color_range(ff::color::Range::MPEG);
        enc.set_color_primaries(ff::color::Primaries::SMPTE170M);
        enc.set_color_transfer_characteristic(ff::color::TransferCharacteristic::SMPTE170M);
        if global_header {
            enc.set_flags(ff::codec::Flags::GLOBAL_HEADER);
        }
        let mut opts = ff::Dictionary::new();
        opts.set("preset", preset);
        opts.set("crf", &crf.to_string());
        let encoder = enc.open_with(opts).map_err(|e| err(format!("cannot open the H.264 encoder: {e}")))?;
        ost.set_parameters(&encoder);
        ost.set_time_base(enc_tb);
        ost.set_avg_frame_rate(fps);
        ost.set_rate(fps);
        if let Some(t) = creation_time {
            let mut meta = ff::Dictionary::new();
            meta.set("creation_time", t);
            octx.set_metadata(meta);
        }
        let mut hdr = ff::Dictionary::new();
        hdr.set("movflags", "+faststart");
        octx.write_header_with(hdr).map_err(|e| err(format!("cannot write the header: {e}")))?;
        let stream_tb = octx.stream(0).map(|s| s.time_base()).unwrap_or(enc_tb);
        let sws = ff::software::scaling::Context::get(
            Pixel::RGB24,
            width,
            height,
            Pixel::YUV420P,
            width,
            height,
            ff::software::scaling::Flags::BILINEAR,
        )
        .map_err(|e| err(format!("cannot set up colour conversion: {e}")))?;
        Ok(H264Writer {
            path: path.to_owned(),
            octx,
            encoder,
            sws: Sws(sws),
            rgb: ff::frame::Video::new(Pixel::RGB24, width, height),
            yuv: ff::frame::Video::new(Pixel::YUV420P, width, height),
            enc_tb,
            stream_tb,
            next_pts: 0,
            frames: 0,
            width,
            height,
        })
    }

    fn err(&self, what: String) -> EncodeError {
        EncodeError { path: self.path.clone(), what }
    }

    /// Appends one frame (packed RGB, `width * height * 3` bytes) one frame after the last.
    pub fn push(&mut self, rgb: &[u8]) -> Result<(), EncodeError> {
        let pts = self.next_pts;
        self.push_at(rgb, pts)
    }

    /// Appends one frame at `pts` in units of 1/fps (increasing; gaps make variable-rate video).
    pub fn push_at(&mut self, rgb: &[u8], pts: i64) -> Result<(), EncodeError> {
        if pts < self.next_pts {
            return Err(self.err(format!("timestamp {pts} does not follow {}", self.next_pts - 1)));
        }
        let row = self.width as usize * 3;
        if rgb.len() != row * self.height as usize {
            return Err(self.err(format!("frame of {} bytes, expected {}", rgb.len(), row * self.height as usize)));
        }
        let stride = self.rgb.stride(0);
        let dst = self.rgb.data_mut(0);
        for (y, src) in rgb.chunks_exact(row).enumerate() {
            dst[y * stride..y * stride + row].copy_from_slice(src);
        }
        self.sws.0.run(&self.rgb, &mut self.yuv).map_err(|e| self.err(format!("colour conversion: {e}")))?;
        self.yuv.set_pts(Some(pts));
        self.next_pts = pts + 1;
        self.frames += 1;
        self.yuv.set_color_space(ff::color::Space::SMPTE170M);
        self.yuv.set_color_range(ff::color::Range::MPEG);
        self.encoder.send_frame(&self.yuv).map_err(|e| self.err(format!("encoder: {e}")))?;
        self.drain()
    }

    fn drain(&mut self) -> Result<(), EncodeError> {
        let mut packet = ff::Packet::empty();
        while self.encoder.receive_packet(&mut packet).is_ok() {
            packet.set_stream(0);
            // FFmpeg 5.1's libx264 wrapper leaves packet durations at 0; the MP4 muxer then
            // drops the last frame's duration and the frame with it. One frame = 1 tick here.
            if packet.duration() <= 0 {
                packet.set_duration(1);
            }
            packet.rescale_ts(self.enc_tb, self.stream_tb);
            packet.write_interleaved(&mut self.octx).map_err(|e| self.err(format!("muxer: {e}")))?;
        }
        Ok(())
    }

    /// Frames written so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Flushes the encoder and writes the trailer (and, with faststart, moves the index first).
    pub fn finish(mut self) -> Result<u64, EncodeError> {
        self.encoder.send_eof().map_err(|e| self.err(format!("encoder: {e}")))?;
        self.drain()?;
        self.octx.write_trailer().map_err(|e| self.err(format!("cannot finish the file: {e}")))?;
        Ok(self.frames)
    }
}

/// A frame rate as a rational: integers exactly, NTSC rates as n*1000/1001.
pub fn fps_rational(fps: f64) -> ff::Rational {
    if (fps - fps.round()).abs() < 1e-9 {
        return ff::Rational::new(fps.round() as i32, 1);
    }
    for base in [24.0, 30.0, 60.0, 120.0] {
        if (fps - base * 1000.0 / 1001.0).abs() < 1e-3 {
            return ff::Rational::new(base as i32 * 1000, 1001);
        }
    }
    ff::Rational::new((fps * 1000.0).round() as i32, 1000)
}
