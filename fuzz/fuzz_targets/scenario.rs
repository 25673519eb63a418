//! The scenario parser: any text is a scenario or a typed error, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(s) = radsurf_sim::Scenario::from_toml(text) {
            // A parsed scenario writes back to a file that parses again.
            let again = radsurf_sim::Scenario::from_toml(&s.to_toml());
            assert!(again.is_ok(), "{:?}", again.err());
        }
    }
});
