//! Figures (SVG, with PNG and PDF copies on request) and tables (Markdown, CSV) from the
//! result database.
//!
//! Every figure is drawn from the jobs it needs; one whose data is missing is skipped with a
//! line naming what is missing. A method has one colour and line style in every figure.
//! `index.html` ([`index`]) shows them all with captions, the tables and what was skipped.

pub mod compute;
pub mod curves;
pub mod export;
pub mod fonts;
pub mod formats;
pub mod index;
pub mod landscape;
mod render;
pub mod rliable;
pub mod stats;
pub mod style;
pub mod table;
pub mod ticks;
pub mod title;
pub mod verdicts;

pub use curves::Band;
pub use render::{Figures, ReportOptions, Roles, Shown, band_label, render};
