//! Planar geometry: oriented boxes and road-boundary polylines. The only module that touches
//! parry2d-f64 (pinned `~0.31.1`; since 0.26 its maths types are glam's, re-exported by
//! `parry2d_f64::math`).
//!
//! Entry points:
//! - [`Obb`]: an oriented box (centre, heading, half extents), plain data.
//! - [`obb_overlap`]: OBB–OBB overlap by our own separating-axis test. parry's cuboid–cuboid queries
//!   had an argument-order bug (dimforge/parry#431), so validity level 1 does not depend on them.
//! - [`RoadBoundary`]: the boundary polylines of one scene, built once ([`RoadBoundary::new`]);
//!   [`RoadBoundary::first_hit`] gives the first step at which the ego box touches any of them.
//!   A polyline has no interior: only touching or crossing a line counts. Our own separating-axis
//!   test over chunk boxes decides, parry's only near tangencies (within 1e-6 m, ten times its
//!   own tolerance).
//! - [`ReferencePath`]: the planner's reference path; [`ReferencePath::distance`] of a point to it.

use ndarray::ArrayView2;
use parry2d_f64::math::{Pose, Vector};
use parry2d_f64::query;
use parry2d_f64::shape::{Cuboid, Polyline, Segment};

use crate::error::RiskError;
use crate::input::check_polyline;

/// An oriented box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obb {
    /// Centre (m).
    pub centre: [f64; 2],
    /// cos(heading).
    pub cos: f64,
    /// sin(heading).
    pub sin: f64,
    /// Half length along the heading, half width across it (m).
    pub half_extents: [f64; 2],
}

impl Obb {
    /// A box of `length` x `width` centred at `centre` with heading `yaw`.
    pub fn new(centre: [f64; 2], yaw: f64, length: f64, width: f64) -> Self {
        let (sin, cos) = yaw.sin_cos();
        Obb {
            centre,
            cos,
            sin,
            half_extents: [0.5 * length, 0.5 * width],
        }
    }

    /// Radius of the circumscribed circle.
    pub fn radius(&self) -> f64 {
        self.half_extents[0].hypot(self.half_extents[1])
    }

    /// Half extents of the world-axis-aligned bounding box.
    pub fn aabb_half_extents(&self) -> [f64; 2] {
        let [hl, hw] = self.half_extents;
        [
            hl * self.cos.abs() + hw * self.sin.abs(),
            hl * self.sin.abs() + hw * self.cos.abs(),
        ]
    }

    /// The two unit axes.
    fn axes(&self) -> [[f64; 2]; 2] {
        [[self.cos, self.sin], [-self.sin, self.cos]]
    }

    /// Projected half extent onto a unit axis.
    fn projected_radius(&self, axis: [f64; 2]) -> f64 {
        let [a0, a1] = self.axes();
        self.half_extents[0] * (a0[0] * axis[0] + a0[1] * axis[1]).abs()
            + self.half_extents[1] * (a1[0] * axis[0] + a1[1] * axis[1]).abs()
    }
}

/// Whether two oriented boxes overlap (touching counts), by the separating-axis theorem on the
/// four face normals. Symmetric in its arguments by construction.
///
/// # Example
/// ```
/// use riskcore::geometry::{obb_overlap, Obb};
/// let a = Obb::new([0.0, 0.0], 0.0, 4.0, 2.0);
/// let b = Obb::new([2.8, 0.0], std::f64::consts::FRAC_PI_2, 4.0, 2.0);
/// assert!(obb_overlap(&a, &b));
/// assert!(!obb_overlap(&a, &Obb::new([5.1, 0.0], 0.0, 4.0, 2.0)));
/// ```
pub fn obb_overlap(a: &Obb, b: &Obb) -> bool {
    let d = [b.centre[0] - a.centre[0], b.centre[1] - a.centre[1]];
    let reach = a.radius() + b.radius();
    if d[0] * d[0] + d[1] * d[1] > reach * reach {
        return false;
    }
    for axis in a.axes().into_iter().chain(b.axes()) {
        let dist = (d[0] * axis[0] + d[1] * axis[1]).abs();
        if dist > a.projected_radius(axis) + b.projected_radius(axis) {
            return false;
        }
    }
    true
}

/// Segments per culling chunk of a [`RoadBoundary`] or a [`ReferencePath`].
const PATH_CHUNK: usize = 8;
/// Chunk boxes tested together (one vector pass).
const BOX_GROUP: usize = 8;

