//! Log set-up shared by the `tldv` and `tldv-replay` binaries: `tracing` to stderr (colour
//! only on a terminal, so journald and log files get plain text), with a level or filter
//! expression given on the command line (`--log-level`).

/// Install the global `tracing` subscriber writing to stderr, filtered by `level`: a level
/// (`error`, `warn`, `info`, `debug`, `trace`) or an `EnvFilter` expression such as
/// `tldv::service=debug,info`. A filter that does not parse is an error naming it, not a
/// silent fallback.
pub fn init(level: &str) -> Result<(), String> {
    let filter = tracing_subscriber::EnvFilter::try_new(level).map_err(|e| {
        format!(
            "--log-level '{level}' is not a level (error, warn, info, debug, trace) \
             or a tracing filter expression: {e}"
        )
    })?;
    use std::io::IsTerminal;
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr)
        .try_init()
        .map_err(|e| format!("cannot install the log subscriber: {e}"))
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_bad_filter_is_an_error_that_names_it() {
        let e = super::init("tldv=loud").expect_err("not a level");
        assert!(e.contains("tldv=loud"), "{e}");
    }
}
