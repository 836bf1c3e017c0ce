//! The 80 COCO classes that LangNav's DETR detections name, and how each maps to mpcat40.
//!
//! A COCO class maps to the mpcat40 class of the Matterport raw category of the same name
//! (`couch`, `potted plant`, `dining table`, `tv`, `refrigerator`, ... are all raw names
//! of `category_mapping.tsv`; a test on the real data checks every row against it). Classes
//! without a raw category of that name (food, cutlery, vehicles, animals) stay unmapped, and
//! so does `person`: the people DETR finds in these scans are paintings, statues and
//! reflections, not part of the building. `floor` marks the classes whose depth may come
//! from the ground-contact point of their box ([`super::detections`]): classes that stand on
//! the floor and whose contact depth is good enough against the triangulated annotations they
//! match (`vln-bench obs stats`: median error at most 0.5 m and 90th percentile at most 2 m;
//! `docs/decisions/detection-floor-classes.md`).

use crate::categories::Class;

/// One COCO class.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CocoClass {
    /// DETR's name for it.
    pub name: &'static str,
    /// Its mpcat40 class, 0 when unmapped.
    pub mpcat40: Class,
    /// Whether its depth may come from its box's ground-contact point.
    pub floor: bool,
}

const fn c(name: &'static str, mpcat40: Class, floor: bool) -> CocoClass {
    CocoClass {
        name,
        mpcat40,
        floor,
    }
}

/// Number of COCO classes.
pub const NUM_COCO: usize = 80;

/// Every COCO class in COCO's order with its mpcat40 class (0: unmapped) and `floor` flag.
/// Mapped, and `floor`: chair → 3 chair, dining table → 5 table, couch → 10 sofa, bed → 11
/// bed, toilet → 18 toilet, bench → 34 seating, oven → 37 appliances. Mapped, not `floor`:
/// potted plant → 14 plant, sink → 15 sink, tv → 22 tv_monitor; refrigerator, microwave and
/// toaster → 37 appliances; suitcase, bicycle, book, clock, vase, bottle, bowl, cup, laptop,
/// teddy bear, handbag, backpack, umbrella, keyboard, mouse and knife → 39 objects.
/// Everything else, person included, is unmapped.
pub const COCO: [CocoClass; NUM_COCO] = [
    c("person", 0, false),
    c("bicycle", 39, false),
    c("car", 0, false),
    c("motorcycle", 0, false),
    c("airplane", 0, false),
    c("bus", 0, false),
    c("train", 0, false),
    c("truck", 0, false),
    c("boat", 0, false),
    c("traffic light", 0, false),
    c("fire hydrant", 0, false),
    c("stop sign", 0, false),
    c("parking meter", 0, false),
    c("bench", 34, true),
    c("bird", 0, false),
    c("cat", 0, false),
    c("dog", 0, false),
    c("horse", 0, false),
    c("sheep", 0, false),
    c("cow", 0, false),
    c("elephant", 0, false),
    c("bear", 0, false),
    c("zebra", 0, false),
    c("giraffe", 0, false),
    c("backpack", 39, false),
    c("umbrella", 39, false),
    c("handbag", 39, false),
    c("tie", 0, false),
    c("suitcase", 39, false),
    c("frisbee", 0, false),
    c("skis", 0, false),
    c("snowboard", 0, false),
    c("sports ball", 0, false),
    c("kite", 0, false),
    c("baseball bat", 0, false),
    c("baseball glove", 0, false),
    c("skateboard", 0, false),
    c("surfboard", 0, false),
    c("tennis racket", 0, false),
    c("bottle", 39, false),
    c("wine glass", 0, false),
    c("cup", 39, false),
    c("fork", 0, false),
    c("knife", 39, false),
    c("spoon", 0, false),
    c("bowl", 39, false),
    c("banana", 0, false),
    c("apple", 0, false),
    c("sandwich", 0, false),
    c("orange", 0, false),
    c("broccoli", 0, false),
    c("carrot", 0, false),
    c("hot dog", 0, false),
    c("pizza", 0, false),
    c("donut", 0, false),
    c("cake", 0, false),
    c("chair", 3, true),
    c("couch", 10, true),
    c("potted plant", 14, false),
    c("bed", 11, true),
    c("dining table", 5, true),
    c("toilet", 18, true),
    c("tv", 22, false),
    c("laptop", 39, false),
    c("mouse", 39, false),
    c("remote", 0, false),
    c("keyboard", 39, false),
    c("cell phone", 0, false),
    c("microwave", 37, false),
    c("oven", 37, true),
    c("toaster", 37, false),
    c("sink", 15, false),
    c("refrigerator", 37, false),
    c("book", 39, false),
    c("clock", 39, false),
    c("vase", 39, false),
    c("scissors", 0, false),
    c("teddy bear", 39, false),
    c("hair drier", 0, false),
    c("toothbrush", 0, false),
];

/// Index of a COCO class in [`COCO`].
pub type CocoId = u8;

/// The index of DETR's class name in [`COCO`].
pub fn coco_id(name: &str) -> Option<CocoId> {
    COCO.iter()
        .position(|c| c.name == name)
        .and_then(|i| CocoId::try_from(i).ok())
}

/// The class of an index (`None` outside 0..80).
pub fn coco(id: CocoId) -> Option<&'static CocoClass> {
    COCO.get(usize::from(id))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_round_trip() {
        for (i, c) in COCO.iter().enumerate() {
            assert_eq!(coco_id(c.name), Some(i as CocoId), "{}", c.name);
            assert!(c.mpcat40 <= 40);
            assert!(
                !c.floor || c.mpcat40 != 0,
                "{} is placed but unmapped",
                c.name
            );
        }
        assert_eq!(coco_id("sofa"), None);
        assert_eq!(coco(80), None);
    }
}
