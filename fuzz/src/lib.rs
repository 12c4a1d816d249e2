//! The one piece every fuzz target shares: run the library's entry for the target (the same
//! function tests/fuzz_corpus.rs replays the corpus through). The result is dropped: a clean
//! `Err` is a fine answer to bad bytes; a panic, hang or unbounded allocation is the finding.

pub fn run(target: &str, data: &[u8]) {
    let entry = bevrt::internals::fuzzing::entry(target)
        .unwrap_or_else(|| panic!("no fuzz entry `{target}` in bevrt::internals::fuzzing"));
    let _ = entry(data);
}
