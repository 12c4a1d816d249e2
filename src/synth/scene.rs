//! A synthetic street scene: a flat ground layout (roads with sidewalks and parking bands,
//! parking lots, a background of terrain or vegetation) plus 3D boxes standing on it
//! (road users, buildings, walls, trees, poles).
//!
//! Vehicle frame throughout: x forward, y left, z up, metres, ego vehicle at the origin.
//! A scene is plain data, so a test can build one by hand; [`Scene::random`] draws one
//! from a per-frame RNG.

use glam::DVec2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::classes::{cam, Class};

/// What the ground is made of at a point (the camera colour differs, the class may not).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ground {
    Road,
    Sidewalk,
    Parking,
    Terrain,
    Vegetation,
}

impl Ground {
    pub fn class(self) -> Class {
        match self {
            Ground::Road => Class::Road,
            Ground::Sidewalk | Ground::Parking => Class::Sidewalk,
            Ground::Terrain | Ground::Vegetation => Class::Vegetation,
        }
    }

    pub fn camera_color(self) -> [u8; 3] {
        match self {
            Ground::Road => cam::ROAD,
            Ground::Sidewalk => cam::SIDEWALK,
            Ground::Parking => cam::PARKING,
            Ground::Terrain => cam::TERRAIN,
            Ground::Vegetation => cam::VEGETATION,
        }
    }
}

/// One piece of a road's centreline. Pieces of a road join with matching tangents.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Piece {
    /// Straight from `a` to `b`.
    Line { a: DVec2, b: DVec2 },
    /// Circular arc around `c` of radius `r`, starting at polar angle `a0` and sweeping
    /// `sweep` radians (positive: counter-clockwise).
    Arc {
        c: DVec2,
        r: f64,
        a0: f64,
        sweep: f64,
    },
}

impl Piece {
    pub fn length(&self) -> f64 {
        match *self {
            Piece::Line { a, b } => (b - a).length(),
            Piece::Arc { r, sweep, .. } => r * sweep.abs(),
        }
    }

    /// Point and unit tangent at arclength `s` from the piece's start, offset `d` to the
    /// left of the direction of travel.
    pub fn frame_at(&self, s: f64, d: f64) -> (DVec2, DVec2) {
        match *self {
            Piece::Line { a, b } => {
                let dir = (b - a).normalize();
                let left = dir.perp();
                (a + dir * s + left * d, dir)
            }
            Piece::Arc { c, r, a0, sweep } => {
                let sign = sweep.signum();
                let th = a0 + sign * s / r;
                let radial = DVec2::new(th.cos(), th.sin());
                // Counter-clockwise travel has the centre on its left.
                let pos = c + radial * (r - sign * d);
                (pos, radial.perp() * sign)
            }
        }
    }

    /// Unsigned distance from the centreline, if `p` lies within the piece's extent
    /// (between the normals through its two ends).
    #[inline]
    pub fn lateral(&self, p: DVec2) -> Option<f64> {
        match *self {
            Piece::Line { a, b } => {
                let ab = b - a;
                let len2 = ab.length_squared();
                let ap = p - a;
                let s = ap.dot(ab);
                if s < 0.0 || s > len2 {
                    return None;
                }
                Some((ap.perp_dot(ab)).abs() / len2.sqrt())
            }
            Piece::Arc { c, r, a0, sweep } => {
                let q = p - c;
                let ang = q.y.atan2(q.x);
                let delta = wrap_angle(ang - a0) * sweep.signum();
                // delta in (-pi, pi]; the arc covers [0, |sweep|].
                if delta < 0.0 || delta > sweep.abs() {
                    return None;
                }
                Some((q.length() - r).abs())
            }
        }
    }
}

fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut x = a % two_pi;
    if x <= -std::f64::consts::PI {
        x += two_pi;
    } else if x > std::f64::consts::PI {
        x -= two_pi;
    }
    x
}

/// The bands on one side of a road, from its edge outwards.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Side {
    /// Width of a parking band next to the road (0: none).
    pub parking: f64,
    /// Width of the sidewalk behind it (0: none).
    pub sidewalk: f64,
}

impl Side {
    pub fn width(&self) -> f64 {
        self.parking + self.sidewalk
    }
}

/// A road: a centreline, lanes, and the same bands on both sides.
#[derive(Debug, Clone, PartialEq)]
pub struct Road {
    pub pieces: Vec<Piece>,
    pub lanes: u32,
    pub lane_width: f64,
    pub left: Side,
    pub right: Side,
}

