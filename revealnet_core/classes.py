"""The eight Scan2CAD benchmark classes used throughout the project (docs/DESIGN.md)."""

CLASS_NAMES = (
    'display',
    'table',
    'bathtub',
    'trashbin',
    'sofa',
    'chair',
    'cabinet',
    'bookshelf',
)
NUM_CLASSES = len(CLASS_NAMES)

# ShapeNet synset id -> class index, in the order of CLASS_NAMES.
SYNSET_TO_CLASS = {
    '03211117': 0,
    '04379243': 1,
    '02808440': 2,
    '02747177': 3,
    '04256520': 4,
    '03001627': 5,
    '02933112': 6,
    '02871439': 7,
}

# Colours (RGB in [0, 1]) used for every visualisation of a class.
CLASS_COLORS = (
    (0.90, 0.10, 0.29),
    (0.24, 0.71, 0.29),
    (0.00, 0.51, 0.78),
    (0.96, 0.51, 0.19),
    (0.57, 0.12, 0.71),
    (1.00, 0.88, 0.10),
    (0.27, 0.94, 0.94),
    (0.94, 0.20, 0.90),
)
