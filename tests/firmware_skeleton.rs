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

fn core() -> PathBuf {
    firmware_dir().join("exo_fw.c")
}

fn out_dir() -> PathBuf {
    let out = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/firmware-test");
    std::fs::create_dir_all(&out).unwrap();
    out
}

/// Compiles the core `core` (the skeleton's `exo_fw.c`, or a mutant of it) with `main_source`
/// and `extra` arguments into `target/firmware-test/<name>`.
fn build(name: &str, core: &Path, main_source: &str, extra: &[&str]) -> PathBuf {
    let exe = out_dir().join(name);
    let status = common::c_compiler()
        .args(["-std=c99", "-Wextra", "-o"])
        .arg(&exe)
        .arg(core)
        .arg(firmware_dir().join(main_source))
        .args(extra)
        .status()
        .expect("the C compiler runs");
    assert!(status.success(), "compiling the firmware with {main_source} failed");
    exe
}

/// The PC build around `core`, compiled as `name` (each test its own file), started on
/// `link_args`: the child and where to connect (its first line). A mutant may leave a
/// parameter unused: its warnings are silenced.
fn start_device(name: &str, core: &Path, link_args: &[&str]) -> (Child, String) {
    let lenient = if core == self::core() { "-Werror" } else { "-w" };
    let exe = build(name, core, "pc_board.c", &["-lm", lenient]);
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
fn the_core_compiles_without_a_warning_under_a_microcontroller_builds_strictness() {
    let status = common::c_compiler()
        .args(["-std=c99", "-pedantic", "-Wextra", "-Wconversion", "-Wsign-conversion", "-Wshadow", "-fsyntax-only"])
        .arg(firmware_dir().join("exo_fw.c"))
        .status()
        .expect("the C compiler runs");
    assert!(status.success(), "exo_fw.c has warnings under -pedantic -Wconversion -Wsign-conversion -Wshadow");
}

#[test]
fn the_cores_own_tests_pass() {
    let exe = build("test-fw", &core(), "test_fw.c", &[]);
    let out = Command::new(exe).output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("firmware core tests passed"), "{}", text(&out));
}

