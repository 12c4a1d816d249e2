//! Ray casting a [`Scene`] into the rig's camera images and its BEV label.
//!
//! Camera pixel: the nearest of (object boxes, the ground plane z = 0, sky) along the ray
//! through the pixel centre. BEV cell: the top-down class (the highest object whose
//! footprint holds the cell centre, else the ground), then visibility: the cell is seen
//! when, for at least one camera, its target point projects inside that camera's image
//! (in front of it) and the segment from the camera centre to the target crosses no box
//! of another object. The target is the ground point for ground cells and the point on
//! the object's top face for object cells. Cells nobody sees are `occluded`; the ego
//! vehicle's footprint stays `car`.
//!
//! Broad phase: per camera and frame, every box gets the bounding rectangle of its
//! projected corners; both the image pass and the visibility pass only test the boxes
//! whose rectangle holds the pixel (the segment to a target lies on the ray through the
//! target's pixel, so the same rectangles serve both).

use glam::{DMat3, DVec2, DVec3};
use image::RgbImage;

use super::classes::{cam, Class, NUM_CLASSES};
use super::photo::{object_albedo, Hit, Lighting};
use super::scene::{Ground, Object, Scene};
use crate::bev::geometry::{BevGrid, CameraModel};
use crate::bev::rig::Rig;
use crate::{Error, Result};

/// One frame's images: the cameras in rig order, the BEV label with occlusion, and (only
/// when asked for) photo-like renders of the cameras in rig order.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameImages {
    pub cameras: Vec<RgbImage>,
    pub bev: RgbImage,
    pub rgb: Vec<RgbImage>,
}

impl FrameImages {
    /// Label pixels per class (index = [`Class`] index).
    pub fn class_counts(&self) -> [u64; NUM_CLASSES] {
        let mut counts = [0u64; NUM_CLASSES];
        for px in self.bev.pixels() {
            if let Some(c) = Class::ALL.iter().find(|c| c.bev_color() == px.0) {
                counts[c.index()] += 1;
            }
        }
        counts
    }
}

/// A camera, prepared for casting.
#[derive(Debug, Clone)]
struct CamGeom {
    width: usize,
    height: usize,
    center: DVec3,
    /// Pixel (u, v, 1) -> ray direction in the vehicle frame (Rᵀ K⁻¹, not normalised).
    pix_to_dir: DMat3,
    /// P = K [R | t], row-major.
    proj: [[f64; 4]; 3],
}

/// Renders scenes for one rig. Build once, render many frames (from any thread).
#[derive(Debug, Clone)]
pub struct Renderer {
    cams: Vec<CamGeom>,
    names: Vec<String>,
    grid: BevGrid,
}

/// A box in its own frame: the camera-independent part of the ray test.
#[derive(Debug, Clone, Copy)]
struct Boxed {
    center: DVec2,
    cos: f64,
    sin: f64,
    hi: [f64; 3],
    lo: [f64; 3],
    group: u32,
    color: [u8; 3],
}

impl Boxed {
    fn new(o: &Object) -> Boxed {
        let (sin, cos) = o.rect.yaw.sin_cos();
        Boxed {
            center: o.rect.center,
            cos,
            sin,
            lo: [-o.rect.half_len, -o.rect.half_wid, o.z0],
            hi: [o.rect.half_len, o.rect.half_wid, o.z1],
            group: o.group,
            color: o.color,
        }
    }

    #[inline]
    fn local_point(&self, p: DVec3) -> [f64; 3] {
        let q = DVec2::new(p.x, p.y) - self.center;
        [
            self.cos * q.x + self.sin * q.y,
            -self.sin * q.x + self.cos * q.y,
            p.z,
        ]
    }

    #[inline]
    fn local_dir(&self, d: DVec3) -> [f64; 3] {
        [
            self.cos * d.x + self.sin * d.y,
            -self.sin * d.x + self.cos * d.y,
            d.z,
        ]
    }
}

