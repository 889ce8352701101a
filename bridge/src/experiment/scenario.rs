//! What the two demo scenarios share: the outcome rows of their tables and the hook that draws
//! a capture's figures.

use std::path::{Path, PathBuf};

use anyhow::Result;
use serde::Serialize;

/// Draws the figures of a capture into a directory and returns the files written: the one
/// place `bridge demo` hands its capture to the plotter (`bridge plot`), when one is given.
pub type PlotHook = fn(capture: &Path, out_dir: &Path) -> Result<Vec<PathBuf>>;

/// One outcome of a demo scenario, next to what the paper reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Outcome {
    /// What is checked.
    pub name: String,
    /// The bound it is checked against.
    pub bound: String,
    /// What the paper reports.
    pub paper: String,
    /// What this run measured.
    pub measured: String,
    /// Met or not.
    pub pass: bool,
}

/// The outcome rows of a demo's summary table (header first); `widths` are those of the
/// measured, bound and paper columns.
pub(crate) fn outcome_rows(outcomes: &[Outcome], widths: [usize; 3]) -> String {
    let w = outcomes
        .iter()
        .map(|o| o.name.chars().count())
        .max()
        .unwrap_or(0);
    let [m, b, p] = widths;
    let mut s = format!(
        "  {:<w$}  {:<m$}  {:<b$}  {:<p$}  result\n",
        "outcome", "measured", "bound", "paper"
    );
    for o in outcomes {
        s.push_str(&format!(
            "  {:<w$}  {:<m$}  {:<b$}  {:<p$}  {}\n",
            o.name,
            o.measured,
            o.bound,
            o.paper,
            if o.pass { "ok" } else { "FAILED" }
        ));
    }
    s
}
