//! How much of what an instruction says each observation layer shows, word by word
//! ([`LayerGrounding`] has the shares measured).
//!
//! An instruction's **words** are its distinct tokens (the caption tokenizer's: HF
//! normalisation and pre-tokenisation, letters only) that an observation could hold: a word
//! of the caption vocabulary, or a word the [`Lexicon`] maps to an mpcat40 class (inside its
//! phrase: "kitchen cabinet" gives both words the class of cabinets). A viewpoint's
//! observation **holds** a word when one of its 36 captions has it (`language`), when the
//! word's class is painted in its annotation panorama (`structure`: the structure before v2),
//! when a detection of the detection layer has a COCO class that maps to the word's class
//! (`detections`), or in any of the three (`all`, where a neighbour's count is the sum of its
//! three layers' counts: `docs/decisions/word-grounding-all-layers.md`).

use std::collections::BTreeMap;

use rayon::prelude::*;
use serde::Serialize;

use super::grounding::gold_and_walk;
use super::language::{CaptionVocab, WordId, MAX_WORDS};
use super::lexicon::{ClassSet, Lexicon};
use crate::categories::Class;
use crate::navgraph::{NavGraph, Node};
use crate::splits::Dataset;

/// The layers compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GroundingLayer {
    /// The annotation panorama.
    Structure,
    /// The captions.
    Language,
    /// The detections.
    Detections,
    /// All three.
    All,
}

impl GroundingLayer {
    /// Every layer, in the order of the table.
    pub const ALL: [GroundingLayer; 4] = [
        GroundingLayer::Structure,
        GroundingLayer::Language,
        GroundingLayer::Detections,
        GroundingLayer::All,
    ];
}

/// What one viewpoint's observation holds, layer by layer.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Holdings {
    /// Caption words of any view, as a bit set over the vocabulary.
    pub words: WordSet,
    /// Classes painted in the annotation panorama.
    pub structure: ClassSet,
    /// Classes of the detections.
    pub detections: ClassSet,
}

/// A set of caption-word ids.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WordSet([u64; MAX_WORDS / 64]);

impl WordSet {
    /// Adds a word.
    pub fn insert(&mut self, w: WordId) {
        let w = usize::from(w);
        if let Some(b) = self.0.get_mut(w / 64) {
            *b |= 1 << (w % 64);
        }
    }

    /// Whether the set has a word.
    pub fn contains(&self, w: WordId) -> bool {
        let w = usize::from(w);
        self.0.get(w / 64).is_some_and(|b| b & (1 << (w % 64)) != 0)
    }
}

impl FromIterator<WordId> for WordSet {
    fn from_iter<I: IntoIterator<Item = WordId>>(iter: I) -> Self {
        let mut s = WordSet::default();
        for w in iter {
            s.insert(w);
        }
        s
    }
}

/// One word of an instruction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Word {
    /// Its caption-vocabulary id.
    pub caption: Option<WordId>,
    /// The class its phrase names.
    pub class: Option<Class>,
}

impl Word {
    fn holdable(&self, layer: GroundingLayer) -> bool {
        match layer {
            GroundingLayer::Language => self.caption.is_some(),
            GroundingLayer::Structure | GroundingLayer::Detections => self.class.is_some(),
            GroundingLayer::All => self.caption.is_some() || self.class.is_some(),
        }
    }

    fn held(&self, layer: GroundingLayer, h: &Holdings) -> bool {
        let in_set = |s: &ClassSet| self.class.is_some_and(|c| s.0 & (1u64 << c) != 0);
        let caption = || self.caption.is_some_and(|w| h.words.contains(w));
        match layer {
            GroundingLayer::Language => caption(),
            GroundingLayer::Structure => in_set(&h.structure),
            GroundingLayer::Detections => in_set(&h.detections),
            GroundingLayer::All => caption() || in_set(&h.structure) || in_set(&h.detections),
        }
    }
}

/// How many of `words` a neighbour's observation holds in `layer`; for `all`, the sum over
/// the three layers.
fn score(words: &[&Word], layer: GroundingLayer, h: &Holdings) -> usize {
    let count = |l: GroundingLayer| {
        words
            .iter()
            .filter(|w| w.holdable(l) && w.held(l, h))
            .count()
    };
    match layer {
        GroundingLayer::All => [
            GroundingLayer::Structure,
            GroundingLayer::Language,
            GroundingLayer::Detections,
        ]
        .into_iter()
        .map(count)
        .sum(),
        l => count(l),
    }
}

/// The distinct words of an instruction.
pub fn instruction_words(text: &str, vocab: &CaptionVocab, lexicon: &Lexicon) -> Vec<Word> {
    let tokens = vocab.tokenizer().words(text);
    let classes = lexicon.word_classes(&tokens);
    let mut words: Vec<Word> = tokens
        .iter()
        .zip(classes)
        .map(|(t, class)| Word {
            caption: vocab.id(t),
            class: class.filter(|&c| usize::from(c) < 64),
        })
        .filter(|w| w.caption.is_some() || w.class.is_some())
        .collect();
    words.sort_unstable();
    words.dedup();
    words
}

