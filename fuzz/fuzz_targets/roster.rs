//! The roster parser: any text is a verified roster or a typed error, never a panic; a
//! roster that parses was signed by the operator key it names.
#![no_main]

use libfuzzer_sys::fuzz_target;
use radsurf_proto::trust::SignedRoster;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(r) = SignedRoster::from_toml(text) {
            assert!(r.verify().is_ok());
            assert_eq!(SignedRoster::from_toml(&r.to_toml()).as_ref(), Ok(&r));
        }
    }
});
