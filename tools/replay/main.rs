//! `tldv-replay`: replays laser-head recordings and candump logs (placeholder).

fn main() {
    eprintln!("tldv-replay: not implemented yet");
    std::process::exit(1);
}
