//! Standard output and standard error the way Unix tools use them: a closed pipe ends the
//! output, never the work; nothing here can panic.

use rainbake::commands::Failure;
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};

/// Set once standard output's reader has gone (`rainbake optics | head -1`).
static STDOUT_CLOSED: AtomicBool = AtomicBool::new(false);

/// Writes to standard output: when the reader has closed the pipe, the rest of the output
/// is dropped and the work goes on to its end (files are still written, the exit status is
/// the work's); any other failure (a full disk) is an error.
pub fn out(text: std::fmt::Arguments) -> Result<(), Failure> {
    if STDOUT_CLOSED.load(Ordering::Relaxed) {
        return Ok(());
    }
    let mut o = std::io::stdout().lock();
    match o.write_fmt(text).and_then(|()| o.flush()) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
            STDOUT_CLOSED.store(true, Ordering::Relaxed);
            Ok(())
        }
        Err(e) => Err(Failure::Other(format!("standard output: {e}"))),
    }
}

/// `println!` through [`out`].
#[macro_export]
macro_rules! say {
    ($($t:tt)*) => { $crate::cli::output::out(format_args!("{}\n", format_args!($($t)*))) };
}

/// `eprintln!` that cannot panic: with standard error closed there is nobody to tell.
pub fn tell(text: &str) {
    let _ = writeln!(std::io::stderr().lock(), "{text}");
}

/// Prints `value` as pretty JSON.
pub fn json(value: &impl serde::Serialize) -> Result<(), Failure> {
    let text = serde_json::to_string_pretty(value).map_err(|e| Failure::Other(e.to_string()))?;
    out(format_args!("{text}\n"))
}