/// The chunk boxes of `n` segments (chunks of [`PATH_CHUNK`] consecutive segments, `seg_box(i)` the
/// box [min x, min y, max x, max y] of segment i) in groups of [`BOX_GROUP`], structure of arrays,
/// and the box around each group: the two-level hierarchy of [`RoadBoundary`] and
/// [`ReferencePath`]. Padding boxes are empty (min +inf, max -inf): they overlap nothing and lie at
/// infinite distance.
fn chunk_boxes(n: usize, seg_box: impl Fn(usize) -> [f64; 4]) -> (ChunkBoxes, Vec<[f64; 4]>) {
    let n_chunks = n.div_ceil(PATH_CHUNK);
    let empty = [
        [f64::INFINITY; BOX_GROUP],
        [f64::INFINITY; BOX_GROUP],
        [f64::NEG_INFINITY; BOX_GROUP],
        [f64::NEG_INFINITY; BOX_GROUP],
    ];
    let mut boxes = vec![empty; n_chunks.div_ceil(BOX_GROUP)];
    for i in 0..n {
        let c = i / PATH_CHUNK;
        let b = &mut boxes[c / BOX_GROUP];
        let l = c % BOX_GROUP;
        let s = seg_box(i);
        b[0][l] = b[0][l].min(s[0]);
        b[1][l] = b[1][l].min(s[1]);
        b[2][l] = b[2][l].max(s[2]);
        b[3][l] = b[3][l].max(s[3]);
    }
    let groups = boxes
        .iter()
        .map(|b| {
            let lo = |v: &[f64; BOX_GROUP]| v.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = |v: &[f64; BOX_GROUP]| v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            [lo(&b[0]), lo(&b[1]), hi(&b[2]), hi(&b[3])]
        })
        .collect();
    (boxes, groups)
}

/// Chunk boxes in groups of [`BOX_GROUP`]: min x, min y, max x, max y, one lane per chunk.
type ChunkBoxes = Vec<[[f64; BOX_GROUP]; 4]>;

/// Half-width (m) of the band around zero separation in which [`RoadBoundary::hits`] leaves the
/// decision to parry's cuboid-polyline test: outside it the separating-axis gap (computed with
/// rounding errors of about 1e-13 m on map coordinates of hundreds of metres) decides alone. parry
/// counts a box up to about 1e-7 m away as touching (its tolerance; measured in the tests), so the
/// band is ten times that: every answer stays parry's.
const TOUCH_BAND: f64 = 1e-6;

/// The road boundary of one scene: every polyline's segments (polylines have no interior: only
/// touching or crossing a line counts), with chunk boxes in a two-level hierarchy like
/// [`ReferencePath`]'s, so that a box query visits only the chunks whose box overlaps its own.
///
/// A box and a segment are tested by the separating-axis theorem on the box's two axes and the
/// segment's normal (complete in 2-D for a segment against a rectangle). Where the largest
/// separation lies within `TOUCH_BAND` (1e-6 m) of zero (a tangency, up to parry's tolerance),
/// parry2d-f64's cuboid-polyline intersection test decides, so every answer is parry's: the previous
/// code asked parry for every polyline, which cost 14 % of a planning cycle (its BVH traversal and
/// GJK per query).
#[derive(Clone)]
pub struct RoadBoundary {
    /// Per segment: a x, a y, b x, b y, and the unit normal (x, y) (0, 0 for a degenerate one).
    segments: Vec<[f64; 6]>,
    /// Per segment, its box [min x, min y, max x, max y].
    segment_boxes: Vec<[f64; 4]>,
    boxes: ChunkBoxes,
    groups: Vec<[f64; 4]>,
}

impl std::fmt::Debug for RoadBoundary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RoadBoundary")
            .field("segments", &self.segments.len())
            .finish()
    }
}

/// What the separating-axis test says of a box and a segment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Sat {
    Apart,
    Touch,
    /// Within [`TOUCH_BAND`] of a tangency: parry decides.
    Unsure,
}