impl Road {
    pub fn half_width(&self) -> f64 {
        self.lanes as f64 * self.lane_width * 0.5
    }

    pub fn length(&self) -> f64 {
        self.pieces.iter().map(Piece::length).sum()
    }

    /// Arclength of the centreline point nearest `p` (to 0.25 m).
    pub fn nearest_s(&self, p: DVec2) -> f64 {
        let len = self.length();
        let steps = (len / 0.25).ceil() as usize;
        let mut best = (f64::INFINITY, 0.0);
        for k in 0..=steps {
            let s = len * k as f64 / steps.max(1) as f64;
            let d = (self.frame_at(s, 0.0).0 - p).length_squared();
            if d < best.0 {
                best = (d, s);
            }
        }
        best.1
    }

    /// A `len` x `wid` rectangle centred at arclength `s`, offset `d`, aligned with the road.
    pub fn rect_at(&self, s: f64, d: f64, len: f64, wid: f64) -> Rect {
        let (center, t) = self.frame_at(s, d);
        Rect::new(center, t.y.atan2(t.x), len * 0.5, wid * 0.5)
    }

    /// Point and unit tangent at arclength `s` along the whole road (clamped to it),
    /// offset `d` to the left.
    pub fn frame_at(&self, s: f64, d: f64) -> (DVec2, DVec2) {
        let mut s = s.max(0.0);
        for (i, piece) in self.pieces.iter().enumerate() {
            let len = piece.length();
            if s <= len || i + 1 == self.pieces.len() {
                return piece.frame_at(s.min(len), d);
            }
            s -= len;
        }
        (DVec2::ZERO, DVec2::X)
    }

    /// Ground at `p` as far as this road decides it (None: not on it or its bands). Road
    /// wins over the bands, parking over sidewalk where pieces overlap.
    #[inline]
    fn ground_at(&self, p: DVec2) -> Option<Ground> {
        let hw = self.half_width();
        let mut best: Option<Ground> = None;
        for piece in &self.pieces {
            let Some(d) = piece.lateral(p) else { continue };
            if d <= hw {
                return Some(Ground::Road);
            }
            let side = self.side_of(piece, p);
            let e = d - hw;
            if e <= side.parking {
                best = Some(Ground::Parking);
            } else if e <= side.width() && best.is_none() {
                best = Some(Ground::Sidewalk);
            }
        }
        best
    }

    /// The bands on the side of `piece` where `p` lies.
    fn side_of(&self, piece: &Piece, p: DVec2) -> Side {
        let left = match *piece {
            Piece::Line { a, b } => (b - a).perp_dot(p - a) > 0.0,
            Piece::Arc { c, r, sweep, .. } => ((p - c).length() < r) == (sweep > 0.0),
        };
        if left {
            self.left
        } else {
            self.right
        }
    }
}

/// An oriented rectangle on the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    pub center: DVec2,
    pub yaw: f64,
    pub half_len: f64,
    pub half_wid: f64,
}

impl Rect {
    pub const fn new(center: DVec2, yaw: f64, half_len: f64, half_wid: f64) -> Rect {
        Rect {
            center,
            yaw,
            half_len,
            half_wid,
        }
    }

    #[inline]
    pub fn to_local(&self, p: DVec2) -> DVec2 {
        let (s, c) = self.yaw.sin_cos();
        let q = p - self.center;
        DVec2::new(c * q.x + s * q.y, -s * q.x + c * q.y)
    }

    #[inline]
    pub fn contains(&self, p: DVec2) -> bool {
        let l = self.to_local(p);
        l.x.abs() <= self.half_len && l.y.abs() <= self.half_wid
    }

    pub fn corners(&self) -> [DVec2; 4] {
        let (s, c) = self.yaw.sin_cos();
        let ax = DVec2::new(c, s) * self.half_len;
        let ay = DVec2::new(-s, c) * self.half_wid;
        [
            self.center + ax + ay,
            self.center + ax - ay,
            self.center - ax - ay,
            self.center - ax + ay,
        ]
    }

