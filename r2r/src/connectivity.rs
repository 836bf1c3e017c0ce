//! The Matterport3D simulator's `<scan>_connectivity.json` files and `scans.txt`.

use std::collections::BTreeMap;

use rayon::prelude::*;

use crate::data_dir::DataDir;
use crate::error::{Error, Result};
use crate::navgraph::NavGraph;
// The upstream entry format lives beside the graph built from it, so that the graph does
// not import the loader.
pub use crate::navgraph::RawViewpoint;

/// Parses a connectivity file.
///
/// The `visible` and `unobstructed` lists (one boolean per viewpoint pair) are nearly all of
/// the bytes, and serde spends most of its time on them. They are cut out with a byte scan
/// first and serde parses the rest; if the cut does not line up with the parsed entries
/// (an unusual but valid file), the plain parser handles the whole file.
pub fn parse_connectivity(bytes: &[u8]) -> std::result::Result<Vec<RawViewpoint>, String> {
    let plain = || {
        serde_json::from_slice::<Vec<RawViewpoint>>(bytes)
            .map_err(|e| format!("not valid for its format: {e}"))
    };
    let Some((rest, mut visible, mut unobstructed)) = cut_bool_lists(bytes) else {
        return plain();
    };
    let Ok(mut entries) = serde_json::from_slice::<Vec<RawViewpoint>>(&rest) else {
        return plain();
    };
    if visible.len() != entries.len() || unobstructed.len() != entries.len() {
        return plain();
    }
    for (e, (v, u)) in entries
        .iter_mut()
        .zip(visible.drain(..).zip(unobstructed.drain(..)))
    {
        if !e.visible.is_empty() || !e.unobstructed.is_empty() {
            return plain();
        }
        e.visible = v;
        e.unobstructed = u;
    }
    Ok(entries)
}

type CutLists = (Vec<u8>, Vec<Vec<bool>>, Vec<Vec<bool>>);

/// Replaces every `"visible": [..]` and `"unobstructed": [..]` list by `[]`, returning the
/// shortened text and the lists in order.
fn cut_bool_lists(bytes: &[u8]) -> Option<CutLists> {
    let keys = [
        memchr::memmem::Finder::new(b"\"visible\""),
        memchr::memmem::Finder::new(b"\"unobstructed\""),
    ];
    let mut rest = Vec::with_capacity(bytes.len() / 8);
    let mut lists = [Vec::new(), Vec::new()];
    let mut pos = 0;
    loop {
        let next = keys
            .iter()
            .enumerate()
            .filter_map(|(k, f)| f.find(&bytes[pos..]).map(|at| (pos + at, k)))
            .min();
        let Some((at, k)) = next else {
            rest.extend_from_slice(&bytes[pos..]);
            let [visible, unobstructed] = lists;
            return Some((rest, visible, unobstructed));
        };
        // A key inside a string would be preceded by an escaped quote.
        if at > 0 && bytes[at - 1] == b'\\' {
            return None;
        }
        let after_key = at + keys[k].needle().len();
        let colon = skip_space(bytes, after_key)?;
        if bytes[colon] != b':' {
            return None;
        }
        let open = skip_space(bytes, colon + 1)?;
        if bytes[open] != b'[' {
            return None;
        }
        let close = open + memchr::memchr(b']', &bytes[open..])?;
        lists[k].push(parse_bool_list(&bytes[open..=close])?);
        rest.extend_from_slice(&bytes[pos..open]);
        rest.extend_from_slice(b"[]");
        pos = close + 1;
    }
}

/// The first non-whitespace position at or after `from`.
fn skip_space(bytes: &[u8], from: usize) -> Option<usize> {
    Some(
        from + bytes
            .get(from..)?
            .iter()
            .position(|b| !b.is_ascii_whitespace())?,
    )
}

