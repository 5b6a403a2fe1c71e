//! What every table of the scene file shares: the validation error, what a table may know
//! of the rest of the scene, and the [`Table`] trait each `[effects.X]` table implements
//! (in its pass's folder, `passes/X/table.rs`, or for wind in the simulation), so the
//! scene validates and resolves the effects it lists without knowing what they do.

use std::path::PathBuf;

/// A value outside its range: the dotted key (`rain.count`) and the message.
pub(crate) type Invalid = (String, String);

/// `Err((key, message))`.
pub(crate) fn bad<T>(key: &str, message: impl Into<String>) -> Result<T, Invalid> {
    Err((key.to_string(), message.into()))
}

/// What a table's validation may know of the rest of the scene.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Context {
    /// The scene has a `[depth]`.
    pub has_depth: bool,
}

/// One `[effects.X]` table.
pub(crate) trait Table {
    /// Keys of this table holding fixed-length arrays, with their length (relative to the
    /// table: `("color", 3)`). serde reads the first N elements of a longer array and
    /// ignores the rest, so the scene checks these lengths on the document.
    const FIXED_ARRAYS: &'static [(&'static str, usize)] = &[];

    /// Checks the values against their ranges, naming the key of the first that is not.
    fn validate(&self, _: &Context) -> Result<(), Invalid> {
        Ok(())
    }

    /// The file paths the table names, to be taken relative to the scene's folder.
    fn paths_mut(&mut self) -> Vec<&mut PathBuf> {
        Vec::new()
    }
}

/// serde's default of 1.0.
pub(crate) fn one() -> f64 {
    1.0
}

/// serde's default seed.
pub(crate) fn default_seed() -> u64 {
    1
}
