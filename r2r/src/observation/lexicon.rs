//! Which object classes an instruction mentions: a word → mpcat40 lexicon built from the
//! Matterport raw category names plus a few common synonyms.
//!
//! Raw names are the annotators' words ("couch", "kitchen cabinet", "stairs"), so most
//! object words in instructions match one directly. Names of the catch-all class 40
//! "misc" are left out ("top", "three", "behind", "bathroom" are raw names there), as are
//! a few words that instructions mostly use as verbs or adjectives.

use rustc_hash::FxHashMap;

use crate::categories::{Categories, Class, NUM_CLASSES};

/// mpcat40 "misc": its raw names are too generic to count as mentions.
const MISC: Class = 40;

/// Words that are raw category names but in instructions are mostly not objects.
const STOP: [&str; 8] = [
    "stand", "glass", "cross", "top", "wood", "set", "end", "light",
];

/// Words instructions use for a class that the raw names lack or map elsewhere.
const SYNONYMS: [(&str, Class); 12] = [
    ("couch", 10),
    ("tv", 22),
    ("television", 22),
    ("bar", 26),
    ("countertop", 26),
    ("doorway", 4),
    ("staircase", 16),
    ("stairway", 16),
    ("stairwell", 16),
    ("fridge", 37),
    ("artwork", 6),
    ("banister", 30),
];

/// Phrases of up to this many words are matched (longest first).
const MAX_PHRASE: usize = 3;

/// The lexicon.
#[derive(Debug, Clone)]
pub struct Lexicon {
    phrases: FxHashMap<String, Class>,
}

impl Lexicon {
    /// Builds the lexicon from the category mapping.
    pub fn new(categories: &Categories) -> Self {
        let mut phrases = FxHashMap::default();
        for (raw, class) in categories.raw_names() {
            if class == 0 || class == MISC {
                continue;
            }
            let words = tokens(raw);
            if words.is_empty() || words.len() > MAX_PHRASE {
                continue;
            }
            if words.len() == 1 && STOP.contains(&words[0].as_str()) {
                continue;
            }
            phrases.entry(words.join(" ")).or_insert(class);
        }
        for (word, class) in SYNONYMS {
            phrases.insert(word.to_string(), class);
        }
        Lexicon { phrases }
    }

    /// The classes `text` mentions, as a bit set (bit c for class c).
    pub fn mentions(&self, text: &str) -> ClassSet {
        self.spans(&tokens(text)).map(|(_, _, c)| c).collect()
    }

    /// For each of `words` (lower-case), the class of the phrase it belongs to, if any:
    /// the same longest-first phrase matching as [`Lexicon::mentions`].
    pub fn word_classes(&self, words: &[String]) -> Vec<Option<Class>> {
        let mut out = vec![None; words.len()];
        for (start, end, class) in self.spans(words) {
            for slot in out.iter_mut().take(end).skip(start) {
                *slot = Some(class);
            }
        }
        out
    }

    /// The matched phrases of `words`: start, end (exclusive) and class, left to right.
    fn spans<'w>(
        &'w self,
        words: &'w [String],
    ) -> impl Iterator<Item = (usize, usize, Class)> + 'w {
        let mut i = 0;
        std::iter::from_fn(move || {
            while i < words.len() {
                let start = i;
                let found = (1..=MAX_PHRASE.min(words.len() - i))
                    .rev()
                    .find_map(|len| Some((len, self.lookup(words.get(i..i + len)?)?)));
                match found {
                    Some((len, class)) => {
                        i += len;
                        return Some((start, start + len, class));
                    }
                    None => i += 1,
                }
            }
            None
        })
    }

    fn lookup(&self, phrase: &[String]) -> Option<Class> {
        let joined = phrase.join(" ");
        if let Some(&c) = self.phrases.get(&joined) {
            return Some(c);
        }
        // Plurals: "chairs", "couches", "stairs" → also try the singular of the last word.
        let (last, head) = phrase.split_last()?;
        [last.strip_suffix("es"), last.strip_suffix('s')]
            .into_iter()
            .flatten()
            .find_map(|stem| {
                let mut p: Vec<&str> = head.iter().map(String::as_str).collect();
                p.push(stem);
                self.phrases.get(&p.join(" ")).copied()
            })
    }
}

/// Lower-case alphabetic words.
fn tokens(text: &str) -> Vec<String> {
    text.split(|c: char| !c.is_ascii_alphabetic())
        .filter(|w| !w.is_empty())
        .map(str::to_ascii_lowercase)
        .collect()
}

/// A set of classes as a bit mask (41 classes fit in 64 bits).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClassSet(pub u64);

impl ClassSet {
    /// Adds a class.
    pub fn insert(&mut self, c: Class) {
        if (c as usize) < NUM_CLASSES {
            self.0 |= 1 << c;
        }
    }

    /// Number of classes.
    pub fn len(&self) -> u32 {
        self.0.count_ones()
    }

    /// Whether the set is empty.
    pub fn is_empty(&self) -> bool {
        self.0 == 0
    }

    /// Classes in both.
    pub fn intersection(self, other: ClassSet) -> ClassSet {
        ClassSet(self.0 & other.0)
    }

    /// Classes in either.
    pub fn union(self, other: ClassSet) -> ClassSet {
        ClassSet(self.0 | other.0)
    }

    /// The classes, ascending.
    pub fn iter(self) -> impl Iterator<Item = Class> {
        (0..NUM_CLASSES as Class).filter(move |&c| self.0 & (1 << c) != 0)
    }
}

impl FromIterator<Class> for ClassSet {
    fn from_iter<I: IntoIterator<Item = Class>>(iter: I) -> Self {
        let mut s = ClassSet::default();
        for c in iter {
            s.insert(c);
        }
        s
    }
}