/// Slab test: the parameter interval (t_near, t_far) of the line o + t·d inside the box;
/// empty (near > far) when it misses.
#[inline(always)]
fn slab(o: &[f64; 3], d: &[f64; 3], lo: &[f64; 3], hi: &[f64; 3]) -> (f64, f64) {
    let (tn, tf, _) = slab_axis(o, d, lo, hi);
    (tn, tf)
}

/// [`slab`], plus the axis of the face where the line enters the box.
#[inline(always)]
fn slab_axis(o: &[f64; 3], d: &[f64; 3], lo: &[f64; 3], hi: &[f64; 3]) -> (f64, f64, usize) {
    let mut tn = f64::NEG_INFINITY;
    let mut tf = f64::INFINITY;
    let mut axis = 0;
    for a in 0..3 {
        if d[a] != 0.0 {
            let inv = 1.0 / d[a];
            let t1 = (lo[a] - o[a]) * inv;
            let t2 = (hi[a] - o[a]) * inv;
            let near = t1.min(t2);
            if near > tn {
                tn = near;
                axis = a;
            }
            tf = tf.min(t1.max(t2));
        } else if o[a] < lo[a] || o[a] > hi[a] {
            return (f64::INFINITY, f64::NEG_INFINITY, 0);
        }
    }
    (tn, tf, axis)
}

/// Tolerance (in segment parameter) below which a segment only touches a box.
const SEG_EPS: f64 = 1e-9;

/// Per camera and frame: which boxes can cover which pixels.
struct Culled {
    /// Camera centre in each box's frame.
    origin: Vec<[f64; 3]>,
    /// Column range (pixel units, margin included) of each box.
    u_range: Vec<(f64, f64)>,
    /// Row `v` holds the boxes `idx[row_start[v]..row_start[v + 1]]`.
    row_start: Vec<u32>,
    idx: Vec<u32>,
}

impl Culled {
    fn new(cam: &CamGeom, boxes: &[Boxed], objects: &[Object]) -> Culled {
        let (w, h) = (cam.width as f64, cam.height as f64);
        let mut u_range = vec![(0.0, -1.0); boxes.len()];
        let mut rows: Vec<(usize, usize)> = vec![(1, 0); boxes.len()];
        let origin: Vec<[f64; 3]> = boxes.iter().map(|b| b.local_point(cam.center)).collect();
        for (i, o) in objects.iter().enumerate() {
            let mut umin = f64::INFINITY;
            let mut umax = f64::NEG_INFINITY;
            let mut vmin = f64::INFINITY;
            let mut vmax = f64::NEG_INFINITY;
            let mut in_front = 0;
            let mut behind = 0;
            for c in o.rect.corners() {
                for z in [o.z0, o.z1] {
                    let q = project_h(&cam.proj, DVec3::new(c.x, c.y, z));
                    if q.z > 1e-6 {
                        in_front += 1;
                        let (u, v) = (q.x / q.z, q.y / q.z);
                        umin = umin.min(u);
                        umax = umax.max(u);
                        vmin = vmin.min(v);
                        vmax = vmax.max(v);
                    } else {
                        behind += 1;
                    }
                }
            }
            if in_front == 0 {
                continue; // wholly behind the camera: no ray reaches it
            }
            if behind > 0 {
                // Straddles the camera plane: its projection is unbounded.
                u_range[i] = (f64::NEG_INFINITY, f64::INFINITY);
                rows[i] = (0, cam.height - 1);
                continue;
            }
            let (u0, u1) = (umin.floor() - 1.0, umax.ceil() + 1.0);
            let (v0, v1) = (vmin.floor() - 1.0, vmax.ceil() + 1.0);
            if u1 < -1.0 || u0 > w || v1 < -1.0 || v0 > h {
                continue;
            }
            u_range[i] = (u0, u1);
            rows[i] = (v0.max(0.0) as usize, (v1.min(h - 1.0)) as usize);
        }
        let mut row_start = vec![0u32; cam.height + 1];
        for &(a, b) in &rows {
            if a <= b {
                for v in a..=b {
                    row_start[v + 1] += 1;
                }
            }
        }
        for v in 0..cam.height {
            row_start[v + 1] += row_start[v];
        }
        let mut fill = row_start.clone();
        let mut idx = vec![0u32; row_start[cam.height] as usize];
        for (i, &(a, b)) in rows.iter().enumerate() {
            if a <= b {
                for v in a..=b {
                    idx[fill[v] as usize] = i as u32;
                    fill[v] += 1;
                }
            }
        }
        Culled {
            origin,
            u_range,
            row_start,
            idx,
        }
    }

