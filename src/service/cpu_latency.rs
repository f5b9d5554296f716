//! The CPU wake-up latency request of the service (`input.cpu_latency_us`): Linux's PM QoS
//! interface, `/dev/cpu_dma_latency`.
//!
//! An idle CPU sleeps in a power state whose exit takes time: tens of µs for a halted vCPU
//! on a VM, up to ~100 µs for a deep C-state on hardware. A record that arrives then waits
//! that long before the gateway runs. While a process holds the device open with a value
//! written to it, the kernel keeps every CPU in states that wake within that many µs (0:
//! polling), at the cost of power; the request ends when the file is closed, so it lasts
//! exactly as long as the returned [`CpuLatency`]. This is what `cyclictest` and other
//! latency-critical services use.

use std::fs::File;
use std::io::Write;
use std::path::Path;

/// The kernel's PM QoS device for the CPU wake-up latency.
pub const DEVICE: &str = "/dev/cpu_dma_latency";

/// A held latency request: it lasts until this is dropped.
#[derive(Debug)]
pub struct CpuLatency {
    _file: File,
    /// The request, µs.
    pub us: u32,
}

/// Ask for CPU wake-ups within `us` µs through the device at `path` (the kernel takes a
/// native-endian `i32`).
pub fn hold_at(path: &Path, us: u32) -> std::io::Result<CpuLatency> {
    let value = i32::try_from(us).map_err(|_| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "latency above i32::MAX µs",
        )
    })?;
    let mut file = std::fs::OpenOptions::new().write(true).open(path)?;
    file.write_all(&value.to_ne_bytes())?;
    file.flush()?;
    Ok(CpuLatency { _file: file, us })
}

/// [`hold_at`] on [`DEVICE`], logged: a request the kernel refuses (no such device, not
/// permitted) is a warning, and the service runs without it.
pub fn hold_logged(us: u32) -> Option<CpuLatency> {
    match hold_at(Path::new(DEVICE), us) {
        Ok(h) => {
            tracing::info!("CPU wake-up latency held at {us} µs ({DEVICE})");
            Some(h)
        }
        Err(e) => {
            tracing::warn!(
                "input.cpu_latency_us = {us}: cannot hold it through {DEVICE} ({e}); \
                 running without it (the device is writable by root only, unless a udev rule says otherwise)"
            );
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_request_is_a_native_endian_i32_and_lasts_while_held() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cpu_dma_latency");
        std::fs::write(&path, b"").unwrap();
        let held = hold_at(&path, 7).unwrap();
        assert_eq!(held.us, 7);
        assert_eq!(std::fs::read(&path).unwrap(), 7i32.to_ne_bytes());
        drop(held);
        // A missing device is an error (logged by `hold_logged`), never a panic.
        assert!(hold_at(&dir.path().join("missing"), 0).is_err());
        assert!(hold_at(&path, u32::MAX).is_err());
    }
}