    /// Separating-axis test for two oriented rectangles, grown by `margin` metres.
    pub fn overlaps(&self, other: &Rect, margin: f64) -> bool {
        let axes = [
            DVec2::from_angle(self.yaw),
            DVec2::from_angle(self.yaw).perp(),
            DVec2::from_angle(other.yaw),
            DVec2::from_angle(other.yaw).perp(),
        ];
        let d = other.center - self.center;
        for axis in axes {
            let ra = self.radius_along(axis) + margin;
            let rb = other.radius_along(axis);
            if d.dot(axis).abs() > ra + rb {
                return false;
            }
        }
        true
    }

    fn radius_along(&self, axis: DVec2) -> f64 {
        let u = DVec2::from_angle(self.yaw);
        self.half_len * u.dot(axis).abs() + self.half_wid * u.perp().dot(axis).abs()
    }
}

/// A box standing on (or floating above) the ground: footprint `rect`, from height `z0`
/// to `z1`. Boxes of one `group` are parts of one thing (a rider on a bicycle, a tree's
/// trunk and crown): they never occlude each other's cells.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Object {
    pub rect: Rect,
    pub z0: f64,
    pub z1: f64,
    pub class: Class,
    pub color: [u8; 3],
    pub group: u32,
}

/// A whole scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub roads: Vec<Road>,
    /// Parking lots (ground class sidewalk, as Cam2BEV folds parking into it).
    pub lots: Vec<Rect>,
    /// The ground wherever no road, band or lot is.
    pub background: Ground,
    pub objects: Vec<Object>,
    /// The ego vehicle's footprint: drawn as `car` in the label, never occluded, and not
    /// part of the camera images or the ray casts (the cameras sit on it).
    pub ego: Option<Rect>,
}

/// The ego vehicle of the 1_FRLR rig: 4.5 m x 1.9 m, centred between the front (x = 1.7)
/// and rear (x = -0.6) camera mounts.
pub const EGO: Rect = Rect::new(DVec2::new(0.55, 0.0), 0.0, 2.25, 0.95);

impl Scene {
    /// An empty scene: `background` everywhere, no objects, no ego.
    pub fn empty(background: Ground) -> Scene {
        Scene {
            roads: Vec::new(),
            lots: Vec::new(),
            background,
            objects: Vec::new(),
            ego: None,
        }
    }

    /// Ground at a point.
    #[inline]
    pub fn ground_at(&self, p: DVec2) -> Ground {
        let mut best: Option<Ground> = None;
        for road in &self.roads {
            match road.ground_at(p) {
                Some(Ground::Road) => return Ground::Road,
                Some(g) if best.is_none() || g == Ground::Parking => best = Some(g),
                _ => {}
            }
        }
        if let Some(g) = best {
            return g;
        }
        if self.lots.iter().any(|l| l.contains(p)) {
            return Ground::Parking;
        }
        self.background
    }

    /// The scene of frame `index` of a dataset with seed `seed`. Each frame has its own
    /// RNG stream, so frames can be made in any order, on any thread.
    pub fn random(seed: u64, index: u64) -> Scene {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(index);
        Builder::new(&mut rng).build()
    }
}

/// Sizes (length, width, height) in metres of the road users, as drawn ranges.
struct Dims {
    len: (f64, f64),
    wid: (f64, f64),
    hgt: (f64, f64),
}

impl Dims {
    const fn new(len: (f64, f64), wid: (f64, f64), hgt: (f64, f64)) -> Dims {
        Dims { len, wid, hgt }
    }
}

const CAR: Dims = Dims::new((3.8, 5.0), (1.7, 2.0), (1.4, 1.7));
const VAN: Dims = Dims::new((4.8, 5.8), (1.9, 2.1), (1.9, 2.4));
const TRUCK: Dims = Dims::new((6.5, 10.0), (2.3, 2.55), (2.9, 3.6));
const BUS: Dims = Dims::new((10.5, 13.0), (2.45, 2.55), (3.0, 3.4));

/// Half the side of the square, around the ego vehicle, in which road users and
/// roadside objects are placed: covers the BEV (70.6 m x 44.2 m for 1_FRLR) and what
/// the cameras see beyond it.
const PLACE_RADIUS: f64 = 55.0;

/// Length of road drawn before and after the ego (well beyond what any camera resolves).
const FAR: f64 = 220.0;

struct Builder<'a> {
    rng: &'a mut ChaCha8Rng,
    scene: Scene,
    /// Footprints reserved so far (objects and the ego), for overlap rejection.
    taken: Vec<Rect>,
    /// Area beside the ego kept free of vehicles in some frames: a vehicle right beside
    /// the cameras hides most of a side view, and a dataset of only such frames teaches
    /// little.
    clear: Option<Rect>,
    next_group: u32,
}

