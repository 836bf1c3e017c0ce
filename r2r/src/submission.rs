//! The R2R leaderboard submission format:
//! `[{"instr_id": "<path_id>_<k>", "trajectory": [[viewpoint, heading, elevation], ...]}]`.
//!
//! Reading checks the shape of every entry; [`resolve`] then checks each trajectory against
//! its episode (known instruction, start viewpoint, known viewpoints, single moves) and
//! turns it into graph nodes. Every error names the entry it is about.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::Path;

use rayon::prelude::*;
use rustc_hash::FxHashSet as HashSet;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::error::{Error, Result};
use crate::metrics::collapse;
use crate::navgraph::{NavGraph, Node};
use crate::splits::{Dataset, Episode};

/// One step of a trajectory: where the agent is and where it looks.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Viewpoint id.
    pub viewpoint: String,
    /// Radians clockwise from +y.
    pub heading: f64,
    /// Radians up from the horizon.
    pub elevation: f64,
}

impl Serialize for Step {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        (&self.viewpoint, self.heading, self.elevation).serialize(s)
    }
}

impl<'de> Deserialize<'de> for Step {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let (viewpoint, heading, elevation) = <(String, f64, f64)>::deserialize(d)?;
        Ok(Step {
            viewpoint,
            heading,
            elevation,
        })
    }
}

/// One entry of a submission.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Prediction {
    /// `"<path_id>_<k>"`.
    pub instr_id: String,
    /// The agent's steps, starting at the episode's start viewpoint.
    pub trajectory: Vec<Step>,
}

/// JSON has no NaN or infinity, but Python's `json` writes them as bare `NaN`, `Infinity`
/// and `-Infinity`. They are turned into tagged strings so that the entry holding one can be
/// named in the error instead of failing the whole file as "not JSON".
const NONFINITE_TAG: &str = "\u{1}nonfinite:";

/// Reads a predictions file, checking the shape of every entry.
pub fn read_predictions(path: &Path) -> Result<Vec<Prediction>> {
    let bytes = std::fs::read(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            sub_err(path, "predictions file does not exist".to_string())
        } else {
            sub_err(path, format!("cannot read predictions file: {e}"))
        }
    })?;
    parse_predictions(path, crate::fs::without_bom(&bytes))
}

/// Parses the bytes of a predictions file; `path` is only used in messages.
///
/// Well-formed files take the typed fast path; anything else is parsed generically so that
/// the error can name the offending entry and step.
pub fn parse_predictions(path: &Path, bytes: &[u8]) -> Result<Vec<Prediction>> {
    if let Ok(predictions) = serde_json::from_slice::<Vec<Prediction>>(bytes) {
        if predictions.iter().all(|p| {
            p.trajectory
                .iter()
                .all(|s| s.heading.is_finite() && s.elevation.is_finite())
        }) {
            return Ok(predictions);
        }
    }
    let value: Value = match serde_json::from_slice(bytes) {
        Ok(v) => v,
        Err(first) => {
            let text = String::from_utf8_lossy(bytes);
            match tag_nonfinite(&text) {
                Cow::Owned(tagged) => serde_json::from_str(&tagged),
                Cow::Borrowed(_) => Err(first),
            }
            .map_err(|e| sub_err(path, format!("not JSON: {e}")))?
        }
    };
    let Value::Array(items) = value else {
        return Err(sub_err(
            path,
            format!(
                "expected a JSON list of {{\"instr_id\", \"trajectory\"}} objects, found {}",
                kind(&value)
            ),
        ));
    };
    items
        .iter()
        .enumerate()
        .map(|(i, item)| parse_entry(item).map_err(|m| sub_err(path, format!("entry {i}{m}"))))
        .collect()
}

fn parse_entry(item: &Value) -> std::result::Result<Prediction, String> {
    let Value::Object(obj) = item else {
        return Err(format!(": expected an object, found {}", kind(item)));
    };
    let instr_id = match obj.get("instr_id") {
        Some(Value::String(s)) => s.clone(),
        Some(other) => {
            return Err(format!(
                ": instr_id must be a string, found {}",
                kind(other)
            ))
        }
        None => return Err(": has no instr_id".to_string()),
    };
    let ctx = format!(" (instr_id {instr_id})");
    let steps = match obj.get("trajectory") {
        Some(Value::Array(a)) => a,
        Some(other) => {
            return Err(format!(
                "{ctx}: trajectory must be a list, found {}",
                kind(other)
            ))
        }
        None => return Err(format!("{ctx}: has no trajectory")),
    };
    let trajectory = steps
        .iter()
        .enumerate()
        .map(|(j, s)| parse_step(s).map_err(|m| format!("{ctx}: step {j}: {m}")))
        .collect::<std::result::Result<Vec<_>, _>>()?;
    Ok(Prediction {
        instr_id,
        trajectory,
    })
}

