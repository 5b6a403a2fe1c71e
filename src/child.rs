//! The programs rainbake runs (ffmpeg and ffprobe), kept on a short leash.
//!
//! - **Local files only.** A media path reaches them as `file:` and its absolute, physical
//!   path ([`media_arg`]), and every run carries `-protocol_whitelist file,pipe`: a name
//!   like `http://…`, `concat:a|b`, `pipe:0.mp4` or `-clip.mp4` is a file on disk to them,
//!   never a URL, a protocol or an option, and nothing can reach the network.
//! - **A timeout.** A child that says nothing for [`timeout`] (no frame, no progress line,
//!   no answer) is killed, and the run fails with a message saying so, instead of hanging.
//! - **Killed and reaped when rainbake stops.** Every running child is registered; an
//!   interruption ([`crate::atomic::abandon`]) kills and reaps them all before it removes
//!   the temporaries, so no encoder writes a file after rainbake removed it.
//!
//! Test hook: `RAINBAKE_TOOL_TIMEOUT=<seconds>` sets the timeout.

use std::ffi::OsString;
use std::io;
use std::path::Path;
use std::process::{Child, Command};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How long a child may stay silent, by default: long enough for ffprobe to count a long
/// film's packets, and for ffmpeg to seek far into one.
pub(crate) const DEFAULT_TIMEOUT: Duration = Duration::from_secs(600);

/// The timeout in force ([`DEFAULT_TIMEOUT`], or `RAINBAKE_TOOL_TIMEOUT` seconds).
pub(crate) fn timeout() -> Duration {
    std::env::var("RAINBAKE_TOOL_TIMEOUT")
        .ok()
        .and_then(|v| v.parse::<f64>().ok())
        .filter(|s| s.is_finite() && *s > 0.0)
        .map(Duration::from_secs_f64)
        .unwrap_or(DEFAULT_TIMEOUT)
}

/// The options that keep ffmpeg and ffprobe to local files (before each `-i` and each
/// output name).
pub(crate) const LOCAL_ONLY: [&str; 2] = ["-protocol_whitelist", "file,pipe"];

/// `path` as ffmpeg and ffprobe must be given it: `file:` and the physical absolute path,
/// which no protocol prefix, option or special name can be read into.
pub(crate) fn media_arg(path: &Path) -> OsString {
    let mut arg = OsString::from("file:");
    arg.push(crate::files::absolute(path).as_os_str());
    arg
}

fn running() -> &'static Mutex<Vec<u32>> {
    static RUNNING: Mutex<Vec<u32>> = Mutex::new(Vec::new());
    &RUNNING
}

/// Set by [`kill_all`]: rainbake is stopping, and starts no child after it.
static STOPPING: AtomicBool = AtomicBool::new(false);

/// Kills and reaps every child still running, and refuses any later start (an
/// interruption; see the module notes).
pub(crate) fn kill_all() {
    let pids = {
        let mut held = running().lock().unwrap_or_else(|e| e.into_inner());
        STOPPING.store(true, Ordering::SeqCst);
        std::mem::take(&mut *held)
    };
    for pid in pids {
        unsafe {
            libc::kill(-(pid as libc::pid_t), libc::SIGKILL);
            libc::waitpid(pid as libc::pid_t, std::ptr::null_mut(), 0);
        }
    }
}

/// A running child, watched: [`Watched::touch`] on every sign of life; silence longer than
/// the timeout kills it. Dropped, it is killed (if still running) and reaped.
pub(crate) struct Watched {
    pub child: Child,
    name: &'static str,
    last: Arc<AtomicU64>,
    done: Arc<AtomicBool>,
    fired: Arc<AtomicBool>,
    start: Instant,
}

/// Milliseconds since `start`.
fn since(start: Instant) -> u64 {
    start.elapsed().as_millis() as u64
}

