//! `tldv`: the TLDV gateway command line (the subcommands are `src/cli/`).

fn main() -> std::process::ExitCode {
    tldv::main()
}