impl<'a> Builder<'a> {
    fn new(rng: &'a mut ChaCha8Rng) -> Self {
        let background = if rng.random_bool(0.3) {
            Ground::Vegetation
        } else {
            Ground::Terrain
        };
        Builder {
            rng,
            scene: Scene {
                roads: Vec::new(),
                lots: Vec::new(),
                background,
                objects: Vec::new(),
                ego: Some(EGO),
            },
            taken: vec![grow(EGO, 0.6)],
            clear: None,
            next_group: 0,
        }
    }

    fn u(&mut self, lo: f64, hi: f64) -> f64 {
        if hi <= lo {
            return lo;
        }
        self.rng.random_range(lo..hi)
    }

    fn chance(&mut self, p: f64) -> bool {
        self.rng.random_bool(p.clamp(0.0, 1.0))
    }

    fn side(&mut self, urban: bool) -> Side {
        let sidewalk = if urban || self.chance(0.7) {
            self.u(1.5, 4.0)
        } else {
            0.0
        };
        let parking = if sidewalk > 0.0 && self.chance(0.3) {
            self.u(2.2, 2.6)
        } else {
            0.0
        };
        Side { parking, sidewalk }
    }

    fn build(mut self) -> Scene {
        let urban = self.chance(0.65);
        if self.chance(0.6) {
            self.clear = Some(Rect::new(DVec2::new(0.5, 0.0), 0.0, 7.0, 6.0));
        }
        // Main road: the ego drives in one of the right-hand lanes.
        let lanes = *[2u32, 2, 3, 4, 4]
            .get(self.rng.random_range(0..5))
            .unwrap_or(&2);
        let lane_width = self.u(2.9, 3.7);
        let hw = lanes as f64 * lane_width * 0.5;
        let right_lanes = lanes.div_ceil(2).max(1);
        let ego_lane = self.rng.random_range(0..right_lanes);
        let ego_off = -hw + (ego_lane as f64 + 0.5) * lane_width + self.u(-0.25, 0.25);
        let heading = self.u(-6f64, 6f64).to_radians();
        let dir = DVec2::from_angle(heading);
        let left = dir.perp();
        // Centreline point beside the ego.
        let c0 = -left * ego_off;
        let far = FAR;
        let layout = self.rng.random_range(0..100);
        let mut main_pieces = Vec::new();
        if layout < 18 {
            // Curve ahead: straight up to s0, an arc, straight again.
            let s0 = self.u(4.0, 30.0);
            let r = self.u(18.0, 60.0);
            let turn =
                self.u(45f64, 90f64).to_radians() * if self.chance(0.5) { 1.0 } else { -1.0 };
            let start = c0 + dir * s0;
            main_pieces.push(Piece::Line {
                a: c0 - dir * far,
                b: start,
            });
            // Centre of the arc on the side the road turns to.
            let c = start + left * r * turn.signum();
            let a0 = (start - c).y.atan2((start - c).x);
            let arc = Piece::Arc {
                c,
                r,
                a0,
                sweep: turn,
            };
            let (end, end_dir) = arc.frame_at(arc.length(), 0.0);
            main_pieces.push(arc);
            main_pieces.push(Piece::Line {
                a: end,
                b: end + end_dir * far,
            });
        } else {
            main_pieces.push(Piece::Line {
                a: c0 - dir * far,
                b: c0 + dir * far,
            });
        }
        let main = Road {
            pieces: main_pieces,
            lanes,
            lane_width,
            left: self.side(urban),
            right: self.side(urban),
        };
        self.scene.roads.push(main);
        // Crossings (a road through) and T-junctions (a road to one side).
        if (18..70).contains(&layout) {
            let s_cross = self.u(-25.0, 30.0);
            let angle = heading + (90f64 + self.u(-20.0, 20.0)).to_radians();
            let cdir = DVec2::from_angle(angle);
            let centre = c0 + dir * s_cross;
            let lanes2 = *[2u32, 2, 4].get(self.rng.random_range(0..3)).unwrap_or(&2);
            let lw2 = self.u(2.8, 3.6);
            let piece = if layout < 48 {
                Piece::Line {
                    a: centre - cdir * far,
                    b: centre + cdir * far,
                }
            } else {
                let sign = if self.chance(0.5) { 1.0 } else { -1.0 };
                Piece::Line {
                    a: centre,
                    b: centre + cdir * far * sign,
                }
            };
            let side_l = self.side(urban);
            let side_r = self.side(urban);
            self.scene.roads.push(Road {
                pieces: vec![piece],
                lanes: lanes2,
                lane_width: lw2,
                left: side_l,
                right: side_r,
            });
        }

        if self.chance(0.3) {
            self.parking_lot();
        }
        self.roadside(urban);
        self.traffic();
        self.parked_cars();
        self.pedestrians();
        self.two_wheelers();
        self.scene
    }

