//! A video file as footage, read through the `ffmpeg` program: `ffprobe` says what the file
//! holds (container, codec, size, frame rate, frame count, colour transfer) before any
//! frame is decoded, and `ffmpeg` sends the frames down a pipe, with no temporary image
//! files: 16-bit RGB (`rgb48le`) for footage of more than 8 bits, which keeps 10- and
//! 12-bit precision, and 8-bit RGB (`rgb24`) for the rest, widened here exactly (v·257:
//! ffmpeg's own 8 → 16-bit widening is v·256 less a dither, off by up to 0.4%).
//!
//! The colour transfer is the stream's own: BT.709 (and its 10/12-bit BT.2020 twins) is
//! undone with the inverse of the BT.709 camera curve, sRGB (and an unstated transfer, as
//! image files are read) with the sRGB curve; a linear stream is kept linear.
//! Frame numbers count from 0, as ffmpeg numbers them; `--frames A-B` selects in them, and
//! `--frames HH:MM:SS:FF-HH:MM:SS:FF` in the file's own timecode ([`resolve_span`]).

use super::source::{
    ClipError, FrameRange, FrameSource, FrameSpan, LoadOptions, Timecode, TimecodeRate,
    frames_count, hex,
};
use crate::imageio::{DecodeLimits, Encoding, ImageIoError};
use crate::progress::Progress;
use ndarray::Array3;
use sha2::{Digest, Sha256};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// File extensions taken for video containers (lower case).
pub const VIDEO_EXTENSIONS: &[&str] = &[
    "mov", "mp4", "m4v", "mkv", "avi", "mxf", "webm", "mpg", "mpeg", "ts", "m2ts", "mts", "wmv",
    "flv", "ogv", "y4m", "nut",
];

/// Whether `path` names a video container (by its extension).
pub fn is_video(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| VIDEO_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
}

/// How a stream's values map to light.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Transfer {
    /// ITU-R BT.709 (also BT.601 and BT.2020 at 10/12 bits, the same curve).
    Bt709,
    /// IEC 61966-2-1; also assumed where the stream states none, as for image files.
    Srgb,
    /// Already linear.
    Linear,
}

impl Transfer {
    fn from_ffprobe(name: Option<&str>) -> Transfer {
        match name {
            Some("bt709" | "smpte170m" | "bt470bg" | "bt2020-10" | "bt2020-12" | "smpte240m") => {
                Transfer::Bt709
            }
            Some("linear") => Transfer::Linear,
            _ => Transfer::Srgb,
        }
    }

    /// The linear value of an encoded one in [0, 1] (docs/math.md §1: the solver works on
    /// linear light).
    fn to_linear(self, v: f32) -> f32 {
        match self {
            Transfer::Srgb => crate::imageio::srgb_to_linear(v),
            Transfer::Linear => v,
            // The inverse of the BT.709 OETF: V = 4.5 L below L = 0.018, else
            // V = 1.099 L^0.45 − 0.099.
            Transfer::Bt709 => {
                if v < 0.081 {
                    v / 4.5
                } else {
                    ((v + 0.099) / 1.099).powf(1.0 / 0.45)
                }
            }
        }
    }
}

/// What `ffprobe` says of a video file.
#[derive(Clone, Debug, serde::Serialize)]
pub struct VideoInfo {
    pub container: String,
    pub codec: String,
    pub pixel_format: String,
    pub width: usize,
    pub height: usize,
    /// Frames per second (the stream's r_frame_rate).
    pub fps: f64,
    /// Frames in the file (counted, not taken from the header).
    pub frames: u64,
    pub transfer: Transfer,
    /// More than 8 bits a sample (read as 16-bit RGB).
    pub deep: bool,
}

/// Whether an ffmpeg pixel format holds more than 8 bits a sample (`yuv422p10le`,
/// `gbrp16le`, `rgb48le`, `p010le`, …).
fn is_deep(pix_fmt: &str) -> bool {
    [
        "p9", "p10", "p12", "p14", "p16", "48", "64", "f16", "f32", "010", "210", "410", "y210",
    ]
    .iter()
    .any(|t| pix_fmt.contains(t))
}