#[test]
fn over_a_pseudo_terminal_every_rule_a_link_can_show_passes_with_the_operators_causes_brought_about() {
    let (mut device, path) = start_device("exo-fw-pc-pty", &core(), &[]);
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
    let (mut device, address) = start_device("exo-fw-pc-udp", &core(), &["--udp", "127.0.0.1:0"]);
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

/// Mutants of the core, each breaking one rule of the protocol: its name, the code it
/// replaces, the replacement, and the one rule the suite must then fail.
const MUTANTS: &[(&str, &str, &str, &str)] = &[
    ("slew-up", "if (move > step) move = step;", "", "slew"),
    ("slew-down", "if (move < -step) move = -step;", "", "slew"),
    ("hello-while-live", "if (exo_fw_session_live(fw, now_us)) {", "if (0) {", "hello-while-live"),
    ("hold-300-ms", "#define SESSION_HOLD_US 500000u", "#define SESSION_HOLD_US 300000u", "hello-while-live"),
    (
        "session-not-forgotten",
        "    fw->live_at_us = now_us;\n    forget_session_state(fw);\n    fw->tx_seq = 0;",
        "    fw->live_at_us = now_us;\n    fw->tx_seq = 0;",
        "session-fresh",
    ),
    (
        "session-zero",
        "if (fw->session == 0 || session != fw->session) {",
        "if (fw->session == 0 || (session != fw->session && session != 0)) {",
        "session-zero",
    ),
    ("duplicate", "if (ahead <= 0) {", "if (ahead < 0) {", "sequence"),
    (
        "sequence-not-kept",
        "    fw->last_seq = seq;\n    fw->counters.accepted++;\n    return true;",
        "    fw->counters.accepted++;\n    return true;",
        "sequence",
    ),
    (
        "ttl-one-tick",
        "now_us - fw->command_at_us <= (uint64_t)fw->life_ms * 1000u",
        "now_us - fw->command_at_us <= (uint64_t)fw->life_ms * 1000u + 20000u",
        "ttl",
    ),
    (
        "ttl-zero-feeds",
        "        fw->counters.command_refused++;\n        return;\n    }\n    uint16_t life",
        "        fw->counters.command_refused++;\n        fw->fed_valid = true;\n        fw->fed_at_us = now_us;\n        return;\n    }\n    uint16_t life",
        "ttl-zero",
    ),
    ("host-time-future", "age < -FUTURE_TOLERANCE_US", "age < -FUTURE_TOLERANCE_US * 100", "host-time"),
    ("host-time-old", "age > (int64_t)life * 1000 ||", "age > (int64_t)life * 100000 ||", "host-time"),
    ("cap-of-hardware", "min16(p_target, fw->config.p_cap)", "min16(p_target, fw->hw_p_cap)", "cap"),
    ("clamped-never", "fw->clamped = p_target > fw->config.p_cap;", "fw->clamped = false;", "cap"),
    (
        "arm-outside-range",
        "if (!inside_rom(fw, fw->angle)) {\n        *detail",
        "if (0) {\n        *detail",
        "range-of-motion",
    ),
    (
        "range-not-latched",
        "    if (fw->armed && fw->configured && !inside_rom(fw, fw->angle))\n",
        "    if (0)\n",
        "range-of-motion",
    ),
    (
        "watchdog-armed-only",
        "if (!fw->configured || !fw->fed_valid",
        "if (!fw->armed || !fw->configured || !fw->fed_valid",
        "watchdog-start",
    ),
    (
        "watchdog-not-restarted-by-clear",
        "        fw->fed_valid = true;\n        fw->fed_at_us = now_us;\n    }\n    uint32_t still",
        "    }\n    uint32_t still",
        "watchdog-latch",
    ),
    ("ttl-equal-to-watchdog", "c->ttl_ms >= c->watchdog_ms", "c->ttl_ms > c->watchdog_ms", "config-validity"),
    (
        "close-unacknowledged",
        "    case T_CLOSE:\n        ack(fw, type, seq, R_DONE, 0);",
        "    case T_CLOSE:\n",
        "acknowledgements",
    ),
    ("arm-unsynced", "    if (fw->sync_count == 0) return R_NOT_SYNCED;", "", "arm-checks"),
    ("length-unchecked", "if (HEADER_LEN + (size_t)len + 4 != n) {", "if (0) {", "malformed-length"),
];

/// The suite, without an operator, on a mutant of the core with `code` replaced by
/// `replacement` (the skeleton's code must still contain it once): the rules that failed, and
/// the suite's table.
fn failed_on_mutant(name: &str, code: &str, replacement: &str) -> (Vec<String>, String) {
    let source = std::fs::read_to_string(core()).unwrap();
    assert_eq!(source.matches(code).count(), 1, "exo_fw.c no longer has {code:?} once: update the mutant {name}");
    let dir = out_dir().join(format!("mutant-{name}"));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("exo_fw.c"), source.replacen(code, replacement, 1)).unwrap();
    std::fs::copy(firmware_dir().join("exo_fw.h"), dir.join("exo_fw.h")).unwrap();
    let (mut device, path) = start_device(&format!("exo-fw-pc-{name}"), &dir.join("exo_fw.c"), &[]);
    let json = std::env::temp_dir().join(format!("mtpilco-firmware-{name}-{}.json", std::process::id()));
    let out = Command::new(bin())
        .args(["exo", "conformance", "--device", &path, "--json", json.to_str().unwrap()])
        .output()
        .unwrap();
    device.kill().ok();
    device.wait().ok();
    let failed = outcomes(&json).into_iter().filter(|(_, o)| o == "fail").map(|(rule, _)| rule).collect();
    std::fs::remove_file(&json).ok();
    assert!(!out.status.success() || failed == Vec::<String>::new(), "{}", text(&out));
    (failed, text(&out))
}

/// The suite's checks can fail on this C code: each mutant fails exactly the rule it breaks
/// (two at a time: the suite waits on the link's real time, not on the processor).
#[test]
fn a_core_that_breaks_one_rule_fails_exactly_that_rule() {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let wrong = std::sync::Mutex::new(vec![]);
    std::thread::scope(|scope| {
        for _ in 0..2 {
            scope.spawn(|| {
                while let Some(&(name, code, replacement, rule)) =
                    MUTANTS.get(next.fetch_add(1, std::sync::atomic::Ordering::SeqCst))
                {
                    let (failed, table) = failed_on_mutant(name, code, replacement);
                    eprintln!("{name}: failed {failed:?}");
                    if failed != [rule] {
                        wrong.lock().unwrap().push(format!("{name}: failed {failed:?}, expected [{rule}]\n{table}"));
                    }
                }
            });
        }
    });
    let wrong = wrong.into_inner().unwrap();
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}
