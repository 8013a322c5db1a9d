//! Figures (SVG) and tables (Markdown, CSV) from the result database.

pub mod curves;
pub mod stats;
pub mod table;

use crate::store::Store;
use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};

/// Renders every figure for `sweep` (or all jobs) from the database at `db` into `out`.
pub fn render(db: &Path, sweep: Option<&str>, out: &Path) -> Result<Vec<PathBuf>> {
    if !db.exists() {
        bail!(
            "no database at {}: run a sweep first (savo-sweep run SPEC)",
            db.display()
        );
    }
    let store = Store::open(db)?;
    let points = store.curves(sweep)?;
    if points.is_empty() {
        bail!(
            "no finished jobs{} in {}: nothing to plot",
            sweep
                .map(|s| format!(" of sweep `{s}`"))
                .unwrap_or_default(),
            db.display()
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut written = curves::render(&points, out)?;
    written.extend(curves::render_diagnostics(
        &points,
        &store.metric_curves(sweep, "q_improvement")?,
        &store.metric_curves(sweep, "return_actor0")?,
        out,
    )?);
    written.extend(table::render(&points, &store.final_metrics(sweep)?, out)?);
    Ok(written)
}
