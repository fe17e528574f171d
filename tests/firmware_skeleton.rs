//! The C firmware skeleton (`exo_elbow/firmware/`), compiled by this test: the core's own
//! tests (the CRC, COBS, the configuration's integrity check), and `mtpilco exo conformance`
//! against its PC build over a pseudo-terminal — with `--operator`, each instruction to the
//! operator carried out on the simulated plant through the build's standard input, so that
//! every rule a link can show is run — and over UDP, where the peer binding is checked.

use mtpilco_exo_elbow::host::conformance::instruction;
use mtpilco_exo_elbow::wire::protocol::fault;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

mod common;
use common::{bin, text};

fn firmware_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("exo_elbow/firmware")
}

/// Compiles the core with `main_source` into `target/firmware-test/<name>`.
fn build(name: &str, main_source: &str, libs: &[&str]) -> PathBuf {
    let out = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/firmware-test");
    std::fs::create_dir_all(&out).unwrap();
    let exe = out.join(name);
    let dir = firmware_dir();
    let status = common::c_compiler()
        .args(["-std=c99", "-Wextra", "-o"])
        .arg(&exe)
        .arg(dir.join("exo_fw.c"))
        .arg(dir.join(main_source))
        .args(libs)
        .status()
        .expect("the C compiler runs");
    assert!(status.success(), "compiling the firmware with {main_source} failed");
    exe
}

/// The PC build, compiled as `name` (each test its own file), started on `link_args`: the
/// child and where to connect (its first line).
fn start_device(name: &str, link_args: &[&str]) -> (Child, String) {
    let exe = build(name, "pc_board.c", &["-lm"]);
    let mut child = Command::new(exe)
        .args(link_args)
        .args(["--seconds", "300"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut device = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut device).unwrap();
    (child, device.trim().to_string())
}

/// The PC build's operator command that brings about (or removes) the cause of `bit`.
fn operator_command(bit: u32, present: bool) -> &'static str {
    match (bit, present) {
        (fault::ESTOP, true) => "estop on",
        (fault::ESTOP, false) => "estop off",
        (fault::OVER_PRESSURE, true) => "overpressure on",
        (fault::OVER_PRESSURE, false) => "overpressure off",
        (fault::ENCODER, true) => "encoder on",
        (fault::ENCODER, false) => "encoder off",
        (fault::SUPPLY, true) => "supply off",
        (fault::SUPPLY, false) => "supply on",
        (fault::RANGE_OF_MOTION, true) => "lift on",
        (fault::RANGE_OF_MOTION, false) => "lift off",
        (fault::RESET, true) => "reset",
        _ => "",
    }
}

/// The conformance report's outcome per rule.
fn outcomes(json: &Path) -> Vec<(String, String)> {
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    report["results"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| (r["rule"].as_str().unwrap().to_string(), r["outcome"].as_str().unwrap().to_string()))
        .collect()
}

#[test]
fn the_cores_own_tests_pass() {
    let exe = build("test-fw", "test_fw.c", &[]);
    let out = Command::new(exe).output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("firmware core tests passed"), "{}", text(&out));
}

#[test]
fn over_a_pseudo_terminal_every_rule_a_link_can_show_passes_with_the_operators_causes_brought_about() {
    let (mut device, path) = start_device("exo-fw-pc-pty", &[]);
    let mut hands = device.stdin.take().unwrap();
    let json = std::env::temp_dir().join(format!("mtpilco-firmware-pty-{}.json", std::process::id()));
    let mut suite = Command::new(bin())
        .args(["exo", "conformance", "--device", &path, "--operator", "--json", json.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Every instruction the suite gives the operator, carried out; one it gives that the plant
    // cannot carry out fails the test.
    let known: Vec<(String, &str)> =
        [fault::ESTOP, fault::OVER_PRESSURE, fault::ENCODER, fault::SUPPLY, fault::RANGE_OF_MOTION, fault::RESET]
            .into_iter()
            .flat_map(|bit| [true, false].map(|present| (bit, present)))
            .filter_map(|(bit, present)| {
                let said = instruction(bit, present).ok().filter(|s| !s.is_empty())?;
                Some((format!("operator: {said}"), operator_command(bit, present)))
            })
            .collect();
    let mut unknown = vec![];
    let mut carried_out = 0;
    for line in BufReader::new(suite.stderr.take().unwrap()).lines() {
        let line = line.unwrap();
        if !line.starts_with("operator: ") {
            continue;
        }
        match known.iter().find(|(said, _)| *said == line) {
            Some((_, command)) => {
                writeln!(hands, "{command}").unwrap();
                carried_out += 1;
            }
            None => unknown.push(line),
        }
    }
    let out = suite.wait_with_output().unwrap();
    device.kill().ok();
    device.wait().ok();
    let table = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(unknown.is_empty(), "instructions the plant cannot carry out: {unknown:?}\n{table}");
    assert!(out.status.success(), "{table}");
    for (rule, outcome) in outcomes(&json) {
        let expected = match rule.as_str() {
            // A corrupted configuration cannot be made from outside: the core's own test shows it.
            "fault-config" => "not-run",
            "udp-peer" => "not-applicable",
            _ => "pass",
        };
        assert_eq!(outcome, expected, "{rule}\n{table}");
    }
    // E-stop (clear-with-cause and its own rule), over-pressure, encoder, supply: on and off;
    // the reset.
    assert!(carried_out >= 11, "{carried_out} instructions carried out\n{table}");
    std::fs::remove_file(&json).ok();
}

#[test]
fn over_udp_the_session_is_bound_to_its_peer() {
    let (mut device, address) = start_device("exo-fw-pc-udp", &["--udp", "127.0.0.1:0"]);
    let json = std::env::temp_dir().join(format!("mtpilco-firmware-udp-{}.json", std::process::id()));
    let out = Command::new(bin())
        .args(["exo", "conformance", "--device", &address, "--json", json.to_str().unwrap()])
        .output()
        .unwrap();
    device.kill().ok();
    device.wait().ok();
    assert!(out.status.success(), "{}", text(&out));
    let results = outcomes(&json);
    assert!(results.iter().any(|(rule, outcome)| rule == "udp-peer" && outcome == "pass"), "{}", text(&out));
    assert!(results.iter().all(|(_, outcome)| outcome != "fail"), "{}", text(&out));
    std::fs::remove_file(&json).ok();
}