fn parse_step(v: &Value) -> std::result::Result<Step, String> {
    let shape = "expected [viewpoint, heading, elevation]";
    let Value::Array(a) = v else {
        return Err(format!("{shape}, found {}", kind(v)));
    };
    let [vp, h, e] = a.as_slice() else {
        return Err(format!("{shape}, found a list of {} items", a.len()));
    };
    let Value::String(viewpoint) = vp else {
        return Err(format!(
            "{shape}: viewpoint must be a string, found {}",
            kind(vp)
        ));
    };
    let angle = |name: &str, x: &Value| -> std::result::Result<f64, String> {
        match x {
            Value::Number(n) => n
                .as_f64()
                .filter(|f| f.is_finite())
                .ok_or_else(|| format!("{name} {n} is not a finite number")),
            Value::String(s) if s.starts_with(NONFINITE_TAG) => Err(format!(
                "{name} is {} (must be a finite number)",
                &s[NONFINITE_TAG.len()..]
            )),
            other => Err(format!(
                "{shape}: {name} must be a number, found {}",
                kind(other)
            )),
        }
    };
    Ok(Step {
        viewpoint: viewpoint.clone(),
        heading: angle("heading", h)?,
        elevation: angle("elevation", e)?,
    })
}

/// Replaces bare `NaN`, `Infinity` and `-Infinity`, and numbers too large for a double,
/// outside strings by tagged strings holding the original text.
fn tag_nonfinite(text: &str) -> Cow<'_, str> {
    const WORDS: [&str; 3] = ["-Infinity", "Infinity", "NaN"];
    let bytes = text.as_bytes();
    let mut out = String::new();
    let mut copied = 0;
    let (mut in_string, mut escaped) = (false, false);
    let mut i = 0;
    while i < bytes.len() {
        let b = bytes[i];
        if in_string {
            match (escaped, b) {
                (true, _) => escaped = false,
                (false, b'\\') => escaped = true,
                (false, b'"') => in_string = false,
                _ => {}
            }
            i += 1;
            continue;
        }
        let token_len = if b == b'"' {
            in_string = true;
            None
        } else if let Some(word) = WORDS
            .iter()
            // Bytes, not text: `i` may be inside a multi-byte character outside any string.
            .find(|w| bytes[i..].starts_with(w.as_bytes()))
        {
            Some(word.len())
        } else if b == b'-' || b.is_ascii_digit() {
            let len = bytes[i..]
                .iter()
                .take_while(|c| c.is_ascii_digit() || matches!(c, b'-' | b'+' | b'.' | b'e' | b'E'))
                .count();
            let overflows = text[i..i + len]
                .parse::<f64>()
                .is_ok_and(|x| x.is_infinite());
            if overflows {
                Some(len)
            } else {
                i += len;
                continue;
            }
        } else {
            None
        };
        match token_len {
            Some(len) => {
                out.push_str(&text[copied..i]);
                out.push('"');
                out.push_str(&NONFINITE_TAG.replace('\u{1}', "\\u0001"));
                out.push_str(&text[i..i + len]);
                out.push('"');
                i += len;
                copied = i;
            }
            None => i += 1,
        }
    }
    if copied == 0 {
        return Cow::Borrowed(text);
    }
    out.push_str(&text[copied..]);
    Cow::Owned(out)
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "a list",
        Value::Object(_) => "an object",
    }
}

fn sub_err(path: &Path, msg: String) -> Error {
    Error::Submission {
        path: path.to_path_buf(),
        msg,
    }
}

/// Writes predictions in the leaderboard format.
pub fn write_predictions(path: &Path, predictions: &[Prediction]) -> Result<()> {
    let text = serde_json::to_string(predictions)
        .map_err(|e| Error::Invalid(format!("cannot serialise predictions: {e}")))?;
    crate::fs::write_atomic(path, text.as_bytes()).map_err(|e| Error::io(path, e))
}

/// A prediction checked against its episode.
#[derive(Debug, Clone)]
pub struct Resolved<'a> {
    /// The episode it answers.
    pub episode: Episode<'a>,
    /// The trajectory as nodes of the episode's graph, repeats collapsed.
    pub nodes: Vec<Node>,
    /// The gold path as nodes (just the start on the test split).
    pub reference: Vec<Node>,
}

/// The checked predictions of a split, in file order.
#[derive(Debug, Clone)]
pub struct ResolvedSubmission<'a> {
    /// One per prediction.
    pub entries: Vec<Resolved<'a>>,
    /// Instructions of the split that have no prediction.
    pub missing: Vec<String>,
}