    fn group(&mut self) -> u32 {
        self.next_group += 1;
        self.next_group
    }

    fn in_range(p: DVec2) -> bool {
        p.x.abs() <= PLACE_RADIUS && p.y.abs() <= PLACE_RADIUS
    }

    /// Reserves `rect` if it overlaps nothing taken (with `margin`); returns success.
    fn reserve(&mut self, rect: Rect, margin: f64) -> bool {
        if self.taken.iter().any(|t| t.overlaps(&rect, margin)) {
            return false;
        }
        self.taken.push(rect);
        true
    }

    fn push(&mut self, rect: Rect, z0: f64, z1: f64, class: Class, color: [u8; 3], group: u32) {
        self.scene.objects.push(Object {
            rect,
            z0,
            z1,
            class,
            color,
            group,
        });
    }

    /// True if the footprint's corners, edge midpoints and centre all lie on ground that
    /// nothing but off-road objects use (terrain or vegetation).
    fn off_road(&self, rect: &Rect) -> bool {
        let c = rect.corners();
        let mut pts = vec![rect.center];
        for i in 0..4 {
            pts.push(c[i]);
            pts.push((c[i] + c[(i + 1) % 4]) * 0.5);
        }
        pts.iter().all(|&p| {
            matches!(
                self.scene.ground_at(p),
                Ground::Terrain | Ground::Vegetation
            )
        })
    }

    /// Arclength of the main road's point nearest the ego (its first piece starts [`FAR`]
    /// metres behind it).
    fn ego_s(&self) -> f64 {
        FAR
    }

    fn parking_lot(&mut self) {
        let road = self.scene.roads[0].clone();
        let left = self.chance(0.5);
        let side = if left { road.left } else { road.right };
        let depth = self.u(12.0, 22.0);
        let len = self.u(15.0, 35.0);
        let s = self.ego_s() + self.u(-25.0, 25.0);
        let off = road.half_width() + side.width() + depth * 0.5 + 0.2;
        let lot = road.rect_at(s, if left { off } else { -off }, len, depth);
        self.scene.lots.push(lot);
        // Parked cars in rows across the lot, nose to the road.
        let rows = ((depth - 1.0) / 5.5).floor().max(1.0) as i32;
        let slots = (len / 2.6).floor() as i32;
        let (sn, cs) = lot.yaw.sin_cos();
        let ax = DVec2::new(cs, sn);
        let ay = ax.perp();
        for row in 0..rows {
            let ly = -lot.half_wid + 3.0 + row as f64 * 5.5;
            for k in 0..slots {
                if !self.chance(0.6) {
                    continue;
                }
                let lx = -lot.half_len + 1.3 + k as f64 * 2.6;
                let center = lot.center + ax * lx + ay * ly;
                let dims = if self.chance(0.15) { VAN } else { CAR };
                let l = self.u(dims.len.0, dims.len.1.min(5.0));
                let w = self.u(dims.wid.0, dims.wid.1);
                let h = self.u(dims.hgt.0, dims.hgt.1);
                let rect = Rect::new(
                    center,
                    lot.yaw + std::f64::consts::FRAC_PI_2 + self.u(-0.05, 0.05),
                    l * 0.5,
                    w * 0.5,
                );
                if Self::in_range(center) && self.reserve(rect, 0.1) {
                    let g = self.group();
                    self.push(rect, 0.0, h, Class::Car, cam::CAR, g);
                }
            }
        }
    }

