//! Projection of world points onto the reference polyline: each point's arc length and signed
//! lateral offset (left positive), as `irpred.planning.ReferencePath.project` defines them.
//!
//! Entry point: [`project`].
//!
//! The rule (the NumPy code this replaced): the nearest **vertex** first (lowest index on ties),
//! then the exact foot point on its two adjacent segments (the one of the two nearer the point, the
//! first on ties); the arc length is interpolated along that segment and the offset's sign is the
//! side of it the point lies on (0 on it). The vertex search visits chunks of [`CHUNK`] vertices
//! through their bounding boxes: a chunk whose box lies farther than the best vertex so far cannot
//! hold a nearer one, so a query costs about K / [`CHUNK`] box tests instead of K distances. The
//! search starts in the chunk of the previous point's vertex (consecutive points of a line or a
//! trajectory are close), which changes how much is visited, never the answer.
//!
//! ```
//! // a straight reference along x: the point (3, -1) is 3 m along it and 1 m to its right
//! let s = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
//! let y = [0.0; 6];
//! let out = frenet::project(&s, &s, &y, &[3.0, -1.0]).unwrap();
//! assert_eq!((out.s[0], out.d[0]), (3.0, -1.0));
//! ```

use crate::{FrenetError, check_finite, check_reference, fail};

/// Vertices per chunk of the vertex search.
pub const CHUNK: usize = 16;

/// What [`project`] returns, one entry per point.
#[derive(Debug, Clone, PartialEq)]
pub struct Projection {
    /// Arc length \[m\] of the foot point.
    pub s: Vec<f64>,
    /// Signed lateral offset \[m\], left of the reference positive.
    pub d: Vec<f64>,
}

/// Arc length and signed lateral offset of the P points `points` ((P, 2) row-major x, y) on the
/// reference polyline of K >= 2 samples (`s` strictly increasing, world `x`, `y`).
///
/// # Errors
/// [`FrenetError`] naming the argument: tables of different lengths, fewer than 2 samples,
/// non-finite values, `s` not increasing, `points` of odd length, a point so far from the reference
/// (about 1e154 m) that its squared distance overflows (regression, session 39: such a point got an
/// infinite offset and the arc length of the first vertex, without an error).
pub fn project(s: &[f64], x: &[f64], y: &[f64], points: &[f64]) -> Result<Projection, FrenetError> {
    check_reference(s, &[("reference.x", x), ("reference.y", y)])?;
    if !points.len().is_multiple_of(2) {
        return fail(
            "points",
            format!("must hold (x, y) pairs, got {} values", points.len()),
        );
    }
    check_finite("points", points)?;
    let boxes = chunk_boxes(x, y);
    let n = points.len() / 2;
    let mut out = Projection {
        s: Vec::with_capacity(n),
        d: Vec::with_capacity(n),
    };
    let mut hint = 0;
    for (i, p) in points.chunks_exact(2).enumerate() {
        let p = [p[0], p[1]];
        let near = nearest_vertex(x, y, &boxes, p, &mut hint);
        let (sp, dp) = on_segments(s, x, y, near, p);
        if !(sp.is_finite() && dp.is_finite()) {
            return fail(
                "points",
                format!(
                    "point {i} ({:?}, {:?}) lies too far from the reference: its squared distance \
                     overflows",
                    p[0], p[1]
                ),
            );
        }
        out.s.push(sp);
        out.d.push(dp);
    }
    Ok(out)
}

/// The bounding box [min x, min y, max x, max y] of each chunk of [`CHUNK`] vertices.
fn chunk_boxes(x: &[f64], y: &[f64]) -> Vec<[f64; 4]> {
    x.chunks(CHUNK)
        .zip(y.chunks(CHUNK))
        .map(|(cx, cy)| {
            let mut b = [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ];
            for (&vx, &vy) in cx.iter().zip(cy) {
                b = [b[0].min(vx), b[1].min(vy), b[2].max(vx), b[3].max(vy)];
            }
            b
        })
        .collect()
}

/// The squared distance of `p` to box `b` (0 inside): no vertex of the chunk is nearer.
#[inline]
fn box_d2(b: &[f64; 4], p: [f64; 2]) -> f64 {
    let dx = (b[0] - p[0]).max(p[0] - b[2]).max(0.0);
    let dy = (b[1] - p[1]).max(p[1] - b[3]).max(0.0);
    dx * dx + dy * dy
}