    #[inline]
    fn row(&self, v: usize) -> &[u32] {
        &self.idx[self.row_start[v] as usize..self.row_start[v + 1] as usize]
    }
}

#[inline]
fn project_h(p: &[[f64; 4]; 3], x: DVec3) -> DVec3 {
    let f = |r: &[f64; 4]| r[0] * x.x + r[1] * x.y + r[2] * x.z + r[3];
    DVec3::new(f(&p[0]), f(&p[1]), f(&p[2]))
}

impl Renderer {
    pub fn new(rig: &Rig) -> Result<Renderer> {
        let grid = BevGrid::from_drone(&rig.drone);
        if grid.width == 0 || grid.height == 0 {
            return Err(Error::invalid(
                "rig drone camera",
                "gives an empty BEV grid",
            ));
        }
        let mut cams = Vec::new();
        let mut names = Vec::new();
        for p in &rig.cameras {
            let m = CameraModel::new(p);
            if m.width == 0 || m.height == 0 {
                return Err(Error::invalid(
                    format!("rig camera `{}`", p.name),
                    "has an empty image (px or py is 0)",
                ));
            }
            let kinv = m.k.inverse();
            cams.push(CamGeom {
                width: m.width,
                height: m.height,
                center: m.center(),
                pix_to_dir: m.r.transpose() * kinv,
                proj: m.projection(),
            });
            names.push(p.name.clone());
        }
        Ok(Renderer { cams, names, grid })
    }

    /// Camera names in rig order (the folder names of a dataset).
    pub fn camera_names(&self) -> &[String] {
        &self.names
    }

    pub fn grid(&self) -> &BevGrid {
        &self.grid
    }

    /// Renders every camera image and the BEV label of `scene`.
    pub fn render(&self, scene: &Scene) -> FrameImages {
        self.render_with(scene, None)
    }

    /// [`Renderer::render`], plus photo-like camera images under `lighting` when given
    /// (the class images and the label are the same either way).
    pub fn render_with(&self, scene: &Scene, lighting: Option<&Lighting>) -> FrameImages {
        let boxes: Vec<Boxed> = scene.objects.iter().map(Boxed::new).collect();
        let culled: Vec<Culled> = self
            .cams
            .iter()
            .map(|c| Culled::new(c, &boxes, &scene.objects))
            .collect();
        let albedo: Vec<[f64; 3]> = match lighting {
            Some(l) => scene
                .objects
                .iter()
                .enumerate()
                .map(|(k, o)| object_albedo(o, k, l.salt))
                .collect(),
            None => Vec::new(),
        };
        let photo = lighting.map(|l| (l, albedo.as_slice()));
        let (images, bev) = rayon::join(
            || {
                use rayon::prelude::*;
                (0..self.cams.len())
                    .into_par_iter()
                    .map(|i| self.render_camera(scene, &boxes, i, &culled[i], photo))
                    .collect::<Vec<_>>()
            },
            || self.render_bev(scene, &boxes, &culled),
        );
        let mut cameras = Vec::with_capacity(images.len());
        let mut rgb = Vec::new();
        for (class_img, photo_img) in images {
            cameras.push(class_img);
            rgb.extend(photo_img);
        }
        FrameImages { cameras, bev, rgb }
    }