/// One row of the table: for one layer, over the instructions of a split with at least one
/// word the layer could hold, and over every gold step of those instructions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LayerGrounding {
    /// The layer.
    pub layer: GroundingLayer,
    /// Mean share of those words held somewhere along the gold path.
    pub gold: f64,
    /// The same along a random walk of the same length from the same start (seeded per path).
    pub random: f64,
    /// Share of gold steps where the navigable neighbour whose observation holds the most of
    /// the instruction's words is the gold next viewpoint (a tie of k neighbours counts 1/k
    /// when the gold one is among them).
    pub next_step_pick: f64,
    /// Mean of 1 / degree over the same steps.
    pub chance: f64,
}

/// Per-path sums: for each layer (instructions, gold, random, pick), then (steps, chance).
type PathSums = ([(usize, f64, f64, f64); 4], (usize, f64));

/// Measures every layer on `dataset`; `holdings(scan, node)` is a viewpoint's observation.
/// The random walk of path `i` is drawn from a generator seeded with `seed + i`, so the
/// result does not depend on the thread count.
pub fn measure(
    dataset: &Dataset,
    graphs: &BTreeMap<String, NavGraph>,
    vocab: &CaptionVocab,
    lexicon: &Lexicon,
    holdings: &(dyn Fn(&str, Node) -> Holdings + Sync),
    seed: u64,
) -> Vec<LayerGrounding> {
    let per_path: Vec<PathSums> = dataset
        .paths
        .par_iter()
        .enumerate()
        .filter_map(|(i, p)| {
            let (g, gold, walk) = gold_and_walk(graphs, p, seed, i)?;
            let at = |n: Node| holdings(&p.scan, n);
            let (gold_h, walk_h): (Vec<Holdings>, Vec<Holdings>) = (
                gold.iter().map(|&n| at(n)).collect(),
                walk.iter().map(|&n| at(n)).collect(),
            );
            let neighbours: Vec<Vec<Holdings>> = gold
                .iter()
                .map(|&n| g.neighbors(n).iter().map(|&m| at(m)).collect())
                .collect();
            let mut sums: PathSums = Default::default();
            for text in &p.instructions {
                let words = instruction_words(text, vocab, lexicon);
                for (li, layer) in GroundingLayer::ALL.iter().enumerate() {
                    let mine: Vec<&Word> = words.iter().filter(|w| w.holdable(*layer)).collect();
                    let Some(slot) = sums.0.get_mut(li) else {
                        continue;
                    };
                    if !mine.is_empty() {
                        let along = |hs: &[Holdings]| {
                            let n = mine
                                .iter()
                                .filter(|w| hs.iter().any(|h| w.held(*layer, h)))
                                .count();
                            n as f64 / mine.len() as f64
                        };
                        slot.0 += 1;
                        slot.1 += along(&gold_h);
                        slot.2 += along(&walk_h);
                    }
                    for (t, pair) in gold.windows(2).enumerate() {
                        let (Some(options), Some(&next)) = (neighbours.get(t), pair.get(1)) else {
                            continue;
                        };
                        let score = |h: &Holdings| score(&mine, *layer, h);
                        let scores: Vec<usize> = options.iter().map(score).collect();
                        let Some(&best) = scores.iter().max() else {
                            continue;
                        };
                        let tied = scores.iter().filter(|&&s| s == best).count();
                        let gold_best = g
                            .neighbors(pair[0])
                            .iter()
                            .zip(&scores)
                            .any(|(&m, &s)| m == next && s == best);
                        if gold_best {
                            slot.3 += 1.0 / tied as f64;
                        }
                    }
                }
                for pair in gold.windows(2) {
                    let degree = g.neighbors(pair[0]).len();
                    if degree > 0 {
                        sums.1 .0 += 1;
                        sums.1 .1 += 1.0 / degree as f64;
                    }
                }
            }
            Some(sums)
        })
        .collect();
    let steps: usize = per_path.iter().map(|p| p.1 .0).sum();
    let chance: f64 = per_path.iter().map(|p| p.1 .1).sum();
    let ratio = |a: f64, b: usize| if b == 0 { 0.0 } else { a / b as f64 };
    GroundingLayer::ALL
        .iter()
        .enumerate()
        .map(|(li, &layer)| {
            let col = |f: fn(&(usize, f64, f64, f64)) -> f64| -> f64 {
                per_path.iter().filter_map(|p| p.0.get(li)).map(f).sum()
            };
            let instructions = col(|s| s.0 as f64) as usize;
            LayerGrounding {
                layer,
                gold: ratio(col(|s| s.1), instructions),
                random: ratio(col(|s| s.2), instructions),
                next_step_pick: ratio(col(|s| s.3), steps),
                chance: ratio(chance, steps),
            }
        })
        .collect()
}

