//! `exo conformance` from the command line, on the in-process emulator and over UDP against
//! `exo emulate` (correct, and breaking the peer binding), and `--device-config`: a lab's
//! driver settings taken, kept in the session folder, and refused by field when wrong.

use std::path::{Path, PathBuf};
use std::process::Child;

mod common;
use common::{mtpilco, text};

/// `exo emulate` on a UDP port of its choosing (with `extra` arguments).
fn emulate(extra: &[&str]) -> (Child, String) {
    common::udp_emulator(60, extra)
}

fn listing() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("book/listings/device-config.toml")
}

#[test]
fn the_suite_passes_on_the_in_process_emulator_and_names_the_rule_a_broken_one_breaks() {
    let ok = mtpilco(&["exo", "conformance", "--device", "in-process"]);
    assert!(ok.status.success(), "{}", text(&ok));
    assert!(text(&ok).contains("29 rules: 28 pass, 0 fail, 0 not run, 1 not applicable"), "{}", text(&ok));
    let broken = mtpilco(&["exo", "conformance", "--device", "in-process", "--broken", "slew"]);
    assert!(!broken.status.success());
    assert!(text(&broken).contains("1 of 29 rules failed: slew"), "{}", text(&broken));
    let unknown = mtpilco(&["exo", "conformance", "--device", "in-process", "--broken", "sleww"]);
    assert!(text(&unknown).contains("sleww: not a rule the emulator can break"), "{}", text(&unknown));
}

#[test]
fn over_udp_the_link_rules_pass_and_a_device_that_answers_any_peer_fails_exactly_the_peer_rule() {
    let dir = std::env::temp_dir().join(format!("mtpilco-conformance-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("conformance.json");
    let (mut good, device) = emulate(&[]);
    let out = mtpilco(&["exo", "conformance", "--device", &device, "--json", json.to_str().unwrap()]);
    good.kill().ok();
    good.wait().ok();
    assert!(out.status.success(), "{}", text(&out));
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let outcome = |rule: &str| {
        report["results"].as_array().unwrap().iter().find(|r| r["rule"] == rule).unwrap()["outcome"].clone()
    };
    assert_eq!(outcome("udp-peer"), "pass", "{}", text(&out));
    assert_eq!(outcome("session-replay"), "pass");
    // A physical cause needs the operator on a link.
    assert_eq!(outcome("fault-estop"), "not-run");

    let (mut bad, device) = emulate(&["--broken", "peer-binding"]);
    let out = mtpilco(&["exo", "conformance", "--device", &device]);
    bad.kill().ok();
    bad.wait().ok();
    assert!(!out.status.success());
    assert!(text(&out).contains("1 of 29 rules failed: udp-peer"), "{}", text(&out));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_device_config_is_taken_kept_with_the_session_and_refused_by_field() {
    let dir = std::env::temp_dir().join(format!("mtpilco-device-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let listing = listing();
    let (mut emulator, device) = emulate(&[]);
    let selftest = mtpilco(&["exo", "selftest", "--device", &device, "--device-config", listing.to_str().unwrap()]);
    assert!(selftest.status.success(), "{}", text(&selftest));
    // The listing's watchdog, the hash it accepts, the cap it lowers to.
    assert!(text(&selftest).contains("watchdog_ms: 80"), "{}", text(&selftest));
    assert!(text(&selftest).contains("p_cap: 5000"), "{}", text(&selftest));
    assert!(!text(&selftest).contains("no list of accepted hashes"), "{}", text(&selftest));
    let session = dir.join("timing");
    let timing = mtpilco(&[
        "exo",
        "timing",
        "--device",
        &device,
        "--seconds",
        "1",
        "--out",
        session.to_str().unwrap(),
        "--device-config",
        listing.to_str().unwrap(),
    ]);
    assert!(timing.status.success(), "{}", text(&timing));
    let kept = std::fs::read_to_string(session.join("device/driver.toml")).unwrap();
    let kept = mtpilco_exo_elbow::host::driver::DriverConfig::from_toml(&kept).unwrap();
    let given =
        mtpilco_exo_elbow::host::driver::DriverConfig::from_toml(&std::fs::read_to_string(&listing).unwrap()).unwrap();
    assert_eq!(kept, given);

    // Another firmware than the one listed: the self-test refuses it.
    let other = dir.join("other-hash.toml");
    std::fs::write(&other, "firmware_hashes = [0x12345678]\n").unwrap();
    let refused = mtpilco(&["exo", "selftest", "--device", &device, "--device-config", other.to_str().unwrap()]);
    emulator.kill().ok();
    emulator.wait().ok();
    assert!(!refused.status.success());
    assert!(text(&refused).contains("handshake                  FAIL"), "{}", text(&refused));

    for (body, named) in [
        ("watchdog_ms = 200\n", "watchdog_ms"),
        ("ttl_ms = 100\n", "ttl_ms"),
        ("muscle_ratin = 0.5\n", "muscle_ratin"),
        ("muscle_rating = -1.0\n", "muscle_rating"),
        ("[limits]\npressure_cap = 0.9\n", "limits.pressure_cap"),
        ("pings = 0\n", "pings"),
    ] {
        let file = dir.join("bad.toml");
        std::fs::write(&file, body).unwrap();
        let out =
            mtpilco(&["exo", "selftest", "--device", "udp:127.0.0.1:9", "--device-config", file.to_str().unwrap()]);
        assert!(!out.status.success());
        assert!(text(&out).contains(named), "{body}: {}", text(&out));
    }
    std::fs::remove_dir_all(&dir).ok();
}