    /// Buildings, walls, fences, hedges, trees and poles along both sides of every road.
    fn roadside(&mut self, urban: bool) {
        let roads = self.scene.roads.clone();
        for road in &roads {
            let len = road.length();
            for left in [true, false] {
                let side = if left { road.left } else { road.right };
                let sgn = if left { 1.0 } else { -1.0 };
                let edge = road.half_width() + side.width();
                let curb = road.half_width() + side.parking;
                let mut s = 0.0;
                while s < len {
                    let (p, _) = road.frame_at(s, 0.0);
                    if !Self::in_range(p) {
                        s += 10.0;
                        continue;
                    }
                    let kind = self.rng.random_range(0..100);
                    let kind = if urban { kind } else { kind / 2 + 50 };
                    let seg_len;
                    if kind < 35 {
                        // Building, often behind a front yard.
                        let front = self.u(8.0, 25.0);
                        let depth = self.u(8.0, 18.0);
                        let height = self.u(5.0, 18.0);
                        let setback = if self.chance(0.5) {
                            self.u(0.3, 2.0)
                        } else {
                            self.u(2.0, 10.0)
                        };
                        let off = edge + setback + depth * 0.5;
                        let rect = road.rect_at(s + front * 0.5, sgn * off, front, depth);
                        if self.off_road(&rect) && self.reserve(rect, 0.2) {
                            let color = if self.chance(0.85) {
                                cam::BUILDING
                            } else {
                                cam::WALL
                            };
                            let g = self.group();
                            self.push(rect, 0.0, height, Class::Obstacle, color, g);
                        }
                        seg_len = front + self.u(1.0, 8.0);
                    } else if kind < 50 {
                        // Wall, fence or guard rail along the back of the sidewalk.
                        let l = self.u(5.0, 20.0);
                        let (color, h, thick) = match self.rng.random_range(0..3) {
                            0 => (cam::WALL, self.u(1.0, 2.5), 0.3),
                            1 => (cam::FENCE, self.u(1.0, 2.0), 0.15),
                            _ => (cam::GUARD_RAIL, self.u(0.7, 1.0), 0.2),
                        };
                        let off = edge + 0.3 + thick;
                        let rect = road.rect_at(s + l * 0.5, sgn * off, l, thick);
                        if self.off_road(&rect) && self.reserve(rect, 0.05) {
                            let g = self.group();
                            self.push(rect, 0.0, h, Class::Obstacle, color, g);
                        }
                        seg_len = l + self.u(0.5, 6.0);
                    } else if kind < 62 {
                        // Hedge.
                        let l = self.u(4.0, 15.0);
                        let w = self.u(0.8, 1.6);
                        let h = self.u(0.6, 1.6);
                        let off = edge + 0.3 + w * 0.5 + self.u(0.0, 2.0);
                        let rect = road.rect_at(s + l * 0.5, sgn * off, l, w);
                        if self.off_road(&rect) && self.reserve(rect, 0.05) {
                            let g = self.group();
                            self.push(rect, 0.0, h, Class::Vegetation, cam::VEGETATION, g);
                        }
                        seg_len = l + self.u(0.5, 5.0);
                    } else if kind < 80 {
                        // A tree: trunk and crown, behind the sidewalk or on a wide one.
                        let crown = self.u(2.5, 5.5);
                        let on_walk = side.sidewalk > 3.0 && self.chance(0.5);
                        let off = if on_walk {
                            curb + side.sidewalk * 0.5
                        } else {
                            edge + crown * 0.5 + self.u(0.3, 3.0)
                        };
                        let (c, t) = road.frame_at(s, sgn * off);
                        let yaw = t.y.atan2(t.x) + self.u(0.0, 1.5);
                        let trunk = Rect::new(c, yaw, 0.18, 0.18);
                        let base = self.u(2.2, 3.5);
                        let top = base + self.u(2.5, 6.0);
                        let crown_rect = Rect::new(c, yaw, crown * 0.5, crown * 0.5);
                        let ok_ground = on_walk || self.off_road(&trunk);
                        if ok_ground && self.reserve(trunk, 0.3) {
                            let g = self.group();
                            self.push(trunk, 0.0, base, Class::Vegetation, cam::VEGETATION, g);
                            self.push(crown_rect, base, top, Class::Vegetation, cam::VEGETATION, g);
                        }
                        seg_len = self.u(5.0, 12.0);
                    } else if kind < 88 {
                        // Pole, traffic sign or traffic light at the curb.
                        let off = curb + 0.4;
                        let (c, t) = road.frame_at(s, sgn * off);
                        let yaw = t.y.atan2(t.x);
                        let pole = Rect::new(c, yaw, 0.1, 0.1);
                        let h = self.u(2.5, 6.0);
                        if side.sidewalk > 0.0 && self.reserve(pole, 0.3) {
                            let g = self.group();
                            self.push(pole, 0.0, h, Class::Obstacle, cam::POLE, g);
                            let head = self.rng.random_range(0..3);
                            if head > 0 {
                                let color = if head == 1 {
                                    cam::TRAFFIC_SIGN
                                } else {
                                    cam::TRAFFIC_LIGHT
                                };
                                let plate =
                                    Rect::new(c, yaw + std::f64::consts::FRAC_PI_2, 0.35, 0.06);
                                self.push(plate, h - 0.8, h, Class::Obstacle, color, g);
                            }
                        }
                        seg_len = self.u(3.0, 10.0);
                    } else {
                        // Open ground.
                        seg_len = self.u(5.0, 25.0);
                    }
                    s += seg_len.max(1.0);
                }
            }
        }
    }

