//! Scenario parsing and validation never panic, whatever the input: every byte string is
//! either refused with an error or becomes a scenario whose run is validated.
#![no_main]

use flexarm::scenario::{Format, Scenario};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    for format in [Format::Toml, Format::Json] {
        if let Ok(scenario) = Scenario::parse(text, format) {
            // Validation must refuse or accept without panicking; running is left to the
            // property tests, which bound the time span.
            let _ = scenario.prepare();
            let _ = Scenario::parse(&scenario.to_toml(), Format::Toml);
        }
    }
});
