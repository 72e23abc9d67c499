//! The union of polygons with holes (geo's boolean operations), as
//! BEV-Planner's road boundary needs: `shapely.ops.unary_union` of the
//! map's road_segment and lane polygons, then its rings.

use geo::{Coord, LineString, Orient, Polygon, orient::Direction};

/// A polygon with holes: an exterior ring and hole rings, each a list of
/// vertices without the closing repeat (a repeated first vertex is allowed).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PolygonWithHoles {
    /// The outer ring.
    pub exterior: Vec<[f64; 2]>,
    /// PolygonWithHoles cut out of it.
    pub holes: Vec<Vec<[f64; 2]>>,
}

fn line(ring: &[[f64; 2]]) -> LineString<f64> {
    LineString::new(ring.iter().map(|p| Coord { x: p[0], y: p[1] }).collect())
}

fn open(ring: &LineString<f64>) -> Vec<[f64; 2]> {
    let mut out: Vec<[f64; 2]> = ring.coords().map(|c| [c.x, c.y]).collect();
    if out.len() > 1 && out.first() == out.last() {
        out.pop();
    }
    out
}

/// The union of `polygons` as disjoint polygons with holes (the same region
/// as `shapely.ops.unary_union`, checked by `scripts/crosscheck`).
///
/// Input rings may wind either way: each polygon is oriented (exterior
/// counter-clockwise, holes clockwise) before the union, since geo's
/// `unary_union` takes its fill rule from the first ring. PolygonWithHoles with fewer
/// than three vertices or a non-finite coordinate enclose nothing and are left
/// out. Output exteriors wind counter-clockwise and holes clockwise; rings are
/// open (no repeated closing vertex).
pub fn union(polygons: &[PolygonWithHoles]) -> Vec<PolygonWithHoles> {
    let usable = |r: &[[f64; 2]]| r.len() >= 3 && r.iter().flatten().all(|v| v.is_finite());
    let oriented: Vec<Polygon<f64>> = polygons
        .iter()
        .filter(|p| usable(&p.exterior))
        .map(|p| {
            Polygon::new(
                line(&p.exterior),
                p.holes
                    .iter()
                    .filter(|h| usable(h))
                    .map(|h| line(h))
                    .collect(),
            )
            .orient(Direction::Default)
        })
        .collect();
    if oriented.is_empty() {
        return Vec::new();
    }
    let merged = geo::unary_union(&oriented);
    let snap = Snap::new(&oriented);
    merged
        .0
        .iter()
        .map(|p| {
            let p = p.orient(Direction::Default);
            let ring = |r: &LineString<f64>| open(r).into_iter().map(|v| snap.get(v)).collect();
            PolygonWithHoles {
                exterior: ring(p.exterior()),
                holes: p.interiors().iter().map(ring).collect(),
            }
        })
        .collect()
}

/// geo's overlay works on an integer grid fitted to the inputs' extent, so
/// an input vertex comes back moved by up to ~1e-9 of the extent. `Snap`
/// puts such a vertex back exactly where the input had it (within 1e-7 of the
/// extent), so only the new vertices where outlines cross are computed ones.
struct Snap {
    cell: f64,
    vertices: std::collections::HashMap<(i64, i64), Vec<[f64; 2]>>,
}

impl Snap {
    fn new(polygons: &[Polygon<f64>]) -> Snap {
        let coords = || {
            polygons
                .iter()
                .flat_map(|p| std::iter::once(p.exterior()).chain(p.interiors()))
                .flat_map(|r| r.coords())
        };
        let extent = coords()
            .map(|c| c.x.abs().max(c.y.abs()))
            .fold(1.0, f64::max);
        let cell = extent * 1e-7;
        let mut vertices: std::collections::HashMap<(i64, i64), Vec<[f64; 2]>> = Default::default();
        for c in coords() {
            let key = ((c.x / cell).floor() as i64, (c.y / cell).floor() as i64);
            vertices.entry(key).or_default().push([c.x, c.y]);
        }
        Snap { cell, vertices }
    }

    /// The input vertex nearest to `v` within one cell, else `v`.
    fn get(&self, v: [f64; 2]) -> [f64; 2] {
        let (kx, ky) = (
            (v[0] / self.cell).floor() as i64,
            (v[1] / self.cell).floor() as i64,
        );
        let mut best = (self.cell, v);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for w in self.vertices.get(&(kx + dx, ky + dy)).into_iter().flatten() {
                    let d = (w[0] - v[0]).hypot(w[1] - v[1]);
                    if d <= best.0 {
                        best = (d, *w);
                    }
                }
            }
        }
        best.1
    }
}

/// The signed area of an open ring (shoelace): positive counter-clockwise.
pub fn ring_area(ring: &[[f64; 2]]) -> f64 {
    let n = ring.len();
    (0..n)
        .map(|i| {
            let (a, b) = (ring[i], ring[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum::<f64>()
        / 2.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(x0: f64, y0: f64, s: f64) -> Vec<[f64; 2]> {
        vec![[x0, y0], [x0 + s, y0], [x0 + s, y0 + s], [x0, y0 + s]]
    }

    fn area(ps: &[PolygonWithHoles]) -> f64 {
        ps.iter()
            .map(|p| ring_area(&p.exterior) + p.holes.iter().map(|h| ring_area(h)).sum::<f64>())
            .sum()
    }

    #[test]
    fn overlapping_squares_of_either_winding_merge_into_one_polygon() {
        let mut cw = square(1.0, 1.0, 2.0);
        cw.reverse();
        let u = union(&[
            PolygonWithHoles {
                exterior: square(0.0, 0.0, 2.0),
                holes: vec![],
            },
            PolygonWithHoles {
                exterior: cw,
                holes: vec![],
            },
        ]);
        assert_eq!(u.len(), 1);
        assert!((area(&u) - 7.0).abs() < 1e-12, "{}", area(&u));
        assert!(ring_area(&u[0].exterior) > 0.0);
    }

    #[test]
    fn a_hole_survives_unless_another_polygon_fills_it() {
        let holed = PolygonWithHoles {
            exterior: square(0.0, 0.0, 10.0),
            holes: vec![square(4.0, 4.0, 2.0)],
        };
        let u = union(std::slice::from_ref(&holed));
        assert_eq!(u.len(), 1);
        assert_eq!(u[0].holes.len(), 1);
        assert!(ring_area(&u[0].holes[0]) < 0.0);
        assert!((area(&u) - 96.0).abs() < 1e-12);
        let filled = union(&[
            holed,
            PolygonWithHoles {
                exterior: square(3.0, 3.0, 4.0),
                holes: vec![],
            },
        ]);
        assert_eq!(filled[0].holes.len(), 0);
        assert!((area(&filled) - 100.0).abs() < 1e-12);
    }

    #[test]
    fn degenerate_and_non_finite_rings_enclose_nothing() {
        let u = union(&[
            PolygonWithHoles {
                exterior: vec![[0.0, 0.0], [1.0, 1.0]],
                holes: vec![],
            },
            PolygonWithHoles {
                exterior: vec![[0.0, 0.0], [f64::NAN, 1.0], [1.0, 0.0]],
                holes: vec![],
            },
        ]);
        assert!(u.is_empty());
    }
}
