//! `report`: every figure and table of a database, and what each shows.

use super::curves::{self, Band};
use super::{compute, formats, index, landscape, rliable, table, verdicts};

use crate::catalog::Catalog;
use crate::metrics;
use crate::store::Store;
use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// How `report` draws and computes.
#[derive(Debug, Clone, Default)]
pub struct ReportOptions {
    /// The band around mean curves.
    pub band: Band,
    /// Bootstrap the aggregate statistics with rliable's own index stream (NumPy's legacy
    /// MT19937 `RandomState`), giving its confidence intervals to the last digit.
    pub rliable_exact: bool,
    /// PNG and PDF copies of the SVG figures.
    pub copies: formats::Copies,
    pub roles: Roles,
}

/// The methods a report measures the others by, named as the database stores them.
#[derive(Debug, Clone)]
pub struct Roles {
    /// Whose lead over each other method is tested: `verdicts.md`'s method and Q-improvement
    /// comparisons, and `aggregates.md`'s P(claimant > method). SAVO in the paper.
    pub claimant: String,
    /// The baseline of `final_returns.md`'s `vs` column. TD3 in the paper.
    pub reference: String,
}

impl Default for Roles {
    fn default() -> Self {
        Self {
            claimant: crate::agent::PAPER_CLAIMANT.to_string(),
            reference: crate::agent::PAPER_REFERENCE.to_string(),
        }
    }
}

/// What a report wrote and what it skipped (with why).
#[derive(Debug, Default)]
pub struct Figures {
    pub written: Vec<PathBuf>,
    pub skipped: Vec<String>,
    /// What each figure shows, by file name: the index's alt text, caption and layout.
    pub shows: std::collections::BTreeMap<String, Shown>,
}

/// What one figure shows.
#[derive(Debug, Clone, PartialEq)]
pub struct Shown {
    /// Its panels, tasks and lines, in a sentence or two.
    pub what: String,
    pub panels: usize,
}

impl Figures {
    pub fn written(&mut self, path: PathBuf) {
        self.written.push(path);
    }

    /// Records a figure of `panels` panels written to `path` and `what` it shows.
    pub fn drawn(&mut self, path: PathBuf, panels: usize, what: String) {
        if let Some(name) = path.file_name() {
            let name = name.to_string_lossy().into_owned();
            self.shows.insert(name, Shown { what, panels });
        }
        self.written(path);
    }

    pub fn skipped(&mut self, name: &str, missing: &str) {
        self.skipped.push(format!("{name}: {missing}"));
    }

    /// File names of what was written, in order.
    pub fn names(&self) -> Vec<String> {
        self.written
            .iter()
            .filter_map(|p| p.file_name())
            .map(|n| n.to_string_lossy().into_owned())
            .collect()
    }
}

/// How a band is named on an axis.
pub fn band_label(band: Band) -> &'static str {
    match band {
        Band::Ci => "mean, 95% bootstrap CI over seeds",
        Band::Se => "mean ± standard error over seeds",
        Band::Std => "mean ± std over seeds",
    }
}

/// Renders every figure and table for `sweep` (or all jobs) from the database at `db`.
pub fn render(
    catalog: &Arc<Catalog>,
    db: &Path,
    sweep: Option<&str>,
    out: &Path,
    options: &ReportOptions,
) -> Result<Figures> {
    if !db.exists() {
        bail!(
            "no database at {}: run a sweep first (savo-sweep run SPEC)",
            db.display()
        );
    }
    let store = Store::open(db, catalog)?;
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
    let finals = store.final_metrics(sweep)?;
    let diagnostics = verdicts::Diagnostics {
        actor0: store.metric_curves(sweep, &metrics::RETURN_VARIANT.named("actor0"))?,
        q_improvement: store.metric_curves(sweep, metrics::Q_IMPROVEMENT.name)?,
        q_a0: store.metric_curves(sweep, metrics::Q_A0.name)?,
    };
    let mut figures = Figures::default();
    curves::render(catalog, &points, options.band, out, &mut figures)?;
    curves::render_diagnostics(
        catalog,
        &points,
        &diagnostics.q_improvement,
        &diagnostics.actor0,
        options.band,
        out,
        &mut figures,
    )?;
    landscape::render(catalog, &store.probes(sweep)?, out, &mut figures)?;
    compute::render(catalog, &points, &finals, out, &mut figures)?;
    let roles = &options.roles;
    rliable::render(
        catalog,
        &points,
        options.rliable_exact,
        &roles.claimant,
        out,
        &mut figures,
    )?;
    formats::write_copies(&mut figures, options.copies)?;
    for path in table::render(catalog, &points, &finals, &roles.reference, out)?
        .into_iter()
        .chain(verdicts::render(
            catalog,
            &points,
            &diagnostics,
            &roles.claimant,
            out,
        )?)
    {
        figures.written(path);
    }
    let origin = index::Origin {
        db,
        sweep,
        commits: store.commits(sweep)?,
    };
    let page = index::write(out, &figures, &origin)?;
    figures.written(page);
    Ok(figures)
}
