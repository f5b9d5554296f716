//! The candump-style inspector behind `tldv dump`.