impl Watched {
    /// Starts `cmd` (named `name` in messages) under the watch.
    pub(crate) fn spawn(cmd: &mut Command, name: &'static str) -> io::Result<Watched> {
        let registry = running().lock().unwrap_or_else(|e| e.into_inner());
        if STOPPING.load(Ordering::SeqCst) {
            return Err(io::Error::other("rainbake is stopping"));
        }
        // Its own process group, so that a kill reaches whatever it started too, and a
        // pipe it shares with them closes.
        std::os::unix::process::CommandExt::process_group(cmd, 0);
        let child = cmd.spawn()?;
        let pid = child.id();
        let mut registry = registry;
        registry.push(pid);
        drop(registry);
        let start = Instant::now();
        let last = Arc::new(AtomicU64::new(0));
        let done = Arc::new(AtomicBool::new(false));
        let fired = Arc::new(AtomicBool::new(false));
        let limit = timeout().as_millis() as u64;
        {
            let (last, done, fired) = (last.clone(), done.clone(), fired.clone());
            std::thread::Builder::new()
                .name(format!("{name} watch"))
                .spawn(move || {
                    while !done.load(Ordering::SeqCst) {
                        std::thread::sleep(Duration::from_millis(50));
                        if since(start).saturating_sub(last.load(Ordering::SeqCst)) > limit {
                            // Still registered means not yet reaped: the pid is the child's.
                            let held = running().lock().unwrap_or_else(|e| e.into_inner());
                            if held.contains(&pid) && !done.load(Ordering::SeqCst) {
                                fired.store(true, Ordering::SeqCst);
                                unsafe {
                                    libc::kill(-(pid as libc::pid_t), libc::SIGKILL);
                                }
                            }
                            return;
                        }
                    }
                })?;
        }
        Ok(Watched {
            child,
            name,
            last,
            done,
            fired,
            start,
        })
    }

    /// The child showed a sign of life: its silence starts again from now.
    pub(crate) fn touch(&self) {
        self.last.store(since(self.start), Ordering::SeqCst);
    }

    /// A shared handle for [`Watched::touch`] from another thread (a reader of its stderr).
    pub(crate) fn toucher(&self) -> impl Fn() + Send + 'static {
        let (last, start) = (self.last.clone(), self.start);
        move || last.store(since(start), Ordering::SeqCst)
    }

    /// Whether the watch killed it for its silence.
    pub(crate) fn timed_out(&self) -> bool {
        self.fired.load(Ordering::SeqCst)
    }

    /// The message for a child the watch killed.
    pub(crate) fn silence_message(&self) -> String {
        format!(
            "{} said nothing for {} s and was stopped (RAINBAKE_TOOL_TIMEOUT sets the limit)",
            self.name,
            crate::budget::Number(timeout().as_secs_f64())
        )
    }

    /// Waits for it to end and reaps it.
    pub(crate) fn wait(&mut self) -> io::Result<std::process::ExitStatus> {
        let status = self.child.wait();
        self.finish();
        status
    }

    /// Kills it (if still running) and reaps it.
    pub(crate) fn kill(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            unsafe {
                libc::kill(-(self.child.id() as libc::pid_t), libc::SIGKILL);
            }
        }
        let _ = self.child.wait();
        self.finish();
    }

    fn finish(&mut self) {
        self.done.store(true, Ordering::SeqCst);
        let pid = self.child.id();
        running()
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .retain(|p| *p != pid);
    }
}

impl Drop for Watched {
    fn drop(&mut self) {
        if !self.done.load(Ordering::SeqCst) {
            self.kill();
        }
    }
}

/// Runs `cmd` to its end under the watch and returns its output (what `Command::output`
/// gives), or an error naming the silence that stopped it.
pub(crate) fn output(cmd: &mut Command, name: &'static str) -> io::Result<std::process::Output> {
    use std::io::Read;
    use std::process::Stdio;
    cmd.stdout(Stdio::piped()).stderr(Stdio::piped());
    let mut w = Watched::spawn(cmd, name)?;
    let mut out = w.child.stdout.take().expect("piped");
    let mut err = w.child.stderr.take().expect("piped");
    let touch = w.toucher();
    let errors = std::thread::spawn(move || {
        let mut s = Vec::new();
        let mut buf = [0u8; 4096];
        while let Ok(n) = err.read(&mut buf) {
            if n == 0 {
                break;
            }
            touch();
            s.extend_from_slice(&buf[..n]);
        }
        s
    });
    let mut stdout = Vec::new();
    let mut buf = [0u8; 65536];
    loop {
        match out.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => {
                w.touch();
                stdout.extend_from_slice(&buf[..n]);
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    let stderr = errors.join().unwrap_or_default();
    let status = w.wait()?;
    if w.timed_out() {
        return Err(io::Error::new(io::ErrorKind::TimedOut, w.silence_message()));
    }
    Ok(std::process::Output {
        status,
        stdout,
        stderr,
    })
}