fn parse_bool_list(text: &[u8]) -> Option<Vec<bool>> {
    let mut out = Vec::with_capacity(text.len() / 6);
    let mut i = 0;
    let mut expect_item = true;
    let mut opened = false;
    while i < text.len() {
        match text[i] {
            b'[' if !opened => opened = true,
            b' ' | b'\n' | b'\r' | b'\t' => {}
            b',' if !expect_item => expect_item = true,
            b't' if expect_item && text[i..].starts_with(b"true") => {
                out.push(true);
                expect_item = false;
                i += 3;
            }
            b'f' if expect_item && text[i..].starts_with(b"false") => {
                out.push(false);
                expect_item = false;
                i += 4;
            }
            b']' if opened && (!expect_item || out.is_empty()) => {
                return text[i + 1..]
                    .iter()
                    .all(u8::is_ascii_whitespace)
                    .then_some(out);
            }
            _ => return None,
        }
        i += 1;
    }
    None
}

/// Reads `connectivity/scans.txt`.
pub fn read_scans(data: &DataDir) -> Result<Vec<String>> {
    let text = data.read_text(&data.scans_file())?;
    Ok(text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(str::to_string)
        .collect())
}

/// Loads the navigation graph of one scan.
pub fn load_graph(data: &DataDir, scan: &str) -> Result<NavGraph> {
    let file = data.connectivity_file(scan);
    // One read buffer per thread: fresh multi-megabyte buffers per file cost more in page
    // faults than the parse itself.
    thread_local! {
        static BUFFER: std::cell::RefCell<Vec<u8>> = const { std::cell::RefCell::new(Vec::new()) };
    }
    let raw = BUFFER.with_borrow_mut(|buf| {
        buf.clear();
        data.read_into(&file, buf)?;
        parse_connectivity(buf).map_err(|msg| Error::format(&file, msg))
    })?;
    NavGraph::from_raw(scan, &raw).map_err(|msg| Error::format(&file, msg))
}

/// Loads the graphs of `scans` in parallel, keyed by scan id.
pub fn load_graphs(data: &DataDir, scans: &[String]) -> Result<BTreeMap<String, NavGraph>> {
    scans
        .par_iter()
        .map(|s| load_graph(data, s).map(|g| (s.clone(), g)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bool_lists_parse_strictly() {
        assert_eq!(
            parse_bool_list(b"[true, false,true]"),
            Some(vec![true, false, true])
        );
        assert_eq!(parse_bool_list(b"[ ]"), Some(vec![]));
        for bad in [
            &b"[true,]"[..],
            b"[,true]",
            b"[truex]",
            b"[true false]",
            b"[1]",
            b"true",
        ] {
            assert_eq!(
                parse_bool_list(bad),
                None,
                "{}",
                String::from_utf8_lossy(bad)
            );
        }
    }

    #[test]
    fn fast_parse_equals_plain_parse() {
        let text = br#"[{"image_id": "a", "pose": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1],
            "included": true, "visible" :[false, true], "unobstructed":[ false,true ],
            "height": 1.5},
           {"unobstructed": [true,false], "image_id": "b", "visible": [true, false],
            "pose": [1,0,0,2, 0,1,0,0, 0,0,1,0, 0,0,0,1], "included": false}]"#;
        let fast = parse_connectivity(text).unwrap();
        let plain: Vec<RawViewpoint> = serde_json::from_slice(text).unwrap();
        assert_eq!(fast, plain);
        assert_eq!(fast[1].unobstructed, vec![true, false]);
        // A file the cut cannot handle still parses, through the plain parser.
        let odd = br#"[{"image_id": "x\"visible\"", "pose": [1,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1],
            "included": true, "visible": [false], "unobstructed": [false]}]"#;
        assert_eq!(parse_connectivity(odd).unwrap()[0].image_id, "x\"visible\"");
        assert!(parse_connectivity(b"[{]")
            .unwrap_err()
            .contains("not valid"));
    }
}
