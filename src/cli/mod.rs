//! The binary's own modules: the grammar ([`args`]), standard output ([`output`]), the
//! terminal's progress bars ([`progress`]) and what a signal does ([`interrupt`]).
//! Everything a command does is in the library (`rainbake::commands`).

pub mod args;
pub mod interrupt;
pub mod output;
pub mod progress;