impl RoadBoundary {
    /// Build the segments of the polylines, each (K, 2) with K >= 2 and finite coordinates (the
    /// rules of [`crate::input::Scene::validate`] for `road_boundary`).
    ///
    /// # Errors
    /// `Shape`, `OutOfRange` or `NonFinite` naming `road_boundary` and the polyline's index.
    /// Regression (session 39): a (K, 1) polyline panicked (an index out of bounds), a one-point
    /// polyline was dropped and a NaN coordinate made every test against its segments false (no
    /// hit), all without a word.
    pub fn new(polylines: &[ArrayView2<'_, f64>]) -> Result<Self, RiskError> {
        for (i, p) in polylines.iter().enumerate() {
            check_polyline("road_boundary", Some(i), p)?;
        }
        let mut segments = Vec::new();
        for p in polylines {
            for i in 1..p.nrows() {
                let (ax, ay, bx, by) = (p[[i - 1, 0]], p[[i - 1, 1]], p[[i, 0]], p[[i, 1]]);
                let len = (bx - ax).hypot(by - ay);
                let (nx, ny) = if len > 0.0 {
                    (-(by - ay) / len, (bx - ax) / len)
                } else {
                    (0.0, 0.0)
                };
                segments.push([ax, ay, bx, by, nx, ny]);
            }
        }
        let segment_boxes: Vec<[f64; 4]> = segments
            .iter()
            .map(|s| {
                [
                    s[0].min(s[2]),
                    s[1].min(s[3]),
                    s[0].max(s[2]),
                    s[1].max(s[3]),
                ]
            })
            .collect();
        let (boxes, groups) = chunk_boxes(segments.len(), |i| segment_boxes[i]);
        Ok(RoadBoundary {
            segments,
            segment_boxes,
            boxes,
            groups,
        })
    }

    /// No polylines at all.
    pub fn is_empty(&self) -> bool {
        self.segments.is_empty()
    }

    /// Whether the box touches any boundary polyline.
    pub fn hits(&self, b: &Obb) -> bool {
        self.any_near(&grown_aabb(b), |i| segment_hits(b, &self.segments[i]))
    }

    /// Whether `test(i)` holds for some segment i whose box overlaps `area` [min x, min y, max x,
    /// max y] (touching counts), visiting the hierarchy's groups, chunks and segments in order.
    fn any_near(&self, area: &[f64; 4], mut test: impl FnMut(usize) -> bool) -> bool {
        for (g, (bx, outer)) in self.boxes.iter().zip(&self.groups).enumerate() {
            if apart(area, outer) {
                continue;
            }
            let mut near = [false; BOX_GROUP];
            for l in 0..BOX_GROUP {
                near[l] = !apart(area, &[bx[0][l], bx[1][l], bx[2][l], bx[3][l]]);
            }
            for (l, _) in near.iter().enumerate().filter(|(_, n)| **n) {
                let start = (g * BOX_GROUP + l) * PATH_CHUNK;
                let end = (start + PATH_CHUNK).min(self.segments.len());
                for i in start..end {
                    if !apart(area, &self.segment_boxes[i]) && test(i) {
                        return true;
                    }
                }
            }
        }
        false
    }

    /// The first index into `boxes` whose box touches the boundary. The hierarchy is searched
    /// once per block of `BOUNDARY_BLOCK` (5) consecutive boxes (the segments near the block's
    /// bounding box), and each box of the block is tested against those segments only: the same
    /// answers as [`RoadBoundary::hits`] box by box.
    pub fn first_hit(&self, boxes: impl IntoIterator<Item = Obb>) -> Option<usize> {
        if self.is_empty() {
            return None;
        }
        let boxes: Vec<Obb> = boxes.into_iter().collect();
        let mut near: Vec<usize> = Vec::new();
        for (k, block) in boxes.chunks(BOUNDARY_BLOCK).enumerate() {
            let mut areas = [[0.0; 4]; BOUNDARY_BLOCK];
            let mut all = [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ];
            for (a, b) in areas.iter_mut().zip(block) {
                *a = grown_aabb(b);
                all = [
                    all[0].min(a[0]),
                    all[1].min(a[1]),
                    all[2].max(a[2]),
                    all[3].max(a[3]),
                ];
            }
            near.clear();
            self.any_near(&all, |i| {
                near.push(i);
                false
            });
            for (o, (b, area)) in block.iter().zip(&areas).enumerate() {
                let hit = near.iter().any(|&i| {
                    !apart(area, &self.segment_boxes[i]) && segment_hits(b, &self.segments[i])
                });
                if hit {
                    return Some(k * BOUNDARY_BLOCK + o);
                }
            }
        }
        None
    }
}

/// Boxes per block of [`RoadBoundary::first_hit`].
const BOUNDARY_BLOCK: usize = 5;

/// The world bounding box [min x, min y, max x, max y] of an oriented box grown by
/// [`TOUCH_BAND`]: a segment that parry may still call touching (its own tolerances, rounding) is
/// never culled.
#[inline]
fn grown_aabb(b: &Obb) -> [f64; 4] {
    let he = b.aabb_half_extents();
    let (ex, ey) = (he[0] + TOUCH_BAND, he[1] + TOUCH_BAND);
    [
        b.centre[0] - ex,
        b.centre[1] - ey,
        b.centre[0] + ex,
        b.centre[1] + ey,
    ]
}

/// Whether two boxes [min x, min y, max x, max y] are apart (a strict gap: touching boxes overlap).
#[inline]
fn apart(a: &[f64; 4], b: &[f64; 4]) -> bool {
    a[2] < b[0] || a[0] > b[2] || a[3] < b[1] || a[1] > b[3]
}

/// Whether the box touches one segment: the separating-axis test, parry's within the band.
#[inline]
fn segment_hits(b: &Obb, s: &[f64; 6]) -> bool {
    match box_segment_sat(b, s) {
        Sat::Apart => false,
        Sat::Touch => true,
        Sat::Unsure => parry_box_segment(b, s),
    }
}

/// The separating-axis test of an oriented box and one [`RoadBoundary`] segment: the largest
/// signed gap (m) over the box's two axes and the segment's unit normal; a positive gap separates
/// them, none on a complete axis set means they touch.
#[inline]
fn box_segment_sat(b: &Obb, s: &[f64; 6]) -> Sat {
    let sep = sat_separation(b, s);
    if sep > TOUCH_BAND {
        Sat::Apart
    } else if sep < -TOUCH_BAND {
        Sat::Touch
    } else {
        Sat::Unsure
    }
}

/// The largest signed gap of [`box_segment_sat`] (m; positive: apart).
#[inline]
fn sat_separation(b: &Obb, s: &[f64; 6]) -> f64 {
    let [hl, hw] = b.half_extents;
    let (ax, ay) = (s[0] - b.centre[0], s[1] - b.centre[1]);
    let (bx, by) = (s[2] - b.centre[0], s[3] - b.centre[1]);
    // the interval [min, max] of the two ends along a unit axis against [-h, h]
    let gap = |ux: f64, uy: f64, h: f64| {
        let (pa, pb) = (ax * ux + ay * uy, bx * ux + by * uy);
        let (mn, mx) = if pa < pb { (pa, pb) } else { (pb, pa) };
        (mn - h).max(-h - mx)
    };
    let mut sep = gap(b.cos, b.sin, hl).max(gap(-b.sin, b.cos, hw));
    let (nx, ny) = (s[4], s[5]);
    if nx != 0.0 || ny != 0.0 {
        let r = hl * (b.cos * nx + b.sin * ny).abs() + hw * (-b.sin * nx + b.cos * ny).abs();
        sep = sep.max((ax * nx + ay * ny).abs() - r);
    }
    sep
}

/// parry2d-f64's exact test of the box against the segment as a one-segment polyline (touching
/// counts): the query the boundary used to make per polyline, whose answer at a tangency can differ
/// from parry's direct cuboid-segment test (GJK's tolerances depend on the shapes' order), so this
/// one keeps every answer as it was.
fn parry_box_segment(b: &Obb, s: &[f64; 6]) -> bool {
    let cuboid = Cuboid::new(Vector::new(b.half_extents[0], b.half_extents[1]));
    let pose = Pose::new(Vector::new(b.centre[0], b.centre[1]), b.sin.atan2(b.cos));
    let line = Polyline::new(vec![Vector::new(s[0], s[1]), Vector::new(s[2], s[3])], None);
    match query::intersection_test(&pose, &cuboid, &Pose::IDENTITY, &line) {
        Ok(hit) => hit.intersecting,
        // Not expected for cuboid-polyline; the per-segment separating-axis test of parry.
        Err(_) => {
            let seg = Segment::new(Vector::new(s[0], s[1]), Vector::new(s[2], s[3]));
            query::details::intersection_test_cuboid_segment(&pose.inverse(), &cuboid, &seg)
        }
    }
}

/// The reference path of the lateral-offset planner term: its segments, and per chunk of
/// `PATH_CHUNK` consecutive segments their bounding box, so that a distance query visits only the
/// chunks whose box is nearer than the best segment found so far (exact: the box distance is a lower
/// bound of every segment distance inside it). Our own code rather than parry's polyline projection,
/// which cost about 5,000 instructions per query in planning cycles (13 % of a cycle).
#[derive(Clone)]
pub struct ReferencePath {
    /// Per segment: start x, start y, direction x, direction y, 1 / |direction|² (0 if degenerate).
    segments: Vec<[f64; 5]>,
    /// The chunk boxes in groups of [`BOX_GROUP`], structure of arrays: min x, min y, max x, max y
    /// (padding boxes are empty: min +inf, max -inf, at infinite distance).
    boxes: ChunkBoxes,
    /// Per group of boxes, the box around them [min x, min y, max x, max y]: a group farther than the
    /// best distance so far is skipped whole (a two-level hierarchy).
    groups: Vec<[f64; 4]>,
    /// Per chunk, the least distance from its box to the box of any chunk that is not a neighbour
    /// (|k - c| > 1; +inf when there is none): the certificate of
    /// [`ReferencePath::distance_with_hint`]'s short path.
    clearance: Vec<f64>,
}

impl std::fmt::Debug for ReferencePath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReferencePath")
            .field("points", &(self.segments.len() + 1))
            .finish()
    }
}

