//! `tldv-replay`: replays laser-head recordings and candump logs (the command line is
//! `src/cli/tldv_replay.rs`, the logic `src/tools/replay.rs`).

fn main() -> std::process::ExitCode {
    tldv::replay_main()
}
