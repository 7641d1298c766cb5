//! Waiting for a child `estlab` with a deadline, for the tests about hangs
//! (`#[path]`-included by tests/cli.rs, tests/interrupt.rs and
//! tests/live_viewer.rs, so that no other test binary carries it unused).

use std::process::{Child, ExitStatus};
use std::time::{Duration, Instant};

/// Waits for `child` to exit. One still running after `limit` is killed and
/// the test fails, saying that `what` hangs.
pub fn wait_or_kill(child: &mut Child, limit: Duration, what: &str) -> ExitStatus {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("{what} did not end within {limit:?}: it hangs");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}