impl ReferencePath {
    /// Build the path from a (K, 2) array, K >= 2, with finite coordinates (the rules of
    /// [`crate::input::Scene::validate`] for `reference_path`).
    ///
    /// # Errors
    /// `Shape`, `OutOfRange` or `NonFinite` naming `reference_path`. Regression (session 39): a
    /// one-point path was accepted and its first [`ReferencePath::distance`] panicked (an index out
    /// of bounds); a (K, 1) array panicked here.
    pub fn new(points: &ArrayView2<'_, f64>) -> Result<Self, RiskError> {
        check_polyline("reference_path", None, points)?;
        let k = points.nrows();
        let segments: Vec<[f64; 5]> = (1..k)
            .map(|i| {
                let (ax, ay) = (points[[i - 1, 0]], points[[i - 1, 1]]);
                let (dx, dy) = (points[[i, 0]] - ax, points[[i, 1]] - ay);
                let len2 = dx * dx + dy * dy;
                // A segment too short for 1 / len2 (below about 1e-154 m: len2 is subnormal or
                // zero) is a point, as a zero one is; an infinite inverse would make 0 * inf = NaN.
                let inv = 1.0 / len2;
                [ax, ay, dx, dy, if inv.is_finite() { inv } else { 0.0 }]
            })
            .collect();
        let (boxes, groups) = chunk_boxes(segments.len(), |i| {
            let s = &segments[i];
            [
                s[0].min(s[0] + s[2]),
                s[1].min(s[1] + s[3]),
                s[0].max(s[0] + s[2]),
                s[1].max(s[1] + s[3]),
            ]
        });
        let n_chunks = segments.len().div_ceil(PATH_CHUNK);
        let chunk_box = |c: usize| {
            let b = &boxes[c / BOX_GROUP];
            let l = c % BOX_GROUP;
            [b[0][l], b[1][l], b[2][l], b[3][l]]
        };
        let clearance = (0..n_chunks)
            .map(|c| {
                let a = chunk_box(c);
                (0..n_chunks)
                    .filter(|k| k.abs_diff(c) > 1)
                    .map(|k| {
                        let b = chunk_box(k);
                        let gx = (a[0] - b[2]).max(b[0] - a[2]).max(0.0);
                        let gy = (a[1] - b[3]).max(b[1] - a[3]).max(0.0);
                        gx.hypot(gy)
                    })
                    .fold(f64::INFINITY, f64::min)
            })
            .collect();
        Ok(ReferencePath {
            segments,
            boxes,
            groups,
            clearance,
        })
    }

