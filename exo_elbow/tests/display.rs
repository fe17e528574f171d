//! The console's server without a browser: a page that stops reading never holds the session
//! up, and once it reads again it is sent the session's state before the stream goes on; the
//! journal keeps every event whatever the pages do.

use mtpilco_exo_elbow::display::Display;
use mtpilco_exo_elbow::host::console::Console;
use mtpilco_exo_elbow::host::telemetry::{Event, FaultEvent, Progress, Telemetry, read_journal};
use std::io::{Read, Write};
use std::time::Duration;

fn tick(k: usize) -> Event {
    serde_json::from_value(serde_json::json!({
        "type": "tick", "host_time": k as f64 * 0.02, "wall_ms": 0.0, "device_time_us": k as u64 * 20_000,
        "angle_deg": 5.0, "velocity_deg_s": 0.0, "trial_time": null, "reference_deg": null,
        "p_commanded": null, "p_clamped": 0.0, "p_applied": 0.0, "p_measured": 0.0, "emg_pct": null,
        "emg_quality": [null, "flat-line"], "supervisor": "inactive", "device_status": 4,
        "device_faults": "", "late": false, "late_ticks": 0, "round_trip_ms": null, "lost_last_second": 0
    }))
    .unwrap()
}

#[test]
fn a_stalled_page_never_holds_the_session_and_is_sent_the_state_when_it_reads_again() {
    let dir = std::env::temp_dir().join(format!("mtpilco-display-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let telemetry = Telemetry::new();
    telemetry.journal_to(&dir.join("journal.jsonl")).unwrap();
    let console = Console::new(telemetry.clone());
    let display = Display::serve("127.0.0.1:0", &telemetry, console).unwrap();
    let mut page = std::net::TcpStream::connect(display.addr).unwrap();
    write!(page, "GET /events HTTP/1.1\r\nHost: x\r\nAccept: text/event-stream\r\n\r\n").unwrap();
    while display.watchers() == 0 {
        std::thread::sleep(Duration::from_millis(10));
    }
    // 20 000 ticks (400 s of a session) with the page reading nothing: publishing returns,
    // whatever the socket's buffers hold.
    let (done_tx, done_rx) = std::sync::mpsc::channel();
    let t = telemetry.clone();
    std::thread::spawn(move || {
        t.publish(Event::Progress(Progress { task: "2.5 kg".into(), trial: 3, trials: 10, ..Progress::default() }));
        for k in 0..20_000 {
            t.publish(tick(k));
            if k == 10_000 {
                t.publish(Event::Fault(FaultEvent {
                    cause: "EMG channel 1: flat line for 0.5 s".into(),
                    hard: false,
                    host_time: 200.0,
                    wall_ms: 0.0,
                }));
            }
        }
        done_tx.send(()).unwrap();
    });
    done_rx.recv_timeout(Duration::from_secs(30)).expect("publishing waited on a page that reads nothing");
    // The page reads again: it fell behind, so it is told to resync and sent the state, the
    // fault among it, then the stream goes on.
    page.set_read_timeout(Some(Duration::from_millis(500))).unwrap();
    let mut got = Vec::new();
    let mut buf = [0u8; 65536];
    while let Ok(n) = page.read(&mut buf) {
        if n == 0 {
            break;
        }
        got.extend_from_slice(&buf[..n]);
    }
    let text = String::from_utf8_lossy(&got);
    let data: Vec<&str> = text.lines().filter_map(|l| l.strip_prefix("data: ")).collect();
    let ticks = data.iter().filter(|d| d.contains(r#""type":"tick""#)).count();
    assert!(ticks < 20_000, "the page was sent every tick ({ticks}): nothing was lossy");
    let resync = data.iter().rposition(|d| d.contains(r#""type":"resync""#)).expect("no resync after the lag");
    let after: Vec<&&str> = data[resync..].iter().collect();
    assert!(after.iter().any(|d| d.contains("flat line")), "the fault is not in the state sent again");
    assert!(after.iter().any(|d| d.contains(r#""type":"progress""#)), "the progress is not in the state sent again");
    // The journal has every event.
    telemetry.finish();
    let journal = read_journal(&dir.join("journal.jsonl")).unwrap();
    assert_eq!(journal.len(), 20_002);
    assert_eq!(journal.iter().filter(|(e, _)| matches!(e, Event::Tick(_))).count(), 20_000);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_journal_cut_short_reads_to_its_last_whole_line_and_a_bad_line_is_named() {
    let dir = std::env::temp_dir().join(format!("mtpilco-journal-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let whole = serde_json::to_string(&tick(1)).unwrap();
    let path = dir.join("cut.jsonl");
    std::fs::write(&path, format!("{whole}\n{}", &whole[..40])).unwrap();
    assert_eq!(read_journal(&path).unwrap().len(), 1);
    std::fs::write(&path, format!("{whole}\nnot json\n{whole}\n")).unwrap();
    let e = read_journal(&path).unwrap_err().to_string();
    assert!(e.contains("line 2"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