/// What every viewpoint of a ground truth holds: `structure` gives the annotation panorama's
/// classes, `after` (with detections painted, the default) the captions and detections.
pub fn holdings_of(
    structure: &super::store::GroundTruth,
    after: &super::store::GroundTruth,
    scan: &str,
    node: Node,
) -> Holdings {
    let words = after
        .words(scan, node)
        .map(|w| w.union().into_iter().collect())
        .unwrap_or_default();
    let classes = structure
        .pano(scan, node)
        .map(|p| p.classes_present().into_iter().collect())
        .unwrap_or_default();
    let detections = after
        .detections(scan, node)
        .unwrap_or(&[])
        .iter()
        .filter_map(|d| super::coco::coco(d.class))
        .map(|c| c.mpcat40)
        .filter(|&c| c != 0)
        .collect();
    Holdings {
        words,
        structure: classes,
        detections,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::categories::Categories;
    use crate::observation::store::{GroundTruth, ObsSettings};
    use crate::splits::Split;
    use crate::DataDir;

    /// The synthetic world and its default ground truth.
    fn world() -> (tempfile::TempDir, DataDir, Categories, GroundTruth) {
        let dir = tempfile::tempdir().unwrap();
        crate::synthetic::write(dir.path(), 5).unwrap();
        let data = DataDir::open(dir.path()).unwrap();
        let cats = Categories::load(&data).unwrap();
        let gt = GroundTruth::build(&data, &cats, ObsSettings::default()).unwrap();
        (dir, data, cats, gt)
    }

    #[test]
    fn words_carry_their_caption_id_and_class() {
        let (_dir, _, cats, gt) = world();
        let lexicon = Lexicon::new(&cats);
        let words = instruction_words(
            "Walk past the chairs to the kitchen cabinet.",
            gt.vocab(),
            &lexicon,
        );
        let chair = gt.vocab().id("chair");
        assert!(chair.is_some());
        assert!(words.contains(&Word {
            caption: chair,
            class: Some(3)
        }));
        // "kitchen cabinet" is one phrase of class 7 (cabinet) for both its words.
        assert!(words
            .iter()
            .any(|w| w.class == Some(7) && w.caption == gt.vocab().id("kitchen")));
        assert_eq!(gt.vocab().id("the"), None);
        assert!(words
            .iter()
            .all(|w| w.caption.is_some() || w.class.is_some()));
    }

    #[test]
    fn each_layer_counts_the_words_it_holds_at_the_gold_step() {
        let (_dir, data, cats, gt) = world();
        let graphs = crate::connectivity::load_graphs(
            &data,
            &crate::connectivity::read_scans(&data).unwrap(),
        )
        .unwrap();
        let g = &graphs["synthA"];
        // A start with three or more neighbours; the gold step goes to the first.
        let a = (0..g.len() as Node)
            .find(|&n| g.neighbors(n).len() >= 3)
            .unwrap();
        let b = g.neighbors(a)[0];
        let degree = g.neighbors(a).len() as f64;
        let path = crate::splits::R2rPath {
            scan: "synthA".into(),
            path_id: 1,
            path: vec![g.id(a).to_string(), g.id(b).to_string()],
            heading: 0.0,
            distance: None,
            instructions: vec!["Walk to the chair.".into(), "Go on.".into()],
        };
        let dataset = Dataset::from_paths(Split::ValSeen, vec![path]).unwrap();
        let chair = gt.vocab().id("chair").unwrap();
        // Only b holds the chair: in its captions and in its structure, not in detections.
        let hold = |_: &str, n: Node| {
            if n == b {
                Holdings {
                    words: [chair].into_iter().collect(),
                    structure: [3].into_iter().collect(),
                    detections: ClassSet::default(),
                }
            } else {
                Holdings::default()
            }
        };
        let lexicon = Lexicon::new(&cats);
        let rows = measure(&dataset, &graphs, gt.vocab(), &lexicon, &hold, 7);
        let row = |l| *rows.iter().find(|r| r.layer == l).unwrap();
        for layer in [
            GroundingLayer::Language,
            GroundingLayer::Structure,
            GroundingLayer::All,
        ] {
            let r = row(layer);
            assert_eq!(r.gold, 1.0, "{r:?}");
            // Two instructions, one step each; "Go on." names nothing, so its step is a
            // tie of every neighbour.
            assert!(
                (r.next_step_pick - (1.0 + 1.0 / degree) / 2.0).abs() < 1e-12,
                "{r:?}"
            );
            assert!((r.chance - 1.0 / degree).abs() < 1e-12, "{r:?}");
        }
        let d = row(GroundingLayer::Detections);
        assert_eq!((d.gold, d.random), (0.0, 0.0));
        assert!((d.next_step_pick - 1.0 / degree).abs() < 1e-12, "{d:?}");
        // The same walks again.
        assert_eq!(
            rows,
            measure(&dataset, &graphs, gt.vocab(), &lexicon, &hold, 7)
        );
    }
}
