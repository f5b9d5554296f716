//! The bus lines of every shipped scenario, held against `tests/golden/scenario_bus.txt`: a
//! change that is meant to leave behaviour alone (a refactor) must leave every frame of every
//! scenario as it was. Each scenario runs offline (`tldv run --input sim:NAME --pace fast`,
//! the default config and DBC); the candump lines without their timestamps are counted and
//! hashed (FNV-1a, 64 bit). The timestamps, and the wall-clock part of `TLDV_Time`, are left
//! out because the offline run starts its clock at the wall-clock time of the run.
//!
//! The golden file was written after issue 20's reorganisation; the binary of the commit
//! before it (2d64686) gave the same lines for all eleven scenarios (compared by md5 of the
//! same timestamp-free lines, outside this test).
//!
//! A change that is meant to change the bus (a new message, a DSP or filter change) updates
//! the file on purpose: `TLDV_BLESS=1 cargo test --test bus scenario_bus_lines`, and the
//! commit says why.

use crate::common::{repo_path, scenario_path, tldv_ok};
use std::fmt::Write as _;

/// FNV-1a 64: a stable hash (std's `DefaultHasher` may change between Rust releases).
fn fnv1a(bytes: &[u8], mut h: u64) -> u64 {
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// `TLDV_Time` (0x30A) carries the wall-clock time of the run (`TimeUtc`, `TimeAge`, and the
/// CRC over them): of its payload only byte 1 (counter, `TimeValid`, `Standstill`,
/// `Direction`) is the scenario's. Every other frame is kept whole.
fn without_wall_clock(frame: &str) -> std::borrow::Cow<'_, str> {
    match frame
        .split_once(' ')
        .map(|(iface, f)| (iface, f.split_once('#')))
    {
        Some((iface, Some(("30A", data)))) if data.len() >= 4 => {
            format!("{iface} 30A#..{}", &data[2..4]).into()
        }
        _ => frame.into(),
    }
}

/// `NAME LINES HASH` for one scenario's bus lines.
fn fingerprint(name: &str) -> String {
    // The scenario by its path relative to the repository (cargo runs the tests there): the
    // input's text is in `TLDV_Quality.ConfigHash`, so an absolute path would make the lines
    // depend on where the checkout is.
    assert!(scenario_path(name).exists(), "no scenario {name}");
    let input = format!("sim:config/scenarios/{name}.toml");
    lines_of(name, &["run", "--input", &input, "--pace", "fast"])
}

/// `NAME LINES HASH` of what `tldv ARGS` puts on stdout.
fn lines_of(name: &str, args: &[&str]) -> String {
    let out = tldv_ok(args);
    let text = String::from_utf8(out.stdout).expect("candump lines are UTF-8");
    let mut h = 0xcbf2_9ce4_8422_2325;
    let mut n = 0usize;
    for line in text.lines() {
        // `(1765605220.123456) can0 123#...`: the frame is what follows the timestamp.
        let frame = line.split_once(") ").map_or(line, |(_, f)| f);
        let frame = without_wall_clock(frame);
        h = fnv1a(frame.as_bytes(), h);
        h = fnv1a(b"\n", h);
        n += 1;
    }
    assert!(n > 0, "scenario {name} put nothing on the bus");
    format!("{name} {n} {h:016x}")
}

fn shipped_scenarios() -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(repo_path("config/scenarios"))
        .expect("config/scenarios")
        .filter_map(|e| {
            let p = e.expect("dir entry").path();
            // A scenario of several heads runs through `[[heads]]` (its own line below).
            let one_head = !std::fs::read_to_string(&p).ok()?.contains("\n[[heads]]");
            (p.extension()? == "toml" && one_head)
                .then(|| p.file_stem()?.to_str().map(str::to_string))?
        })
        .collect();
    names.sort();
    names
}

/// Every shipped scenario gives the bus lines it gave when the golden file was written.
#[test]
fn scenario_bus_lines() {
    let golden_path = repo_path("tests/golden/scenario_bus.txt");
    let mut now = String::new();
    for name in shipped_scenarios() {
        let _ = writeln!(now, "{}", fingerprint(&name));
    }
    // The two-head scenario through its `[[heads]]` config.
    let two = lines_of("two_heads", &["run", "--config", "config/two_heads.toml"]);
    let _ = writeln!(now, "{two}");
    if std::env::var_os("TLDV_BLESS").is_some() {
        std::fs::write(&golden_path, &now).expect("write the golden file");
        return;
    }
    let golden = std::fs::read_to_string(&golden_path).expect("tests/golden/scenario_bus.txt");
    let differ: Vec<String> = now
        .lines()
        .filter(|l| !golden.lines().any(|g| g == *l))
        .map(str::to_string)
        .collect();
    assert!(
        differ.is_empty() && now.lines().count() == golden.lines().count(),
        "bus lines changed (NAME LINES HASH now; golden file:\n{golden}):\n  {}\n\
         If the change is meant, bless it: TLDV_BLESS=1 cargo test --test bus scenario_bus_lines",
        differ.join("\n  ")
    );
}
