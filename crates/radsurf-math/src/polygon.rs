//! Convex polygons: validated construction, containment, area, centroid, projection, and
//! clipping by half-planes (the building block of bounded Voronoi cells).

use crate::Point;
use thiserror::Error;

/// Why a vertex list is not a usable convex polygon.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PolygonError {
    /// Fewer than three distinct, non-collinear vertices.
    #[error("a polygon needs at least 3 vertices, got {0}")]
    TooFewVertices(usize),
    /// A coordinate is NaN or infinite.
    #[error("vertex {0} has a non-finite coordinate")]
    NonFinite(usize),
    /// Two consecutive vertices coincide.
    #[error("vertices {0} and {1} coincide")]
    DuplicateVertex(usize, usize),
    /// All vertices lie on one line: the polygon has no area.
    #[error("the vertices are collinear: the polygon has no area")]
    Degenerate,
    /// The boundary turns both ways.
    #[error("the polygon is not convex at vertex {0}")]
    NonConvex(usize),
    /// The boundary turns one way but winds around more than once.
    #[error("the polygon's boundary intersects itself")]
    SelfIntersecting,
}

/// A convex polygon with counter-clockwise vertices, no two consecutive ones equal and no
/// three consecutive ones collinear.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvexPolygon {
    /// Vertices in counter-clockwise order.
    vertices: Vec<Point>,
}

