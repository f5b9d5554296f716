//! The Janus head's physics: beam geometry and the forward Doppler model ([`geometry`]), and
//! its inversion — Doppler shifts to body velocity, slip and pitch with their uncertainty
//! ([`solve`]). Pure maths on nalgebra; no I/O, no state.

pub mod geometry;
pub mod solve;