    fn render_camera(
        &self,
        scene: &Scene,
        boxes: &[Boxed],
        ci: usize,
        cull: &Culled,
        photo: Option<(&Lighting, &[[f64; 3]])>,
    ) -> (RgbImage, Option<RgbImage>) {
        let cam = &self.cams[ci];
        let (w, h) = (cam.width, cam.height);
        let mut img = RgbImage::new(w as u32, h as u32);
        let mut photo_img = photo.map(|_| RgbImage::new(w as u32, h as u32));
        let c = cam.center;
        let buf: &mut [u8] = &mut img;
        let mut photo_buf: Option<&mut [u8]> = photo_img.as_deref_mut();
        for v in 0..h {
            let cands = cull.row(v);
            for u in 0..w {
                let d = cam.pix_to_dir * DVec3::new(u as f64, v as f64, 1.0);
                let mut best_t = if d.z < 0.0 { -c.z / d.z } else { f64::INFINITY };
                let mut best: Option<usize> = None;
                let mut best_axis = 2;
                let uf = u as f64;
                for &i in cands {
                    let i = i as usize;
                    let (u0, u1) = cull.u_range[i];
                    if uf < u0 || uf > u1 {
                        continue;
                    }
                    let b = &boxes[i];
                    let (tn, tf, axis) = slab_axis(&cull.origin[i], &b.local_dir(d), &b.lo, &b.hi);
                    if tn <= tf && tf > 0.0 {
                        let t = tn.max(0.0);
                        if t < best_t {
                            best_t = t;
                            best = Some(i);
                            best_axis = axis;
                        }
                    }
                }
                let mut ground = None;
                let color = match best {
                    Some(i) => boxes[i].color,
                    None if best_t.is_finite() => {
                        let p = c + d * best_t;
                        let g = scene.ground_at(DVec2::new(p.x, p.y));
                        ground = Some(g);
                        g.camera_color()
                    }
                    None => cam::SKY,
                };
                let k = (v * w + u) * 3;
                buf[k..k + 3].copy_from_slice(&color);
                if let (Some((light, albedo)), Some(pb)) = (photo, photo_buf.as_deref_mut()) {
                    // Sensor noise differs per camera: the camera is part of the pixel key.
                    let pixel = (u, v + ci * 65536);
                    let rgb = match (best, ground) {
                        (None, None) => light.sky(d, pixel),
                        _ => {
                            let point = c + d * best_t;
                            let distance = best_t * d.length();
                            let hit = match best {
                                Some(i) => {
                                    let b = &boxes[i];
                                    let dl = b.local_dir(d);
                                    let sign = if dl[best_axis] > 0.0 { -1.0 } else { 1.0 };
                                    let normal = match best_axis {
                                        0 => DVec3::new(b.cos, b.sin, 0.0) * sign,
                                        1 => DVec3::new(-b.sin, b.cos, 0.0) * sign,
                                        _ => DVec3::new(0.0, 0.0, sign),
                                    };
                                    Hit {
                                        object: Some((&scene.objects[i], albedo[i])),
                                        ground: Ground::Road,
                                        point,
                                        normal,
                                        local: b.local_point(point),
                                        axis: best_axis,
                                        distance,
                                    }
                                }
                                None => Hit {
                                    object: None,
                                    ground: ground.unwrap_or(Ground::Road),
                                    point,
                                    normal: DVec3::Z,
                                    local: [0.0; 3],
                                    axis: 2,
                                    distance,
                                },
                            };
                            light.shade(&hit, pixel)
                        }
                    };
                    pb[k..k + 3].copy_from_slice(&rgb);
                }
            }
        }
        (img, photo_img)
    }

    /// Top-down owner of every BEV cell: index of the highest object whose footprint
    /// holds the cell centre (`u32::MAX`: ground).
    fn owners(&self, scene: &Scene) -> Vec<u32> {
        let (w, h) = (self.grid.width, self.grid.height);
        let mut owner = vec![u32::MAX; w * h];
        let mut order: Vec<usize> = (0..scene.objects.len()).collect();
        // Lower tops first, so the highest box wins (a stable sort keeps ties in order).
        order.sort_by(|&a, &b| scene.objects[a].z1.total_cmp(&scene.objects[b].z1));
        for i in order {
            let rect = &scene.objects[i].rect;
            let (c0, c1, r0, r1) = self.cell_range(&rect.corners());
            for r in r0..r1 {
                for col in c0..c1 {
                    let g = self.grid.pixel_to_ground(col as f64, r as f64);
                    if rect.contains(g) {
                        owner[r * w + col] = i as u32;
                    }
                }
            }
        }
        owner
    }

