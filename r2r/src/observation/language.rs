//! The language layer: each view's caption as a bag of caption words, a fixed, readable and
//! sparse representation that a world model can predict word by word and decode back to the
//! nearest real caption ([`LanguageIndex::nearest`]); `docs/decisions/caption-bag-of-words.md`.
//!
//! **Vocabulary**, built from the captions of the train scans only, so that nothing of the
//! validation or test houses shapes it:
//! - words are HF `tokenizers` pre-tokens after the instruction tokenizer's normalisation
//!   (NFD, accents stripped, lower case; split on whitespace and punctuation), letters only;
//! - [`STOP_WORDS`] (function words) are left out; a plural counts as its singular when the
//!   singular also occurs ("chairs" → "chair": `docs/decisions/caption-plural-folding.md`);
//! - words seen at least [`MIN_COUNT`] times, the [`MAX_WORDS`] most frequent (ties by the
//!   word), indexed from 0 in that order.

use rayon::prelude::*;
use rustc_hash::FxHashMap;
use tokenizers::normalizers::{Lowercase, Sequence, StripAccents, NFD};
use tokenizers::pre_tokenizers::whitespace::Whitespace;
use tokenizers::{
    NormalizedString, Normalizer, OffsetReferential, OffsetType, PreTokenizedString, PreTokenizer,
};

use crate::geometry::NUM_VIEWS;

/// Most words in the vocabulary; the language block of the features has this many numbers
/// per view whatever the vocabulary's size.
pub const MAX_WORDS: usize = 512;

/// Fewest occurrences in the train captions for a word to enter the vocabulary.
pub const MIN_COUNT: u64 = 5;

/// Function words: they say nothing about what a view shows.
pub const STOP_WORDS: [&str; 100] = [
    "a", "an", "the", "and", "or", "but", "if", "of", "on", "in", "at", "to", "from", "by", "for",
    "with", "without", "into", "onto", "over", "under", "up", "down", "out", "off", "about",
    "above", "below", "near", "next", "it", "its", "is", "are", "was", "were", "be", "been",
    "being", "has", "have", "had", "this", "that", "these", "those", "there", "here", "some",
    "any", "all", "very", "lot", "lots", "bunch", "couple", "two", "three", "one", "other",
    "another", "which", "who", "what", "where", "when", "while", "than", "then", "so", "as",
    "also", "just", "only", "can", "will", "would", "should", "could", "may", "not", "no", "i",
    "you", "he", "she", "we", "they", "them", "his", "her", "their", "our", "your", "me", "my",
    "him", "us", "do", "does",
];

/// Word id in the caption vocabulary.
pub type WordId = u16;

/// The normalisation and pre-tokenisation of the instruction tokenizer
/// (`agents::tokenizer`), from the HF `tokenizers` crate, keeping the alphabetic words.
#[derive(Debug, Clone)]
pub struct CaptionTokenizer {
    normalizer: Sequence,
}

impl Default for CaptionTokenizer {
    fn default() -> Self {
        CaptionTokenizer {
            normalizer: Sequence::new(vec![NFD.into(), StripAccents.into(), Lowercase.into()]),
        }
    }
}

impl CaptionTokenizer {
    /// The lower-case alphabetic words of `text`, in order.
    ///
    /// ASCII text takes a shortcut that gives the same words: the normaliser only lowers its
    /// case, the pre-tokens are then the runs of word characters (`[A-Za-z0-9_]`) and the
    /// runs of punctuation, and only runs of letters are kept. Every caption of the data is
    /// ASCII, and the general path spent about five seconds of every command's start in
    /// its normalisation and regex.
    pub fn words(&self, text: &str) -> Vec<String> {
        if text.is_ascii() {
            return ascii_words(text);
        }
        self.general_words(text)
    }

