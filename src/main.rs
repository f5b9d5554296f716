//! `tldv`: the TLDV gateway command line. Thin: parses flags, calls the library.

mod cli;

use std::process::ExitCode;

fn main() -> ExitCode {
    cli::main()
}
