//! The generator's classes and their exact palette colours.
//!
//! Colours are copied from palettes/cam2bev_input_10.csv (camera images) and
//! palettes/cam2bev_bev_9_occl.csv (BEV labels); tests/synth.rs checks every constant here
//! against those files, so the two cannot drift apart.

/// The ten BEV label classes, in palette index order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Class {
    Road = 0,
    Sidewalk = 1,
    Person = 2,
    Car = 3,
    Truck = 4,
    Bus = 5,
    TwoWheeler = 6,
    Obstacle = 7,
    Vegetation = 8,
    Occluded = 9,
}

pub const NUM_CLASSES: usize = 10;

impl Class {
    pub const ALL: [Class; NUM_CLASSES] = [
        Class::Road,
        Class::Sidewalk,
        Class::Person,
        Class::Car,
        Class::Truck,
        Class::Bus,
        Class::TwoWheeler,
        Class::Obstacle,
        Class::Vegetation,
        Class::Occluded,
    ];

    /// Name as in the palette CSVs.
    pub fn name(self) -> &'static str {
        [
            "road",
            "sidewalk",
            "person",
            "car",
            "truck",
            "bus",
            "two-wheeler",
            "obstacle",
            "vegetation",
            "occluded",
        ][self as usize]
    }

    /// The label colour: the first colour the BEV palette lists for the class.
    pub fn bev_color(self) -> [u8; 3] {
        BEV_COLORS[self as usize]
    }

    pub fn index(self) -> usize {
        self as usize
    }
}

/// First colour per class of cam2bev_bev_9_occl.csv, in class order.
pub const BEV_COLORS: [[u8; 3]; NUM_CLASSES] = [
    [128, 64, 128],
    [244, 35, 232],
    [255, 0, 0],
    [0, 0, 142],
    [0, 0, 70],
    [0, 60, 100],
    [220, 20, 60],
    [0, 0, 0],
    [107, 142, 35],
    [150, 150, 150],
];

/// Camera-image colours (cam2bev_input_10.csv). Several source labels share a class; the
/// generator uses them for variety (parking vs sidewalk, wall vs building, terrain vs
/// vegetation), as real segmentations do.
pub mod cam {
    pub const ROAD: [u8; 3] = [128, 64, 128];
    pub const SIDEWALK: [u8; 3] = [244, 35, 232];
    pub const PARKING: [u8; 3] = [250, 170, 160];
    pub const PERSON: [u8; 3] = [255, 0, 0];
    pub const CAR: [u8; 3] = [0, 0, 142];
    pub const TRAILER: [u8; 3] = [0, 0, 110];
    pub const TRUCK: [u8; 3] = [0, 0, 70];
    pub const BUS: [u8; 3] = [0, 60, 100];
    pub const CARAVAN: [u8; 3] = [0, 0, 90];
    pub const RIDER: [u8; 3] = [220, 20, 60];
    pub const MOTORCYCLE: [u8; 3] = [0, 0, 230];
    pub const BICYCLE: [u8; 3] = [119, 11, 32];
    pub const BUILDING: [u8; 3] = [70, 70, 70];
    pub const WALL: [u8; 3] = [102, 102, 156];
    pub const FENCE: [u8; 3] = [190, 153, 153];
    pub const GUARD_RAIL: [u8; 3] = [180, 165, 180];
    pub const POLE: [u8; 3] = [153, 153, 153];
    pub const TRAFFIC_LIGHT: [u8; 3] = [250, 170, 30];
    pub const TRAFFIC_SIGN: [u8; 3] = [220, 220, 0];
    pub const STATIC: [u8; 3] = [0, 0, 0];
    pub const VEGETATION: [u8; 3] = [107, 142, 35];
    pub const TERRAIN: [u8; 3] = [152, 251, 152];
    pub const SKY: [u8; 3] = [70, 130, 180];

    /// Every camera colour the generator can emit, with its input-palette class name.
    pub const ALL: [([u8; 3], &str); 23] = [
        (ROAD, "road"),
        (SIDEWALK, "sidewalk"),
        (PARKING, "sidewalk"),
        (PERSON, "person"),
        (CAR, "car"),
        (TRAILER, "car"),
        (TRUCK, "truck"),
        (BUS, "bus"),
        (CARAVAN, "bus"),
        (RIDER, "two-wheeler"),
        (MOTORCYCLE, "two-wheeler"),
        (BICYCLE, "two-wheeler"),
        (BUILDING, "obstacle"),
        (WALL, "obstacle"),
        (FENCE, "obstacle"),
        (GUARD_RAIL, "obstacle"),
        (POLE, "obstacle"),
        (TRAFFIC_LIGHT, "obstacle"),
        (TRAFFIC_SIGN, "obstacle"),
        (STATIC, "obstacle"),
        (VEGETATION, "vegetation"),
        (TERRAIN, "vegetation"),
        (SKY, "sky"),
    ];
}
