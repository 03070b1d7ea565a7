//! Progress output for offline designs that take longer than a second.

use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use dsmpc::controller::ControllerKind;

/// How long a design runs before the spinner appears.
const SHOW_AFTER: Duration = Duration::from_secs(1);

/// A spinner on stderr naming the designs still running, shown only once the designs have
/// taken [`SHOW_AFTER`] (short designs print nothing), and only on a terminal.
pub struct DesignProgress {
    bar: ProgressBar,
    pending: Arc<Mutex<Vec<ControllerKind>>>,
    finished: Arc<AtomicBool>,
}

impl DesignProgress {
    /// Starts watching the designs of `kinds` (hidden when `quiet` or stderr is no terminal).
    pub fn start(kinds: &[ControllerKind], quiet: bool) -> Self {
        let bar = ProgressBar::hidden();
        let pending = Arc::new(Mutex::new(kinds.to_vec()));
        let finished = Arc::new(AtomicBool::new(false));
        if !quiet && std::io::stderr().is_terminal() {
            let (bar, pending, finished) = (bar.clone(), pending.clone(), finished.clone());
            std::thread::spawn(move || {
                std::thread::sleep(SHOW_AFTER);
                if finished.load(Ordering::SeqCst) {
                    return;
                }
                bar.set_style(
                    ProgressStyle::with_template("{spinner} designing {msg} ({elapsed})")
                        .unwrap_or_else(|_| ProgressStyle::default_spinner()),
                );
                bar.set_message(names(&pending));
                bar.set_draw_target(ProgressDrawTarget::stderr());
                bar.enable_steady_tick(Duration::from_millis(120));
            });
        }
        Self {
            bar,
            pending,
            finished,
        }
    }

    /// Records that the design of `kind` finished after `seconds`; the spinner goes away
    /// with the last one.
    pub fn done(&self, kind: ControllerKind, seconds: f64) {
        let mut p = self.pending.lock().unwrap_or_else(|e| e.into_inner());
        p.retain(|k| *k != kind);
        let rest = p.iter().map(|k| k.name()).collect::<Vec<_>>().join(", ");
        let last = p.is_empty();
        drop(p);
        if seconds >= SHOW_AFTER.as_secs_f64() {
            self.bar
                .println(format!("designed {} in {seconds:.1} s", kind.name()));
        }
        if last {
            self.finish();
        } else {
            self.bar.set_message(rest);
        }
    }

    /// Removes the spinner (also when a design failed).
    pub fn finish(&self) {
        self.finished.store(true, Ordering::SeqCst);
        self.bar.finish_and_clear();
    }
}

fn names(p: &Mutex<Vec<ControllerKind>>) -> String {
    p.lock()
        .unwrap_or_else(|e| e.into_inner())
        .iter()
        .map(|k| k.name())
        .collect::<Vec<_>>()
        .join(", ")
}
