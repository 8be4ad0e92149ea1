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
//!   A polyline has no interior: only touching or crossing a line counts.
//! - [`ReferencePath`]: the planner's reference path; [`ReferencePath::distance`] of a point to it.

use ndarray::ArrayView2;
use parry2d_f64::bounding_volume::Aabb;
use parry2d_f64::math::{Pose, Vector};
use parry2d_f64::query::{self, PointQuery};
use parry2d_f64::shape::{Cuboid, Polyline};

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

/// The road boundary of one scene: parry polylines with their bounding boxes.
#[derive(Clone)]
pub struct RoadBoundary {
    lines: Vec<(Polyline, Aabb)>,
}

impl std::fmt::Debug for RoadBoundary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RoadBoundary")
            .field("polylines", &self.lines.len())
            .finish()
    }
}

impl RoadBoundary {
    /// Build the polylines (each (K, 2) with K >= 2, validated by [`crate::input::Scene::validate`]).
    pub fn new(polylines: &[ArrayView2<'_, f64>]) -> Self {
        let lines = polylines
            .iter()
            .filter(|p| p.nrows() >= 2)
            .map(|p| {
                let vertices: Vec<Vector> = p
                    .rows()
                    .into_iter()
                    .map(|r| Vector::new(r[0], r[1]))
                    .collect();
                let line = Polyline::new(vertices, None);
                let aabb = line.aabb(&Pose::IDENTITY);
                (line, aabb)
            })
            .collect();
        RoadBoundary { lines }
    }

    /// No polylines at all.
    pub fn is_empty(&self) -> bool {
        self.lines.is_empty()
    }

    /// Whether the box touches any boundary polyline.
    pub fn hits(&self, b: &Obb) -> bool {
        let he = b.aabb_half_extents();
        let (lo, hi) = (
            [b.centre[0] - he[0], b.centre[1] - he[1]],
            [b.centre[0] + he[0], b.centre[1] + he[1]],
        );
        let cuboid = Cuboid::new(Vector::new(b.half_extents[0], b.half_extents[1]));
        let pose = Pose::new(Vector::new(b.centre[0], b.centre[1]), b.sin.atan2(b.cos));
        self.lines.iter().any(|(line, aabb)| {
            // Cheap cull before parry.
            if hi[0] < aabb.mins.x
                || lo[0] > aabb.maxs.x
                || hi[1] < aabb.mins.y
                || lo[1] > aabb.maxs.y
            {
                return false;
            }
            match query::intersection_test(&pose, &cuboid, &Pose::IDENTITY, line) {
                Ok(hit) => hit.intersecting,
                // Not expected for cuboid-polyline; fall back to the per-segment SAT.
                Err(_) => {
                    let pos12 = pose.inverse();
                    line.segments().any(|s| {
                        query::details::intersection_test_cuboid_segment(&pos12, &cuboid, &s)
                    })
                }
            }
        })
    }

    /// The first index into `boxes` whose box touches the boundary.
    pub fn first_hit(&self, boxes: impl IntoIterator<Item = Obb>) -> Option<usize> {
        if self.is_empty() {
            return None;
        }
        boxes.into_iter().position(|b| self.hits(&b))
    }
}

/// The reference path of the lateral-offset planner term.
#[derive(Clone)]
pub struct ReferencePath {
    line: Polyline,
}

impl std::fmt::Debug for ReferencePath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReferencePath")
            .field("points", &self.line.vertices().len())
            .finish()
    }
}

impl ReferencePath {
    /// Build the path from a validated (K, 2) array, K >= 2.
    pub fn new(points: &ArrayView2<'_, f64>) -> Self {
        let vertices: Vec<Vector> = points
            .rows()
            .into_iter()
            .map(|r| Vector::new(r[0], r[1]))
            .collect();
        ReferencePath {
            line: Polyline::new(vertices, None),
        }
    }

    /// Unsigned distance of `p` to the path (m).
    pub fn distance(&self, p: [f64; 2]) -> f64 {
        self.line
            .distance_to_local_point(Vector::new(p[0], p[1]), false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn box_crossing_a_line_hits_and_parallel_box_does_not() {
        let line = array![[-10.0, 2.0], [10.0, 2.0]];
        let rb = RoadBoundary::new(&[line.view()]);
        assert!(!rb.hits(&Obb::new([0.0, 0.0], 0.0, 4.5, 1.8)));
        assert!(rb.hits(&Obb::new([0.0, 1.5], 0.0, 4.5, 1.8)));
        // Rotated by 90°: the 4.5 m length now reaches y = 2.25.
        assert!(rb.hits(&Obb::new([0.0, 0.0], std::f64::consts::FRAC_PI_2, 4.5, 1.8)));
        let boxes = (0..10).map(|k| Obb::new([0.0, -1.0 + 0.3 * k as f64], 0.0, 4.5, 1.8));
        // Upper edge y + 0.9 >= 2 first at k = 7 (y = 1.1).
        assert_eq!(rb.first_hit(boxes), Some(7));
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

    #[test]
    fn reference_path_distance() {
        let path = array![[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]];
        let rp = ReferencePath::new(&path.view());
        assert!((rp.distance([5.0, 2.0]) - 2.0).abs() < 1e-12);
        assert!((rp.distance([12.0, 5.0]) - 2.0).abs() < 1e-12);
        assert!((rp.distance([-3.0, 4.0]) - 5.0).abs() < 1e-12);
    }
}
