//! The tables of `vln-bench obs grounding`: how much of what instructions say each
//! observation layer shows along the gold path against a random walk
//! (`r2r::observation::word_grounding`), and which annotation layers of the structure carry
//! the objects instructions mention (`r2r::observation::grounding`).

use anyhow::Result;
use r2r::observation::grounding::Grounding;
use r2r::observation::word_grounding::LayerGrounding;
use serde::Serialize;

use crate::markdown::Table;

/// One annotation-layer setting's grounding (a row of `--settings`).
#[derive(Debug, Serialize)]
pub struct SettingRow {
    /// The layers, as `--layers` spells them.
    pub layers: String,
    /// The shares along the gold path and along a random walk.
    #[serde(flatten)]
    pub grounding: Grounding,
    /// Gold minus random.
    pub gap: f64,
    /// Whether these are the default layers.
    pub default: bool,
}

/// The JSON of the layer table.
#[derive(Debug, Serialize)]
pub struct LayersJson {
    /// One row per layer.
    pub layers: Vec<LayerGrounding>,
}

/// The layer table for people, with its two lines of explanation.
pub fn layers_text(split: &str, rows: &[LayerGrounding]) -> Result<String> {
    let mut t = Table::labelled(&[
        "layer",
        "gold",
        "random",
        "next-step pick",
        "chance",
        "pick - chance",
    ]);
    for r in rows {
        t.row(&[
            serde_json::to_value(r.layer)?
                .as_str()
                .unwrap_or("?")
                .to_string(),
            format!("{:.3}", r.gold),
            format!("{:.3}", r.random),
            format!("{:.3}", r.next_step_pick),
            format!("{:.3}", r.chance),
            format!("{:+.3}", r.next_step_pick - r.chance),
        ]);
    }
    Ok(format!(
        "grounding on {split}: the share of an instruction's words that each layer holds along the gold path vs a random walk,\nand how often the neighbour whose observation holds the most of them is the gold next viewpoint\n{t}"
    ))
}

/// The table of `--settings` for people, with its explanation and the setting of the
/// largest gap.
pub fn settings_text(split: &str, rows: &[SettingRow]) -> String {
    let mut t = Table::labelled(&["layers", "instructions", "gold", "random", "gap"]);
    for r in rows {
        t.row(&[
            format!("{}{}", r.layers, if r.default { " (default)" } else { "" }),
            r.grounding.instructions.to_string(),
            format!("{:.3}", r.grounding.gold),
            format!("{:.3}", r.grounding.random),
            format!("{:.3}", r.gap),
        ]);
    }
    let mut text = format!(
        "grounding on {split}: fraction of the object classes an instruction mentions that appear\nalong the gold path vs along a random walk of the same length from the same start\n{t}"
    );
    if let Some(best) = rows.iter().max_by(|a, b| a.gap.total_cmp(&b.gap)) {
        text.push_str(&format!(
            "largest gap: {}{}\n",
            best.layers,
            if best.default {
                " (the default)"
            } else {
                " (NOT the default)"
            }
        ));
    }
    text
}
