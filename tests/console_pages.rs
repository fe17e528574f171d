//! The subject's monitor and the operator's console in a real browser: headless Chromium
//! through WebDriver (Debian's `chromium` and `chromium-driver`, which `.ci/browser-up`
//! installs and starts; `MTPILCO_WEBDRIVER` names another WebDriver), against
//! `exo run --display` on the UDP emulator, and against `exo replay` of the bundled recorded
//! session.
//!
//! With `MTPILCO_BOOK_SCREENSHOTS=DIR` the pictures of both views are written there (the book's
//! build does so for the hardware chapter).

mod common;

use fantoccini::{Client, ClientBuilder};
use serde_json::{Value, json};
use std::io::{BufRead, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The bundled recorded session (its strategy is the one the live test runs).
fn recorded() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("exo_elbow/data/recorded-session")
}

/// A child killed when dropped.
struct Killed(Child);
impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The WebDriver to use: `MTPILCO_WEBDRIVER`, the one `.ci/browser-up` starts on port 9515,
/// or a chromedriver started here on a free port.
fn webdriver() -> (String, Option<Killed>) {
    if let Ok(url) = std::env::var("MTPILCO_WEBDRIVER") {
        return (url, None);
    }
    if std::net::TcpStream::connect(("127.0.0.1", 9515)).is_ok() {
        return ("http://127.0.0.1:9515".into(), None);
    }
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let child = Command::new("chromedriver")
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("chromedriver is missing: run .ci/browser-up (root; Debian's chromium and chromium-driver)");
    let url = format!("http://127.0.0.1:{port}");
    let until = Instant::now() + Duration::from_secs(20);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(Instant::now() < until, "chromedriver did not listen on {url}");
        std::thread::sleep(Duration::from_millis(50));
    }
    (url, Some(Killed(child)))
}

/// Headless Chromium, as this machine runs it (no sandbox as root, no background networking).
async fn browser(webdriver: &str) -> Client {
    let mut caps = serde_json::Map::new();
    caps.insert(
        "goog:chromeOptions".into(),
        json!({
            "binary": "/usr/bin/chromium",
            "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                     "--disable-background-networking", "--disable-component-update", "--disable-sync",
                     "--disable-background-timer-throttling", "--disable-renderer-backgrounding",
                     "--window-size=1280,800"]
        }),
    );
    ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
        .capabilities(caps)
        .connect(webdriver)
        .await
        .expect("a WebDriver session in headless Chromium")
}

async fn eval(c: &Client, script: &str) -> Value {
    c.execute(script, vec![]).await.unwrap_or_else(|e| panic!("{script}: {e}"))
}

/// Reads a child's standard error into a shared string, and waits for the pages' addresses.
fn pages_of(child: &mut Child) -> (Arc<Mutex<String>>, String, String) {
    let err = child.stderr.take().unwrap();
    let log = Arc::new(Mutex::new(String::new()));
    let (tx, rx) = std::sync::mpsc::channel();
    let l = log.clone();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(err).lines().map_while(Result::ok) {
            for (prefix, which) in [("subject's monitor: ", 0), ("operator's console: ", 1)] {
                if let Some(url) = line.strip_prefix(prefix) {
                    let _ = tx.send((which, url.to_string()));
                }
            }
            l.lock().unwrap().push_str(&(line + "\n"));
        }
    });
    let mut urls = [String::new(), String::new()];
    for _ in 0..2 {
        let (k, url) = rx.recv_timeout(Duration::from_secs(30)).expect("the pages' addresses on standard error");
        urls[k] = url;
    }
    let [subject, operator] = urls;
    (log, subject, operator)
}

