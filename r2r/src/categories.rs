//! Matterport categories: raw names -> mpcat40 classes, and the mpcat40 names and colours.

use std::collections::HashMap;

use crate::data_dir::DataDir;
use crate::error::{Error, Result};

/// Number of semantic classes: 0 void plus the 40 mpcat40 classes.
pub const NUM_CLASSES: usize = 41;

/// mpcat40 index of "unlabeled". Four raw names ("unknown", "other room", ...) map there;
/// it carries no more information than void, so it is folded into void (0).
const UNLABELED: u8 = 41;

/// A semantic class index: 0 void, 1..=40 mpcat40.
pub type Class = u8;

/// The mapping from raw Matterport category names to mpcat40 classes.
#[derive(Debug, Clone)]
pub struct Categories {
    raw_to_class: HashMap<String, Class>,
    names: Vec<String>,
    colors: Vec<[u8; 3]>,
}

impl Categories {
    /// Loads `category_mapping.tsv` and `mpcat40.tsv`.
    pub fn load(data: &DataDir) -> Result<Self> {
        let map_file = data.category_mapping_file();
        let map_text = data.read_text(&map_file)?;
        let cat_file = data.mpcat40_file();
        let cat_text = data.read_text(&cat_file)?;
        let raw_to_class = parse_mapping(&map_text).map_err(|m| Error::format(&map_file, m))?;
        let (names, colors) = parse_mpcat40(&cat_text).map_err(|m| Error::format(&cat_file, m))?;
        Ok(Categories {
            raw_to_class,
            names,
            colors,
        })
    }

    /// The class of a raw category name (REVERIE's `#` may stand for spaces); `None` when the
    /// name is not in the mapping.
    pub fn class_of(&self, raw_name: &str) -> Option<Class> {
        let key = raw_name.replace('#', " ").trim().to_lowercase();
        self.raw_to_class.get(&key).copied()
    }

    /// The mpcat40 name of a class ("void" for 0).
    pub fn name(&self, class: Class) -> &str {
        self.names
            .get(class as usize)
            .map(String::as_str)
            .unwrap_or("void")
    }

    /// All class names, indexed by class.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// The mpcat40 palette colour of a class.
    pub fn color(&self, class: Class) -> [u8; 3] {
        self.colors
            .get(class as usize)
            .copied()
            .unwrap_or([255, 255, 255])
    }

    /// Raw category names and their classes.
    pub fn raw_names(&self) -> impl Iterator<Item = (&str, Class)> {
        self.raw_to_class.iter().map(|(k, &v)| (k.as_str(), v))
    }
}

fn header_index(header: &[&str], name: &str) -> std::result::Result<usize, String> {
    header
        .iter()
        .position(|h| *h == name)
        .ok_or_else(|| format!("no column {name:?} in the header"))
}

fn parse_mapping(text: &str) -> std::result::Result<HashMap<String, Class>, String> {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().ok_or("empty file")?.split('\t').collect();
    let raw_col = header_index(&header, "raw_category")?;
    let idx_col = header_index(&header, "mpcat40index")?;
    let mut map = HashMap::new();
    for (i, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let cols: Vec<&str> = line.split('\t').collect();
        let (Some(raw), Some(idx)) = (cols.get(raw_col), cols.get(idx_col)) else {
            return Err(format!("line {}: too few columns", i + 2));
        };
        let class: u8 = idx
            .trim()
            .parse()
            .map_err(|_| format!("line {}: mpcat40index {idx:?} is not a number", i + 2))?;
        if class > UNLABELED {
            return Err(format!("line {}: mpcat40index {class} out of range", i + 2));
        }
        let class = if class == UNLABELED { 0 } else { class };
        map.insert(raw.trim().to_lowercase(), class);
    }
    Ok(map)
}

type Palette = (Vec<String>, Vec<[u8; 3]>);

fn parse_mpcat40(text: &str) -> std::result::Result<Palette, String> {
    let mut names = vec![String::new(); NUM_CLASSES];
    let mut colors = vec![[255u8; 3]; NUM_CLASSES];
    let mut seen = [false; NUM_CLASSES];
    for (i, line) in text.lines().enumerate().skip(1) {
        let cols: Vec<&str> = line.split('\t').collect();
        let (Some(idx), Some(name), Some(hex)) = (cols.first(), cols.get(1), cols.get(2)) else {
            continue;
        };
        let class: usize = idx
            .trim()
            .parse()
            .map_err(|_| format!("line {}: index {idx:?} is not a number", i + 1))?;
        if class >= NUM_CLASSES {
            continue; // 41 "unlabeled" is folded into void
        }
        let rgb = parse_hex(hex.trim())
            .ok_or_else(|| format!("line {}: colour {hex:?} is not #rrggbb", i + 1))?;
        names[class] = name.trim().to_string();
        colors[class] = rgb;
        seen[class] = true;
    }
    if let Some(missing) = seen.iter().position(|s| !s) {
        return Err(format!("class {missing} is missing"));
    }
    Ok((names, colors))
}

fn parse_hex(s: &str) -> Option<[u8; 3]> {
    let h = s.strip_prefix('#')?;
    if h.len() != 6 {
        return None;
    }
    let byte = |i: usize| u8::from_str_radix(h.get(i..i + 2)?, 16).ok();
    Some([byte(0)?, byte(2)?, byte(4)?])
}