/// A video file, probed, with the frame numbers to read.
pub struct VideoSource {
    pub path: PathBuf,
    pub info: VideoInfo,
    /// The first and last frame number read (inclusive).
    pub first: u64,
    pub last: u64,
    /// The decoder of the last frame read one at a time (a plate, frame after frame): the
    /// next frame continues it instead of decoding the file again from its start.
    stream: std::sync::Mutex<Option<Stream>>,
}

/// The program that reads videos, and the package that installs it.
const FFMPEG_HELP: &str = "reading a video needs the ffmpeg program (ffmpeg and ffprobe on \
     PATH): install it (Debian/Ubuntu: apt install ffmpeg; macOS: brew install ffmpeg), or \
     give a folder of frames";

fn tool(name: &str) -> Command {
    let mut c = Command::new(name);
    c.stdin(Stdio::null());
    c
}

/// Whether `name` starts at all (absent from PATH, it does not).
fn missing(e: &std::io::Error) -> bool {
    e.kind() == std::io::ErrorKind::NotFound
}

fn video_error(path: &Path, what: impl Into<String>) -> ClipError {
    ClipError::Video {
        path: path.to_path_buf(),
        what: what.into(),
    }
}

impl VideoSource {
    /// Probes `path` (which must be a regular file) and applies the options' frame range.
    pub fn open(
        path: &Path,
        options: &LoadOptions,
        min_frames: usize,
    ) -> Result<VideoSource, ClipError> {
        // A FIFO or a device is refused before ffmpeg could block on it.
        crate::files::open_input(path).map_err(|e| ImageIoError::Io {
            path: path.to_path_buf(),
            source: e,
        })?;
        let mut probe = tool("ffprobe");
        probe
            .args(["-v", "error", "-select_streams", "v:0", "-count_packets"])
            .args([
                "-show_entries",
                "stream=codec_name,width,height,pix_fmt,r_frame_rate,color_transfer,nb_read_packets:format=format_name",
                "-of",
                "json",
            ])
            .args(crate::child::LOCAL_ONLY)
            .arg(crate::child::media_arg(path));
        let out = crate::child::output(&mut probe, "ffprobe").map_err(|e| {
            if missing(&e) {
                video_error(path, FFMPEG_HELP)
            } else {
                video_error(path, format!("ffprobe did not run: {e}"))
            }
        })?;
        if !out.status.success() {
            let msg = String::from_utf8_lossy(&out.stderr);
            return Err(video_error(
                path,
                format!(
                    "ffprobe cannot read it: {}",
                    msg.lines().last().unwrap_or("no reason given").trim()
                ),
            ));
        }
        let info = parse_probe(path, &out.stdout)?;
        if info.width == 0 || info.height == 0 || info.frames == 0 {
            return Err(video_error(path, "it holds no video frames"));
        }
        if !(info.fps.is_finite() && info.fps > 0.0 && info.fps <= 10_000.0) {
            return Err(video_error(
                path,
                format!(
                    "ffprobe gives it a frame rate of {}, which is no frame rate",
                    crate::budget::Number(info.fps)
                ),
            ));
        }
        let side = info.width.max(info.height) as u32;
        if side > options.limits.max_side {
            return Err(ImageIoError::TooLarge {
                path: path.to_path_buf(),
                width: info.width as u32,
                height: info.height as u32,
                limit: options.limits.max_side,
            }
            .into());
        }
        let (first, last) = match options.range {
            None => (0, info.frames - 1),
            Some(r) if r.first < info.frames => (r.first, r.last.min(info.frames - 1)),
            Some(r) => {
                return Err(ClipError::BadRange {
                    dir: path.to_path_buf(),
                    range: r.to_string(),
                    message: format!(
                        "the video has {} (numbered 0 to {})",
                        frames_count(info.frames),
                        info.frames - 1
                    ),
                });
            }
        };
        let count = (last - first + 1) as usize;
        if count < min_frames.max(1) {
            return Err(ClipError::TooFewFrames {
                dir: path.to_path_buf(),
                count,
            });
        }
        Ok(VideoSource {
            path: path.to_path_buf(),
            info,
            first,
            last,
            stream: std::sync::Mutex::new(None),
        })
    }

