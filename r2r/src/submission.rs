//! The R2R leaderboard submission format:
//! `[{"instr_id": "<path_id>_<k>", "trajectory": [[viewpoint, heading, elevation], ...]}]`.
//!
//! Reading checks the shape of every entry ([`read_prediction_file`] keeps the malformed ones
//! aside); [`check`] then checks each trajectory against its episode (known instruction,
//! start viewpoint, known viewpoints, single moves) and turns it into graph nodes. Every
//! invalid entry is named — all of them, not just the first — and on request skipped.
//! A step may also be `[viewpoint]` alone (heading and elevation unknown): other tools
//! write that shape, and no metric reads the angles.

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

/// One step of a trajectory: where the agent is and, when the file says, where it looks.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Viewpoint id.
    pub viewpoint: String,
    /// Radians clockwise from +y; `None` for a `[viewpoint]` step.
    pub heading: Option<f64>,
    /// Radians up from the horizon; `None` for a `[viewpoint]` step.
    pub elevation: Option<f64>,
}

impl Step {
    /// A step with a known heading and elevation.
    pub fn new(viewpoint: impl Into<String>, heading: f64, elevation: f64) -> Self {
        Step {
            viewpoint: viewpoint.into(),
            heading: Some(heading),
            elevation: Some(elevation),
        }
    }

    fn angles_finite(&self) -> bool {
        self.heading.is_none_or(f64::is_finite) && self.elevation.is_none_or(f64::is_finite)
    }
}

impl Serialize for Step {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        match (self.heading, self.elevation) {
            (Some(h), Some(e)) => (&self.viewpoint, h, e).serialize(s),
            _ => (&self.viewpoint,).serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for Step {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        d.deserialize_seq(StepVisitor)
    }
}

/// `[viewpoint, heading, elevation]` or `[viewpoint]`, read without buffering (the typed fast
/// path of large files).
struct StepVisitor;

impl<'de> serde::de::Visitor<'de> for StepVisitor {
    type Value = Step;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("[viewpoint, heading, elevation] or [viewpoint]")
    }

    fn visit_seq<A: serde::de::SeqAccess<'de>>(
        self,
        mut seq: A,
    ) -> std::result::Result<Step, A::Error> {
        use serde::de::Error as _;
        let viewpoint: String = seq
            .next_element()?
            .ok_or_else(|| A::Error::invalid_length(0, &self))?;
        let Some(heading) = seq.next_element::<f64>()? else {
            return Ok(Step {
                viewpoint,
                heading: None,
                elevation: None,
            });
        };
        let elevation: f64 = seq
            .next_element()?
            .ok_or_else(|| A::Error::invalid_length(2, &self))?;
        if seq.next_element::<serde::de::IgnoredAny>()?.is_some() {
            return Err(A::Error::invalid_length(4, &self));
        }
        Ok(Step::new(viewpoint, heading, elevation))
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

/// A number that is not finite, as the entry readers see one in a file (`NaN`, `Infinity`,
/// `-Infinity`): for predictions built in memory, so that the entry holding it is named.
pub fn nonfinite_value(x: f64) -> Value {
    let text = if x.is_nan() {
        "NaN"
    } else if x > 0.0 {
        "Infinity"
    } else {
        "-Infinity"
    };
    Value::String(format!("{NONFINITE_TAG}{text}"))
}

/// An entry of a predictions file that cannot be scored, and why.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct InvalidEntry {
    /// Its position in the file, from 0.
    pub entry: usize,
    /// Its instr_id, when it has a readable one.
    pub instr_id: Option<String>,
    /// What is wrong with it.
    pub reason: String,
}

impl std::fmt::Display for InvalidEntry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.instr_id {
            // The id is named once: some reasons ("unknown instr_id X") name it themselves.
            Some(id) if !self.reason.contains(id.as_str()) => {
                write!(f, "entry {} (instr_id {id}): {}", self.entry, self.reason)
            }
            _ => write!(f, "entry {}: {}", self.entry, self.reason),
        }
    }
}

/// How many invalid entries an error lists before "… and N more".
pub const LISTED_INVALID: usize = 10;

/// The message of a file with invalid entries: one of them on one line, as it always was;
/// several as their count, then the first [`LISTED_INVALID`] on indented lines of their own.
pub fn describe_invalid(path: &Path, entries: usize, invalid: &[InvalidEntry]) -> String {
    if let [only] = invalid {
        return format!("{}: {only}", path.display());
    }
    let mut text = format!(
        "{}: {} of {entries} entries are invalid (--skip-invalid scores the valid rest):",
        path.display(),
        invalid.len()
    );
    for e in invalid.iter().take(LISTED_INVALID) {
        text.push_str(&format!("\n  {e}"));
    }
    if invalid.len() > LISTED_INVALID {
        text.push_str(&format!(
            "\n  … and {} more",
            invalid.len() - LISTED_INVALID
        ));
    }
    text
}

