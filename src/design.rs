//! design (placeholder)