    /// [`words`](Self::words) through the HF normaliser and pre-tokenizer.
    fn general_words(&self, text: &str) -> Vec<String> {
        let mut normalized = NormalizedString::from(text);
        if self.normalizer.normalize(&mut normalized).is_err() {
            return Vec::new();
        }
        let mut pre = PreTokenizedString::from(normalized);
        if Whitespace.pre_tokenize(&mut pre).is_err() {
            return Vec::new();
        }
        pre.get_splits(OffsetReferential::Normalized, OffsetType::None)
            .into_iter()
            .map(|(s, _, _)| s)
            .filter(|s| s.chars().all(char::is_alphabetic))
            .map(str::to_string)
            .collect()
    }
}

/// The words of ASCII `text` as [`CaptionTokenizer::words`] finds them.
fn ascii_words(text: &str) -> Vec<String> {
    text.split(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
        .filter(|run| !run.is_empty() && run.bytes().all(|b| b.is_ascii_alphabetic()))
        .map(str::to_ascii_lowercase)
        .collect()
}

/// The caption vocabulary.
#[derive(Debug, Clone)]
pub struct CaptionVocab {
    tokenizer: CaptionTokenizer,
    words: Vec<String>,
    /// Every surface form seen in the train captions whose (folded) word is in the vocabulary.
    lookup: FxHashMap<String, WordId>,
}

/// The singular a plural folds to, when `known` has it ("chairs" → "chair", "couches" →
/// "couch"); `None` for a word that is not such a plural.
fn singular<'w>(word: &'w str, known: &dyn Fn(&str) -> bool) -> Option<&'w str> {
    if word.len() <= 3 || word.ends_with("ss") {
        return None;
    }
    [word.strip_suffix('s'), word.strip_suffix("es")]
        .into_iter()
        .flatten()
        .find(|stem| known(stem))
}

impl CaptionVocab {
    /// Builds the vocabulary from `captions` (the train scans' captions).
    pub fn build<'a>(captions: impl ParallelIterator<Item = &'a str>) -> Self {
        let tokenizer = CaptionTokenizer::default();
        let stop: rustc_hash::FxHashSet<&str> = STOP_WORDS.into_iter().collect();
        let counts: FxHashMap<String, u64> = captions
            .fold(FxHashMap::default, |mut m: FxHashMap<String, u64>, c| {
                for w in tokenizer.words(c) {
                    if !stop.contains(w.as_str()) {
                        *m.entry(w).or_default() += 1;
                    }
                }
                m
            })
            .reduce(FxHashMap::default, |mut a, b| {
                for (w, n) in b {
                    *a.entry(w).or_default() += n;
                }
                a
            });
        let fold = |w: &str| -> String {
            singular(w, &|s| counts.contains_key(s))
                .unwrap_or(w)
                .to_string()
        };
        let mut folded: FxHashMap<String, u64> = FxHashMap::default();
        for (w, n) in &counts {
            *folded.entry(fold(w)).or_default() += n;
        }
        let mut ranked: Vec<(&String, u64)> = folded
            .iter()
            .filter(|(_, &n)| n >= MIN_COUNT)
            .map(|(w, &n)| (w, n))
            .collect();
        ranked.sort_by(|a, b| b.1.cmp(&a.1).then_with(|| a.0.cmp(b.0)));
        let words: Vec<String> = ranked
            .into_iter()
            .take(MAX_WORDS)
            .map(|(w, _)| w.clone())
            .collect();
        let index: FxHashMap<&str, WordId> = words
            .iter()
            .enumerate()
            .map(|(i, w)| (w.as_str(), i as WordId))
            .collect();
        let lookup = counts
            .keys()
            .filter_map(|w| Some((w.clone(), *index.get(fold(w).as_str())?)))
            .collect();
        CaptionVocab {
            tokenizer,
            words,
            lookup,
        }
    }

    /// The words and every surface form's id (sorted), for the cache.
    pub(crate) fn parts(&self) -> (Vec<String>, Vec<(String, WordId)>) {
        let mut forms: Vec<(String, WordId)> =
            self.lookup.iter().map(|(w, &i)| (w.clone(), i)).collect();
        forms.sort();
        (self.words.clone(), forms)
    }

    /// From the parts [`CaptionVocab::parts`] gave.
    pub(crate) fn from_parts(words: Vec<String>, forms: Vec<(String, WordId)>) -> Option<Self> {
        forms
            .iter()
            .all(|(_, i)| usize::from(*i) < words.len())
            .then(|| CaptionVocab {
                tokenizer: CaptionTokenizer::default(),
                words,
                lookup: forms.into_iter().collect(),
            })
    }

    /// Number of words.
    pub fn len(&self) -> usize {
        self.words.len()
    }

    /// Whether the vocabulary is empty.
    pub fn is_empty(&self) -> bool {
        self.words.is_empty()
    }

    /// The words, by id.
    pub fn words(&self) -> &[String] {
        &self.words
    }

    /// The word of an id.
    pub fn word(&self, id: WordId) -> Option<&str> {
        self.words.get(usize::from(id)).map(String::as_str)
    }

    /// The id of a (lower-case) word, a plural also through its singular.
    pub fn id(&self, word: &str) -> Option<WordId> {
        self.lookup.get(word).copied().or_else(|| {
            let stem = singular(word, &|s| self.lookup.contains_key(s))?;
            self.lookup.get(stem).copied()
        })
    }

    /// The tokenizer.
    pub fn tokenizer(&self) -> &CaptionTokenizer {
        &self.tokenizer
    }

    /// The sorted, distinct word ids of `text`.
    pub fn encode(&self, text: &str) -> Vec<WordId> {
        let mut ids: Vec<WordId> = self
            .tokenizer
            .words(text)
            .iter()
            .filter_map(|w| self.id(w))
            .collect();
        ids.sort_unstable();
        ids.dedup();
        ids
    }
}

