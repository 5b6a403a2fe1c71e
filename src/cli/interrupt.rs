//! Ctrl-C, `kill` and a closed terminal (SIGINT, SIGTERM, SIGHUP) end a run cleanly: what
//! it had not yet published (a half-built pack, a frame or report being written, a tiled
//! extraction's scratch, its locks) is removed by `rainbake::atomic::abandon`, which first
//! lets a rename in progress finish, and the process exits with 128 + the signal's number,
//! the status a shell gives a process that signal killed. Outputs already finished, and
//! whatever was at an output path before (an older pack, a user's file), are as they were.
//! SIGKILL cannot be caught; after one, the next run that writes to the same place removes
//! the dead run's leftovers (`rainbake::atomic::clean_leftovers`).

use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
use signal_hook::iterator::Signals;
use std::io::Write;

/// Starts the thread that waits for the signals; call it before any work. Where the
/// handlers cannot be installed, a signal ends the process as it would without them.
pub fn install() {
    let Ok(mut signals) = Signals::new([SIGINT, SIGTERM, SIGHUP]) else {
        return;
    };
    let _ = std::thread::Builder::new()
        .name("interrupt".into())
        .spawn(move || {
            if let Some(sig) = signals.forever().next() {
                // The locks it held are removed too, but they are nothing a user made.
                let removed: Vec<_> = rainbake::atomic::abandon()
                    .into_iter()
                    .filter(|p| !p.to_string_lossy().ends_with(".rainbake-lock"))
                    .collect();
                let name = match sig {
                    SIGINT => "SIGINT",
                    SIGTERM => "SIGTERM",
                    _ => "SIGHUP",
                };
                let what = match removed.len() {
                    0 => String::new(),
                    1 => format!(
                        "; removed what it had not finished: {}",
                        removed[0].display()
                    ),
                    n => format!(
                        "; removed the {n} things it had not finished, {} among them",
                        removed[0].display()
                    ),
                };
                // The terminal may be gone (SIGHUP): a failed write must not stop the exit.
                let _ = writeln!(
                    std::io::stderr().lock(),
                    "\nrainbake: stopped by {name}{what}; finished outputs, and whatever was at \
                     the outputs before, are as they were"
                );
                std::process::exit(128 + sig);
            }
        });
}