/// Checks every prediction against `dataset` and the graphs of its scans.
///
/// Unknown or duplicate instruction ids, empty trajectories, a wrong start, unknown
/// viewpoints and moves between viewpoints that are not adjacent are errors. Instructions
/// without a prediction are an error unless `allow_missing`.
pub fn resolve<'a>(
    path: &Path,
    predictions: &[Prediction],
    dataset: &'a Dataset,
    graphs: &BTreeMap<String, NavGraph>,
    allow_missing: bool,
) -> Result<ResolvedSubmission<'a>> {
    let err = |msg: String| sub_err(path, msg);
    // Ids first (serially, so that the first duplicate is the one named), then the
    // trajectories in parallel; the first failing entry in file order is reported.
    let mut seen = HashSet::default();
    let mut episodes = Vec::with_capacity(predictions.len());
    for (i, p) in predictions.iter().enumerate() {
        let id = &p.instr_id;
        let episode = dataset.episode(id).ok_or_else(|| {
            err(format!(
                "entry {i}: unknown instr_id {id} (not an instruction of {})",
                dataset.describe()
            ))
        })?;
        if !seen.insert(id.as_str()) {
            return Err(err(format!("entry {i}: duplicate instr_id {id}")));
        }
        episodes.push(episode);
    }
    let checked: Vec<Result<Resolved<'a>>> = predictions
        .par_iter()
        .zip(episodes)
        .enumerate()
        .map(|(i, (p, episode))| {
            let scan = &episode.path.scan;
            let graph = graphs
                .get(scan)
                .ok_or_else(|| Error::UnknownScan(scan.clone()))?;
            let reference = nodes_of(graph, &episode.path.path).map_err(|vp| {
                Error::Invalid(format!(
                    "path {} of {} names viewpoint {vp}, which is not in scan {scan}",
                    episode.path.path_id,
                    dataset.describe()
                ))
            })?;
            let nodes = check_trajectory(graph, &p.trajectory, reference.first().copied())
                .map_err(|m| err(format!("entry {i} (instr_id {}): {m}", p.instr_id)))?;
            Ok(Resolved {
                episode,
                nodes,
                reference,
            })
        })
        .collect();
    let entries = checked.into_iter().collect::<Result<Vec<_>>>()?;
    let missing: Vec<String> = dataset
        .episodes()
        .map(|e| e.instr_id())
        .filter(|id| !seen.contains(id.as_str()))
        .collect();
    if !missing.is_empty() && !allow_missing {
        return Err(err(format!(
            "{} of the {} instructions of {} have no prediction (first missing instr_id: {}); \
             the leaderboard needs all of them, or pass --allow-missing to score a subset",
            missing.len(),
            dataset.num_instructions(),
            dataset.describe(),
            missing[0]
        )));
    }
    Ok(ResolvedSubmission { entries, missing })
}

fn nodes_of(graph: &NavGraph, ids: &[String]) -> std::result::Result<Vec<Node>, String> {
    ids.iter()
        .map(|id| graph.node(id).ok_or_else(|| id.clone()))
        .collect()
}

/// Checks one trajectory: non-empty, starts at `start`, known viewpoints, single moves.
fn check_trajectory(
    graph: &NavGraph,
    steps: &[Step],
    start: Option<Node>,
) -> std::result::Result<Vec<Node>, String> {
    let first = steps.first().ok_or("trajectory is empty")?;
    let mut nodes = Vec::with_capacity(steps.len());
    for (j, s) in steps.iter().enumerate() {
        let node = graph.node(&s.viewpoint).ok_or_else(|| {
            let why = if graph.is_excluded(&s.viewpoint) {
                "a viewpoint the simulator excludes"
            } else {
                "not a viewpoint"
            };
            format!(
                "step {j}: viewpoint {} is {why} of scan {}",
                s.viewpoint,
                graph.scan()
            )
        })?;
        nodes.push(node);
    }
    if let Some(start) = start {
        if nodes.first() != Some(&start) {
            return Err(format!(
                "trajectory starts at {} but the episode starts at {}",
                first.viewpoint,
                graph.id(start)
            ));
        }
    }
    let nodes = collapse(nodes);
    if let Some(w) = nodes.windows(2).find(|w| !graph.is_adjacent(w[0], w[1])) {
        return Err(format!(
            "move from {} to {}: viewpoints are not adjacent in scan {}",
            graph.id(w[0]),
            graph.id(w[1]),
            graph.scan()
        ));
    }
    Ok(nodes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_multibyte_character_outside_strings_is_an_error_not_a_panic() {
        // Found by tests/fuzz_inputs.rs: the scan for NaN and Infinity sliced the text at a
        // byte inside a character.
        let text = "[{\"instr_id\": \"1_0\", \"trajectory\": [[\"a\", 0.5, 0.0]]}, \u{FFFD}]";
        let err = parse_predictions(Path::new("x.json"), text.as_bytes()).unwrap_err();
        assert!(err.to_string().contains("x.json"), "{err}");
    }
}
