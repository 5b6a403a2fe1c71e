//! The thin runtime: renders lit rain strokes over plate frames (issue 5).