#[inline]
fn cross(o: Point, a: Point, b: Point) -> f64 {
    (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
}

impl ConvexPolygon {
    /// Validates a vertex list in either orientation. A closing vertex equal to the first is
    /// dropped, and so are vertices collinear with their neighbours; anything else that is
    /// not a simple convex polygon with positive area is an error.
    pub fn new(points: &[Point]) -> Result<Self, PolygonError> {
        if let Some(i) = points
            .iter()
            .position(|p| !(p.x.is_finite() && p.y.is_finite()))
        {
            return Err(PolygonError::NonFinite(i));
        }
        let mut pts: Vec<Point> = points.to_vec();
        if pts.len() > 1 && pts.first() == pts.last() {
            pts.pop();
        }
        if pts.len() < 3 {
            return Err(PolygonError::TooFewVertices(pts.len()));
        }
        let n = pts.len();
        for i in 0..n {
            let j = (i + 1) % n;
            if pts[i] == pts[j] {
                return Err(PolygonError::DuplicateVertex(i, j));
            }
        }
        // Scale for the collinearity tolerance.
        let (mut lo, mut hi) = (pts[0], pts[0]);
        for p in &pts {
            lo = Point::new(lo.x.min(p.x), lo.y.min(p.y));
            hi = Point::new(hi.x.max(p.x), hi.y.max(p.y));
        }
        let scale = (hi - lo).norm();
        let tol = 1e-12 * scale * scale;
        // Drop collinear vertices, remembering the original indices for error messages.
        let mut kept: Vec<(usize, Point)> = pts.iter().copied().enumerate().collect();
        loop {
            let m = kept.len();
            if m < 3 {
                return Err(PolygonError::Degenerate);
            }
            let mut removed = false;
            for k in 0..m {
                let (a, b, c) = (kept[(k + m - 1) % m].1, kept[k].1, kept[(k + 1) % m].1);
                if cross(a, b, c).abs() <= tol {
                    kept.remove(k);
                    removed = true;
                    break;
                }
            }
            if !removed {
                break;
            }
        }
        let m = kept.len();
        let sign = cross(kept[m - 1].1, kept[0].1, kept[1].1).signum();
        for k in 0..m {
            let (a, b, c) = (kept[(k + m - 1) % m].1, kept[k].1, kept[(k + 1) % m].1);
            if cross(a, b, c).signum() != sign {
                return Err(PolygonError::NonConvex(kept[k].0));
            }
        }
        // All turns agree: the total turning is 2π·w; w = 1 exactly for a simple polygon.
        let mut turning = 0.0;
        for k in 0..m {
            let (a, b, c) = (kept[(k + m - 1) % m].1, kept[k].1, kept[(k + 1) % m].1);
            let (u, v) = (b - a, c - b);
            turning += f64::atan2(u.x * v.y - u.y * v.x, u.dot(&v));
        }
        if (turning.abs() - std::f64::consts::TAU).abs() > 1e-6 {
            return Err(PolygonError::SelfIntersecting);
        }
        let mut vertices: Vec<Point> = kept.into_iter().map(|(_, p)| p).collect();
        if sign < 0.0 {
            vertices.reverse();
        }
        Ok(Self { vertices })
    }

    /// [`ConvexPolygon::new`] from `[x, y]` pairs, the form of scenario files, plans and
    /// operator commands.
    pub fn from_xy(vertices: &[[f64; 2]]) -> Result<Self, PolygonError> {
        let pts: Vec<Point> = vertices.iter().map(|v| Point::new(v[0], v[1])).collect();
        Self::new(&pts)
    }

    /// The vertices as `[x, y]` pairs (the inverse of [`ConvexPolygon::from_xy`]).
    pub fn to_xy(&self) -> Vec<[f64; 2]> {
        self.vertices.iter().map(|p| [p.x, p.y]).collect()
    }

    /// An axis-aligned rectangle.
    pub fn rectangle(min: Point, max: Point) -> Result<Self, PolygonError> {
        Self::new(&[min, Point::new(max.x, min.y), max, Point::new(min.x, max.y)])
    }

    /// The vertices, counter-clockwise.
    pub fn vertices(&self) -> &[Point] {
        &self.vertices
    }

    /// Area (positive).
    pub fn area(&self) -> f64 {
        let v = &self.vertices;
        let o = v[0];
        (1..v.len() - 1)
            .map(|i| cross(o, v[i], v[i + 1]))
            .sum::<f64>()
            * 0.5
    }

    /// Centroid of the area.
    pub fn centroid(&self) -> Point {
        let v = &self.vertices;
        let o = v[0];
        let (mut a, mut cx, mut cy) = (0.0, 0.0, 0.0);
        for i in 1..v.len() - 1 {
            let t = cross(o, v[i], v[i + 1]);
            a += t;
            cx += t * (o.x + v[i].x + v[i + 1].x);
            cy += t * (o.y + v[i].y + v[i + 1].y);
        }
        Point::new(cx / (3.0 * a), cy / (3.0 * a))
    }

    /// Whether `p` is inside or on the boundary (within `1e-9` of the polygon's size).
    pub fn contains(&self, p: Point) -> bool {
        let v = &self.vertices;
        let n = v.len();
        let tol = 1e-9 * self.diameter_hint();
        (0..n).all(|i| {
            let (a, b) = (v[i], v[(i + 1) % n]);
            cross(a, b, p) / (b - a).norm() >= -tol
        })
    }

    fn diameter_hint(&self) -> f64 {
        let (lo, hi) = self.bounds();
        (hi - lo).norm().max(f64::MIN_POSITIVE)
    }

    /// Bounding box `(min, max)`.
    pub fn bounds(&self) -> (Point, Point) {
        let mut lo = self.vertices[0];
        let mut hi = lo;
        for p in &self.vertices {
            lo = Point::new(lo.x.min(p.x), lo.y.min(p.y));
            hi = Point::new(hi.x.max(p.x), hi.y.max(p.y));
        }
        (lo, hi)
    }

    /// The nearest point of the polygon to `p` (`p` itself if inside).
    pub fn project(&self, p: Point) -> Point {
        if self.contains(p) {
            return p;
        }
        let v = &self.vertices;
        let n = v.len();
        let mut best = v[0];
        let mut best_d = f64::INFINITY;
        for i in 0..n {
            let (a, b) = (v[i], v[(i + 1) % n]);
            let d = b - a;
            let t = ((p - a).dot(&d) / d.norm_squared()).clamp(0.0, 1.0);
            let q = a + d * t;
            let dq = (p - q).norm_squared();
            if dq < best_d {
                best_d = dq;
                best = q;
            }
        }
        best
    }

    /// The part of the polygon where `normal · x <= offset`, or `None` if that has no area.
    pub fn clip(&self, normal: nalgebra::Vector2<f64>, offset: f64) -> Option<Self> {
        let v = &self.vertices;
        let n = v.len();
        let scale = normal.norm() * self.diameter_hint();
        let side = |p: Point| normal.dot(&p.coords) - offset;
        let mut out: Vec<Point> = Vec::with_capacity(n + 1);
        for i in 0..n {
            let (a, b) = (v[i], v[(i + 1) % n]);
            let (sa, sb) = (side(a), side(b));
            if sa <= 0.0 {
                out.push(a);
            }
            if (sa < 0.0 && sb > 0.0) || (sa > 0.0 && sb < 0.0) {
                let t = sa / (sa - sb);
                out.push(a + (b - a) * t);
            }
        }
        Self::from_clipped(
            out,
            1e-12 * scale.max(f64::MIN_POSITIVE) * self.diameter_hint(),
        )
    }

    /// Cleans a clipped vertex list (convex by construction): drops repeats and collinear
    /// points, and returns `None` if no area is left.
    fn from_clipped(mut pts: Vec<Point>, tol: f64) -> Option<Self> {
        pts.dedup_by(|a, b| (*a - *b).norm_squared() == 0.0);
        while pts.len() > 1 && pts.first() == pts.last() {
            pts.pop();
        }
        let mut changed = true;
        while changed && pts.len() >= 3 {
            changed = false;
            let m = pts.len();
            for k in 0..m {
                let (a, b, c) = (pts[(k + m - 1) % m], pts[k], pts[(k + 1) % m]);
                if cross(a, b, c) <= tol {
                    pts.remove(k);
                    changed = true;
                    break;
                }
            }
        }
        if pts.len() < 3 {
            return None;
        }
        let poly = Self { vertices: pts };
        (poly.area() > 0.0).then_some(poly)
    }

    /// The `x` extent of the polygon on the horizontal line at height `y`, if it crosses it.
    pub fn x_span(&self, y: f64) -> Option<(f64, f64)> {
        let v = &self.vertices;
        let n = v.len();
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for i in 0..n {
            let (a, b) = (v[i], v[(i + 1) % n]);
            let (ymin, ymax) = if a.y < b.y { (a.y, b.y) } else { (b.y, a.y) };
            if y < ymin || y > ymax {
                continue;
            }
            if a.y == b.y {
                lo = lo.min(a.x.min(b.x));
                hi = hi.max(a.x.max(b.x));
            } else {
                let x = a.x + (b.x - a.x) * (y - a.y) / (b.y - a.y);
                lo = lo.min(x);
                hi = hi.max(x);
            }
        }
        (lo <= hi).then_some((lo, hi))
    }

    /// The polygon with every edge moved inward by `d` (the points at least `d` from every
    /// edge's line), or `None` if nothing with area is left.
    pub fn inset(&self, d: f64) -> Option<Self> {
        let v = &self.vertices;
        let n = v.len();
        let mut out = self.clone();
        for i in 0..n {
            let (a, b) = (v[i], v[(i + 1) % n]);
            let e = b - a;
            // Counter-clockwise: the outward normal is the edge turned clockwise.
            let normal = nalgebra::Vector2::new(e.y, -e.x) / e.norm();
            out = out.clip(normal, normal.dot(&a.coords) - d)?;
        }
        Some(out)
    }

    /// The part of the segment `p -> q` inside the polygon, as its end points in the
    /// segment's direction, or `None` if the segment misses it (or only touches it).
    pub fn clip_segment(&self, p: Point, q: Point) -> Option<(Point, Point)> {
        let v = &self.vertices;
        let n = v.len();
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        let d = q - p;
        for i in 0..n {
            let (a, b) = (v[i], v[(i + 1) % n]);
            let e = b - a;
            // Inside is to the left of each edge: cross(e, x - a) >= 0.
            let at_p = e.x * (p.y - a.y) - e.y * (p.x - a.x);
            let rate = e.x * d.y - e.y * d.x;
            if rate == 0.0 {
                if at_p < 0.0 {
                    return None;
                }
            } else {
                let t = -at_p / rate;
                if rate > 0.0 {
                    t0 = t0.max(t);
                } else {
                    t1 = t1.min(t);
                }
            }
        }
        (t0 < t1).then(|| (p + d * t0, p + d * t1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn pts(v: &[(f64, f64)]) -> Vec<Point> {
        v.iter().map(|&(x, y)| Point::new(x, y)).collect()
    }

    #[test]
    fn an_inset_is_the_points_at_least_d_from_every_edge() {
        // Clockwise input: the inset does not depend on the orientation given.
        let tri = ConvexPolygon::new(&pts(&[(0.0, 0.0), (0.0, 10.0), (10.0, 0.0)])).unwrap();
        let d = 1.0;
        let inner = tri.inset(d).expect("an inset");
        // The inset of a triangle is the triangle of the incircle's centre scaled about it:
        // inradius r = area / semiperimeter; the inset's inradius is r - d.
        let r = 50.0 / (10.0 + 0.5 * 200f64.sqrt());
        let r_in = inner.area() / (0.5 * perimeter(&inner));
        assert_relative_eq!(r_in, r - d, epsilon = 1e-9);
        for p in inner.vertices() {
            assert!(p.x >= d - 1e-9 && p.y >= d - 1e-9, "{p:?}");
            // distance to the hypotenuse x + y = 10
            assert!((10.0 - p.x - p.y) / 2f64.sqrt() >= d - 1e-9, "{p:?}");
        }
        assert!(tri.inset(r + 0.1).is_none());
        let sq = ConvexPolygon::rectangle(Point::new(0.0, 0.0), Point::new(100.0, 50.0)).unwrap();
        let i = sq.inset(2.5).unwrap();
        assert_eq!(i.bounds(), (Point::new(2.5, 2.5), Point::new(97.5, 47.5)));
    }

    fn perimeter(p: &ConvexPolygon) -> f64 {
        let v = p.vertices();
        (0..v.len())
            .map(|k| (v[(k + 1) % v.len()] - v[k]).norm())
            .sum()
    }

    #[test]
    fn a_clipped_segment_is_its_part_inside() {
        let sq = ConvexPolygon::rectangle(Point::new(0.0, 0.0), Point::new(10.0, 10.0)).unwrap();
        let (a, b) = sq
            .clip_segment(Point::new(-5.0, 5.0), Point::new(15.0, 5.0))
            .unwrap();
        assert_relative_eq!(a.x, 0.0, epsilon = 1e-12);
        assert_relative_eq!(b.x, 10.0, epsilon = 1e-12);
        // Inside throughout: itself; direction kept.
        let (a, b) = sq
            .clip_segment(Point::new(8.0, 2.0), Point::new(2.0, 8.0))
            .unwrap();
        assert_eq!((a, b), (Point::new(8.0, 2.0), Point::new(2.0, 8.0)));
        // Outside, or along an edge's line outside: none.
        assert!(sq
            .clip_segment(Point::new(11.0, 0.0), Point::new(11.0, 10.0))
            .is_none());
        assert!(sq
            .clip_segment(Point::new(-3.0, 12.0), Point::new(12.0, 12.0))
            .is_none());
        // A diagonal through a corner's cut-off: its part between the two edges.
        let (a, b) = sq
            .clip_segment(Point::new(-2.0, 4.0), Point::new(4.0, -2.0))
            .unwrap();
        assert_relative_eq!(a.x, 0.0, epsilon = 1e-12);
        assert_relative_eq!(a.y, 2.0, epsilon = 1e-12);
        assert_relative_eq!(b.x, 2.0, epsilon = 1e-12);
        assert_relative_eq!(b.y, 0.0, epsilon = 1e-12);
    }

    #[test]
    fn accepts_both_orientations_and_closing_vertex() {
        let ccw =
            ConvexPolygon::new(&pts(&[(0.0, 0.0), (2.0, 0.0), (2.0, 1.0), (0.0, 1.0)])).unwrap();
        let cw = ConvexPolygon::new(&pts(&[
            (0.0, 0.0),
            (0.0, 1.0),
            (2.0, 1.0),
            (2.0, 0.0),
            (0.0, 0.0),
        ]))
        .unwrap();
        assert_relative_eq!(ccw.area(), 2.0);
        assert_relative_eq!(cw.area(), 2.0);
        assert_relative_eq!(cw.centroid(), Point::new(1.0, 0.5));
        // Collinear midpoints are dropped.
        let mid = ConvexPolygon::new(&pts(&[
            (0.0, 0.0),
            (1.0, 0.0),
            (2.0, 0.0),
            (2.0, 1.0),
            (0.0, 1.0),
        ]))
        .unwrap();
        assert_eq!(mid.vertices().len(), 4);
    }

    #[test]
    fn rejects_bad_vertex_lists() {
        use PolygonError::*;
        assert_eq!(
            ConvexPolygon::new(&pts(&[(0.0, 0.0), (1.0, 0.0)])),
            Err(TooFewVertices(2))
        );
        assert_eq!(
            ConvexPolygon::new(&pts(&[(0.0, 0.0), (1.0, 1.0), (2.0, 2.0)])),
            Err(Degenerate)
        );
        assert_eq!(
            ConvexPolygon::new(&pts(&[(0.0, 0.0), (f64::NAN, 0.0), (1.0, 1.0)])),
            Err(NonFinite(1))
        );
        assert_eq!(
            ConvexPolygon::new(&pts(&[(0.0, 0.0), (0.0, 0.0), (1.0, 1.0), (0.0, 1.0)])),
            Err(DuplicateVertex(0, 1))
        );
        // An L shape (non-convex at its inner corner).
        let l = pts(&[
            (0.0, 0.0),
            (2.0, 0.0),
            (2.0, 1.0),
            (1.0, 1.0),
            (1.0, 2.0),
            (0.0, 2.0),
        ]);
        assert_eq!(ConvexPolygon::new(&l), Err(NonConvex(3)));
        // A bow tie: edges cross.
        let bow = pts(&[(0.0, 0.0), (1.0, 1.0), (1.0, 0.0), (0.0, 1.0)]);
        assert!(ConvexPolygon::new(&bow).is_err());
        // A pentagram turns one way but winds twice.
        let star: Vec<Point> = (0..5)
            .map(|k| {
                let t = std::f64::consts::TAU * f64::from(k * 2) / 5.0;
                Point::new(t.cos(), t.sin())
            })
            .collect();
        assert_eq!(ConvexPolygon::new(&star), Err(SelfIntersecting));
    }

    #[test]
    fn contains_and_project() {
        let sq = ConvexPolygon::rectangle(Point::new(0.0, 0.0), Point::new(1.0, 1.0)).unwrap();
        assert!(sq.contains(Point::new(0.5, 0.5)));
        assert!(sq.contains(Point::new(1.0, 0.5)));
        assert!(!sq.contains(Point::new(1.01, 0.5)));
        assert_eq!(sq.project(Point::new(0.2, 0.3)), Point::new(0.2, 0.3));
        assert_relative_eq!(sq.project(Point::new(2.0, 0.5)), Point::new(1.0, 0.5));
        assert_relative_eq!(sq.project(Point::new(-1.0, -3.0)), Point::new(0.0, 0.0));
    }

    #[test]
    fn clip_and_span() {
        let sq = ConvexPolygon::rectangle(Point::new(0.0, 0.0), Point::new(2.0, 2.0)).unwrap();
        let half = sq.clip(nalgebra::Vector2::new(1.0, 0.0), 1.0).unwrap();
        assert_relative_eq!(half.area(), 2.0, epsilon = 1e-12);
        let tri = sq.clip(nalgebra::Vector2::new(1.0, 1.0), 2.0).unwrap();
        assert_relative_eq!(tri.area(), 2.0, epsilon = 1e-12);
        assert!(sq.clip(nalgebra::Vector2::new(1.0, 0.0), -0.5).is_none());
        assert_eq!(
            sq.clip(nalgebra::Vector2::new(1.0, 0.0), 5.0)
                .unwrap()
                .area(),
            4.0
        );
        let (lo, hi) = tri.x_span(0.5).unwrap();
        assert_relative_eq!(lo, 0.0);
        assert_relative_eq!(hi, 1.5);
        assert!(tri.x_span(3.0).is_none());
    }
}
