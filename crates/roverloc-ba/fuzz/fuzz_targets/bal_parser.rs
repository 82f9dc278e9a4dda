//! Fuzz target: the BAL reader must return `Ok` or a `BalError`, never panic, on any bytes
//! (plain text, bzip2 streams, truncated files, huge counts, NaN, out-of-range indices).
//! A parsed problem must also survive formatting and re-parsing.
#![no_main]

use libfuzzer_sys::fuzz_target;
use roverloc_ba::io::bal::{decode_bal, format_bal, parse_bal};

fuzz_target!(|data: &[u8]| {
    if let Ok(problem) = decode_bal(data) {
        let text = format_bal(&problem);
        let again = parse_bal(&text).expect("a formatted problem parses");
        assert_eq!(again.observations.len(), problem.observations.len());
    }
});