    /// The squared distance of `p` to the box of chunk `c` (a lower bound of its segments').
    #[inline]
    fn chunk_box_d2(&self, c: usize, p: [f64; 2]) -> f64 {
        let b = &self.boxes[c / BOX_GROUP];
        let l = c % BOX_GROUP;
        let dx = (b[0][l] - p[0]).max(p[0] - b[2][l]).max(0.0);
        let dy = (b[1][l] - p[1]).max(p[1] - b[3][l]).max(0.0);
        dx * dx + dy * dy
    }

    /// The least squared distance of `p` to the segments of chunk `c`.
    #[inline]
    fn chunk_d2(&self, c: usize, p: [f64; 2]) -> f64 {
        let start = c * PATH_CHUNK;
        let end = (start + PATH_CHUNK).min(self.segments.len());
        self.segments[start..end]
            .iter()
            .map(|s| segment_distance2(s, p))
            .fold(f64::INFINITY, |a, b| if b < a { b } else { a })
    }

    /// Unsigned distance of `p` to the path (m).
    pub fn distance(&self, p: [f64; 2]) -> f64 {
        self.distance_with_hint(p, &std::cell::Cell::new(0))
    }

    /// [`ReferencePath::distance`], starting from the chunk in `hint` (the chunk of the nearest
    /// segment of the previous query, which it updates): for the steps of one trajectory the first
    /// chunk visited then usually holds the answer, and every other chunk is rejected by its box.
    /// The result does not depend on the hint.
    pub fn distance_with_hint(&self, p: [f64; 2], hint: &std::cell::Cell<usize>) -> f64 {
        let n_chunks = self.segments.len().div_ceil(PATH_CHUNK);
        let first = hint.get().min(n_chunks - 1);
        // The short path: the hint's chunk and its two neighbours (each only when its box is
        // nearer than the best so far). Every other chunk k lies at least clearance - delta from
        // p (delta: p's distance to the hint's box; the triangle inequality through the point of
        // that box nearest p), so if d + delta <= clearance none of them is nearer than d (with a
        // margin far above the rounding of these sums). Else the full search below.
        let mut best = self.chunk_d2(first, p);
        let mut best_chunk = first;
        for k in [first.wrapping_sub(1), first + 1] {
            if k < n_chunks && self.chunk_box_d2(k, p) < best {
                let d = self.chunk_d2(k, p);
                if d < best {
                    (best, best_chunk) = (d, k);
                }
            }
        }
        let (d, delta) = (best.sqrt(), self.chunk_box_d2(first, p).sqrt());
        if d + delta <= self.clearance[first] * (1.0 - 1e-12) - 1e-12 {
            hint.set(best_chunk);
            return d;
        }
        // The full search, from the best found so far (chunks already visited give no smaller d).
        let chunk_d2 = |c: usize| self.chunk_d2(c, p);
        // Plain comparisons, not f64::max (whose NaN rules cost several instructions each): the
        // coordinates are validated finite, and a padding box's infinities compare as they should.
        let gap = |lo: f64, hi: f64, x: f64| {
            let d = if lo - x > x - hi { lo - x } else { x - hi };
            if d > 0.0 { d } else { 0.0 }
        };
        for (g, (b, outer)) in self.boxes.iter().zip(&self.groups).enumerate() {
            let (dx, dy) = (gap(outer[0], outer[2], p[0]), gap(outer[1], outer[3], p[1]));
            if dx * dx + dy * dy >= best {
                continue;
            }
            let mut lower = [0.0; BOX_GROUP];
            for l in 0..BOX_GROUP {
                let (dx, dy) = (gap(b[0][l], b[2][l], p[0]), gap(b[1][l], b[3][l], p[1]));
                lower[l] = dx * dx + dy * dy;
            }
            for (l, &lb) in lower.iter().enumerate() {
                let c = g * BOX_GROUP + l;
                if lb < best && c != first {
                    let d = chunk_d2(c);
                    if d < best {
                        (best, best_chunk) = (d, c);
                    }
                }
            }
        }
        hint.set(best_chunk);
        best.sqrt()
    }
}