/// The bags of words of every view of every viewpoint of one scan.
#[derive(Debug, Clone, Default)]
pub struct ScanWords {
    ids: Vec<WordId>,
    /// Where the bag of view `36 · node + view` starts in `ids` (one more at the end).
    starts: Vec<u32>,
}

impl ScanWords {
    /// Encodes the captions of `nodes` viewpoints, 36 per node, view by view.
    pub fn encode<'a>(vocab: &CaptionVocab, captions: impl Iterator<Item = &'a str>) -> Self {
        let mut out = ScanWords {
            ids: Vec::new(),
            starts: vec![0],
        };
        for c in captions {
            out.ids.extend(vocab.encode(c));
            out.starts
                .push(u32::try_from(out.ids.len()).unwrap_or(u32::MAX));
        }
        out
    }

    /// Number of viewpoints.
    pub fn len(&self) -> usize {
        self.starts.len().saturating_sub(1) / NUM_VIEWS
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The bags of one viewpoint.
    pub fn viewpoint(&self, node: usize) -> Option<ViewWords<'_>> {
        let s = node.checked_mul(NUM_VIEWS)?;
        let starts = self.starts.get(s..=s + NUM_VIEWS)?;
        Some(ViewWords {
            ids: &self.ids,
            starts,
        })
    }

    /// The bags with viewpoint `n`'s replaced by viewpoint `source(n)`'s (where that is a
    /// viewpoint of the scan), for tests that change what an agent must not see.
    pub fn remapped(&self, source: impl Fn(usize) -> usize) -> Self {
        let mut out = ScanWords {
            ids: Vec::with_capacity(self.ids.len()),
            starts: vec![0],
        };
        for n in 0..self.len() {
            let from = Some(source(n)).filter(|&m| m < self.len()).unwrap_or(n);
            if let Some(words) = self.viewpoint(from) {
                for v in 0..NUM_VIEWS {
                    out.ids.extend_from_slice(words.view(v));
                    out.starts
                        .push(u32::try_from(out.ids.len()).unwrap_or(u32::MAX));
                }
            }
        }
        out
    }

    /// All ids and the bag starts, for the cache.
    pub(crate) fn parts(&self) -> (&[WordId], &[u32]) {
        (&self.ids, &self.starts)
    }

    /// From the parts [`ScanWords::parts`] gave; `None` when they do not fit together.
    pub(crate) fn from_parts(ids: Vec<WordId>, starts: Vec<u32>) -> Option<Self> {
        let ok = starts.first() == Some(&0)
            && starts.windows(2).all(|w| w[0] <= w[1])
            && starts.last().is_some_and(|&e| e as usize == ids.len())
            && (starts.len() - 1).is_multiple_of(NUM_VIEWS);
        ok.then_some(ScanWords { ids, starts })
    }
}

