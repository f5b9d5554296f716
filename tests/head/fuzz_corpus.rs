//! Replays the committed fuzz corpora on stable Rust: every file under
//! `fuzz/corpus/<target>/` and `fuzz/regressions/<target>/` goes through the same entry
//! point (`tldv::testkit::fuzzing`) the cargo-fuzz target calls. A panic is a failure; the
//! regressions are the inputs that once crashed a target (see docs/reliability.md).

use std::path::Path;

fn replay(dir: &str, require: bool) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz").join(dir);
    for target in tldv::testkit::fuzzing::TARGETS {
        let d = root.join(target);
        let mut files: Vec<_> = match std::fs::read_dir(&d) {
            Ok(rd) => rd.map(|e| e.unwrap().path()).collect(),
            Err(_) if !require => continue,
            Err(e) => panic!("{}: {e}", d.display()),
        };
        files.sort();
        // A corpus with no files would make this test pass on nothing.
        assert!(!require || !files.is_empty(), "{} is empty", d.display());
        for f in &files {
            let data = std::fs::read(f).unwrap();
            let r = std::panic::catch_unwind(|| tldv::testkit::fuzzing::run(target, &data));
            match r {
                Ok(known) => assert!(known, "unknown target {target}"),
                Err(_) => panic!(
                    "{} panicked (replay with cargo fuzz run {target} {})",
                    f.display(),
                    f.display()
                ),
            }
        }
    }
}

#[test]
fn corpora_replay_without_panics() {
    replay("corpus", true);
}

#[test]
fn crash_regressions_replay_without_panics() {
    replay("regressions", false);
}