    /// Places a road user of size `dims` at arclength `s`, lateral offset `d` on `road`.
    fn vehicle(
        &mut self,
        road: &Road,
        s: f64,
        d: f64,
        class: Class,
        dims: &Dims,
        color: [u8; 3],
    ) -> Option<f64> {
        let l = self.u(dims.len.0, dims.len.1);
        let w = self.u(dims.wid.0, dims.wid.1);
        let h = self.u(dims.hgt.0, dims.hgt.1);
        let (c, t) = road.frame_at(s + l * 0.5, d);
        if !Self::in_range(c) {
            return None;
        }
        let yaw = t.y.atan2(t.x) + self.u(-0.04, 0.04);
        let rect = Rect::new(c, yaw, l * 0.5, w * 0.5);
        if self.clear.is_some_and(|z| z.overlaps(&rect, 0.0)) {
            return None;
        }
        if self.reserve(rect, 0.3) {
            let g = self.group();
            self.push(rect, 0.0, h, class, color, g);
            Some(l)
        } else {
            None
        }
    }

    /// `a` with probability `p`, else `b`.
    fn either<T>(&mut self, p: f64, a: T, b: T) -> T {
        if self.chance(p) {
            a
        } else {
            b
        }
    }

    fn random_vehicle(&mut self) -> (Class, &'static Dims, [u8; 3]) {
        let r = self.rng.random_range(0..100);
        match r {
            0..=66 => (Class::Car, &CAR, cam::CAR),
            67..=74 => (Class::Car, &VAN, self.either(0.5, cam::CAR, cam::TRAILER)),
            75..=86 => (Class::Truck, &TRUCK, cam::TRUCK),
            _ => (Class::Bus, &BUS, self.either(0.8, cam::BUS, cam::CARAVAN)),
        }
    }

    /// Moving traffic in every lane of every road.
    fn traffic(&mut self) {
        let roads = self.scene.roads.clone();
        let density = self.u(0.1, 0.5);
        for (ri, road) in roads.iter().enumerate() {
            let len = road.length();
            for lane in 0..road.lanes {
                let d = -road.half_width() + (lane as f64 + 0.5) * road.lane_width;
                let mut s = if ri == 0 {
                    self.ego_s() - PLACE_RADIUS
                } else {
                    0.0
                };
                let end = if ri == 0 {
                    self.ego_s() + PLACE_RADIUS
                } else {
                    len
                };
                // The first gap is short so that some vehicles come close to the ego.
                s += self.u(0.0, 10.0);
                while s < end {
                    let (p, _) = road.frame_at(s, d);
                    if !Self::in_range(p) {
                        s += 5.0;
                        continue;
                    }
                    let placed = if self.chance(density) {
                        let (class, dims, color) = self.random_vehicle();
                        let jitter = self.u(-0.3, 0.3);
                        self.vehicle(road, s, d + jitter, class, dims, color)
                    } else {
                        None
                    };
                    s += placed.unwrap_or(0.0) + self.u(5.0, 30.0);
                }
            }
        }
    }

