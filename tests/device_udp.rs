//! The emulator served over UDP on the loopback, driven by `exo timing` in another process:
//! the host fits the device's clock (the emulator's runs at the host's rate, so the drift it
//! finds must be near zero) and one-way times come out as loopback times, not as the 4 ms
//! offsets a receive timeout rounded to the kernel's tick gave (+220 to +440 ppm, 12–16 ms).
//! The bounds are loose (a loaded CI machine), the figures of a quiet one are in the book.

mod common;

use std::process::Command;

#[test]
fn a_host_over_udp_fits_the_devices_clock_and_measures_one_way_times() {
    let bin = common::bin();
    let dir = std::env::temp_dir().join(format!("mtpilco-udp-{}", std::process::id()));
    let (mut emulator, device) = common::udp_emulator(30, &[]);
    let out = Command::new(bin)
        .args(["exo", "timing", "--device", &device, "--seconds", "5", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    emulator.kill().ok();
    emulator.wait().ok();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("device").join("timing.json")).unwrap()).unwrap();
    let drift = timing["clock_drift_ppm"].as_f64().unwrap_or_else(|| panic!("no drift fitted: {timing}"));
    let one_way = timing["device_to_host"]["p50"].as_f64().unwrap();
    eprintln!("{text}");
    assert!(drift.abs() < 100.0, "fitted drift {drift} ppm on a device clock that has none");
    assert!((0.0..0.004).contains(&one_way), "device to host p50 {one_way} s on the loopback");
    std::fs::remove_dir_all(&dir).ok();
}
