//! Progress on stderr: a bar per phase on a terminal, plain log lines otherwise.

use std::io::IsTerminal;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

use indicatif::{ProgressBar, ProgressStyle};

/// Reports phases and their progress.
pub struct Progress {
    bar: Option<Mutex<ProgressBar>>,
    done: AtomicU64,
    total: AtomicU64,
    name: Mutex<String>,
}

impl Progress {
    /// A bar on a terminal, log lines otherwise.
    pub fn new() -> Self {
        let bar = std::io::stderr().is_terminal().then(|| Mutex::new(ProgressBar::hidden()));
        Self { bar, done: AtomicU64::new(0), total: AtomicU64::new(0), name: Mutex::new(String::new()) }
    }

    /// Starts a phase of `total` units.
    pub fn phase(&self, name: &str, total: u64) {
        self.done.store(0, Ordering::SeqCst);
        self.total.store(total, Ordering::SeqCst);
        *self.name.lock().expect("progress lock") = name.to_string();
        match &self.bar {
            Some(bar) => {
                let mut bar = bar.lock().expect("progress lock");
                bar.finish_and_clear();
                let style = ProgressStyle::with_template("{msg:50} [{bar:30}] {pos}/{len} {elapsed_precise}")
                    .expect("a valid template")
                    .progress_chars("=> ");
                *bar = ProgressBar::new(total).with_style(style).with_message(name.to_string());
            }
            None => eprintln!("[reproduce] {name} ({total} units)"),
        }
    }

    /// Marks `units` more units done.
    pub fn advance(&self, units: u64) {
        if units == 0 {
            return;
        }
        let done = self.done.fetch_add(units, Ordering::SeqCst) + units;
        let total = self.total.load(Ordering::SeqCst).max(1);
        match &self.bar {
            Some(bar) => bar.lock().expect("progress lock").set_position(done),
            None => {
                // A line at every quarter.
                let before = (done - units) * 4 / total;
                if done * 4 / total > before {
                    let name = self.name.lock().expect("progress lock").clone();
                    eprintln!("[reproduce]   {name}: {done}/{total}");
                }
            }
        }
    }

    /// Prints a line without breaking the bar.
    pub fn log(&self, line: &str) {
        match &self.bar {
            Some(bar) => bar.lock().expect("progress lock").println(line),
            None => eprintln!("[reproduce] {line}"),
        }
    }

    /// Ends the last phase.
    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.lock().expect("progress lock").finish_and_clear();
        }
    }
}