/// The 36 bags of words of one viewpoint: each the sorted set of its caption's word ids;
/// densified (for models) one number per vocabulary word, 1 when the caption has the word
/// (ground truth), a probability for a prediction.
#[derive(Debug, Clone, Copy)]
pub struct ViewWords<'a> {
    ids: &'a [WordId],
    starts: &'a [u32],
}

impl<'a> ViewWords<'a> {
    /// The bag of view `ix` (empty outside 0..36).
    pub fn view(&self, ix: usize) -> &'a [WordId] {
        match (self.starts.get(ix), self.starts.get(ix + 1)) {
            (Some(&a), Some(&b)) => self.ids.get(a as usize..b as usize).unwrap_or(&[]),
            _ => &[],
        }
    }

    /// The words of every view together, sorted and distinct.
    pub fn union(&self) -> Vec<WordId> {
        let mut all: Vec<WordId> = (0..NUM_VIEWS).flat_map(|v| self.view(v)).copied().collect();
        all.sort_unstable();
        all.dedup();
        all
    }
}

/// The distinct bags of words of a set of views with one caption each, for turning a
/// predicted bag back into text.
#[derive(Debug, Clone, Default)]
pub struct LanguageIndex {
    bags: Vec<(Vec<WordId>, String)>,
}

impl LanguageIndex {
    /// Indexes `(bag, caption)` pairs; the first caption of each distinct bag is kept.
    pub fn new<'a>(views: impl Iterator<Item = (&'a [WordId], &'a str)>) -> Self {
        let mut seen: FxHashMap<&[WordId], usize> = FxHashMap::default();
        let mut bags = Vec::new();
        for (bag, caption) in views {
            if bag.is_empty() || seen.contains_key(bag) {
                continue;
            }
            seen.insert(bag, bags.len());
            bags.push((bag.to_vec(), caption.to_string()));
        }
        LanguageIndex { bags }
    }

    /// Number of distinct bags.
    pub fn len(&self) -> usize {
        self.bags.len()
    }

    /// Whether the index is empty.
    pub fn is_empty(&self) -> bool {
        self.bags.is_empty()
    }

    /// The caption whose bag is most similar (cosine) to per-word probabilities `probs`,
    /// with the similarity; `None` for an empty index or all-zero probabilities.
    pub fn nearest(&self, probs: &[f32]) -> Option<(&str, f32)> {
        let norm = probs.iter().map(|p| p * p).sum::<f32>().sqrt();
        if norm <= 0.0 {
            return None;
        }
        self.bags
            .iter()
            .map(|(bag, caption)| {
                let dot: f32 = bag.iter().filter_map(|&w| probs.get(usize::from(w))).sum();
                (caption.as_str(), dot / (norm * (bag.len() as f32).sqrt()))
            })
            .fold(None, |best: Option<(&str, f32)>, (c, s)| match best {
                Some((_, b)) if b >= s => best,
                _ => Some((c, s)),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vocab(captions: &[&str]) -> CaptionVocab {
        CaptionVocab::build(captions.par_iter().copied())
    }

    #[test]
    fn words_are_normalised_alphabetic_pre_tokens() {
        let t = CaptionTokenizer::default();
        assert_eq!(
            t.words("A Café, with 2 chairs/stools!"),
            ["a", "cafe", "with", "chairs", "stools"]
        );
    }

    /// The ASCII shortcut agrees with the HF path on random text over letters of both
    /// cases, digits, underscores, punctuation and every kind of ASCII whitespace.
    #[test]
    fn the_ascii_shortcut_finds_the_words_the_tokenizer_finds() {
        use rand::{Rng, SeedableRng};
        let t = CaptionTokenizer::default();
        let alphabet: Vec<char> = "aBcDeZz09_ .,;:!?'\"-/()[]#&*+=<>@\t\n\r\x0b\x0c\x1f~|`^%$"
            .chars()
            .collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut words = 0;
        for _ in 0..3000 {
            let len = rng.random_range(0..40);
            let text: String = (0..len)
                .map(|_| alphabet[rng.random_range(0..alphabet.len())])
                .collect();
            let want = t.general_words(&text);
            assert_eq!(ascii_words(&text), want, "{text:?}");
            words += want.len();
        }
        assert!(words > 3000, "{words}");
        let caption = "A Living-Room with 2 couches, a TV_stand and a fire place.";
        assert_eq!(t.words(caption), t.general_words(caption));
    }

    #[test]
    fn the_vocabulary_drops_stop_words_folds_plurals_and_keeps_frequent_words() {
        let mut caps = vec!["a chair and a table"; 6];
        caps.extend(["two chairs near the couches"; 3]);
        caps.extend(["a couch"; 2]);
        caps.push("a rare lamp");
        let v = vocab(&caps);
        // chair 6 + 3, table 6, couch 2 + 3; lamp and rare once: below the minimum count.
        assert_eq!(v.words(), ["chair", "table", "couch"]);
        assert_eq!(v.id("chairs"), v.id("chair"));
        assert_eq!(v.id("couches"), Some(2));
        // A plural never seen in the captions still finds its singular.
        assert_eq!(v.id("tables"), Some(1));
        assert_eq!(v.id("lamp"), None);
        assert_eq!(v.id("the"), None);
        assert_eq!(v.encode("The couches, a TABLE and chairs"), vec![0, 1, 2]);
        assert!(v.encode("nothing known").is_empty());
    }

    #[test]
    fn bags_are_stored_per_view_and_decoded_to_the_nearest_caption() {
        let v = vocab(&["a chair and a table"; 5]);
        let mut caps = vec![""; 2 * NUM_VIEWS];
        caps[3] = "a table";
        caps[NUM_VIEWS + 7] = "a chair by a table";
        let words = ScanWords::encode(&v, caps.iter().copied());
        assert_eq!(words.len(), 2);
        let (a, b) = (words.viewpoint(0).unwrap(), words.viewpoint(1).unwrap());
        assert_eq!(a.view(3), [1]);
        assert!(a.view(7).is_empty() && a.view(99).is_empty());
        assert_eq!(b.view(7), [0, 1]);
        assert_eq!(b.union(), vec![0, 1]);
        assert!(words.viewpoint(2).is_none());
        let (ids, starts) = words.parts();
        assert!(ScanWords::from_parts(ids.to_vec(), starts.to_vec()).is_some());
        assert!(ScanWords::from_parts(ids.to_vec(), starts[1..].to_vec()).is_none());
        // Viewpoint 0 shows viewpoint 1's bags; 1 keeps its own; a source outside the scan
        // leaves the viewpoint as it was.
        let swapped = words.remapped(|n| if n == 0 { 1 } else { 5 });
        let (a2, b2) = (swapped.viewpoint(0).unwrap(), swapped.viewpoint(1).unwrap());
        assert_eq!(a2.view(7), [0, 1]);
        assert!(a2.view(3).is_empty());
        assert_eq!(b2.view(7), [0, 1]);
        assert_eq!(swapped.len(), 2);
        let index = LanguageIndex::new(
            (0..NUM_VIEWS)
                .map(|ix| (a.view(ix), caps[ix]))
                .chain((0..NUM_VIEWS).map(|ix| (b.view(ix), caps[NUM_VIEWS + ix]))),
        );
        assert_eq!(index.len(), 2);
        assert_eq!(index.nearest(&[0.9, 0.8]).unwrap().0, "a chair by a table");
        assert_eq!(index.nearest(&[0.1, 0.9]).unwrap().0, "a table");
        assert!(index.nearest(&[0.0, 0.0]).is_none());
    }
}