/// A predictions file read entry by entry: the well-formed entries with their positions in
/// the file, and the malformed ones set aside.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PredictionFile {
    /// The well-formed entries, in file order.
    pub predictions: Vec<Prediction>,
    /// The position in the file of each of `predictions`.
    pub positions: Vec<usize>,
    /// The entries whose shape is wrong (no instr_id, a step that is not a step, …).
    pub malformed: Vec<InvalidEntry>,
}

impl PredictionFile {
    /// Predictions that were never a file (a run's journal, a list built in memory): every
    /// entry well formed, at its index.
    pub fn from_predictions(predictions: Vec<Prediction>) -> Self {
        PredictionFile {
            positions: (0..predictions.len()).collect(),
            predictions,
            malformed: Vec::new(),
        }
    }

    /// How many entries the file holds, malformed ones included.
    pub fn len(&self) -> usize {
        self.predictions.len() + self.malformed.len()
    }

    /// Whether the file holds no entry at all.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Reads a predictions file, checking the shape of every entry: an error lists every
/// malformed entry.
pub fn read_predictions(path: &Path) -> Result<Vec<Prediction>> {
    let file = read_prediction_file(path)?;
    if !file.malformed.is_empty() {
        return Err(invalid_entries(path, file.len(), file.malformed));
    }
    Ok(file.predictions)
}

/// Reads a predictions file entry by entry, setting malformed entries aside; only a file
/// that is not a JSON list at all is an error.
pub fn read_prediction_file(path: &Path) -> Result<PredictionFile> {
    let bytes = std::fs::read(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            Error::NotFound {
                path: path.to_path_buf(),
                what: "predictions file",
            }
        } else {
            sub_err(path, format!("cannot read predictions file: {e}"))
        }
    })?;
    parse_prediction_file(path, &bytes)
}

/// Parses the bytes of a predictions file; `path` is only used in messages. Malformed
/// entries are an error that lists them all.
pub fn parse_predictions(path: &Path, bytes: &[u8]) -> Result<Vec<Prediction>> {
    let file = parse_prediction_file(path, bytes)?;
    if !file.malformed.is_empty() {
        return Err(invalid_entries(path, file.len(), file.malformed));
    }
    Ok(file.predictions)
}

/// The error of a file with invalid entries (see [`describe_invalid`]).
fn invalid_entries(path: &Path, entries: usize, invalid: Vec<InvalidEntry>) -> Error {
    Error::InvalidEntries {
        path: path.to_path_buf(),
        entries,
        invalid,
    }
}

