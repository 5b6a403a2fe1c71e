//! The binary's own modules: the grammar ([`args`]), standard output ([`output`]) and the
//! terminal's progress bars ([`progress`]). Everything a command does is in the library
//! (`rainbake::commands`).

pub mod args;
pub mod output;
pub mod progress;
