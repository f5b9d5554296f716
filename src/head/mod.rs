//! What the laser head sends and how it sampled it: the first stage of the data path.
//!
//! - [`protocol`]: the wire format of a record (Doppler frequencies, real or I/Q samples),
//!   its framing on datagrams and byte streams, recordings and the CSV Doppler form;
//! - [`raw`]: headerless sample streams (`input.format = "raw"`): sample types, layouts,
//!   cutting a stream into gapless blocks and thinning it when the DSP cannot keep up;
//! - [`wav`] and [`sigmf`]: recordings of other tools (RIFF/WAVE, SigMF) read as blocks;
//!   [`sigmf`] also writes one;
//! - [`serial`]: Doppler frequency lines from an LDV signal processor's serial port;
//! - [`sampling`]: the head's sampling mode ([`sampling::SamplingMode`]), the one type the DSP,
//!   the ambiguity resolver, the design check, the simulator and recordings share.
//!
//! Nothing here knows the DSP or the physics; everything above reads the head through it.

pub mod protocol;
pub mod raw;
pub mod sampling;
pub mod serial;
pub mod sigmf;
pub mod wav;