/// The index of the vertex nearest `p` (the lowest on ties), starting from chunk `hint`, which it
/// sets to the winner's chunk.
fn nearest_vertex(
    x: &[f64],
    y: &[f64],
    boxes: &[[f64; 4]],
    p: [f64; 2],
    hint: &mut usize,
) -> usize {
    let mut best = (f64::INFINITY, usize::MAX);
    let visit = |c: usize, best: &mut (f64, usize)| {
        let end = ((c + 1) * CHUNK).min(x.len());
        for i in c * CHUNK..end {
            let (dx, dy) = (x[i] - p[0], y[i] - p[1]);
            let d2 = dx * dx + dy * dy;
            if d2 < best.0 || (d2 == best.0 && i < best.1) {
                *best = (d2, i);
            }
        }
    };
    let first = (*hint).min(boxes.len() - 1);
    visit(first, &mut best);
    for (c, b) in boxes.iter().enumerate() {
        // `<=`: a chunk at exactly the best distance may hold a tie with a lower index.
        if c != first && box_d2(b, p) <= best.0 {
            visit(c, &mut best);
        }
    }
    *hint = best.1 / CHUNK;
    best.1
}

/// The foot point of a query on one segment: what the arc length and the offset are read from.
struct Foot {
    /// Squared distance from the query.
    dist2: f64,
    /// The segment (from vertex `k` to `k + 1`) ...
    k: usize,
    /// ... the foot's parameter on it in [0, 1] ...
    u: f64,
    /// ... the query minus the foot ...
    rel: [f64; 2],
    /// ... and the segment's direction (vertex `k + 1` minus vertex `k`).
    ab: [f64; 2],
}

