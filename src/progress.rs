//! Progress reporting for long work. Library code takes a `&dyn Progress` and never knows
//! who listens (a terminal bar in the CLI, nothing in tests).

/// Receives progress from long-running library calls. Implementations must be cheap: the
/// library calls `advance` from inner loops (at most a few thousand times per stage).
pub trait Progress: Sync {
    /// A new stage begins, with `total` units of work (0 when unknown).
    fn stage(&self, name: &str, total: u64);
    /// `n` more units of the current stage are done.
    fn advance(&self, n: u64);
    /// A note for the user (skipped files, fallbacks taken). Shown even when quiet is off.
    fn note(&self, message: &str);
}

/// Reports nothing; notes are dropped too.
pub struct NoProgress;

impl Progress for NoProgress {
    fn stage(&self, _name: &str, _total: u64) {}
    fn advance(&self, _n: u64) {}
    fn note(&self, _message: &str) {}
}

/// Collects notes in memory; useful in tests that check what the user would be told.
#[derive(Default)]
pub struct CollectNotes {
    pub notes: std::sync::Mutex<Vec<String>>,
}

impl Progress for CollectNotes {
    fn stage(&self, _name: &str, _total: u64) {}
    fn advance(&self, _n: u64) {}
    fn note(&self, message: &str) {
        self.notes.lock().unwrap().push(message.to_string());
    }
}
