//! The kept inputs of every fuzz target (fuzz/corpus), replayed in the ordinary test run: what
//! the fuzzer once found stays covered without nightly or libFuzzer.

use std::path::{Path, PathBuf};

use trackdrop_fuzzing::TARGETS;

fn corpus(target: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fuzz/corpus")
        .join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|entry| entry.unwrap().path())
        .collect();
    files.sort();
    files
}

#[test]
fn every_kept_input_runs_clean() {
    for (name, target) in TARGETS {
        let files = corpus(name);
        assert!(!files.is_empty(), "no corpus for {name}");
        for file in files {
            let data = std::fs::read(&file).unwrap();
            if std::panic::catch_unwind(|| target(&data)).is_err() {
                panic!("{name} fails on {}", file.display());
            }
        }
    }
}

/// The operator-command corpus holds a command signed with the target's key, so that fuzzing
/// starts from the path where an authorization is taken, not only from refusals.
#[test]
fn the_corpus_reaches_an_accepted_authorization() {
    use trackdrop_fuzzing::payloads::{authorizer, decode_command, NOW_UNIX_MS};
    let accepted = corpus("operator_command").iter().any(|file| {
        let data = std::fs::read(file).unwrap();
        decode_command(&data)
            .is_some_and(|command| authorizer().apply(&command, NOW_UNIX_MS).is_ok())
    });
    assert!(accepted);
}
