//! The gateway service: `run(config, shutdown)`.
