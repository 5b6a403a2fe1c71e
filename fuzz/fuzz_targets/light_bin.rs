//! Any bytes fed to the light.bin decoder give Ok or a LightError, never a panic or a huge
//! allocation. Run: `cargo +nightly fuzz run light_bin` from the repository root.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = rainbake::pack::codec::decode_light(data);
});
