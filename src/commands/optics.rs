//! `rainbake optics`: the raindrop's light transfer for one index of refraction (power per
//! scattering order, caustics, zonal SH coefficients; docs/math.md §3, §4), and on request
//! the plot of its outgoing distribution.
//!
//! ```
//! use rainbake::commands::optics::{run, OpticsJob};
//!
//! let report = run(&OpticsJob::default()).unwrap();
//! assert!(report.power_total > 0.99);
//! ```

use super::{Failure, check_extension};
use crate::files::{OutputKind, check_output};
use crate::light::optics::OpticsReport;
use crate::light::{OpticsSettings, ZonalWindow};
use std::path::PathBuf;

#[derive(Clone, Debug)]
pub struct OpticsJob {
    /// Relative refractive index (water in air: 1.333).
    pub ior: f64,
    /// Scattering orders kept.
    pub orders: u32,
    /// SH bands of the zonal coefficients.
    pub bands: u32,
    pub window: ZonalWindow,
    /// Draw D(θ) on a log scale into this PNG.
    pub plot: Option<PathBuf>,
}

impl Default for OpticsJob {
    fn default() -> Self {
        let o = OpticsSettings::default();
        OpticsJob {
            ior: o.ior[1],
            orders: o.orders,
            bands: o.bands,
            window: o.window,
            plot: None,
        }
    }
}

/// Checks the values (the bounds of [`OpticsSettings::check`]) and the plot's path and
/// cost before any work, then computes the report and draws the plot.
pub fn run(job: &OpticsJob) -> Result<OpticsReport, Failure> {
    OpticsSettings {
        ior: [job.ior; 3],
        orders: job.orders,
        bands: job.bands,
        window: job.window,
        ..OpticsSettings::default()
    }
    .check()
    .map_err(Failure::Input)?;
    if let Some(path) = &job.plot {
        check_extension(path, &["png"], "--plot")?;
        check_output(path, OutputKind::File, false)?;
        crate::light::optics::check_plot_cost(job.ior, job.orders).map_err(Failure::Input)?;
    }
    let report = crate::light::optics::report(job.ior, job.orders, job.bands, job.window);
    if let Some(path) = &job.plot {
        crate::light::optics::plot_distribution(path, job.ior, job.orders)
            .map_err(|e| Failure::Other(crate::files::strip_path(path, &e.to_string())))?;
    }
    Ok(report)
}