    /// Runs ffmpeg over frames `first..=last`, calling `each` with every frame's 16-bit
    /// samples in order.
    fn decode(&self, first: u64, last: u64, mut each: impl FnMut(&[u16])) -> Result<(), ClipError> {
        let mut stream = Stream::start(self, first, last)?;
        let mut samples = vec![0u16; self.info.width * self.info.height * 3];
        while stream.next <= last {
            if !stream.next_frame(&mut samples)? {
                return Err(stream.shortfall());
            }
            each(&samples);
        }
        Ok(())
    }

    /// The value of every 16-bit code under `encoding`: the transfer curve is evaluated
    /// 65,536 times for a clip, not once per sample.
    fn code_values(&self, encoding: Encoding) -> Vec<f32> {
        let transfer = self.info.transfer;
        (0..=u16::MAX)
            .map(|c| {
                let v = c as f32 / 65535.0;
                match encoding {
                    Encoding::Linear => transfer.to_linear(v),
                    Encoding::Encoded => v,
                }
            })
            .collect()
    }

    fn to_frame(&self, samples: &[u16], values: &[f32]) -> Array3<f32> {
        let (w, h) = (self.info.width, self.info.height);
        Array3::from_shape_fn((h, w, 3), |(y, x, c)| {
            values[samples[(y * w + x) * 3 + c] as usize]
        })
    }
}

/// One ffmpeg process decoding frames `next..=last` down a pipe, in order.
struct Stream {
    path: PathBuf,
    child: crate::child::Watched,
    stdout: std::process::ChildStdout,
    errors: Option<std::thread::JoinHandle<String>>,
    first: u64,
    next: u64,
    last: u64,
    deep: bool,
    bytes: Vec<u8>,
}