/// Squared distance of `p` to one segment [ax, ay, dx, dy, 1/|d|²] of a [`ReferencePath`].
#[inline]
#[allow(clippy::manual_clamp)] // plain comparisons: no NaN handling needed (validated input)
fn segment_distance2(s: &[f64; 5], p: [f64; 2]) -> f64 {
    let (wx, wy) = (p[0] - s[0], p[1] - s[1]);
    let t = (wx * s[2] + wy * s[3]) * s[4];
    let t = if t < 0.0 {
        0.0
    } else if t > 1.0 {
        1.0
    } else {
        t
    };
    let (ex, ey) = (wx - t * s[2], wy - t * s[3]);
    ex * ex + ey * ey
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::Xorshift;
    use ndarray::array;

    #[test]
    fn box_crossing_a_line_hits_and_parallel_box_does_not() {
        let line = array![[-10.0, 2.0], [10.0, 2.0]];
        let rb = RoadBoundary::new(&[line.view()]).unwrap();
        assert!(!rb.hits(&Obb::new([0.0, 0.0], 0.0, 4.5, 1.8)));
        assert!(rb.hits(&Obb::new([0.0, 1.5], 0.0, 4.5, 1.8)));
        // Rotated by 90°: the 4.5 m length now reaches y = 2.25.
        assert!(rb.hits(&Obb::new([0.0, 0.0], std::f64::consts::FRAC_PI_2, 4.5, 1.8)));
        let boxes = (0..10).map(|k| Obb::new([0.0, -1.0 + 0.3 * k as f64], 0.0, 4.5, 1.8));
        // Upper edge y + 0.9 >= 2 first at k = 7 (y = 1.1).
        assert_eq!(rb.first_hit(boxes), Some(7));
    }

    /// The previous implementation: parry's cuboid-polyline query per polyline.
    fn parry_polyline_hits(lines: &[ndarray::Array2<f64>], b: &Obb) -> bool {
        let cuboid = Cuboid::new(Vector::new(b.half_extents[0], b.half_extents[1]));
        let pose = Pose::new(Vector::new(b.centre[0], b.centre[1]), b.sin.atan2(b.cos));
        lines.iter().any(|p| {
            let v = p
                .rows()
                .into_iter()
                .map(|r| Vector::new(r[0], r[1]))
                .collect();
            let line = Polyline::new(v, None);
            query::intersection_test(&pose, &cuboid, &Pose::IDENTITY, &line)
                .expect("cuboid-polyline is supported")
                .intersecting
        })
    }

    proptest::proptest! {
        /// Our boundary test gives parry's answer on random polylines (several, with repeated
        /// vertices, 40 segments or more so that several chunks are culled) and boxes near them,
        /// including boxes placed to touch a segment exactly at a corner or along a side.
        #[test]
        fn road_boundary_hits_agree_with_parry(
            seed in 0u64..u64::MAX,
            cx in -30.0f64..30.0, cy in -30.0f64..30.0, yaw in -4.0f64..4.0,
            length in 0.5f64..6.0, width in 0.3f64..3.0,
            touch in 0usize..3,
        ) {
            let mut rng = Xorshift(seed | 1);
            let mut next = || rng.uniform();
            let mut lines = Vec::new();
            for _ in 0..3 {
                let k = 2 + (next() * 30.0) as usize;
                let (mut x, mut y) = (next() * 60.0 - 30.0, next() * 60.0 - 30.0);
                let mut pts = Vec::new();
                for _ in 0..k {
                    pts.extend([x, y]);
                    if next() > 0.1 {
                        x += next() * 8.0 - 4.0;
                        y += next() * 8.0 - 4.0;
                    }
                }
                lines.push(ndarray::Array2::from_shape_vec((k, 2), pts).expect("shape"));
            }
            let mut b = Obb::new([cx, cy], yaw, length, width);
            if touch > 0 {
                // move the box so that a corner (1) or the middle of its front side (2) lies exactly
                // on a point of a segment
                let line = &lines[0];
                let i = 1 + (next() * (line.nrows() - 1) as f64) as usize % (line.nrows() - 1);
                let u = next();
                let p = [
                    line[[i - 1, 0]] + u * (line[[i, 0]] - line[[i - 1, 0]]),
                    line[[i - 1, 1]] + u * (line[[i, 1]] - line[[i - 1, 1]]),
                ];
                let [hl, hw] = b.half_extents;
                let (ox, oy) = if touch == 1 { (hl, hw) } else { (hl, 0.0) };
                b.centre = [p[0] - (b.cos * ox - b.sin * oy), p[1] - (b.sin * ox + b.cos * oy)];
            }
            let rb = RoadBoundary::new(&lines.iter().map(|l| l.view()).collect::<Vec<_>>()).unwrap();
            proptest::prop_assert_eq!(rb.hits(&b), parry_polyline_hits(&lines, &b));
            // A trajectory of 23 boxes through the box (4 full blocks and a short one): the first
            // hit by blocks is the first box parry says touches.
            let (vx, vy) = (next() * 4.0 - 2.0, next() * 4.0 - 2.0);
            let path: Vec<Obb> = (0..23)
                .map(|k| {
                    let t = k as f64 - 11.0;
                    Obb { centre: [b.centre[0] + vx * t, b.centre[1] + vy * t], ..b }
                })
                .collect();
            let expected = path.iter().position(|o| parry_polyline_hits(&lines, o));
            proptest::prop_assert_eq!(rb.first_hit(path.iter().copied()), expected);
        }
    }

    /// parry calls a box touching up to about 1e-7 m away from a segment (its tolerance): the
    /// boundary must keep parry's answer there, so [`TOUCH_BAND`] (1e-6 m) hands every such case to
    /// parry. Boxes at gaps from -1e-6 to 2e-6 m beside segments of every direction, side-on or at a
    /// corner.
    #[test]
    fn road_boundary_keeps_parrys_answer_within_its_tolerance() {
        let mut rng = Xorshift(12345);
        let mut next = || rng.uniform();
        let mut parry_touch_apart = 0;
        for gap in [
            -1e-6, -1e-9, 0.0, 1e-10, 1e-9, 1e-8, 5e-8, 1e-7, 1.2e-7, 5e-7, 1e-6, 2e-6,
        ] {
            for _ in 0..3000 {
                let (ax, ay) = (next() * 200.0 - 100.0, next() * 200.0 - 100.0);
                let ang = next() * 6.3;
                let (ux, uy) = (ang.cos(), ang.sin());
                let len = 1.0 + next() * 10.0;
                let line = ndarray::array![[ax, ay], [ax + len * ux, ay + len * uy]];
                let yaw = if next() < 0.5 {
                    ang
                } else {
                    ang + next() * 6.3
                };
                let b0 = Obb::new([0.0, 0.0], yaw, 4.5, 1.8);
                // the box's support along the segment's normal, placed `gap` beyond the segment
                let (nx, ny) = (-uy, ux);
                let r = b0.projected_radius([nx, ny]);
                let mid = [ax + 0.5 * len * ux, ay + 0.5 * len * uy];
                let b = Obb {
                    centre: [mid[0] + nx * (r + gap), mid[1] + ny * (r + gap)],
                    ..b0
                };
                let parry = parry_polyline_hits(std::slice::from_ref(&line), &b);
                let rb = RoadBoundary::new(&[line.view()]).unwrap();
                assert_eq!(rb.hits(&b), parry, "gap {gap:e}, {b:?}, {line:?}");
                if parry && sat_separation(&b, &rb.segments[0]) > 0.0 {
                    parry_touch_apart += 1;
                }
            }
        }
        // the case this guards: parry says touching where the exact separation is positive
        assert!(parry_touch_apart > 1000, "{parry_touch_apart}");
    }

    #[test]
    fn obb_overlap_is_symmetric_and_rotation_aware() {
        let a = Obb::new([0.0, 0.0], 0.3, 4.5, 1.8);
        for k in 0..50 {
            let b = Obb::new([0.2 * k as f64 - 5.0, 1.0], 0.1 * k as f64, 4.0, 1.7);
            assert_eq!(obb_overlap(&a, &b), obb_overlap(&b, &a));
        }
        // Diagonal neighbours: AABBs overlap, boxes do not.
        let a = Obb::new([0.0, 0.0], std::f64::consts::FRAC_PI_4, 4.0, 0.5);
        let b = Obb::new([1.5, -1.5], std::f64::consts::FRAC_PI_4, 4.0, 0.5);
        assert!(!obb_overlap(&a, &b));
    }

    /// Regression (session 39): a (K, 1) boundary polyline or reference path panicked in `new`, a
    /// one-point reference path panicked in its first `distance`, a one-point boundary polyline was
    /// dropped and a NaN one never hit; each is now an error naming the argument (and the
    /// polyline's index).
    #[test]
    fn session_39_bad_polylines_are_errors() {
        let good = array![[-10.0, 2.0], [10.0, 2.0]];
        let one_col = ndarray::Array2::<f64>::zeros((3, 1));
        let one_row = array![[1.0, 2.0]];
        let nan = array![[-10.0, 2.0], [f64::NAN, 2.0]];
        for (bad, what) in [(&one_col, "shape"), (&one_row, "at least 2"), (&nan, "NaN")] {
            let err = RoadBoundary::new(&[good.view(), bad.view()]).unwrap_err();
            assert_eq!(err.arg(), "road_boundary", "{err}");
            let msg = err.to_string();
            assert!(
                msg.contains("polyline 1") || msg.contains("road_boundary[1"),
                "the index of the polyline: {err}"
            );
            assert!(err.to_string().contains(what), "{err}");
            let err = ReferencePath::new(&bad.view()).unwrap_err();
            assert_eq!(err.arg(), "reference_path", "{err}");
            assert!(err.to_string().contains(what), "{err}");
        }
    }

    #[test]
    fn reference_path_distance() {
        let path = array![[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]];
        let rp = ReferencePath::new(&path.view()).unwrap();
        assert!((rp.distance([5.0, 2.0]) - 2.0).abs() < 1e-12);
        assert!((rp.distance([12.0, 5.0]) - 2.0).abs() < 1e-12);
        assert!((rp.distance([-3.0, 4.0]) - 5.0).abs() < 1e-12);
    }

    /// Regression (session 37): a segment of length 1e-161 m has a subnormal squared length, whose
    /// inverse overflowed to inf; 0 * inf made the projection NaN and the lateral cost infinite.
    #[test]
    fn regression_a_segment_with_a_subnormal_squared_length_is_a_point() {
        for tiny in [1e-161, 1e-200, 5e-324, 0.0] {
            let path = array![[0.0, 0.0], [tiny, 0.0]];
            let rp = ReferencePath::new(&path.view()).unwrap();
            assert_eq!(rp.distance([0.0, 2.0]), 2.0, "segment length {tiny}");
        }
    }

    /// The distance of `p` to a polyline, segment by segment (the oracle of the path tests).
    fn brute_distance(path: &ndarray::Array2<f64>, p: [f64; 2]) -> f64 {
        (1..path.nrows())
            .map(|i| {
                let a = [path[[i - 1, 0]], path[[i - 1, 1]]];
                let d = [path[[i, 0]] - a[0], path[[i, 1]] - a[1]];
                let l2 = d[0] * d[0] + d[1] * d[1];
                let inv = if l2 > 0.0 { 1.0 / l2 } else { 0.0 };
                segment_distance2(&[a[0], a[1], d[0], d[1], inv], p)
            })
            .fold(f64::INFINITY, f64::min)
            .sqrt()
    }

    #[test]
    fn reference_path_distance_matches_brute_force_over_many_chunks() {
        // A winding path of 200 segments (13 chunks), points near and far.
        let k = 201;
        let path = ndarray::Array2::from_shape_fn((k, 2), |(i, c)| {
            let s = i as f64 * 0.5;
            if c == 0 {
                10.0 * (s / 15.0).cos() + s * 0.3
            } else {
                10.0 * (s / 15.0).sin()
            }
        });
        let rp = ReferencePath::new(&path.view()).unwrap();
        let brute = |p: [f64; 2]| brute_distance(&path, p);
        let hint = std::cell::Cell::new(7);
        for i in 0..400 {
            let p = [
                -20.0 + 0.17 * i as f64,
                -15.0 + 0.077 * ((i * 37) % 400) as f64,
            ];
            assert_eq!(rp.distance(p), brute(p), "{p:?}");
            // A hint carried from query to query (any chunk) changes nothing.
            assert_eq!(
                rp.distance_with_hint(p, &hint),
                brute(p),
                "{p:?} with a hint"
            );
        }
        // Queries that follow the path (the hint right, the short path taken), on the winding path
        // and on a hairpin whose two legs run 3 m apart (small clearances: the certificate must
        // fail there and the full search decide).
        let hairpin = ndarray::Array2::from_shape_fn((161, 2), |(i, c)| {
            let s = i as f64 * 0.5;
            let (x, y) = if s <= 40.0 {
                (s, 0.0)
            } else {
                let a = (s - 40.0) / 1.5; // half a turn of radius 1.5 m over 4.7 m
                if a <= std::f64::consts::PI {
                    (40.0 + 1.5 * a.sin(), 1.5 - 1.5 * a.cos())
                } else {
                    (40.0 - (s - 40.0 - 1.5 * std::f64::consts::PI), 3.0)
                }
            };
            if c == 0 { x } else { y }
        });
        for path in [&path, &hairpin] {
            let rp = ReferencePath::new(&path.view()).unwrap();
            let k = path.nrows();
            let brute = |p: [f64; 2]| brute_distance(path, p);
            let hint = std::cell::Cell::new(0);
            for i in 0..k {
                for off in [-2.0, -0.7, 0.0, 0.4, 1.6] {
                    let p = [path[[i, 0]] + 0.3 * off, path[[i, 1]] + off];
                    assert_eq!(rp.distance_with_hint(p, &hint), brute(p), "{p:?}");
                }
            }
        }
        // A repeated vertex (a degenerate segment) is a point.
        let path = array![[0.0, 0.0], [0.0, 0.0], [4.0, 0.0]];
        let rp = ReferencePath::new(&path.view()).unwrap();
        assert!((rp.distance([-3.0, 4.0]) - 5.0).abs() < 1e-12);
    }
}