    /// Parked cars (and some vans and trucks) on the parking bands.
    fn parked_cars(&mut self) {
        let roads = self.scene.roads.clone();
        for road in &roads {
            for left in [true, false] {
                let side = if left { road.left } else { road.right };
                if side.parking <= 0.0 {
                    continue;
                }
                let d = (road.half_width() + side.parking * 0.5) * if left { 1.0 } else { -1.0 };
                let mut s = 0.0;
                let len = road.length();
                while s < len {
                    let (p, _) = road.frame_at(s, d);
                    if !Self::in_range(p) {
                        s += 5.0;
                        continue;
                    }
                    let mut step = self.u(0.8, 2.0);
                    if self.chance(0.45) {
                        let r = self.rng.random_range(0..100);
                        let (class, dims, color) = match r {
                            0..=84 => (Class::Car, &CAR, cam::CAR),
                            85..=93 => (Class::Car, &VAN, cam::TRAILER),
                            _ => (Class::Truck, &TRUCK, cam::TRUCK),
                        };
                        let dims = Dims {
                            len: dims.len,
                            wid: (dims.wid.0, dims.wid.1.min(side.parking)),
                            hgt: dims.hgt,
                        };
                        if let Some(l) = self.vehicle(road, s, d, class, &dims, color) {
                            step += l;
                        } else {
                            step += 4.0;
                        }
                    } else {
                        step += 5.0;
                    }
                    s += step;
                }
            }
        }
    }

    // 3.14, not PI: the value is part of every seeded dataset (changing it moves each person).
    #[allow(clippy::approx_constant)]
    fn person_at(&mut self, c: DVec2) -> bool {
        let w = self.u(0.4, 0.65);
        let h = self.u(1.5, 1.95);
        let rect = Rect::new(c, self.u(0.0, 3.14), w * 0.5, w * 0.4);
        if Self::in_range(c) && self.reserve(rect, 0.1) {
            let g = self.group();
            self.push(rect, 0.0, h, Class::Person, cam::PERSON, g);
            true
        } else {
            false
        }
    }

    /// Persons on sidewalks (some in small groups) and a few crossing the road.
    fn pedestrians(&mut self) {
        let roads = self.scene.roads.clone();
        let n = self.rng.random_range(4..16);
        for _ in 0..n {
            let road = &roads[self.rng.random_range(0..roads.len())];
            let left = self.chance(0.5);
            let side = if left { road.left } else { road.right };
            let sgn = if left { 1.0 } else { -1.0 };
            let s = road.nearest_s(DVec2::ZERO) + self.u(-32.0, 32.0);
            let on_road = side.sidewalk <= 0.0 || self.chance(0.12);
            let d = if on_road {
                self.u(-road.half_width(), road.half_width())
            } else {
                let curb = road.half_width() + side.parking;
                sgn * (curb + self.u(0.3, (side.sidewalk - 0.3).max(0.4)))
            };
            let (c, t) = road.frame_at(s, d);
            if self.person_at(c) && self.chance(0.35) {
                // A companion walking beside.
                let (along, across) = (self.u(0.7, 1.2), self.u(-0.3, 0.3));
                let _ = self.person_at(c + t * along + t.perp() * across);
            }
        }
    }

    /// Bicycles and motorcycles: ridden at the right edge of lanes, parked on sidewalks.
    fn two_wheelers(&mut self) {
        let roads = self.scene.roads.clone();
        let n = self.rng.random_range(1..5);
        for _ in 0..n {
            let road = &roads[self.rng.random_range(0..roads.len())];
            let s = road.nearest_s(DVec2::ZERO) + self.u(-32.0, 32.0);
            let ridden = self.chance(0.7);
            let left = self.chance(0.5);
            let side = if left { road.left } else { road.right };
            let sgn = if left { 1.0 } else { -1.0 };
            let d = if ridden || side.sidewalk <= 0.0 {
                sgn * (road.half_width() - 0.6)
            } else {
                sgn * (road.half_width() + side.parking + self.u(0.5, side.sidewalk.max(0.6)))
            };
            let motor = self.chance(0.4);
            let (len, color) = if motor {
                (self.u(1.9, 2.3), cam::MOTORCYCLE)
            } else {
                (self.u(1.6, 1.9), cam::BICYCLE)
            };
            let rect = road.rect_at(s, d, len, 0.7);
            if Self::in_range(rect.center) && self.reserve(rect, 0.2) {
                let g = self.group();
                let frame_h = if motor { 1.15 } else { 1.05 };
                self.push(rect, 0.0, frame_h, Class::TwoWheeler, color, g);
                if ridden {
                    let rider = Rect::new(rect.center, rect.yaw, 0.3, 0.25);
                    let top = frame_h + self.u(0.65, 0.8);
                    self.push(rider, frame_h - 0.3, top, Class::TwoWheeler, cam::RIDER, g);
                }
            }
        }
    }
}

fn grow(r: Rect, m: f64) -> Rect {
    Rect {
        half_len: r.half_len + m,
        half_wid: r.half_wid + m,
        ..r
    }
}
