//! The tools around the gateway, each the library behind a subcommand:
//!
//! - [`replay`]: recordings and logs sent again, or run offline (`tldv-replay`);
//! - [`calibration`]: mounting angles from a straight drive (`tldv calibrate`);
//! - [`dump`]: the candump-style inspector (`tldv dump`), and [`decoded_log`], a log decoded
//!   into per-message columns, which [`drive_plot`] (`tldv plot`) and [`export`]
//!   (`tldv export`: CSV, MDF4) work from;
//! - [`monitor`]: the live terminal view (`tldv monitor`);
//! - [`plots`]: the paper's figures (`tldv plots`).

pub mod calibration;
pub mod decoded_log;
pub mod drive_plot;
pub mod dump;
pub mod export;
pub mod monitor;
pub mod plots;
pub mod replay;
