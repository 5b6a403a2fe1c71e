//! `rainbake inspect`: what a pack holds, and on request a contact sheet of its strokes.
//!
//! ```no_run
//! use rainbake::commands::inspect::{run, InspectJob};
//!
//! let job = InspectJob { pack: "rain.rainpack".into(), contact_sheet: None };
//! let summary = run(&job).expect("inspect");
//! println!("{summary}");
//! ```

use super::{Failure, check_extension, write_output};
use crate::files::{OutputKind, check_output, check_overlap};
use crate::pack::Pack;
use crate::pack::inspect::Summary;
use std::path::PathBuf;

/// Which pack, and where to draw its strokes.
#[derive(Clone, Debug)]
pub struct InspectJob {
    pub pack: PathBuf,
    /// A PNG of every stroke enlarged in a labelled grid.
    pub contact_sheet: Option<PathBuf>,
}

/// Enlargement and columns of the contact sheet.
const SHEET_ZOOM: u32 = 4;
const SHEET_COLUMNS: u32 = 16;

/// Loads (and so fully checks) the pack, writes the contact sheet if asked, and returns
/// the summary (`Display` for people, `Serialize` for pipelines).
pub fn run(job: &InspectJob) -> Result<Summary, Failure> {
    let pack = Pack::load(&job.pack)?;
    if let Some(path) = &job.contact_sheet {
        // A stream (`/dev/stdout` into a pipe, a FIFO) has no extension to check and gets
        // PNG bytes; a link (`/dev/stdout` into `> sheet.png`) is checked by what it names.
        if !crate::files::is_stream(path) {
            let named = crate::files::resolve_links(path).unwrap_or_else(|_| path.clone());
            check_extension(&named, &["png"], "--contact-sheet")?;
        }
        check_output(path, OutputKind::Bytes, false)?;
        check_overlap(&[("contact sheet", path)], &[("pack", &job.pack)])?;
    }
    let summary = crate::pack::inspect::summary(&pack);
    if let Some(path) = &job.contact_sheet {
        let img = crate::pack::contact::contact_sheet(&pack, SHEET_ZOOM, SHEET_COLUMNS)
            .map_err(|e| Failure::Input(format!("{}: {e}", job.pack.display())))?;
        let mut bytes = Vec::new();
        img.write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .map_err(Failure::other)?;
        write_output(path, &bytes)?;
    }
    Ok(summary)
}
