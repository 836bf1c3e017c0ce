//! Printing metric summaries for people (Markdown, percent) and programs (JSON, CSV), and
//! the number formats the tables share.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use r2r::metrics::{summary_columns, EpisodeMetrics, Metric, Summary, Unit, METRICS};

use crate::markdown::Table;

/// The output format of a metrics summary.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// One JSON object with the keys of the official evaluation (fractions and metres).
    Json,
    /// A Markdown table in percent, as papers report it.
    Md,
}

/// A fraction as a percentage with one decimal (`0.4463` → `44.6`).
pub fn pct(fraction: f64) -> String {
    format!("{:.1}", 100.0 * fraction)
}

/// A percentage with one decimal, or `—` where there is none.
pub fn pct_or_dash(percent: Option<f64>) -> String {
    percent.map_or("—".to_string(), |x| format!("{x:.1}"))
}

/// A metric's value as its tables show it: metres with two decimals, rates in percent.
pub fn metric_cell(metric: &Metric, value: f64) -> String {
    match metric.unit {
        Unit::Metres => format!("{value:.2}"),
        Unit::Fraction => pct(value),
    }
}

/// A summary as one Markdown table row (`label` first): the metrics of the summary table
/// (`r2r::metrics::summary_columns`), rates in percent.
pub fn summary_table(label: &str, s: &Summary) -> Table {
    let columns = summary_columns();
    let mut header = vec!["Run".to_string(), "Episodes".to_string()];
    header.extend(columns.iter().map(|m| m.header()));
    let mut t = Table::labelled(&header);
    let mut row = vec![label.to_string(), s.episodes.to_string()];
    row.extend(columns.iter().map(|m| metric_cell(m, s[m])));
    t.row(&row);
    t
}

/// Prints a summary in `format` with `label` naming the row.
pub fn print_summary(label: &str, s: &Summary, format: Format) -> Result<()> {
    match format {
        Format::Json => println!("{}", serde_json::to_string(s)?),
        Format::Md => print!("{}", summary_table(label, s)),
    }
    Ok(())
}

/// Writes the per-episode CSV: `instr_id`, then every metric's key (`r2r::metrics::METRICS`:
/// `nav_error,oracle_error,success,oracle_success,spl,length,ndtw,sdtw,cls`).
pub fn write_per_episode<'a>(
    path: &Path,
    rows: impl IntoIterator<Item = (String, &'a EpisodeMetrics)>,
) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header = vec!["instr_id"];
    header.extend(METRICS.iter().map(|m| m.key));
    w.write_record(&header)?;
    for (id, m) in rows {
        let mut rec = vec![id];
        rec.extend(m.values().iter().map(|v| v.to_string()));
        w.write_record(&rec)?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    write_file(path, &bytes)
}

/// Writes `bytes` to `path`, creating its folder.
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    create_parent(path)?;
    r2r::fs::write_atomic(path, bytes).with_context(|| format!("cannot write {}", path.display()))
}

/// Writes `value` as pretty JSON and a final newline to `path`, creating its folder.
pub fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<()> {
    write_file(
        path,
        (serde_json::to_string_pretty(value)? + "\n").as_bytes(),
    )
}

/// Whether two paths name one place, however each is spelled (`results`, `./results/`,
/// `$PWD/results`, `../work/results`, a link to it), whether or not it exists yet.
pub fn same_place(a: &Path, b: &Path) -> bool {
    resolved(a) == resolved(b)
}

/// `p` made absolute through its longest existing ancestor (links resolved there), with
/// the components that do not exist yet after it.
fn resolved(p: &Path) -> PathBuf {
    let abs = std::env::current_dir().map_or_else(|_| p.to_path_buf(), |cwd| cwd.join(p));
    let mut missing = Vec::new();
    let mut at = abs.as_path();
    loop {
        if let Ok(mut found) = std::fs::canonicalize(at) {
            found.extend(missing.iter().rev());
            return found;
        }
        match (at.parent(), at.file_name()) {
            (Some(parent), Some(name)) => {
                missing.push(name.to_os_string());
                at = parent;
            }
            _ => return abs,
        }
    }
}

/// Creates the folder `path` lies in, if it has one.
pub fn create_parent(path: &Path) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    Ok(())
}