/// Arc length and signed offset of `p` on the nearer of the two segments next to vertex `near`,
/// with the operations of the NumPy rule in the same order (so the same bits for the same vertex).
fn on_segments(s: &[f64], x: &[f64], y: &[f64], near: usize, p: [f64; 2]) -> (f64, f64) {
    let last = x.len() - 2;
    let foot_on = |k: usize| {
        let (a, ab) = ([x[k], y[k]], [x[k + 1] - x[k], y[k + 1] - y[k]]);
        let ab2 = (ab[0] * ab[0] + ab[1] * ab[1]).max(1e-12);
        let u = (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / ab2).clamp(0.0, 1.0);
        let foot = [a[0] + u * ab[0], a[1] + u * ab[1]];
        let rel = [p[0] - foot[0], p[1] - foot[1]];
        Foot {
            dist2: rel[0] * rel[0] + rel[1] * rel[1],
            k,
            u,
            rel,
            ab,
        }
    };
    let (before, after) = (
        foot_on(near.saturating_sub(1).min(last)),
        foot_on(near.min(last)),
    );
    // the first of the two on ties (NumPy's argmin)
    let f = if after.dist2 < before.dist2 {
        after
    } else {
        before
    };
    let along = s[f.k] + f.u * (s[f.k + 1] - s[f.k]);
    let cross = f.ab[0] * f.rel[1] - f.ab[1] * f.rel[0];
    let sign = if cross > 0.0 {
        1.0
    } else if cross < 0.0 {
        -1.0
    } else {
        0.0
    };
    (along, sign * f.dist2.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The rule without the chunks: every vertex measured.
    fn brute_vertex(x: &[f64], y: &[f64], p: [f64; 2]) -> usize {
        let mut best = (f64::INFINITY, 0);
        for i in 0..x.len() {
            let d2 = (x[i] - p[0]).powi(2) + (y[i] - p[1]).powi(2);
            if d2 < best.0 {
                best = (d2, i);
            }
        }
        best.1
    }

    fn spiral(k: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let (mut s, mut x, mut y) = (vec![0.0], vec![0.0], vec![0.0]);
        for i in 1..k {
            let a = 0.05 * i as f64;
            let r = 5.0 + 0.5 * a;
            let (nx, ny) = (r * a.cos(), r * a.sin());
            let step = (nx - x[i - 1]).hypot(ny - y[i - 1]);
            s.push(s[i - 1] + step);
            x.push(nx);
            y.push(ny);
        }
        (s, x, y)
    }

    #[test]
    fn chunked_search_finds_the_brute_force_vertex() {
        let (_, x, y) = spiral(300);
        let boxes = chunk_boxes(&x, &y);
        let mut hint = 7;
        let mut state = 12345u64;
        for _ in 0..2000 {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = (state >> 11) as f64 / (1u64 << 53) as f64;
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let v = (state >> 11) as f64 / (1u64 << 53) as f64;
            let p = [40.0 * u - 20.0, 40.0 * v - 20.0];
            assert_eq!(
                nearest_vertex(&x, &y, &boxes, p, &mut hint),
                brute_vertex(&x, &y, p),
                "{p:?}"
            );
        }
    }

    #[test]
    fn ties_go_to_the_lowest_vertex_whatever_the_hint() {
        // a U-turn over three chunks: out along y = 0 (vertices 0-20), back along y = 2 (23-43);
        // (5, 1) is exactly 1 m from vertex 5 and from vertex 38
        let mut x: Vec<f64> = (0..=20).map(f64::from).collect();
        let mut y = vec![0.0; 21];
        x.extend([21.0, 21.0]);
        y.extend([0.5, 1.5]);
        x.extend((0..=20).rev().map(f64::from));
        y.extend([2.0; 21]);
        let boxes = chunk_boxes(&x, &y);
        assert!(boxes.len() >= 3);
        assert_eq!((x[38], y[38]), (5.0, 2.0));
        for hint in [0, 1, 2] {
            let mut h = hint;
            assert_eq!(nearest_vertex(&x, &y, &boxes, [5.0, 1.0], &mut h), 5);
            assert_eq!(h, 0);
        }
    }

    #[test]
    fn offsets_are_signed_left_positive_and_zero_on_the_line() {
        let (s, x, y) = ([0.0, 10.0], [0.0, 10.0], [0.0, 0.0]);
        let out = project(
            &s,
            &x,
            &y,
            &[2.5, 1.5, 2.5, -1.5, 4.0, 0.0, -3.0, 0.0, 12.0, 4.0],
        )
        .unwrap();
        assert_eq!(out.s, vec![2.5, 2.5, 4.0, 0.0, 10.0]);
        assert_eq!(out.d[..3], [1.5, -1.5, 0.0]);
        assert_eq!(out.d[3], 0.0); // on the line's backward extension: the side's sign is 0
        assert!((out.d[4] - 20f64.sqrt()).abs() < 1e-12); // past the end: distance to the last vertex, left
    }

    /// Regression (session 39): a point about 1e154 m or more from every vertex overflowed the
    /// squared distances: every vertex tied at infinity, the first won, and the point came back with
    /// the arc length of the reference's start and an infinite offset. Now an error naming the
    /// point; a point as far as the squares allow is still projected.
    #[test]
    fn session_39_a_point_whose_squared_distance_overflows_is_an_error() {
        let s: Vec<f64> = (0..200).map(|i| i as f64).collect();
        let z = vec![0.0; 200];
        for far in [[1e308, -1e308], [3.0, 1e155], [-2e154, 0.0]] {
            let err = project(&s, &s, &z, &[3.0, 1.0, far[0], far[1]]).unwrap_err();
            assert_eq!(err.arg, "points", "{err}");
            assert!(err.rule.contains("point 1"), "{err}");
        }
        let out = project(&s, &s, &z, &[1e150, -1e150]).unwrap();
        assert!(out.s[0].is_finite() && out.d[0].is_finite() && out.d[0] < -1e150);
    }

    #[test]
    fn bad_input_names_the_argument() {
        let s = [0.0, 1.0];
        let err = project(&s, &s, &[0.0], &[0.0, 0.0]).unwrap_err();
        assert_eq!(err.arg, "reference.y");
        assert_eq!(
            project(&[0.0, 0.0], &s, &s, &[]).unwrap_err().arg,
            "reference.s"
        );
        assert_eq!(project(&s, &s, &s, &[0.0]).unwrap_err().arg, "points");
        assert_eq!(
            project(&s, &s, &s, &[0.0, f64::NAN]).unwrap_err().arg,
            "points"
        );
        assert!(project(&s, &s, &s, &[]).unwrap().s.is_empty());
    }
}
