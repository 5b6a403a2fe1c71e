//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

/// The Python interpreter for reference scripts: `$RAINBAKE_PYTHON`, else
/// `<repo>/.venv/bin/python`. Panics (fails the test) when neither exists: a reference
/// test that cannot run its reference must not pass silently.
pub fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("RAINBAKE_PYTHON") {
        let p = PathBuf::from(p);
        assert!(p.exists(), "RAINBAKE_PYTHON={} does not exist", p.display());
        return p;
    }
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    assert!(
        p.exists(),
        "no Python for reference tests: set RAINBAKE_PYTHON or run scripts/setup-venv.sh (looked for {})",
        p.display()
    );
    p
}

/// Runs `scripts/<script>` (a path relative to the repository root) with `args` and
/// returns its stdout. Panics with the script's stderr when it fails.
pub fn run_python(script: &str, args: &[&str]) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(script);
    let out = Command::new(python())
        .arg(&path)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", path.display()));
    assert!(
        out.status.success(),
        "{} failed ({}):\n{}",
        path.display(),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("script output is UTF-8")
}
