//! Any bytes fed to the manifest parser give Ok or an error message, never a panic.
//! Run: `cargo +nightly fuzz run manifest` from the repository root.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = rainbake::pack::manifest::parse(data);
});