impl Stream {
    fn start(src: &VideoSource, first: u64, last: u64) -> Result<Stream, ClipError> {
        let (w, h) = (src.info.width, src.info.height);
        let (pix_fmt, bytes_per_sample) = if src.info.deep {
            ("rgb48le", 2)
        } else {
            ("rgb24", 1)
        };
        let mut cmd = tool("ffmpeg");
        cmd.args(["-v", "error", "-nostdin"])
            // Progress lines on stderr, every second, even while frames before the range
            // are decoded and dropped: signs of life for the watch.
            .args(["-progress", "pipe:2", "-stats_period", "1"])
            .args(crate::child::LOCAL_ONLY)
            .arg("-i")
            .arg(crate::child::media_arg(&src.path))
            .args([
                "-map",
                "0:v:0",
                "-vf",
                &format!("select=between(n\\,{first}\\,{last})"),
                "-fps_mode",
                "passthrough",
                "-f",
                "rawvideo",
                "-pix_fmt",
                pix_fmt,
                "pipe:1",
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        let mut child = crate::child::Watched::spawn(&mut cmd, "ffmpeg").map_err(|e| {
            if missing(&e) {
                video_error(&src.path, FFMPEG_HELP)
            } else {
                video_error(&src.path, format!("ffmpeg did not run: {e}"))
            }
        })?;
        let stdout = child.child.stdout.take().expect("piped");
        let mut stderr = child.child.stderr.take().expect("piped");
        // Drain stderr beside the frames, so a chatty ffmpeg cannot fill its pipe and stall;
        // its progress lines are signs of life, and only the other lines are its words.
        let touch = child.toucher();
        let errors = std::thread::spawn(move || {
            let mut s = String::new();
            let mut line = String::new();
            let mut r = std::io::BufReader::new(&mut stderr);
            while std::io::BufRead::read_line(&mut r, &mut line).is_ok_and(|n| n > 0) {
                touch();
                let progress = line
                    .split_once('=')
                    .is_some_and(|(k, _)| !k.is_empty() && !k.contains(' '));
                if !progress {
                    s.push_str(&line);
                }
                line.clear();
            }
            s
        });
        Ok(Stream {
            path: src.path.clone(),
            child,
            stdout,
            errors: Some(errors),
            first,
            next: first,
            last,
            deep: src.info.deep,
            bytes: vec![0u8; w * h * 3 * bytes_per_sample],
        })
    }

    /// The next frame's samples into `samples`; false when ffmpeg ended before it.
    fn next_frame(&mut self, samples: &mut [u16]) -> Result<bool, ClipError> {
        let touch = self.child.toucher();
        match read_full(&mut self.stdout, &mut self.bytes, &touch) {
            Ok(true) => {}
            Ok(false) if self.child.timed_out() => {
                return Err(video_error(&self.path, self.child.silence_message()));
            }
            Ok(false) => return Ok(false),
            Err(_) if self.child.timed_out() => {
                return Err(video_error(&self.path, self.child.silence_message()));
            }
            Err(e) => return Err(video_error(&self.path, format!("reading ffmpeg: {e}"))),
        }
        if self.deep {
            for (s, b) in samples.iter_mut().zip(self.bytes.chunks_exact(2)) {
                *s = u16::from_le_bytes([b[0], b[1]]);
            }
        } else {
            for (s, b) in samples.iter_mut().zip(&self.bytes) {
                *s = *b as u16 * 257;
            }
        }
        self.next += 1;
        Ok(true)
    }

    /// The error for a stream that ended early, in ffmpeg's own last words.
    fn shortfall(&mut self) -> ClipError {
        let _ = self.child.wait();
        if self.child.timed_out() {
            return video_error(&self.path, self.child.silence_message());
        }
        let log = self
            .errors
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default();
        let why = log
            .lines()
            .rev()
            .find(|l| !l.trim().is_empty())
            .map(|l| format!(": {}", l.trim()))
            .unwrap_or_default();
        let (got, want) = (self.next - self.first, self.last - self.first + 1);
        video_error(
            &self.path,
            format!(
                "ffmpeg decoded {got} of {} ({}-{}; the file is damaged or truncated{why})",
                frames_count(want),
                self.first,
                self.last
            ),
        )
    }
}

impl Drop for Stream {
    fn drop(&mut self) {
        // Frames not read are not wanted: stop the decoder rather than wait for it.
        self.child.kill();
    }
}

/// Fills `buf` from `r`; false at a clean end of stream before the first byte.
fn read_full(r: &mut impl Read, buf: &mut [u8], touch: &dyn Fn()) -> std::io::Result<bool> {
    let mut filled = 0;
    while filled < buf.len() {
        let got = r.read(&mut buf[filled..]);
        if matches!(got, Ok(n) if n > 0) {
            touch();
        }
        match got {
            Ok(0) if filled == 0 => return Ok(false),
            Ok(0) => {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::UnexpectedEof,
                    "a frame cut short",
                ));
            }
            Ok(n) => filled += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(true)
}

fn parse_probe(path: &Path, json: &[u8]) -> Result<VideoInfo, ClipError> {
    let v: serde_json::Value = serde_json::from_slice(json)
        .map_err(|e| video_error(path, format!("ffprobe's answer is not JSON: {e}")))?;
    let stream = v["streams"]
        .get(0)
        .ok_or_else(|| video_error(path, "it has no video stream"))?;
    let text = |k: &str| stream[k].as_str().unwrap_or("").to_string();
    let number = |k: &str| {
        stream[k]
            .as_u64()
            .or_else(|| stream[k].as_str().and_then(|s| s.parse().ok()))
            .unwrap_or(0)
    };
    let fps = {
        let r = text("r_frame_rate");
        match r.split_once('/') {
            Some((a, b)) => match (a.parse::<f64>(), b.parse::<f64>()) {
                (Ok(a), Ok(b)) if b > 0.0 => a / b,
                _ => 0.0,
            },
            None => r.parse().unwrap_or(0.0),
        }
    };
    let pixel_format = text("pix_fmt");
    Ok(VideoInfo {
        container: v["format"]["format_name"]
            .as_str()
            .unwrap_or("")
            .to_string(),
        codec: text("codec_name"),
        deep: is_deep(&pixel_format),
        pixel_format,
        width: number("width") as usize,
        height: number("height") as usize,
        fps,
        frames: number("nb_read_packets"),
        transfer: Transfer::from_ffprobe(stream["color_transfer"].as_str()),
    })
}

impl FrameSource for VideoSource {
    fn origin(&self) -> &Path {
        &self.path
    }

    fn len(&self) -> usize {
        (self.last - self.first + 1) as usize
    }

    fn size(&self) -> (usize, usize) {
        (self.info.width, self.info.height)
    }

    /// `shot.mov/frame_00012`: the file, and the frame number ffmpeg gives it.
    fn frame_path(&self, k: usize) -> PathBuf {
        self.path
            .join(format!("frame_{:05}", self.first + k as u64))
    }

    fn sequential(&self) -> bool {
        true
    }

    fn read(
        &self,
        k: usize,
        encoding: Encoding,
        _limits: DecodeLimits,
    ) -> Result<Array3<f32>, ClipError> {
        let n = self.first + k as u64;
        if n > self.last {
            return Err(video_error(
                &self.path,
                format!(
                    "frame {n} is beyond the frames {}-{} read",
                    self.first, self.last
                ),
            ));
        }
        let mut slot = self.stream.lock().unwrap_or_else(|e| e.into_inner());
        // Frames in order continue one decoder; any other frame starts a new one there.
        if slot.as_ref().is_none_or(|s| s.next != n) {
            *slot = Some(Stream::start(self, n, self.last)?);
        }
        let stream = slot.as_mut().expect("just set");
        let mut samples = vec![0u16; self.info.width * self.info.height * 3];
        if !stream.next_frame(&mut samples)? {
            let e = stream.shortfall();
            *slot = None;
            return Err(e);
        }
        Ok(self.to_frame(&samples, &self.code_values(encoding)))
    }

    /// One pass of ffmpeg over the range: frames come down the pipe in order.
    fn read_all(
        &self,
        encoding: Encoding,
        _limits: DecodeLimits,
        progress: &dyn Progress,
    ) -> Result<Vec<Array3<f32>>, ClipError> {
        let mut frames = Vec::with_capacity(self.len());
        let values = self.code_values(encoding);
        self.decode(self.first, self.last, |s| {
            frames.push(self.to_frame(s, &values));
            progress.advance(1);
        })?;
        Ok(frames)
    }

    fn video(&self) -> Option<super::source::VideoOrigin> {
        let i = &self.info;
        Some(super::source::VideoOrigin {
            container: i.container.clone(),
            codec: i.codec.clone(),
            pixel_format: i.pixel_format.clone(),
            fps: i.fps,
            transfer: serde_json::to_value(i.transfer)
                .ok()
                .and_then(|v| v.as_str().map(String::from))
                .unwrap_or_default(),
            first_frame: self.first,
            last_frame: self.last,
        })
    }

    /// The file's bytes and the frame numbers read.
    fn digest(&self) -> Result<String, ClipError> {
        let mut hasher = Sha256::new();
        let mut file = crate::files::open_input(&self.path).map_err(|e| ImageIoError::Io {
            path: self.path.clone(),
            source: e,
        })?;
        let mut buf = vec![0u8; 1 << 20];
        loop {
            let n = file.read(&mut buf).map_err(|e| ImageIoError::Io {
                path: self.path.clone(),
                source: e,
            })?;
            if n == 0 {
                break;
            }
            hasher.update(&buf[..n]);
        }
        hasher.update(self.first.to_le_bytes());
        hasher.update(self.last.to_le_bytes());
        Ok(hex(&hasher.finalize()))
    }
}

/// Frame numbers a span asks for, and a remark for the user (how a timecode was counted).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ResolvedSpan {
    pub range: FrameRange,
    pub note: Option<String>,
}

/// The frame numbers of `span` in the footage at `path`. Numbers pass through as they are
/// (each source applies its own rule to them). A timecode range needs a frame rate, so only
/// a video serves one: it is counted from the file's start timecode (the container's or
/// the video stream's `timecode` tag, or a timecode track's) when the file has one, else
/// from 00:00:00:00 at its first frame, and both ends must lie within the file.
pub fn resolve_span(path: &Path, span: &FrameSpan) -> Result<ResolvedSpan, ClipError> {
    let (first, last) = match *span {
        FrameSpan::Numbers(range) => return Ok(ResolvedSpan { range, note: None }),
        FrameSpan::Timecodes { first, last } => (first, last),
    };
    let bad = |message: String| ClipError::BadRange {
        dir: path.to_path_buf(),
        range: span.to_string(),
        message,
    };
    // A missing video is VideoSource::open's error, as without a timecode.
    if !is_video(path) || path.is_dir() {
        return Err(bad(
            "a timecode needs a frame rate, which a folder of frames (or an image) does not have: give frame numbers (--frames A-B)"
                .into(),
        ));
    }
    let info = VideoSource::open(path, &LoadOptions::default(), 1)?.info;
    let start = start_timecode(path)?;
    let drop_frame = first.drop_frame || last.drop_frame || start.is_some_and(|t| t.drop_frame);
    let rate = TimecodeRate::new(info.fps, drop_frame).map_err(bad)?;
    let origin = match start {
        Some(t) => t
            .frame_number(rate)
            .map_err(|e| bad(format!("its start timecode {e}")))?,
        None => 0,
    };
    let start_label = Timecode::from_frame_number(origin, rate);
    let end_label = Timecode::from_frame_number(origin + info.frames - 1, rate);
    let index = |t: Timecode| -> Result<u64, ClipError> {
        let n = t.frame_number(rate).map_err(&bad)?;
        if n < origin {
            return Err(bad(format!(
                "{t} is before the file's first frame, {start_label}"
            )));
        }
        if n - origin >= info.frames {
            return Err(bad(format!(
                "{t} is past the file's last frame, {end_label} (frame {})",
                info.frames - 1
            )));
        }
        Ok(n - origin)
    };
    let range = FrameRange {
        first: index(first)?,
        last: index(last)?,
    };
    if range.first > range.last {
        return Err(bad("the first timecode is after the last".into()));
    }
    let note = start.is_none().then(|| {
        format!(
            "{}: the file records no start timecode; --frames {span} counts from 00:00:00:00 at its first frame (frames {range})",
            path.display()
        )
    });
    Ok(ResolvedSpan { range, note })
}

/// The file's start timecode: the container's `timecode` tag, else the video stream's,
/// else any other stream's (a QuickTime `tmcd` track); `None` when it records none.
fn start_timecode(path: &Path) -> Result<Option<Timecode>, ClipError> {
    let mut probe = tool("ffprobe");
    probe
        .args(["-v", "error", "-show_entries", "format_tags:stream_tags"])
        .args(["-of", "json"])
        .args(crate::child::LOCAL_ONLY)
        .arg(crate::child::media_arg(path));
    let out = crate::child::output(&mut probe, "ffprobe")
        .map_err(|e| video_error(path, format!("ffprobe did not run: {e}")))?;
    if !out.status.success() {
        return Err(video_error(path, "ffprobe cannot read its timecode"));
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)
        .map_err(|e| video_error(path, format!("ffprobe's answer is not JSON: {e}")))?;
    // Matroska writes the tag as TIMECODE, QuickTime as timecode.
    let tag = |tags: &serde_json::Value| {
        tags.as_object()?
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case("timecode"))
            .and_then(|(_, t)| t.as_str().map(String::from))
    };
    let streams = v["streams"].as_array().cloned().unwrap_or_default();
    let found = tag(&v["format"]["tags"]).or_else(|| streams.iter().find_map(|s| tag(&s["tags"])));
    match found {
        None => Ok(None),
        Some(t) => t
            .parse::<Timecode>()
            .map(Some)
            .map_err(|e| video_error(path, format!("its timecode tag: {e}"))),
    }
}
