//! plots (placeholder)
