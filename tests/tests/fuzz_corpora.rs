//! The fuzz corpora (`fuzz/corpus/<target>/`) replayed through the same
//! input surfaces as the fuzz targets (`gateway::fuzz_harness`), on every
//! test run: a smoke run of each target without libFuzzer, so an input
//! that once found a bug, or covered a path, keeps being checked in CI.

use std::path::PathBuf;

use gateway::fuzz_harness as h;

fn corpus(target: &str) -> Vec<Vec<u8>> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../fuzz/corpus")
        .join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    files.sort();
    let v: Vec<Vec<u8>> = files.iter().filter_map(|p| std::fs::read(p).ok()).collect();
    assert!(!v.is_empty(), "empty corpus {}", dir.display());
    v
}

#[test]
fn candump_replay_corpus() {
    corpus("candump_replay")
        .iter()
        .for_each(|d| h::candump_replay(d));
}

#[test]
fn ulog_reader_corpus() {
    corpus("ulog_reader").iter().for_each(|d| h::ulog_reader(d));
}

#[test]
fn params_autopilot_corpus() {
    let flown = corpus("params_autopilot")
        .iter()
        .filter(|d| h::params_autopilot(d))
        .count();
    assert!(flown > 0, "no valid parameter file in the corpus");
}

#[test]
fn fault_wind_grammar_corpus() {
    corpus("fault_wind_grammar")
        .iter()
        .for_each(|d| h::fault_wind_grammar(d));
}

#[test]
fn busmap_corpus() {
    corpus("busmap").iter().for_each(|d| h::busmap(d));
}

#[test]
fn frame_receive_e2e_corpus() {
    corpus("frame_receive_e2e")
        .iter()
        .for_each(|d| h::frame_receive_e2e(d));
}
