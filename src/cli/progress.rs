//! Terminal progress bars for the CLI (indicatif), quiet when stderr is not a terminal.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rainbake::progress::Progress;
use std::io::IsTerminal;
use std::sync::Mutex;

pub struct Bars {
    bar: Mutex<Option<ProgressBar>>,
    quiet: bool,
}

impl Bars {
    /// Bars on stderr when it is a terminal and `quiet` is off.
    pub fn new(quiet: bool) -> Bars {
        Bars {
            bar: Mutex::new(None),
            quiet: quiet || !std::io::stderr().is_terminal(),
        }
    }

    pub fn finish(&self) {
        if let Some(b) = self.bar.lock().unwrap().take() {
            b.finish();
        }
    }
}

impl Progress for Bars {
    fn stage(&self, name: &str, total: u64) {
        let mut slot = self.bar.lock().unwrap();
        if let Some(b) = slot.take() {
            b.finish();
        }
        if self.quiet {
            return;
        }
        let b = if total > 0 {
            ProgressBar::new(total)
        } else {
            ProgressBar::new_spinner()
        };
        b.set_draw_target(ProgressDrawTarget::stderr());
        let style = ProgressStyle::with_template("{prefix:>12} [{bar:30}] {pos}/{len} {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> ");
        b.set_style(style);
        b.set_prefix(name.to_string());
        *slot = Some(b);
    }

    fn advance(&self, n: u64) {
        if let Some(b) = self.bar.lock().unwrap().as_ref() {
            b.inc(n);
        }
    }

    fn note(&self, message: &str) {
        match self.bar.lock().unwrap().as_ref() {
            Some(b) => b.println(format!("note: {message}")),
            None => {
                use std::io::Write;
                let _ = writeln!(std::io::stderr().lock(), "note: {message}");
            }
        }
    }
}
