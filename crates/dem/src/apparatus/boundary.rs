//! The flexible boundary of a near-circular sample (docs/method.md §3): the boundary discs are the discs
//! whose centres are the vertices of the convex hull of all disc centres; the sample area V is
//! the area of that polygon.
//!
//! The hull is found by Andrew's monotone chain. The x-order of the centres is kept between
//! updates and re-sorted by insertion sort, which is O(N) for the nearly sorted order a
//! quasi-static sample keeps, so an update costs O(N). Measured (test
//! `hull_update_is_cheap_next_to_a_cycle`, 400 discs): an update costs 0.4–0.8 of one cycle,
//! so the apparatus refreshes the hull every `update_every` = 10 cycles (4–8% overhead) and
//! at every measurement, not every cycle. Discs move ~1e-5 of a radius per cycle in a
//! quasi-static test, so a disc that crosses a side joins the boundary at most 10 cycles late.
//!
//! Polygon vertices are counter-clockwise; the outward normal of side a→b is
//! (b − a) rotated by −90°, i.e. (dy, −dx)/|b − a|.

use serde::{Deserialize, Serialize};

use crate::engine::world::World;

/// One side of the boundary polygon, from vertex disc `a` to vertex disc `b` (counter-clockwise).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Side {
    pub a: usize,
    pub b: usize,
    /// Outward unit normal e.
    pub normal: [f64; 2],
    /// Side length S.
    pub length: f64,
}

/// The boundary discs and the polygon through their centres.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Boundary {
    /// Hull vertices, counter-clockwise, as disc indices (no collinear vertices).
    pub vertices: Vec<usize>,
    /// `is_boundary[k]`: disc k is a hull vertex.
    pub is_boundary: Vec<bool>,
    /// Polygon area V.
    pub area: f64,
    /// Polygon centroid x_c, the centre of the applied strain rate (4.20).
    pub centroid: [f64; 2],
    /// Disc indices sorted by (x, y) at the last update (kept to make the next sort O(N)).
    order: Vec<usize>,
    /// Hull updates that changed the vertex set.
    pub changes: u64,
}

/// Every disc's centre, in disc order.
pub fn centres(w: &World) -> Vec<[f64; 2]> {
    w.discs.kin.iter().map(|k| [k.x, k.y]).collect()
}