fn journal(dir: &Path) -> Vec<Value> {
    std::fs::read_to_string(dir.join("device/journal-000.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// The sensor batches the driver logged: (host time s, device time µs, angle °, status).
fn batches(dir: &Path) -> Vec<(f64, u64, f64, u16)> {
    let text = std::fs::read_to_string(dir.join("device/sensors-000.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].parse().unwrap(), f[2].parse().unwrap(), f[3].parse::<f64>().unwrap() / 100.0, f[8].parse().unwrap())
        })
        .collect()
}

fn screenshot_dir() -> Option<PathBuf> {
    std::env::var_os("MTPILCO_BOOK_SCREENSHOTS").map(PathBuf::from)
}

async fn save_screenshot(c: &Client, name: &str, fallback: &Path) {
    let png = c.screenshot().await.expect("a screenshot");
    let dir = screenshot_dir().unwrap_or_else(|| fallback.to_path_buf());
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join(name), png).unwrap();
}

fn percentile(mut v: Vec<f64>, q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

#[tokio::test(flavor = "current_thread")]
async fn the_pages_follow_a_session_on_the_emulator_and_the_console_acts_on_it() {
    let dir = std::env::temp_dir().join(format!("mtpilco-console-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("run");
    // The fault: the encoder jumps by 30° for 0.1 s, 13.5 s after the device boots (after the
    // self-test and the MVC calibration, about the first trial's motion).
    let plan = dir.join("faults.toml");
    std::fs::write(&plan, "[[fault]]\nat = 13.5\nfor = 0.1\nfault = \"encoder-jump\"\nvalue = 0.52\n").unwrap();
    let emulator_log = dir.join("emulator.log");
    let mut emulator = Command::new(common::bin())
        .args(["exo", "emulate", "--link", "udp:127.0.0.1:0", "--seconds", "150", "--faults"])
        .arg(&plan)
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&emulator_log).unwrap())
        .spawn()
        .unwrap();
    let mut device = String::new();
    std::io::BufReader::new(emulator.stdout.take().unwrap()).read_line(&mut device).unwrap();
    let emulator = Killed(emulator);
    // The browsers start first: Chromium's start would otherwise share the two cores with
    // the session's self-test.
    let (wd, _driver) = webdriver();
    let subject = browser(&wd).await;
    let operator = browser(&wd).await;
    // The self-test's link check allows 50 ms (10 by default): its 200 pings share the machine
    // with two browsers, which is not what this test is about.
    let config = dir.join("driver.toml");
    std::fs::write(&config, "max_round_trip = 0.05\n").unwrap();
    let strategy = recorded().join("strategy.json");
    let mut run = Command::new(common::bin())
        .args(["exo", "run", "--device", device.trim(), "--device-config"])
        .arg(&config)
        .arg(&strategy)
        .args(["--eta", "1.2", "--load", "3.0", "--amplitude", "2.0", "--trials", "3", "--countdown", "1.5"])
        .arg("--out")
        .arg(&out)
        .arg("--display")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (log, subject_url, operator_url) = pages_of(&mut run);
    let mut run = Killed(run);

    // A browser that stops reading: the stream opened, nothing read, for the whole session.
    let addr = subject_url.trim_start_matches("http://").split('/').next().unwrap().to_string();
    let mut stalled = std::net::TcpStream::connect(&addr).unwrap();
    write!(stalled, "GET /events HTTP/1.1\r\nHost: {addr}\r\nAccept: text/event-stream\r\n\r\n").unwrap();
    let stalled_at = Instant::now();

    subject.goto(&subject_url).await.unwrap();
    operator.goto(&operator_url).await.unwrap();

    let until = Instant::now() + Duration::from_secs(140);
    let (mut cleared, mut stop_wall, mut shots) = (false, None::<f64>, [false, false]);
    let (mut paused, mut resumed) = (false, false);
    loop {
        assert!(Instant::now() < until, "the session did not end; it said:\n{}", log.lock().unwrap());
        if run.0.try_wait().unwrap().is_some() {
            break;
        }
        let v = eval(
            &operator,
            "const v = window.operatorView; return { phase: v.phase || null, faults: v.faults.length, \
             ends: v.ends.length };",
        )
        .await;
        let phase = v["phase"]["phase"].as_str().unwrap_or("");
        let trial = v["phase"]["trial"].as_u64().unwrap_or(0);
        if phase == "fault" && !cleared {
            // The operator checks the wearer, then clears: the self-test runs, then the arm.
            eval(&operator, "document.getElementById('clear').click(); return null;").await;
            cleared = true;
        }
        if phase == "go" && trial == 2 && !shots[0] {
            tokio::time::sleep(Duration::from_millis(900)).await;
            save_screenshot(&subject, "console-subject.png", &dir).await;
            save_screenshot(&operator, "console-operator.png", &dir).await;
            shots[0] = true;
            // The operator marks this trial disturbed and pauses before the next one.
            eval(&operator, "document.getElementById('disturbed').click(); return null;").await;
            eval(&operator, "document.getElementById('pause').click(); return null;").await;
            paused = true;
        }
        if phase == "paused" && paused && !resumed {
            tokio::time::sleep(Duration::from_millis(500)).await;
            eval(&operator, "document.getElementById('resume').click(); return null;").await;
            resumed = true;
        }
        if phase == "go" && trial == 3 && stop_wall.is_none() {
            tokio::time::sleep(Duration::from_millis(700)).await;
            let t = eval(&operator, "const t = nowMs(); document.getElementById('stop').click(); return t;").await;
            stop_wall = t.as_f64();
            shots[1] = true;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let held = stalled_at.elapsed();
    let status = run.0.wait().unwrap();
    let said = log.lock().unwrap().clone();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let shown: Vec<Value> = serde_json::from_value(eval(&subject, "return window.shown;").await).unwrap();
    let view = eval(&operator, "return window.operatorView;").await;
    drop(emulator);
    let _ = subject.close().await;
    let _ = operator.close().await;
    let mut sink = [0u8; 16];
    let _ = stalled.set_read_timeout(Some(Duration::from_millis(10)));
    let _ = stalled.read(&mut sink);

    assert!(cleared, "the session never waited for a clear; it said:\n{said}");
    let stop_wall = stop_wall.unwrap_or_else(|| panic!("trial 3 never began; the session said:\n{said}"));
    assert!(!status.success() && said.contains("stopped by the operator"), "{said}");
    let events = journal(&out);
    let ticks: Vec<&Value> = events.iter().filter(|e| e["type"] == "tick").collect();

    // The subject's target is the trial's reference at the device's time: the emulator logs
    // when each trial's mark came, and its user's reference starts a pre-roll later.
    let emulated = std::fs::read_to_string(&emulator_log).unwrap();
    let starts: Vec<(u64, f64)> = emulated
        .lines()
        .filter_map(|l| {
            let (t, rest) = l.strip_prefix("t=")?.split_once(' ')?;
            let n = rest.strip_prefix("mark trial-start ")?;
            Some((n.parse().ok()?, t.parse::<f64>().ok()? + mtpilco_exo_elbow::trial::PRE_ROLL))
        })
        .collect();
    assert!(starts.len() >= 3, "the emulator's marks: {emulated}");
    let reference = mtpilco_exo_elbow::ExoParams::preset("default").unwrap().reference.clone();
    let mut worst: f64 = 0.0;
    let mut moving = 0;
    for s in shown.iter().filter(|s| s["target_deg"].is_number()) {
        let trial = s["trial"].as_u64().unwrap();
        let d0 = starts.iter().find(|(n, _)| *n == trial).unwrap_or_else(|| panic!("no mark of trial {trial}")).1;
        let t = s["device_time_us"].as_f64().unwrap() * 1e-6 - d0;
        let target = s["target_deg"].as_f64().unwrap();
        // The nearest the reference comes to the target within 50 ms of that time.
        let off = (-50..=50)
            .map(|ms| {
                let r = mtpilco_exo_elbow::trial::reference::reference(&reference, 2.0, t + ms as f64 * 1e-3).0;
                (r.to_degrees() - target).abs()
            })
            .fold(f64::INFINITY, f64::min);
        worst = worst.max(off);
        moving += 1;
    }
    assert!(moving > 150, "{moving} moving targets shown");
    assert!(worst <= 2.0, "the target strayed {worst:.2}° from the device's reference (±50 ms)");
    let late: Vec<f64> =
        shown.iter().map(|s| s["drawn_wall_ms"].as_f64().unwrap() - s["tick_wall_ms"].as_f64().unwrap()).collect();
    let (p50, p95) = (percentile(late.clone(), 0.5), percentile(late.clone(), 0.95));
    eprintln!(
        "subject's view: {} ticks drawn, {p50:.1} ms (p50) / {p95:.1} ms (p95) after the host had them",
        late.len()
    );
    assert!(p95 <= 50.0, "the subject's view lags the session: p95 {p95:.1} ms");

    // The cursor is the device's measured angle at that device time.
    let logged = batches(&out);
    let mut compared = 0;
    for s in &shown {
        let at = s["device_time_us"].as_u64().unwrap();
        if let Some(b) = logged.iter().find(|b| b.1 == at) {
            let cursor = s["cursor_deg"].as_f64().unwrap();
            assert!((cursor - b.2).abs() < 0.006, "cursor {cursor}° where the device measured {}° at {at} µs", b.2);
            compared += 1;
        }
    }
    assert!(compared as f64 > 0.95 * shown.len() as f64, "{compared} of {} cursor samples found", shown.len());

    // The countdown precedes every trial (a trial the injected fault stopped in its pre-roll
    // never reached go, and is kept as incomplete).
    let mut went = 0;
    for trial in 1..=3u64 {
        let first_go = shown.iter().position(|s| s["trial"] == trial && s["phase"] == "go");
        let before = first_go.unwrap_or(shown.len());
        let ready = shown[..before].iter().filter(|s| s["trial"] == trial && s["phase"] == "get-ready").count();
        assert!(ready >= 50, "trial {trial}: {ready} ticks of get-ready before go (1.5 s + the pre-roll is 125)");
        match first_go {
            Some(_) => went += 1,
            None => assert!(out.join(format!("incomplete-run-{trial:03}.json")).exists(), "trial {trial} never went"),
        }
    }
    assert!(went >= 2, "{went} trials reached go");

    // The fault the plan injected, with its cause, on the operator's page within 200 ms.
    let latched = events.iter().find(|e| e["type"] == "fault").expect("a fault in the journal");
    let seen = &view["faults"][0];
    assert_eq!(seen["cause"], latched["cause"]);
    assert!(seen["cause"].as_str().unwrap().contains("encoder"), "{seen}");
    let delay = seen["seen_ms"].as_f64().unwrap() - seen["wall_ms"].as_f64().unwrap();
    eprintln!("fault {} shown {delay:.0} ms after it latched", seen["cause"]);
    assert!(delay <= 200.0, "the fault was shown {delay:.0} ms after it latched");

    // The stop vents the device within its watchdog time: from the click (wall clock, mapped
    // onto the host's through the tick at that moment) to the first batch that reports vented.
    let tick = ticks.iter().min_by(|a, b| {
        let d = |t: &Value| (t["wall_ms"].as_f64().unwrap() - stop_wall).abs();
        d(a).total_cmp(&d(b))
    });
    let tick = tick.unwrap();
    let click_host = tick["host_time"].as_f64().unwrap() + (stop_wall - tick["wall_ms"].as_f64().unwrap()) * 1e-3;
    let vented = mtpilco_exo_elbow::wire::protocol::status::VENTED;
    let armed = mtpilco_exo_elbow::wire::protocol::status::ARMED;
    let was_armed = logged.iter().rev().find(|b| b.0 <= click_host).expect("a batch before the click");
    assert!(was_armed.3 & armed != 0, "the device was not armed at the stop");
    let vent = logged.iter().find(|b| b.0 >= click_host && b.3 & vented != 0).expect("a vented batch after the stop");
    let took = vent.0 - click_host;
    eprintln!("stop: vented {:.0} ms after the click", took * 1e3);
    assert!(took <= 0.100, "vented {:.0} ms after the stop (watchdog 100 ms)", took * 1e3);

    // Every trial on disk, as the journal and the page saw it.
    for trial in 1..=3u32 {
        let file = ["trial", "incomplete"]
            .map(|k| out.join(format!("{k}-run-{trial:03}.json")))
            .into_iter()
            .find(|f| f.exists())
            .unwrap_or_else(|| panic!("trial {trial} is not on disk"));
        let record: Value = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
        let states = &record["trajectory"]["states"];
        let page = &view["trials"][format!("run#{trial}")]["states"];
        assert_eq!(page, states, "trial {trial}: the page's states against {}", file.display());
        assert_eq!(record["late_ticks"], 0, "trial {trial} had late ticks with a page that stopped reading");
    }
    assert!(resumed, "the session never held for the pause");
    let pauses: Vec<&Value> = events.iter().filter(|e| e["type"] == "phase" && e["phase"] == "paused").collect();
    assert_eq!(pauses.len(), 1, "one pause, before trial 3");
    assert_eq!(pauses[0]["trial"], 3);
    for trial in 1..=3u32 {
        let file = ["trial", "incomplete"]
            .map(|k| out.join(format!("{k}-run-{trial:03}.json")))
            .into_iter()
            .find(|f| f.exists());
        let record: Value = serde_json::from_str(&std::fs::read_to_string(file.unwrap()).unwrap()).unwrap();
        assert_eq!(record["disturbed"], trial == 2, "trial {trial}'s disturbed flag");
    }
    let last: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("incomplete-run-003.json")).unwrap()).unwrap();
    assert_eq!(last["fault"], "stopped by the operator");
    // Outside the trials (self-test, calibration, rest) the two cores are shared with two
    // browsers starting and drawing; what the stalled reader must not change is the trials'.
    let timing: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("device/timing.json")).unwrap()).unwrap();
    eprintln!("late ticks over the whole session: {}", timing["overruns"]);
    assert!(held >= Duration::from_secs(10), "the stalled reader was held {held:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `exo replay` of `session` at `speed`, serving 3 s after its end: the child, what it says,
/// and the operator's page.
fn replay_of(session: &Path, speed: &str) -> (Killed, Arc<Mutex<String>>, String) {
    let mut replay = Command::new(common::bin())
        .args(["exo", "replay"])
        .arg(session)
        .args(["--speed", speed, "--hold", "3"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (log, _, operator_url) = pages_of(&mut replay);
    (Killed(replay), log, operator_url)
}

#[tokio::test(flavor = "current_thread")]
async fn a_replay_of_the_bundled_session_shows_its_trial_files() {
    let session = recorded();
    let (replay, log, operator_url) = replay_of(&session, "4");
    let (wd, _driver) = webdriver();
    let page = browser(&wd).await;
    page.goto(&operator_url).await.unwrap();
    let until = Instant::now() + Duration::from_secs(60);
    while eval(&page, "return window.operatorView.ended || null;").await.is_null() {
        assert!(Instant::now() < until, "the replay did not end: {}", log.lock().unwrap());
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let view = eval(&page, "return window.operatorView;").await;
    assert_eq!(view["session"]["replay"], true);
    for trial in 1..=2 {
        let record: Value =
            serde_json::from_str(&std::fs::read_to_string(session.join(format!("trial-run-{trial:03}.json"))).unwrap())
                .unwrap();
        let shown = &view["trials"][format!("run#{trial}")];
        assert_eq!(shown["states"], record["trajectory"]["states"], "trial {trial}'s states");
        assert_eq!(shown["controls"], record["trajectory"]["controls"], "trial {trial}'s controls");
    }
    // The traces: every tick of the journal reached the page (a replay at 4× is 200 events a
    // second), the last one the journal's last.
    let ticks = journal(&session).into_iter().filter(|e| e["type"] == "tick").collect::<Vec<_>>();
    assert_eq!(view["ticks"].as_u64().unwrap() as usize, ticks.len());
    let last = ticks.last().unwrap().as_object().unwrap();
    for (k, v) in last {
        let shown = &view["last"][k];
        let same = match (v.as_f64(), shown.as_f64()) {
            (Some(a), Some(b)) => a == b,
            _ => v == shown,
        };
        assert!(same, "the last tick's {k}: {shown} shown, {v} recorded");
    }
    // A replay refuses actions.
    let answer = eval(
        &page,
        "return fetch('/action/stop', {method: 'POST', headers: {'x-console-token': TOKEN}}).then(r => r.status);",
    )
    .await;
    assert_eq!(answer, 409);
    drop(replay);
    let _ = page.close().await;
}

#[test]
fn actions_need_the_consoles_token() {
    let (_replay, _log, operator_url) = replay_of(&recorded(), "50");
    let addr = operator_url.trim_start_matches("http://").split('/').next().unwrap().to_string();
    let mut s = std::net::TcpStream::connect(&addr).unwrap();
    write!(s, "POST /action/stop HTTP/1.1\r\nHost: {addr}\r\nContent-Length: 0\r\nConnection: close\r\n\r\n").unwrap();
    let mut answer = String::new();
    s.read_to_string(&mut answer).unwrap();
    assert!(answer.starts_with("HTTP/1.1 403"), "{answer}");
}
