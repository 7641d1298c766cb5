//! `--live` with a viewer that leaves or freezes mid-run: the experiment must
//! end, with every file written as without `--live`. The viewer is a stand-in
//! on the viewer's port (`rerun::DEFAULT_SERVER_PORT`, 9876) that takes the
//! first stream's opening bytes and then either goes away, socket and port
//! both, as a viewer closed by its user does, or holds the connection and
//! reads no more. Its own test binary, so that no other test sees the
//! stand-in on that port (tests/cli.rs expects none there).

#[path = "common/child.rs"]
mod child;
use child::wait_or_kill;
use std::fs;
use std::io::Read;
use std::net::{SocketAddr, TcpListener};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

const PORT: u16 = 9876;

const SMALL: &str = r#"
description: Three runs of the kick, recorded, for the live-viewer test.
runs: 3
seed: 90
duration_s: 3.0
estimators: [ekf-analytic, ukf, naive-diff]
scenarios:
  - name: kick
    events:
      - kick: { t: 1.5, delta_omega: 2.2 }
"#;

fn scratch(how: Viewer) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("estlab-live-{how:?}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir
}

/// What the stand-in viewer does once a stream has started.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Viewer {
    /// Closes the connection and the port: the user closed the viewer.
    Leaves,
    /// Keeps the connection open and reads no more: a viewer that froze.
    Freezes,
}

/// Accepts connections until one sends data (the SDK's probes connect and
/// close at once; its gRPC sink opens with the HTTP/2 preface), reads what
/// arrives in the next moment, then leaves or freezes (`how`). Reports how
/// many bytes the stream delivered, and a frozen viewer holds its connection
/// until `release` says the run is over.
fn stand_in(
    how: Viewer,
    listener: TcpListener,
    left: mpsc::Sender<usize>,
    release: mpsc::Receiver<()>,
) {
    listener.set_nonblocking(true).unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    while Instant::now() < deadline {
        let Ok((mut conn, _)) = listener.accept() else {
            std::thread::sleep(Duration::from_millis(5));
            continue;
        };
        conn.set_nonblocking(false).unwrap();
        conn.set_read_timeout(Some(Duration::from_millis(300)))
            .unwrap();
        let mut got = 0usize;
        let mut buf = [0u8; 4096];
        while let Ok(n) = conn.read(&mut buf) {
            if n == 0 {
                break;
            }
            got += n;
        }
        if got > 0 {
            let _ = left.send(got);
            if how == Viewer::Freezes {
                let _ = release.recv_timeout(Duration::from_secs(180));
            }
            drop(conn);
            drop(listener);
            return;
        }
    }
    let _ = left.send(0);
}

fn estlab_experiment(file: &Path, out: &Path, live: bool, path_env: &Path) -> std::process::Child {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_estlab"));
    cmd.args(["experiment", file.to_str().unwrap()])
        .args(["--out", out.to_str().unwrap(), "--quiet", "--record", "all"])
        // No `rerun` to start: the stand-in is the only viewer.
        .env("PATH", path_env)
        .stderr(Stdio::piped());
    if live {
        cmd.arg("--live");
    }
    cmd.spawn().unwrap()
}

/// Waits for the child (still running after `limit`, it fails the test) and
/// returns its stderr, once it has succeeded.
fn wait(mut child: std::process::Child, limit: Duration, what: &str) -> String {
    let status = wait_or_kill(&mut child, limit, what);
    let mut stderr = String::new();
    child
        .stderr
        .as_mut()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    assert!(status.success(), "{what} failed: {stderr}");
    stderr
}

/// The two stand-ins share the viewer's port: one at a time.
static PORT_HELD: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[test]
fn live_with_a_viewer_that_leaves_mid_run_ends_and_writes_every_file() {
    live_run_ends(Viewer::Leaves);
}

#[test]
fn live_with_a_viewer_that_freezes_mid_run_ends_and_writes_every_file() {
    live_run_ends(Viewer::Freezes);
}

fn live_run_ends(how: Viewer) {
    let _port = PORT_HELD.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch(how);
    let file = dir.join("live-leaves.yaml");
    fs::write(&file, SMALL).unwrap();
    let empty = dir.join("empty-path");
    fs::create_dir_all(&empty).unwrap();
    let (plain, live) = (dir.join("plain"), dir.join("live"));
    wait(
        estlab_experiment(&file, &plain, false, &empty),
        Duration::from_secs(120),
        "the run without --live",
    );

    let listener =
        TcpListener::bind(SocketAddr::from(([127, 0, 0, 1], PORT))).unwrap_or_else(|e| {
            panic!(
                "port {PORT} is taken ({e}): a Rerun viewer is running; close it to run this test"
            )
        });
    let (tx, rx) = mpsc::channel();
    let (release, held) = mpsc::channel();
    let viewer = std::thread::spawn(move || stand_in(how, listener, tx, held));
    let stderr = wait(
        estlab_experiment(&file, &live, true, &empty),
        Duration::from_secs(120),
        &format!("estlab --live with a viewer that {how:?}"),
    );
    let _ = release.send(());
    viewer.join().unwrap();
    let delivered = rx.recv().unwrap();
    assert!(
        delivered > 0,
        "the live run never streamed to the viewer, so its leaving was not tested: {stderr}"
    );
    assert!(
        stderr.contains("streaming to the Rerun viewer"),
        "the run did not find the viewer: {stderr}"
    );
    // A frozen viewer is named once, with where its recording is; the run
    // streams nothing more. One that left ends its stream at once.
    let notices = stderr.matches("did not take").count();
    match how {
        Viewer::Freezes => {
            assert_eq!(notices, 1, "{stderr}");
            assert!(
                stderr.contains("live recording live-leaves-kick-seed0090: the Rerun viewer"),
                "the notice names the first run's recording: {stderr}"
            );
        }
        Viewer::Leaves => assert_eq!(notices, 0, "{stderr}"),
    }

    // Everything a run without --live writes, the same.
    for f in [
        "data/live-leaves/runs.parquet",
        "data/live-leaves/metrics.parquet",
        "reports/live-leaves/summary.md",
        "reports/live-leaves/summary.csv",
    ] {
        assert_eq!(
            fs::read(plain.join(f)).unwrap(),
            fs::read(live.join(f)).unwrap(),
            "{f} differs with --live"
        );
    }
    let names = |d: &Path| -> Vec<(String, bool)> {
        let mut v: Vec<(String, bool)> = fs::read_dir(d.join("reports/live-leaves/recordings"))
            .unwrap()
            .map(|e| {
                let e = e.unwrap();
                let len = e.metadata().unwrap().len();
                (e.file_name().to_string_lossy().into_owned(), len > 0)
            })
            .collect();
        v.sort();
        v
    };
    assert_eq!(names(&plain), names(&live));
    assert_eq!(names(&live).len(), 3);
    assert!(live.join("reports/live-leaves/summary.rrd").is_file());
    let _ = fs::remove_dir_all(&dir);
}