fn cross(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

fn less(p: [f64; 2], q: [f64; 2]) -> bool {
    p[0] < q[0] || (p[0] == q[0] && p[1] < q[1])
}

/// Convex hull (monotone chain) of points `sorted` by (x, y). Returns the vertices'
/// positions in `sorted`, counter-clockwise starting from the lowest-x point; collinear
/// points are left out.
fn chain(sorted: &[[f64; 2]]) -> Vec<usize> {
    let n = sorted.len();
    if n < 3 {
        return (0..n).collect();
    }
    // The stack holds each vertex's position beside its index, so a turn test reads the
    // stack's top, not `sorted` through two indices (the chain was 2.7% of a test's
    // instructions). The tests and their order are the same.
    let mut h: Vec<(usize, [f64; 2])> = Vec::with_capacity(64);
    let turns_right = |h: &[(usize, [f64; 2])], floor: usize, p: [f64; 2]| {
        let m = h.len();
        m >= floor && cross(h[m - 2].1, h[m - 1].1, p) <= 0.0
    };
    for (k, &p) in sorted.iter().enumerate() {
        while turns_right(&h, 2, p) {
            h.pop();
        }
        h.push((k, p));
    }
    let lower = h.len() + 1;
    for (k, &p) in sorted[..n - 1].iter().enumerate().rev() {
        while turns_right(&h, lower, p) {
            h.pop();
        }
        h.push((k, p));
    }
    h.pop();
    h.into_iter().map(|(k, _)| k).collect()
}

/// Convex hull of a point set, counter-clockwise (for tests and one-off use).
pub fn convex_hull(points: &[[f64; 2]]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by(|&a, &b| points[a][0].total_cmp(&points[b][0]).then(points[a][1].total_cmp(&points[b][1])));
    let sorted: Vec<[f64; 2]> = order.iter().map(|&k| points[k]).collect();
    chain(&sorted).into_iter().map(|s| order[s]).collect()
}

/// Area and centroid of a simple polygon given counter-clockwise (shoelace formula).
pub fn polygon_area_centroid(p: &[[f64; 2]]) -> (f64, [f64; 2]) {
    let n = p.len();
    if n < 3 {
        return (0.0, if n == 0 { [0.0; 2] } else { p[0] });
    }
    // Relative to the first vertex for accuracy.
    let o = p[0];
    let (mut a2, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for k in 1..n - 1 {
        let (u, v) = ([p[k][0] - o[0], p[k][1] - o[1]], [p[k + 1][0] - o[0], p[k + 1][1] - o[1]]);
        let c = u[0] * v[1] - u[1] * v[0];
        a2 += c;
        cx += c * (u[0] + v[0]);
        cy += c * (u[1] + v[1]);
    }
    if a2 == 0.0 {
        return (0.0, o);
    }
    (0.5 * a2, [o[0] + cx / (3.0 * a2), o[1] + cy / (3.0 * a2)])
}

impl Boundary {
    /// The boundary of the world's current disc centres.
    pub fn new(w: &World) -> Self {
        let mut b = Boundary::default();
        b.update(w);
        b.changes = 0;
        b
    }

    /// Recompute the hull of the current centres. Returns true if the vertex set changed.
    pub fn update(&mut self, w: &World) -> bool {
        self.update_at(&centres(w))
    }

    /// [`Boundary::update`] for the centres `pts` (the world's, in disc order).
    pub fn update_at(&mut self, pts: &[[f64; 2]]) -> bool {
        if self.order.len() != pts.len() {
            self.order = (0..pts.len()).collect();
            self.order.sort_by(|&a, &b| pts[a][0].total_cmp(&pts[b][0]).then(pts[a][1].total_cmp(&pts[b][1])));
        }
        // Insertion sort: O(N) when the order barely changed since the last update. It moves
        // the points with their indices, so that the sort and the chain read memory in order
        // (through the indices they cost 5% of a Table 5.1 job).
        let o = &mut self.order;
        let mut sorted: Vec<[f64; 2]> = o.iter().map(|&k| pts[k]).collect();
        for i in 1..o.len() {
            let (k, p) = (o[i], sorted[i]);
            let mut j = i;
            while j > 0 && less(p, sorted[j - 1]) {
                o[j] = o[j - 1];
                sorted[j] = sorted[j - 1];
                j -= 1;
            }
            o[j] = k;
            sorted[j] = p;
        }
        let hull: Vec<usize> = chain(&sorted).into_iter().map(|s| o[s]).collect();
        let changed = hull != self.vertices;
        if changed {
            if self.is_boundary.len() != pts.len() {
                self.is_boundary = vec![false; pts.len()];
            }
            for &k in &self.vertices {
                self.is_boundary[k] = false;
            }
            for &k in &hull {
                self.is_boundary[k] = true;
            }
            self.vertices = hull;
            self.changes += 1;
        }
        let poly: Vec<[f64; 2]> = self.vertices.iter().map(|&k| pts[k]).collect();
        let (a, c) = polygon_area_centroid(&poly);
        self.area = a;
        self.centroid = c;
        changed
    }

    /// Recompute only the polygon area and centroid for the current vertex set.
    pub fn update_area(&mut self, w: &World) {
        let poly: Vec<[f64; 2]> =
            self.vertices.iter().map(|&k| [w.discs.kin[k].x, w.discs.kin[k].y]).collect();
        let (a, c) = polygon_area_centroid(&poly);
        self.area = a;
        self.centroid = c;
    }

    /// The polygon's sides with outward normals and lengths, for the current positions.
    pub fn sides(&self, w: &World) -> Vec<Side> {
        let n = self.vertices.len();
        let kin = &w.discs.kin;
        (0..n)
            .map(|s| {
                let (a, b) = (self.vertices[s], self.vertices[(s + 1) % n]);
                let (dx, dy) = (kin[b].x - kin[a].x, kin[b].y - kin[a].y);
                let length = dx.hypot(dy);
                let normal = if length > 0.0 { [dy / length, -dx / length] } else { [0.0; 2] };
                Side { a, b, normal, length }
            })
            .collect()
    }

    /// Area V_in of the region the contact stress (4.16) averages over: the polygon inset by
    /// the boundary discs' mean radius r̄_b,
    ///
    ///     V_in = V − P r̄_b + r̄_b² Σ tan(χ/2)
    ///
    /// (P the perimeter, χ the turning angle at each vertex; exact for a convex polygon while
    /// no side shrinks to nothing, ≈ V − P r̄_b + π r̄_b² for a near-circular one).
    ///
    /// Why: (4.16) sums the contacts of the non-boundary discs only. By their equilibrium that
    /// sum is the moment of the forces the boundary discs exert on them, which act about one
    /// boundary-disc radius inside the polygon through the boundary centres; the strip between
    /// holds the boundary discs' inner halves, whose own contacts (4.16) leaves out. Dividing by
    /// the whole V instead under-reports the stress by the strip's share, 2 r̄_b / R ∝ 1/√N
    /// (4.6% at 1000 discs). The hull area V itself stays the sample area for the void ratio
    /// and for the strain (4.17). A degenerate boundary (fewer than 3 vertices, or so few discs
    /// that the inset vanishes) keeps V.
    pub fn inner_area(&self, w: &World) -> f64 {
        let n = self.vertices.len();
        if n < 3 {
            return self.area;
        }
        let kin = &w.discs.kin;
        let at = |s: usize| {
            let k = &kin[self.vertices[s % n]];
            [k.x, k.y]
        };
        let d = self.vertices.iter().map(|&k| kin[k].r).sum::<f64>() / n as f64;
        let (mut perimeter, mut tan_sum) = (0.0, 0.0);
        for s in 0..n {
            let (p, k, q) = (at(s + n - 1), at(s), at(s + 1));
            let (u, v) = ([k[0] - p[0], k[1] - p[1]], [q[0] - k[0], q[1] - k[1]]);
            perimeter += v[0].hypot(v[1]);
            let turn = (u[0] * v[1] - u[1] * v[0]).atan2(u[0] * v[0] + u[1] * v[1]);
            tan_sum += (0.5 * turn).tan();
        }
        let inner = self.area - perimeter * d + d * d * tan_sum;
        if inner > 0.0 { inner } else { self.area }
    }

    /// Is the point strictly outside the polygon of the current vertex positions (beyond some
    /// side)? A disc whose centre is outside must become a boundary disc.
    pub fn outside(&self, w: &World, p: [f64; 2]) -> bool {
        let n = self.vertices.len();
        let kin = &w.discs.kin;
        (0..n).any(|s| {
            let (a, b) = (&kin[self.vertices[s]], &kin[self.vertices[(s + 1) % n]]);
            cross([a.x, a.y], [b.x, b.y], p) < 0.0
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_with_inner_and_collinear_points() {
        let p = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5], [0.5, 0.0]];
        let h = convex_hull(&p);
        assert_eq!(h, vec![0, 1, 2, 3]);
        let poly: Vec<_> = h.iter().map(|&k| p[k]).collect();
        let (a, c) = polygon_area_centroid(&poly);
        assert!((a - 1.0).abs() < 1e-15);
        assert!((c[0] - 0.5).abs() < 1e-15 && (c[1] - 0.5).abs() < 1e-15);
    }

    /// The inset area of a square of side L by d is (L − 2d)²; of a regular n-gon with
    /// circumradius ρ by d, that of the n-gon with apothem ρ cos(π/n) − d.
    #[test]
    fn inner_area_is_the_inset_polygon() {
        use crate::engine::{domain::Domain, material::DiscType, world::World};
        let corners = |pts: &[[f64; 2]], r: f64| {
            let mut w = World::new(vec![DiscType::thesis(r, 0.5)], Domain::Open).unwrap();
            for p in pts {
                w.add_disc(p[0], p[1], 0);
            }
            let b = Boundary::new(&w);
            b.inner_area(&w)
        };
        let a = corners(&[[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0], [5.0, 5.0]], 1.5);
        assert!((a - 49.0).abs() < 1e-12, "{a}");
        let (n, rho, d) = (24, 20.0, 1.0);
        let pts: Vec<[f64; 2]> = (0..n)
            .map(|k| {
                let t = std::f64::consts::TAU * k as f64 / n as f64;
                [rho * t.cos(), rho * t.sin()]
            })
            .collect();
        let apothem = rho * (std::f64::consts::PI / n as f64).cos() - d;
        let exact = n as f64 * apothem * apothem * (std::f64::consts::PI / n as f64).tan();
        let a = corners(&pts, d);
        assert!((a - exact).abs() < 1e-9 * exact, "{a} vs {exact}");
    }
}
