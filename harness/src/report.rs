//! Printing metric summaries for people (Markdown, percent) and programs (JSON, CSV).

use std::io::Write;
use std::path::Path;

use anyhow::{Context, Result};
use r2r::metrics::{EpisodeMetrics, Summary};

/// The output format of a metrics summary.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// One JSON object with the keys of the official evaluation (fractions and metres).
    Json,
    /// A Markdown table in percent, as papers report it.
    Md,
}

/// The Markdown header of a summary table (after a leading label column).
pub const MD_HEADER: &str = "| Episodes | TL (m) | NE (m) | OSR | SR | SPL | nDTW | sDTW | CLS |";

/// One Markdown table row of a summary, percentages with one decimal.
pub fn md_cells(s: &Summary) -> String {
    let pct = |x: f64| format!("{:.1}", 100.0 * x);
    format!(
        "| {} | {:.2} | {:.2} | {} | {} | {} | {} | {} | {} |",
        s.episodes,
        s.length,
        s.nav_error,
        pct(s.oracle_success_rate),
        pct(s.success_rate),
        pct(s.spl),
        pct(s.ndtw),
        pct(s.sdtw),
        pct(s.cls)
    )
}

/// Prints a summary in `format` with `label` naming the row.
pub fn print_summary(label: &str, s: &Summary, format: Format) -> Result<()> {
    match format {
        Format::Json => println!("{}", serde_json::to_string(s)?),
        Format::Md => {
            println!("| Run {MD_HEADER}");
            println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
            println!("| {label} {}", md_cells(s));
        }
    }
    Ok(())
}

/// Writes the per-episode CSV:
/// `instr_id,nav_error,oracle_error,success,oracle_success,spl,length,ndtw,sdtw,cls`.
pub fn write_per_episode<'a>(
    path: &Path,
    rows: impl IntoIterator<Item = (String, &'a EpisodeMetrics)>,
) -> Result<()> {
    let file =
        std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let mut w = csv::Writer::from_writer(std::io::BufWriter::new(file));
    let mut header = vec!["instr_id"];
    header.extend(EpisodeMetrics::NAMES);
    w.write_record(&header)?;
    for (id, m) in rows {
        let mut rec = vec![id];
        rec.extend(m.values().iter().map(|v| v.to_string()));
        w.write_record(&rec)?;
    }
    w.into_inner()
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?
        .flush()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}