/// Parses the bytes of a predictions file entry by entry; `path` is only used in messages.
///
/// Well-formed files take the typed fast path; anything else is parsed generically so that
/// each malformed entry can be named with what is wrong in it.
pub fn parse_prediction_file(path: &Path, bytes: &[u8]) -> Result<PredictionFile> {
    // A byte-order mark is not JSON, but editors on Windows write one.
    let bytes = crate::fs::without_bom(bytes);
    if let Ok(predictions) = serde_json::from_slice::<Vec<Prediction>>(bytes) {
        if predictions
            .iter()
            .all(|p| p.trajectory.iter().all(Step::angles_finite))
        {
            return Ok(PredictionFile::from_predictions(predictions));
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
    Ok(prediction_file_of(&items))
}

/// Entries already parsed as JSON (a list built in memory, say) read as a predictions file
/// is: the well-formed ones, and the malformed ones set aside with what is wrong in each.
pub fn prediction_file_of(items: &[Value]) -> PredictionFile {
    let mut file = PredictionFile::default();
    for (i, item) in items.iter().enumerate() {
        match parse_entry(item) {
            Ok(p) => {
                file.predictions.push(p);
                file.positions.push(i);
            }
            Err((instr_id, reason)) => file.malformed.push(InvalidEntry {
                entry: i,
                instr_id,
                reason,
            }),
        }
    }
    file
}

/// One entry, or its instr_id (when readable) and what is wrong with it.
fn parse_entry(item: &Value) -> std::result::Result<Prediction, (Option<String>, String)> {
    let Value::Object(obj) = item else {
        return Err((None, format!("expected an object, found {}", kind(item))));
    };
    let instr_id = match obj.get("instr_id") {
        Some(Value::String(s)) => s.clone(),
        Some(other) => {
            return Err((
                None,
                format!("instr_id must be a string, found {}", kind(other)),
            ))
        }
        None => return Err((None, "has no instr_id".to_string())),
    };
    let steps = match obj.get("trajectory") {
        Some(Value::Array(a)) => a,
        Some(other) => {
            return Err((
                Some(instr_id),
                format!("trajectory must be a list, found {}", kind(other)),
            ))
        }
        None => return Err((Some(instr_id), "has no trajectory".to_string())),
    };
    let trajectory = steps
        .iter()
        .enumerate()
        .map(|(j, s)| parse_step(s).map_err(|m| format!("step {j}: {m}")))
        .collect::<std::result::Result<Vec<_>, _>>();
    match trajectory {
        Ok(trajectory) => Ok(Prediction {
            instr_id,
            trajectory,
        }),
        Err(m) => Err((Some(instr_id), m)),
    }
}

fn parse_step(v: &Value) -> std::result::Result<Step, String> {
    let shape = "expected [viewpoint, heading, elevation] or [viewpoint]";
    let Value::Array(a) = v else {
        return Err(format!("{shape}, found {}", kind(v)));
    };
    let (vp, angles) = match a.as_slice() {
        [vp] => (vp, None),
        [vp, h, e] => (vp, Some((h, e))),
        _ => return Err(format!("{shape}, found a list of {} items", a.len())),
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
    let (heading, elevation) = match angles {
        Some((h, e)) => (Some(angle("heading", h)?), Some(angle("elevation", e)?)),
        None => (None, None),
    };
    Ok(Step {
        viewpoint: viewpoint.clone(),
        heading,
        elevation,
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
    /// One per valid prediction.
    pub entries: Vec<Resolved<'a>>,
    /// Instructions of the split that have no prediction (those whose entries were all
    /// skipped as invalid are in `skipped` instead).
    pub missing: Vec<String>,
    /// The invalid entries that were skipped, in file order (only with
    /// [`CheckOptions::skip_invalid`]).
    pub skipped: Vec<InvalidEntry>,
}

/// What checking predictions lets through.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CheckOptions {
    /// Instructions without a prediction are left out (and listed) instead of an error.
    pub allow_missing: bool,
    /// Invalid entries are skipped (and listed) instead of an error.
    pub skip_invalid: bool,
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
    let file = PredictionFile::from_predictions(predictions.to_vec());
    let options = CheckOptions {
        allow_missing,
        skip_invalid: false,
    };
    check(path, &file, dataset, graphs, options)
}

/// Checks every entry of `file` against `dataset` and the graphs of its scans.
///
/// An entry is invalid when it is malformed, its instr_id is unknown or given before, or
/// its trajectory is empty, starts elsewhere, names an unknown viewpoint or jumps between
/// viewpoints that are not adjacent. Every invalid entry is named in one error — or, with
/// `skip_invalid`, left out and listed in [`ResolvedSubmission::skipped`]. Instructions
/// without a prediction are an error unless `allow_missing`.
pub fn check<'a>(
    path: &Path,
    file: &PredictionFile,
    dataset: &'a Dataset,
    graphs: &BTreeMap<String, NavGraph>,
    options: CheckOptions,
) -> Result<ResolvedSubmission<'a>> {
    let err = |msg: String| sub_err(path, msg);
    let mut invalid = file.malformed.clone();
    let bad = |entry: usize, p: &Prediction, reason: String| InvalidEntry {
        entry,
        instr_id: Some(p.instr_id.clone()),
        reason,
    };
    // Ids first, serially, so that the first of two entries of one instruction is the one
    // kept; then the trajectories in parallel.
    let mut seen = HashSet::default();
    let mut known = Vec::with_capacity(file.predictions.len());
    for (p, &i) in file.predictions.iter().zip(&file.positions) {
        let id = &p.instr_id;
        let Some(episode) = dataset.episode(id) else {
            let why = format!(
                "unknown instr_id {id} (not an instruction of {})",
                dataset.describe()
            );
            invalid.push(bad(i, p, why));
            continue;
        };
        if !seen.insert(id.as_str()) {
            invalid.push(bad(i, p, format!("duplicate instr_id {id}")));
            continue;
        }
        known.push((i, p, episode));
    }
    let checked: Vec<Result<std::result::Result<Resolved<'a>, InvalidEntry>>> = known
        .par_iter()
        .map(|&(i, p, episode)| {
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
            Ok(
                match check_trajectory(graph, &p.trajectory, reference.first().copied()) {
                    Ok(nodes) => Ok(Resolved {
                        episode,
                        nodes,
                        reference,
                    }),
                    Err(reason) => Err(bad(i, p, reason)),
                },
            )
        })
        .collect();
    let mut entries = Vec::with_capacity(checked.len());
    for c in checked {
        match c? {
            Ok(r) => entries.push(r),
            Err(e) => invalid.push(e),
        }
    }
    invalid.sort_by_key(|e| e.entry);
    if !invalid.is_empty() && !options.skip_invalid {
        return Err(invalid_entries(path, file.len(), invalid));
    }
    // An instruction whose every entry was skipped is reported as skipped, not missing.
    let scored: HashSet<String> = entries.iter().map(|r| r.episode.instr_id()).collect();
    let skipped_ids: HashSet<&str> = invalid
        .iter()
        .filter_map(|e| e.instr_id.as_deref())
        .collect();
    let missing: Vec<String> = dataset
        .episodes()
        .map(|e| e.instr_id())
        .filter(|id| !scored.contains(id) && !skipped_ids.contains(id.as_str()))
        .collect();
    if !missing.is_empty() && !options.allow_missing {
        return Err(err(format!(
            "{} of the {} instructions of {} have no prediction (first missing instr_id: {}); \
             the leaderboard needs all of them, or pass --allow-missing to score a subset",
            missing.len(),
            dataset.num_instructions(),
            dataset.describe(),
            missing[0]
        )));
    }
    Ok(ResolvedSubmission {
        entries,
        missing,
        skipped: invalid,
    })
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