    /// Cell range [c0, c1) x [r0, r1) holding the points (clamped to the grid).
    fn cell_range(&self, pts: &[DVec2]) -> (usize, usize, usize, usize) {
        let (mut umin, mut umax, mut vmin, mut vmax) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for p in pts {
            let q = self.grid.ground_to_pixel(p.x, p.y);
            umin = umin.min(q.x);
            umax = umax.max(q.x);
            vmin = vmin.min(q.y);
            vmax = vmax.max(q.y);
        }
        let clamp = |x: f64, n: usize| x.max(0.0).min(n as f64) as usize;
        (
            clamp(umin.floor(), self.grid.width),
            clamp(umax.ceil() + 1.0, self.grid.width),
            clamp(vmin.floor(), self.grid.height),
            clamp(vmax.ceil() + 1.0, self.grid.height),
        )
    }

    fn render_bev(&self, scene: &Scene, boxes: &[Boxed], culled: &[Culled]) -> RgbImage {
        let (w, h) = (self.grid.width, self.grid.height);
        let owner = self.owners(scene);
        let mut img = RgbImage::new(w as u32, h as u32);
        let buf: &mut [u8] = &mut img;
        for r in 0..h {
            for col in 0..w {
                let g = self.grid.pixel_to_ground(col as f64, r as f64);
                let o = owner[r * w + col];
                let (class, target, group) = if scene.ego.is_some_and(|e| e.contains(g)) {
                    (Class::Car, None, None)
                } else if o == u32::MAX {
                    (
                        scene.ground_at(g).class(),
                        Some(DVec3::new(g.x, g.y, 0.0)),
                        None,
                    )
                } else {
                    let ob = &scene.objects[o as usize];
                    (ob.class, Some(DVec3::new(g.x, g.y, ob.z1)), Some(ob.group))
                };
                let seen = match target {
                    None => true,
                    Some(p) => self.visible(p, group, boxes, culled),
                };
                let color = if seen {
                    class.bev_color()
                } else {
                    Class::Occluded.bev_color()
                };
                let k = (r * w + col) * 3;
                buf[k..k + 3].copy_from_slice(&color);
            }
        }
        img
    }

    /// True if some camera sees `p`: it projects into the image and the segment from the
    /// camera centre to it crosses no box outside `group`.
    fn visible(&self, p: DVec3, group: Option<u32>, boxes: &[Boxed], culled: &[Culled]) -> bool {
        for (cam, cull) in self.cams.iter().zip(culled) {
            let q = project_h(&cam.proj, p);
            if !(q.z > 0.0) {
                continue;
            }
            let (u, v) = (q.x / q.z, q.y / q.z);
            if !(u >= -0.5
                && u < cam.width as f64 - 0.5
                && v >= -0.5
                && v < cam.height as f64 - 0.5)
            {
                continue;
            }
            let row = ((v + 0.5).floor() as usize).min(cam.height - 1);
            let d = p - cam.center;
            let mut blocked = false;
            for &i in cull.row(row) {
                let i = i as usize;
                let b = &boxes[i];
                if Some(b.group) == group {
                    continue;
                }
                let (u0, u1) = cull.u_range[i];
                if u < u0 || u > u1 {
                    continue;
                }
                let (tn, tf) = slab(&cull.origin[i], &b.local_dir(d), &b.lo, &b.hi);
                if tn.max(0.0) < tf.min(1.0) - SEG_EPS {
                    blocked = true;
                    break;
                }
            }
            if !blocked {
                return true;
            }
        }
        false
    }
}
